//! Positions from strides: the session's anchor plus the anchor's rotation applied to the
//! running sum of the strides' displacements, and floors from height.
//!
//! Only the running sums are stored (with each stride, [`crate::store::strides`]); the
//! anchor is applied when read, so a changed anchor moves the whole history at once.

use crate::building::Geo;
use strider_protocol::{Anchor, live::Position};

/// Turns running sums of displacements into building-frame positions for one anchor.
#[derive(Debug, Clone, Copy)]
pub struct Projector {
    anchor: Anchor,
    storey_height_m: f64,
    sin: f64,
    cos: f64,
    building: Option<Geo>,
}

impl Projector {
    /// A projector for `anchor`, counting floors every `storey_height_m` metres.
    pub fn new(anchor: Anchor, storey_height_m: f64) -> Self {
        let (sin, cos) = if anchor.rotation_deg == 0.0 {
            (0.0, 1.0)
        } else {
            anchor.rotation_rad().sin_cos()
        };
        Self {
            anchor,
            storey_height_m,
            sin,
            cos,
            building: None,
        }
    }

    /// The same, with the building placed on the earth at `geo` (when known): geographic
    /// coordinates then come from the building, not from the anchor's own lat/lon.
    pub fn with_building(mut self, geo: Option<Geo>) -> Self {
        self.building = geo;
        self
    }

    /// Whether positions have geographic coordinates: the building is placed on the
    /// earth, or the anchor has a latitude and longitude.
    pub fn geographic(&self) -> bool {
        self.building.is_some() || (self.anchor.lat.is_some() && self.anchor.lon.is_some())
    }

    /// The anchor.
    pub fn anchor(&self) -> &Anchor {
        &self.anchor
    }

    /// Rotates a north-east-up vector (m) clockwise (seen from above) by the anchor's
    /// rotation: `n' = n cos r - e sin r`, `e' = n sin r + e cos r`, up unchanged.
    pub fn rotate(&self, [n, e, u]: [f64; 3]) -> [f64; 3] {
        if self.sin == 0.0 {
            return [n, e, u];
        }
        [self.cos * n - self.sin * e, self.sin * n + self.cos * e, u]
    }

    /// The position after displacements summing to `sum` (north, east, up in m).
    pub fn position(&self, sum: [f64; 3]) -> Position {
        let [n, e, u] = self.rotate(sum);
        Position {
            north_m: self.anchor.north_m + n,
            east_m: self.anchor.east_m + e,
            up_m: self.anchor.up_m + u,
            floor: self.floor(sum[2]),
        }
    }

    /// The floor at height `up_m` over the anchor: the anchor's floor plus the height in
    /// storeys, rounded to the nearest (half a storey up counts as the next floor).
    pub fn floor(&self, up_m: f64) -> i32 {
        let storeys = ((up_m + 0.5 * self.storey_height_m) / self.storey_height_m).floor();
        // saturating: absurd heights cannot reach here (strides are capped at 10 m)
        self.anchor.floor.saturating_add(storeys as i32)
    }

    /// A heading (rad, clockwise from north) turned by the anchor, in (-pi, pi].
    pub fn heading(&self, heading_rad: f64) -> f64 {
        if self.sin == 0.0 {
            return heading_rad;
        }
        let h = heading_rad + self.anchor.rotation_rad();
        let wrapped = h.rem_euclid(std::f64::consts::TAU);
        if wrapped > std::f64::consts::PI {
            wrapped - std::f64::consts::TAU
        } else {
            wrapped
        }
    }

    /// Geographic coordinates (degrees latitude, longitude) of a building-frame position,
    /// on a local tangent plane at the anchor (spherical Earth, radius 6 371 008.8 m):
    /// plenty for a building. Always valid WGS84: a latitude past a pole comes back down
    /// the other side, a longitude past ±180 wraps around. `None` without a geographic
    /// anchor. A building placed on the earth ([`Self::with_building`]) takes precedence.
    pub fn lat_lon(&self, p: &Position) -> Option<(f64, f64)> {
        if let Some(geo) = &self.building {
            return Some(geo.lat_lon(p.north_m, p.east_m));
        }
        let at_anchor = Geo {
            lat: self.anchor.lat?,
            lon: self.anchor.lon?,
            rotation_deg: 0.0,
        };
        Some(at_anchor.lat_lon(
            p.north_m - self.anchor.north_m,
            p.east_m - self.anchor.east_m,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zero_anchor_leaves_the_sums_untouched() {
        let p = Projector::new(Anchor::default(), 3.0).position([1.25, -0.5, 0.1]);
        assert_eq!((p.north_m, p.east_m, p.up_m, p.floor), (1.25, -0.5, 0.1, 0));
    }

    #[test]
    fn a_quarter_turn_sends_north_to_east() {
        let anchor = Anchor {
            north_m: 10.0,
            east_m: 20.0,
            rotation_deg: 90.0,
            ..Anchor::default()
        };
        let p = Projector::new(anchor, 3.0).position([2.0, 0.0, 0.0]);
        assert!((p.north_m - 10.0).abs() < 1e-12);
        assert!((p.east_m - 22.0).abs() < 1e-12);
    }

    #[test]
    fn floors_round_to_the_nearest_storey() {
        let pr = Projector::new(
            Anchor {
                floor: 2,
                ..Anchor::default()
            },
            3.0,
        );
        assert_eq!(pr.floor(0.0), 2);
        assert_eq!(pr.floor(1.4), 2);
        assert_eq!(pr.floor(1.6), 3);
        assert_eq!(pr.floor(6.1), 4);
        assert_eq!(pr.floor(-3.2), 1);
    }

    #[test]
    fn coordinates_wrap_at_the_date_line_and_stay_on_the_globe_past_a_pole() {
        let at = |lat, lon, north_m, east_m| {
            let anchor = Anchor {
                lat: Some(lat),
                lon: Some(lon),
                ..Anchor::default()
            };
            let pr = Projector::new(anchor, 3.0);
            pr.lat_lon(&pr.position([north_m, east_m, 0.0]))
                .expect("geographic")
        };
        // 100 m east of 179.9995 E at the equator is 179.9996 W
        let (lat, lon) = at(0.0, 179.9995, 0.0, 100.0);
        assert!(lat.abs() < 1e-12);
        assert!((lon - (-179.999601)).abs() < 1e-5, "{lon}");
        let (_, lon) = at(0.0, -179.9995, 0.0, -100.0);
        assert!((lon - 179.999601).abs() < 1e-5, "{lon}");
        // 20 km north of 89.9 N crosses the pole: 89.92 N on the other side
        let (lat, lon) = at(89.9, 10.0, 20_000.0, 0.0);
        assert!(lat <= 90.0 && (lat - 89.92).abs() < 0.01, "{lat}");
        assert!((lon - (-170.0)).abs() < 1e-9, "{lon}");
        let (lat, _) = at(-89.9, 10.0, -20_000.0, 0.0);
        assert!(lat >= -90.0, "{lat}");
    }

    #[test]
    fn headings_wrap_after_turning() {
        let pr = Projector::new(
            Anchor {
                rotation_deg: 90.0,
                ..Anchor::default()
            },
            3.0,
        );
        let h = pr.heading(std::f64::consts::PI * 0.75);
        assert!((h + std::f64::consts::PI * 0.75).abs() < 1e-12);
    }
}
