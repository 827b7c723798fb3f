//! The building under the tracks: floor plans per storey (PNG, JPEG or SVG, placed in the
//! building frame by a scale, a rotation and an origin, or by two points of known building
//! coordinates), the storey height, named entrances that sessions start at, and where the
//! building lies on the earth (when known) for WGS84 exports.
//!
//! The building frame is the frame of every position the server serves: metres north, east
//! and up of the building's origin, floors counted from 0.

use crate::error::ApiError;
use crate::error::WriteError;
use crate::store::{Conn, on};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};

/// Largest floor plan image accepted (bytes).
pub const MAX_PLAN_BYTES: usize = 32 * 1024 * 1024;
/// Largest side of a floor plan (pixels).
pub const MAX_PLAN_SIDE_PX: u32 = 20_000;
/// Scale of a plan that was never placed (m per pixel): 5 cm, a common scan.
pub const DEFAULT_SCALE_M_PER_PX: f64 = 0.05;
/// Lowest and highest floor a plan or an entrance may be on.
pub const FLOORS: std::ops::RangeInclusive<i32> = -20..=200;
/// Farthest a placed point may be from the building's origin (m).
pub const MAX_EXTENT_M: f64 = 100_000.0;
/// Longest name of a plan or an entrance (bytes).
pub const MAX_NAME: usize = 64;

/// Where the building lies on the earth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, remote = "Self")]
#[derive(utoipa::ToSchema)]
pub struct Geo {
    /// Latitude of the building's origin (degrees, WGS84), within ±89.9.
    #[schema(minimum = -89.9, maximum = 89.9)]
    pub lat: f64,
    /// Longitude of the building's origin (degrees, WGS84), within ±180.
    #[schema(minimum = -180.0, maximum = 180.0)]
    pub lon: f64,
    /// Bearing of the building's north axis, clockwise from true north (degrees).
    #[serde(default)]
    #[schema(minimum = -360.0, maximum = 360.0)]
    pub rotation_deg: f64,
}

impl Geo {
    /// WGS84 latitude and longitude (degrees) of a building-frame point, on the local
    /// tangent plane at the origin (spherical earth): plenty for a building.
    pub fn lat_lon(&self, north_m: f64, east_m: f64) -> (f64, f64) {
        const EARTH_RADIUS_M: f64 = 6_371_008.8;
        let (s, c) = self.rotation_deg.to_radians().sin_cos();
        // clockwise by the bearing: the building's north axis points to `rotation_deg`
        let (n, e) = if s == 0.0 {
            (north_m, east_m)
        } else {
            (c * north_m - s * east_m, s * north_m + c * east_m)
        };
        let mut lat = self.lat + (n / EARTH_RADIUS_M).to_degrees();
        let mut lon = self.lon + (e / (EARTH_RADIUS_M * self.lat.to_radians().cos())).to_degrees();
        // always valid WGS84: past a pole comes back down the other side, past ±180 wraps
        if lat.abs() > 90.0 {
            lat = 180.0f64.copysign(lat) - lat;
            lon += 180.0;
        }
        if lon.abs() > 180.0 {
            lon = (lon + 180.0).rem_euclid(360.0) - 180.0;
        }
        (lat, lon)
    }

    fn validate(&self) -> Result<(), ApiError> {
        if !(self.lat.is_finite() && self.lat.abs() <= 89.9) {
            return Err(invalid(format!(
                "lat must be within ±89.9°, got {}",
                self.lat
            )));
        }
        if !(self.lon.is_finite() && self.lon.abs() <= 180.0) {
            return Err(invalid(format!(
                "lon must be within ±180°, got {}",
                self.lon
            )));
        }
        check_degrees("rotation_deg", self.rotation_deg)
    }
}

/// `PUT /api/v1/building`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, remote = "Self")]
#[derive(utoipa::ToSchema)]
pub struct BuildingSettings {
    /// Height of one storey (m), for floors from height: 1 to 20.
    #[schema(minimum = 1.0, maximum = 20.0)]
    pub storey_height_m: f64,
    /// Where the building lies on the earth; `null`: not known (exports in local metres).
    #[serde(default)]
    pub geo: Option<Geo>,
}

impl BuildingSettings {
    /// Refuses what cannot be a building (422 `invalid-building`).
    pub fn validate(&self) -> Result<(), ApiError> {
        if !(self.storey_height_m.is_finite() && (1.0..=20.0).contains(&self.storey_height_m)) {
            return Err(invalid(format!(
                "storey_height_m must be 1 to 20 m, got {}",
                self.storey_height_m
            )));
        }
        self.geo.as_ref().map_or(Ok(()), Geo::validate)
    }
}

/// How a plan's pixels lie in the building frame: pixel (x right, y down) goes to
/// `east = origin_east + s (x cos r - y sin r)`, `north = origin_north - s (x sin r + y cos r)`,
/// with `s` the scale and `r` the rotation (clockwise seen from above: 90 puts the top of
/// the image to the building's east).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, sqlx::FromRow)]
#[serde(deny_unknown_fields, remote = "Self")]
#[derive(utoipa::ToSchema)]
pub struct Placement {
    /// Metres per pixel.
    #[schema(minimum = 0.0001, maximum = 10.0)]
    pub scale_m_per_px: f64,
    /// Rotation of the image (degrees, clockwise).
    #[serde(default)]
    #[schema(minimum = -360.0, maximum = 360.0)]
    pub rotation_deg: f64,
    /// Building easting of the image's top-left corner (m).
    #[serde(default)]
    #[schema(minimum = -100_000.0, maximum = 100_000.0)]
    pub origin_east_m: f64,
    /// Building northing of the image's top-left corner (m).
    #[serde(default)]
    #[schema(minimum = -100_000.0, maximum = 100_000.0)]
    pub origin_north_m: f64,
}

impl Placement {
    /// The building point (east, north) of pixel (x, y).
    pub fn to_building(&self, x: f64, y: f64) -> (f64, f64) {
        let (s, c) = self.rotation_deg.to_radians().sin_cos();
        let k = self.scale_m_per_px;
        (
            self.origin_east_m + k * (x * c - y * s),
            self.origin_north_m - k * (x * s + y * c),
        )
    }

    /// The placement that sends two pixels to two building points: a similarity (scale,
    /// rotation, shift). Written as complex numbers `b = o + k u` with `u = x - i y` and
    /// `b = east + i north`, `k = (b2 - b1) / (u2 - u1)`.
    pub fn from_points(p: &[PlanPoint; 2]) -> Result<Self, ApiError> {
        let (ux, uy) = (p[1].x_px - p[0].x_px, -(p[1].y_px - p[0].y_px));
        let (bx, by) = (p[1].east_m - p[0].east_m, p[1].north_m - p[0].north_m);
        let du = ux * ux + uy * uy;
        if du < 100.0 {
            return Err(invalid(
                "the two pixels must be at least 10 px apart".to_owned(),
            ));
        }
        if bx * bx + by * by < 0.01 {
            return Err(invalid(
                "the two building points must be at least 10 cm apart".to_owned(),
            ));
        }
        // k = b / u
        let (kr, ki) = ((bx * ux + by * uy) / du, (by * ux - bx * uy) / du);
        let scale = kr.hypot(ki);
        let rotation_deg = -ki.atan2(kr).to_degrees();
        // o = b1 - k u1
        let (u1x, u1y) = (p[0].x_px, -p[0].y_px);
        let placement = Self {
            scale_m_per_px: scale,
            rotation_deg,
            origin_east_m: p[0].east_m - (kr * u1x - ki * u1y),
            origin_north_m: p[0].north_m - (kr * u1y + ki * u1x),
        };
        placement.validate()?;
        Ok(placement)
    }

    fn validate(&self) -> Result<(), ApiError> {
        let s = self.scale_m_per_px;
        if !(s.is_finite() && (1e-4..=10.0).contains(&s)) {
            return Err(invalid(format!(
                "scale_m_per_px must be 0.0001 to 10 m per pixel, got {s}"
            )));
        }
        check_degrees("rotation_deg", self.rotation_deg)?;
        check_metres("origin_east_m", self.origin_east_m)?;
        check_metres("origin_north_m", self.origin_north_m)
    }
}

impl Default for Placement {
    fn default() -> Self {
        Self {
            scale_m_per_px: DEFAULT_SCALE_M_PER_PX,
            rotation_deg: 0.0,
            origin_east_m: 0.0,
            origin_north_m: 0.0,
        }
    }
}

/// A pixel of a plan and the building point it shows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, remote = "Self")]
#[derive(utoipa::ToSchema)]
pub struct PlanPoint {
    /// Pixel column (from the left).
    #[schema(minimum = -100_000.0, maximum = 100_000.0)]
    pub x_px: f64,
    /// Pixel row (from the top).
    #[schema(minimum = -100_000.0, maximum = 100_000.0)]
    pub y_px: f64,
    /// Building easting (m).
    #[schema(minimum = -100_000.0, maximum = 100_000.0)]
    pub east_m: f64,
    /// Building northing (m).
    #[schema(minimum = -100_000.0, maximum = 100_000.0)]
    pub north_m: f64,
}

/// Two pixels of a plan and the building points they show.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, remote = "Self")]
#[derive(utoipa::ToSchema)]
pub struct PlanPoints {
    /// The two points.
    pub points: [PlanPoint; 2],
}

strider_protocol::object_only!(
    Geo,
    BuildingSettings,
    Placement,
    PlanPoint,
    PlanPoints,
    NewEntrance
);

/// `PUT /api/v1/building/plans/{floor}/placement`: a placement, or two points.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(untagged)]
#[derive(utoipa::ToSchema)]
pub enum PlacementRequest {
    /// Two pixels and the building points they show.
    Points(PlanPoints),
    /// Scale, rotation and origin.
    Placement(Placement),
}

impl PlacementRequest {
    /// The placement asked for (422 `invalid-building` if it cannot be one).
    pub fn placement(&self) -> Result<Placement, ApiError> {
        match self {
            Self::Points(PlanPoints { points }) => {
                for p in points {
                    let ok = [p.x_px, p.y_px, p.east_m, p.north_m]
                        .iter()
                        .all(|v| v.is_finite() && v.abs() <= MAX_EXTENT_M);
                    if !ok {
                        return Err(invalid(format!(
                            "plan points must be finite and within {MAX_EXTENT_M}: {p:?}"
                        )));
                    }
                }
                Placement::from_points(points)
            }
            Self::Placement(p) => {
                p.validate()?;
                Ok(*p)
            }
        }
    }
}

/// The kinds of image a plan may be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
pub enum MediaType {
    /// PNG.
    #[serde(rename = "image/png")]
    Png,
    /// JPEG.
    #[serde(rename = "image/jpeg")]
    Jpeg,
    /// SVG.
    #[serde(rename = "image/svg+xml")]
    Svg,
}

impl MediaType {
    /// The MIME type.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Png => "image/png",
            Self::Jpeg => "image/jpeg",
            Self::Svg => "image/svg+xml",
        }
    }

    /// The type named by a `Content-Type` value (parameters ignored).
    pub fn parse(content_type: &str) -> Option<Self> {
        let essence = content_type.split(';').next()?.trim().to_ascii_lowercase();
        [Self::Png, Self::Jpeg, Self::Svg]
            .into_iter()
            .find(|m| m.as_str() == essence)
    }
}

impl TryFrom<String> for MediaType {
    type Error = String;

    /// The type as stored.
    fn try_from(stored: String) -> Result<Self, String> {
        Self::parse(&stored).ok_or_else(|| format!("unknown media type {stored:?}"))
    }
}

/// A plan image's size in pixels, read from the image itself: PNG and JPEG from their
/// headers, SVG from the root element's `width` and `height` (or its `viewBox`). Refuses
/// what is not an image of the type it claims (422 `invalid-plan`).
pub fn image_size(media: MediaType, bytes: &[u8]) -> Result<(u32, u32), ApiError> {
    let bad = |m: String| ApiError::unprocessable("invalid-plan", m);
    let (w, h) = match media {
        MediaType::Png | MediaType::Jpeg => {
            let kind = imagesize::image_type(bytes)
                .map_err(|e| bad(format!("not a readable image: {e}")))?;
            let expected = match media {
                MediaType::Png => imagesize::ImageType::Png,
                _ => imagesize::ImageType::Jpeg,
            };
            if kind != expected {
                return Err(bad(format!(
                    "the body is {kind:?}, not the {} its Content-Type says",
                    media.as_str()
                )));
            }
            let size = imagesize::blob_size(bytes)
                .map_err(|e| bad(format!("not a readable {}: {e}", media.as_str())))?;
            (size.width as f64, size.height as f64)
        }
        MediaType::Svg => svg_size(bytes).map_err(bad)?,
    };
    let side = MAX_PLAN_SIDE_PX as f64;
    if !(w >= 1.0 && h >= 1.0 && w <= side && h <= side) {
        return Err(bad(format!(
            "a plan is 1 to {MAX_PLAN_SIDE_PX} px on each side, this one {w} x {h}"
        )));
    }
    Ok((w.round() as u32, h.round() as u32))
}

fn svg_size(bytes: &[u8]) -> Result<(f64, f64), String> {
    let text = std::str::from_utf8(bytes).map_err(|_| "an SVG must be UTF-8 text".to_owned())?;
    let doc = roxmltree::Document::parse(text).map_err(|e| format!("not well-formed SVG: {e}"))?;
    let root = doc.root_element();
    if root.tag_name().name() != "svg" {
        return Err(format!(
            "the root element is <{}>, not <svg>",
            root.tag_name().name()
        ));
    }
    // a length in px (or unitless); other units have no pixel size
    let length = |name: &str| -> Option<f64> {
        let v = root.attribute(name)?.trim();
        let v = v.strip_suffix("px").unwrap_or(v);
        v.parse::<f64>().ok().filter(|x| x.is_finite() && *x > 0.0)
    };
    let view_box = root.attribute("viewBox").and_then(|v| {
        let n: Vec<f64> = v
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .filter_map(|s| s.parse().ok())
            .collect();
        (n.len() == 4 && n[2] > 0.0 && n[3] > 0.0).then(|| (n[2], n[3]))
    });
    match (length("width"), length("height"), view_box) {
        (Some(w), Some(h), _) => Ok((w, h)),
        (_, _, Some((w, h))) => Ok((w, h)),
        _ => Err(
            "an SVG plan needs width and height in pixels, or a viewBox, on its <svg>".to_owned(),
        ),
    }
}

/// A stored floor plan, without its image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, sqlx::FromRow, utoipa::ToSchema)]
pub struct PlanInfo {
    /// The storey it shows.
    pub floor: i32,
    /// The storey's name ("ground", "2nd floor").
    pub name: String,
    /// The image's type.
    #[sqlx(try_from = "String")]
    pub media_type: MediaType,
    /// Image width (px).
    #[sqlx(try_from = "i64")]
    pub width_px: u32,
    /// Image height (px).
    #[sqlx(try_from = "i64")]
    pub height_px: u32,
    /// Image size (bytes).
    #[sqlx(try_from = "i64")]
    pub bytes: u64,
    /// Where it lies in the building frame.
    #[sqlx(flatten)]
    pub placement: Placement,
    /// When it was last changed (ms, server clock): the image URL's version.
    pub updated_ms: i64,
}

/// A named start point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, sqlx::FromRow, utoipa::ToSchema)]
pub struct Entrance {
    /// Its id.
    pub id: i64,
    /// Its name, unique in the building.
    pub name: String,
    /// Floor.
    pub floor: i32,
    /// Building northing (m).
    pub north_m: f64,
    /// Building easting (m).
    pub east_m: f64,
    /// Height (m).
    pub up_m: f64,
    /// Which way one faces going in (degrees clockwise from the building's north): the
    /// direction of a session's first strides when its heading is relative to its start.
    pub heading_deg: f64,
}

/// `POST /api/v1/building/entrances`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, remote = "Self")]
#[derive(utoipa::ToSchema)]
pub struct NewEntrance {
    /// Name (1 to 64 bytes, unique).
    #[schema(min_length = 1, max_length = 64, pattern = "\\S")]
    pub name: String,
    /// Floor.
    #[serde(default)]
    #[schema(minimum = -20, maximum = 200)]
    pub floor: i32,
    /// Building northing (m).
    #[schema(minimum = -100_000.0, maximum = 100_000.0)]
    pub north_m: f64,
    /// Building easting (m).
    #[schema(minimum = -100_000.0, maximum = 100_000.0)]
    pub east_m: f64,
    /// Height (m), within 1 km as an anchor's (a session starts here); default 0.
    #[serde(default)]
    #[schema(minimum = -1_000.0, maximum = 1_000.0)]
    pub up_m: f64,
    /// Which way one faces going in (degrees); default 0.
    #[serde(default)]
    #[schema(minimum = -360.0, maximum = 360.0)]
    pub heading_deg: f64,
}

impl NewEntrance {
    /// Refuses what cannot be an entrance (422 `invalid-building`).
    pub fn validate(&self) -> Result<(), ApiError> {
        check_name(&self.name)?;
        check_floor(self.floor)?;
        check_metres("north_m", self.north_m)?;
        check_metres("east_m", self.east_m)?;
        // a session starts here: within an anchor's height
        if !(self.up_m.is_finite() && self.up_m.abs() <= strider_protocol::MAX_ANCHOR_UP_M) {
            return Err(invalid(format!(
                "up_m must be within {} m, got {}",
                strider_protocol::MAX_ANCHOR_UP_M,
                self.up_m
            )));
        }
        check_degrees("heading_deg", self.heading_deg)
    }
}

/// `GET /api/v1/building`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct BuildingView {
    /// Height of one storey (m).
    pub storey_height_m: f64,
    /// Where it lies on the earth, when known.
    pub geo: Option<Geo>,
    /// Its plans, by floor.
    pub plans: Vec<PlanInfo>,
    /// Its entrances, by name.
    pub entrances: Vec<Entrance>,
}

fn invalid(message: String) -> ApiError {
    ApiError::unprocessable("invalid-building", message)
}

/// An angle of the building: finite, within ±360°.
fn check_degrees(what: &str, v: f64) -> Result<(), ApiError> {
    if v.is_finite() && v.abs() <= 360.0 {
        return Ok(());
    }
    Err(invalid(format!("{what} must be within ±360°, got {v}")))
}

/// A length of the building: finite, within [`MAX_EXTENT_M`] of its origin.
fn check_metres(what: &str, v: f64) -> Result<(), ApiError> {
    if v.is_finite() && v.abs() <= MAX_EXTENT_M {
        return Ok(());
    }
    Err(invalid(format!(
        "{what} must be within {MAX_EXTENT_M} m, got {v}"
    )))
}

/// A plan's or an entrance's name: 1 to 64 bytes, printable.
pub fn check_name(name: &str) -> Result<(), ApiError> {
    if name.trim().is_empty() || name.len() > MAX_NAME || name.chars().any(char::is_control) {
        return Err(invalid(format!(
            "names are 1 to {MAX_NAME} bytes of printable text, got {name:?}"
        )));
    }
    Ok(())
}

/// A floor within [`FLOORS`].
pub fn check_floor(floor: i32) -> Result<(), ApiError> {
    if !FLOORS.contains(&floor) {
        return Err(invalid(format!(
            "floors are {} to {}, got {floor}",
            FLOORS.start(),
            FLOORS.end()
        )));
    }
    Ok(())
}

/// A plan too large to take (413).
pub fn too_large() -> ApiError {
    ApiError::Rejected {
        status: StatusCode::PAYLOAD_TOO_LARGE,
        message: format!("a plan is at most {MAX_PLAN_BYTES} bytes"),
    }
}

// ---------------------------------------------------------------- storage

/// What the writer is asked to change.
#[derive(Debug)]
pub enum Change {
    /// Storey height and earth placement.
    Settings(BuildingSettings),
    /// A new or replaced plan image for `floor` (its placement kept when replaced).
    Plan {
        /// Floor.
        floor: i32,
        /// Name.
        name: String,
        /// Type.
        media_type: MediaType,
        /// Size (px).
        size: (u32, u32),
        /// The image.
        image: Vec<u8>,
    },
    /// A plan's placement.
    Place {
        /// Floor.
        floor: i32,
        /// Where.
        placement: Placement,
    },
    /// A plan removed.
    RemovePlan(i32),
    /// An entrance added.
    AddEntrance(NewEntrance),
    /// An entrance removed.
    RemoveEntrance(i64),
}

/// What a change did.
#[derive(Debug, Clone, PartialEq)]
pub enum Changed {
    /// The new settings.
    Settings(BuildingSettings),
    /// The plan as stored now.
    Plan(PlanInfo),
    /// The entrance as stored.
    Entrance(Entrance),
    /// Something was removed.
    Removed,
}

/// Applies `change` in the writer's transaction, at `now_ms`. What is missing or taken is
/// found before any statement could fail on it (a failed statement would roll back the
/// other commands of the group commit).
pub async fn apply(mut conn: Conn<'_>, change: Change, now_ms: i64) -> Result<Changed, WriteError> {
    let no_plan = |floor: i32| WriteError::Missing(format!("floor {floor} has no plan"));
    match change {
        Change::Settings(s) => {
            let sql = "INSERT INTO building (id, storey_height_m, lat, lon, rotation_deg, updated_ms) \
                 VALUES (1, $1, $2, $3, $4, $5) ON CONFLICT (id) DO UPDATE SET \
                 storey_height_m = excluded.storey_height_m, lat = excluded.lat, lon = excluded.lon, \
                 rotation_deg = excluded.rotation_deg, updated_ms = excluded.updated_ms";
            on!(conn, |c| sqlx::query(sql)
                .bind(s.storey_height_m)
                .bind(s.geo.map(|g| g.lat))
                .bind(s.geo.map(|g| g.lon))
                .bind(s.geo.map(|g| g.rotation_deg))
                .bind(now_ms)
                .execute(&mut *c)
                .await
                .map(|_| ()))?;
            Ok(Changed::Settings(s))
        }
        Change::Plan {
            floor,
            name,
            media_type,
            size,
            image,
        } => {
            let d = Placement::default();
            let sql = "INSERT INTO floor_plans (floor, name, media_type, width_px, height_px, image, \
                 scale_m_per_px, rotation_deg, origin_east_m, origin_north_m, updated_ms) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11) ON CONFLICT (floor) DO UPDATE SET \
                 name = excluded.name, media_type = excluded.media_type, width_px = excluded.width_px, \
                 height_px = excluded.height_px, image = excluded.image, updated_ms = excluded.updated_ms";
            on!(conn.reborrow(), |c| sqlx::query(sql)
                .bind(floor)
                .bind(&name)
                .bind(media_type.as_str())
                .bind(i64::from(size.0))
                .bind(i64::from(size.1))
                .bind(&image)
                .bind(d.scale_m_per_px)
                .bind(d.rotation_deg)
                .bind(d.origin_east_m)
                .bind(d.origin_north_m)
                .bind(now_ms)
                .execute(&mut *c)
                .await
                .map(|_| ()))?;
            plan_on(conn, floor)
                .await?
                .map(Changed::Plan)
                .ok_or_else(|| no_plan(floor))
        }
        Change::Place { floor, placement } => {
            if plan_on(conn.reborrow(), floor).await?.is_none() {
                return Err(no_plan(floor));
            }
            let sql = "UPDATE floor_plans SET scale_m_per_px = $1, rotation_deg = $2, origin_east_m = $3, \
                 origin_north_m = $4, updated_ms = $5 WHERE floor = $6";
            on!(conn.reborrow(), |c| sqlx::query(sql)
                .bind(placement.scale_m_per_px)
                .bind(placement.rotation_deg)
                .bind(placement.origin_east_m)
                .bind(placement.origin_north_m)
                .bind(now_ms)
                .bind(floor)
                .execute(&mut *c)
                .await
                .map(|_| ()))?;
            plan_on(conn, floor)
                .await?
                .map(Changed::Plan)
                .ok_or_else(|| no_plan(floor))
        }
        Change::RemovePlan(floor) => {
            let done = on!(conn, |c| sqlx::query(
                "DELETE FROM floor_plans WHERE floor = $1"
            )
            .bind(floor)
            .execute(&mut *c)
            .await
            .map(|d| d.rows_affected()))?;
            if done == 0 {
                return Err(no_plan(floor));
            }
            Ok(Changed::Removed)
        }
        Change::AddEntrance(e) => {
            let taken: Option<i64> = on!(conn.reborrow(), |c| sqlx::query_scalar(
                "SELECT id FROM entrances WHERE name = $1"
            )
            .bind(&e.name)
            .fetch_optional(&mut *c)
            .await)?;
            if taken.is_some() {
                return Err(WriteError::Taken(format!(
                    "an entrance named {:?} exists",
                    e.name
                )));
            }
            let sql = "INSERT INTO entrances (name, floor, north_m, east_m, up_m, heading_deg, created_ms) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7) RETURNING id";
            let id: i64 = on!(conn, |c| sqlx::query_scalar(sql)
                .bind(&e.name)
                .bind(e.floor)
                .bind(e.north_m)
                .bind(e.east_m)
                .bind(e.up_m)
                .bind(e.heading_deg)
                .bind(now_ms)
                .fetch_one(&mut *c)
                .await)?;
            Ok(Changed::Entrance(Entrance {
                id,
                name: e.name,
                floor: e.floor,
                north_m: e.north_m,
                east_m: e.east_m,
                up_m: e.up_m,
                heading_deg: e.heading_deg,
            }))
        }
        Change::RemoveEntrance(id) => {
            let done = on!(conn, |c| sqlx::query("DELETE FROM entrances WHERE id = $1")
                .bind(id)
                .execute(&mut *c)
                .await
                .map(|d| d.rows_affected()))?;
            if done == 0 {
                return Err(WriteError::Missing(format!("no entrance has id {id}")));
            }
            Ok(Changed::Removed)
        }
    }
}

/// The columns of [`PlanInfo`] (read by name; the image's length as a 64-bit integer in
/// both dialects).
const PLAN_COLUMNS: &str = "floor, name, media_type, width_px, height_px, \
    CAST(length(image) AS BIGINT) AS bytes, scale_m_per_px, rotation_deg, origin_east_m, \
    origin_north_m, updated_ms";

async fn plan_on(conn: Conn<'_>, floor: i32) -> Result<Option<PlanInfo>, sqlx::Error> {
    let sql = format!("SELECT {PLAN_COLUMNS} FROM floor_plans WHERE floor = $1");
    on!(conn, |c| sqlx::query_as(&sql)
        .bind(floor)
        .fetch_optional(&mut *c)
        .await)
}

/// The columns of [`Entrance`] (read by name).
const ENTRANCE_COLUMNS: &str = "id, name, floor, north_m, east_m, up_m, heading_deg";

/// The stored settings, or `None` when never set.
pub async fn settings(conn: Conn<'_>) -> Result<Option<BuildingSettings>, sqlx::Error> {
    /// The building row's columns, read by name.
    #[derive(sqlx::FromRow)]
    struct Record {
        storey_height_m: f64,
        lat: Option<f64>,
        lon: Option<f64>,
        rotation_deg: Option<f64>,
    }
    let sql = "SELECT storey_height_m, lat, lon, rotation_deg FROM building WHERE id = 1";
    let row: Option<Record> = on!(conn, |c| sqlx::query_as(sql).fetch_optional(&mut *c).await)?;
    Ok(row.map(|r| BuildingSettings {
        storey_height_m: r.storey_height_m,
        geo: r.lat.zip(r.lon).map(|(lat, lon)| Geo {
            lat,
            lon,
            rotation_deg: r.rotation_deg.unwrap_or(0.0),
        }),
    }))
}

/// The whole building (without images); `storey_height_m` is the one in force.
pub async fn view(mut conn: Conn<'_>, storey_height_m: f64) -> Result<BuildingView, sqlx::Error> {
    let geo = settings(conn.reborrow()).await?.and_then(|s| s.geo);
    let sql = format!("SELECT {PLAN_COLUMNS} FROM floor_plans ORDER BY floor");
    let plans = on!(conn.reborrow(), |c| sqlx::query_as(&sql)
        .fetch_all(&mut *c)
        .await)?;
    let sql = format!("SELECT {ENTRANCE_COLUMNS} FROM entrances ORDER BY name");
    let entrances = on!(conn, |c| sqlx::query_as(&sql).fetch_all(&mut *c).await)?;
    Ok(BuildingView {
        storey_height_m,
        geo,
        plans,
        entrances,
    })
}

/// A plan's image, type and version.
pub async fn image(
    conn: Conn<'_>,
    floor: i32,
) -> Result<Option<(MediaType, Vec<u8>, i64)>, sqlx::Error> {
    let sql = "SELECT media_type, image, updated_ms FROM floor_plans WHERE floor = $1";
    let row: Option<(String, Vec<u8>, i64)> = on!(conn, |c| sqlx::query_as(sql)
        .bind(floor)
        .fetch_optional(&mut *c)
        .await)?;
    row.map(|(media, image, updated_ms)| {
        let media = MediaType::try_from(media).map_err(|e| sqlx::Error::Decode(e.into()))?;
        Ok((media, image, updated_ms))
    })
    .transpose()
}

/// The entrance named `name`.
pub async fn entrance(conn: Conn<'_>, name: &str) -> Result<Option<Entrance>, sqlx::Error> {
    let sql = format!("SELECT {ENTRANCE_COLUMNS} FROM entrances WHERE name = $1");
    on!(conn, |c| sqlx::query_as(&sql)
        .bind(name)
        .fetch_optional(&mut *c)
        .await)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: (f64, f64), b: (f64, f64)) -> bool {
        (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9
    }

    #[test]
    fn an_unturned_plan_runs_east_along_its_rows_and_south_down_its_columns() {
        let p = Placement {
            scale_m_per_px: 0.1,
            rotation_deg: 0.0,
            origin_east_m: 5.0,
            origin_north_m: 20.0,
        };
        assert!(close(p.to_building(100.0, 0.0), (15.0, 20.0)));
        assert!(close(p.to_building(0.0, 100.0), (5.0, 10.0)));
    }

    #[test]
    fn a_quarter_turn_puts_the_top_of_the_image_to_the_east() {
        let p = Placement {
            scale_m_per_px: 1.0,
            rotation_deg: 90.0,
            ..Placement::default()
        };
        // one pixel up (y - 1) is one metre east
        assert!(close(p.to_building(0.0, -1.0), (1.0, 0.0)));
        // one pixel right is one metre south
        assert!(close(p.to_building(1.0, 0.0), (0.0, -1.0)));
    }

    #[test]
    fn two_points_give_back_the_placement_that_made_them() {
        for rotation_deg in [0.0, 30.0, -75.0, 135.0] {
            let truth = Placement {
                scale_m_per_px: 0.037,
                rotation_deg,
                origin_east_m: -12.5,
                origin_north_m: 40.0,
            };
            let point = |x: f64, y: f64| {
                let (east_m, north_m) = truth.to_building(x, y);
                PlanPoint {
                    x_px: x,
                    y_px: y,
                    east_m,
                    north_m,
                }
            };
            let fitted = Placement::from_points(&[point(120.0, 80.0), point(900.0, 610.0)])
                .expect("a placement");
            assert!((fitted.scale_m_per_px - 0.037).abs() < 1e-12, "{fitted:?}");
            let dr = (fitted.rotation_deg - rotation_deg + 540.0).rem_euclid(360.0) - 180.0;
            assert!(dr.abs() < 1e-9, "{fitted:?}");
            assert!(close(
                fitted.to_building(3000.0, -50.0),
                truth.to_building(3000.0, -50.0)
            ));
        }
    }

    #[test]
    fn two_points_on_one_pixel_place_nothing() {
        let p = PlanPoint {
            x_px: 10.0,
            y_px: 10.0,
            east_m: 0.0,
            north_m: 0.0,
        };
        let q = PlanPoint { x_px: 12.0, ..p };
        assert!(Placement::from_points(&[p, q]).is_err());
    }

    #[test]
    fn a_building_turned_east_sends_its_north_to_the_east() {
        let g = Geo {
            lat: 48.0,
            lon: 11.0,
            rotation_deg: 90.0,
        };
        let (lat, lon) = g.lat_lon(100.0, 0.0);
        assert!((lat - 48.0).abs() < 1e-9, "{lat}");
        assert!(lon > 11.001, "{lon}");
    }

    #[test]
    fn images_are_what_they_claim_and_svgs_say_their_size() {
        let svg = br#"<svg xmlns="http://www.w3.org/2000/svg" width="800" height="600"/>"#;
        assert_eq!(image_size(MediaType::Svg, svg).expect("svg"), (800, 600));
        let boxed = br#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1200 400"></svg>"#;
        assert_eq!(image_size(MediaType::Svg, boxed).expect("svg"), (1200, 400));
        assert!(image_size(MediaType::Svg, b"<html/>").is_err());
        assert!(image_size(MediaType::Svg, b"<svg").is_err());
        assert!(image_size(MediaType::Png, svg).is_err());
        assert!(image_size(MediaType::Jpeg, b"\x89PNG\r\n\x1a\n").is_err());
    }
}
