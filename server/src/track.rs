//! A responder's track: stored strides projected through the session's anchor, filtered
//! and paged, rendered as JSON, CSV (the same rows `strider-agent track` writes), GeoJSON
//! or GPX (written by quick-xml, which escapes what it writes).

use crate::building::Geo;
use crate::error::ApiError;
use crate::positions::Projector;
use crate::store::{SessionRow, StoredStride};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use strider_protocol::live::Position;
use strider_protocol::track::{CsvStride, CsvTrack};
use strider_protocol::{Anchor, Gait, HeadingSource, NorthReference, StrideFlags};

/// Output formats.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// Paged JSON (the default).
    #[default]
    Json,
    /// CSV, one row per stance, the standing start first.
    Csv,
    /// A GeoJSON FeatureCollection with one LineString.
    Geojson,
    /// GPX 1.1; needs a geographic anchor.
    Gpx,
}

/// Query of `GET /api/v1/responders/{name}/track`.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct TrackQuery {
    /// Output format.
    #[serde(default)]
    pub format: Format,
    /// The session (default: the responder's latest).
    pub session: Option<i64>,
    /// Only strides with seq at least this.
    pub from_seq: Option<u64>,
    /// Only strides with seq at most this.
    pub to_seq: Option<u64>,
    /// Only strides whose arrival stance began at or after this (s, recording clock).
    pub from_t: Option<f64>,
    /// ... and at or before this (s).
    pub to_t: Option<f64>,
    /// Page size for JSON (default 1000, at most 10000).
    pub limit: Option<usize>,
    /// Continue after this cursor (a `next_cursor` of an earlier page).
    pub cursor: Option<String>,
}

/// Largest page of the JSON track (and of the events).
pub const MAX_LIMIT: usize = 10_000;

impl TrackQuery {
    /// Refuses what the query parser lets through but selects nothing sensible: times that
    /// are not finite numbers, ranges whose end comes before their start, a page size
    /// outside 1..=10 000 (400 `invalid-query`, as for a query that does not parse).
    pub fn validate(&self) -> Result<(), ApiError> {
        let invalid = |m: String| Err(ApiError::bad_request("invalid-query", m));
        for (name, t) in [("from_t", self.from_t), ("to_t", self.to_t)] {
            if let Some(t) = t.filter(|t| !t.is_finite()) {
                return invalid(format!(
                    "{name} must be a finite number of seconds, got {t}"
                ));
            }
        }
        if let (Some(from), Some(to)) = (self.from_t, self.to_t)
            && from > to
        {
            return invalid(format!("from_t ({from}) is after to_t ({to})"));
        }
        if let (Some(from), Some(to)) = (self.from_seq, self.to_seq)
            && from > to
        {
            return invalid(format!("from_seq ({from}) is above to_seq ({to})"));
        }
        check_limit(self.limit)
    }
}

/// A page size, when given, must be 1 to [`MAX_LIMIT`] (400 `invalid-query`).
pub fn check_limit(limit: Option<usize>) -> Result<(), ApiError> {
    match limit {
        Some(l) if !(1..=MAX_LIMIT).contains(&l) => Err(ApiError::bad_request(
            "invalid-query",
            format!("limit must be 1 to {MAX_LIMIT}, got {l}"),
        )),
        _ => Ok(()),
    }
}

/// One stance of the track, in the building frame.
#[derive(Debug, Clone, Serialize)]
pub struct TrackPoint {
    /// The stride's seq.
    pub seq: u64,
    /// Start of the stance the foot left (s, recording clock).
    pub t_start_s: f64,
    /// When the foot left it (s).
    pub t_depart_s: f64,
    /// Start of the arrival stance: the time of `position` (s).
    pub t_s: f64,
    /// Position at the start of the arrival stance.
    pub position: Position,
    /// Horizontal length (m).
    pub length_m: f64,
    /// Heading, clockwise from the building's north (rad).
    pub heading_rad: f64,
    /// Displacement north, east, up in the building frame (m).
    pub delta_m: [f64; 3],
    /// Where the heading came from.
    pub heading_source: HeadingSource,
    /// Quality flags (bits).
    pub flags: StrideFlags,
    /// How the foot moved, when the agent says.
    pub gait: Option<Gait>,
    /// When the agent emitted it (ms since the Unix epoch, agent clock).
    pub agent_time_ms: i64,
    /// When the server received it (ms, server clock).
    pub received_ms: i64,
}

/// The standing start: the anchor itself, at the first stride's `t_start_s`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Standing {
    /// When the standing start began (s).
    pub t_s: f64,
    /// Where (the anchor).
    pub position: Position,
}

/// A rendered body and its content type.
#[derive(Debug)]
pub struct Rendered {
    /// MIME type.
    pub content_type: &'static str,
    /// The body.
    pub body: String,
}

/// Projects `strides` (seq order, from seq 1 through the query's `to_seq`) through the
/// session's anchor and renders what the query selects.
pub fn render(
    session: &SessionRow,
    strides: &[StoredStride],
    query: &TrackQuery,
    storey_height_m: f64,
    geo: Option<Geo>,
) -> Result<Response, ApiError> {
    let after = match &query.cursor {
        None => 0,
        Some(c) => c.parse::<u64>().map_err(|_| {
            ApiError::bad_request("invalid-cursor", "cursor is not one this server issued")
        })?,
    };
    let projector = Projector::new(session.anchor, storey_height_m).with_building(geo);
    let all = project(&projector, strides);
    let selected: Vec<&TrackPoint> = all
        .iter()
        .filter(|p| p.seq > after)
        .filter(|p| query.from_seq.is_none_or(|f| p.seq >= f))
        .filter(|p| query.to_seq.is_none_or(|t| p.seq <= t))
        .filter(|p| query.from_t.is_none_or(|f| p.t_s >= f))
        .filter(|p| query.to_t.is_none_or(|t| p.t_s <= t))
        .collect();
    let standing = all.first().filter(|_| {
        after == 0
            && query.from_seq.is_none_or(|f| f <= 1)
            && query
                .from_t
                .is_none_or(|f| strides.first().is_some_and(|s| s.stride.t_start_s >= f))
    });
    let standing = standing.map(|_| Standing {
        t_s: strides[0].stride.t_start_s,
        position: projector.position([0.0; 3]),
    });
    let rendered = match query.format {
        Format::Csv => Rendered {
            content_type: "text/csv; charset=utf-8",
            body: csv(standing, &selected)?,
        },
        Format::Json => return Ok(json(session, standing, &selected, query).into_response()),
        Format::Geojson => Rendered {
            content_type: "application/geo+json",
            body: geojson(session, &projector, standing, &selected).to_string(),
        },
        Format::Gpx => Rendered {
            content_type: "application/gpx+xml",
            body: gpx(session, &projector, standing, &selected)?,
        },
    };
    Ok(rendered.into_response())
}

/// Positions after each stride: the anchor plus the rotated running sum (seq order).
pub fn project(projector: &Projector, strides: &[StoredStride]) -> Vec<TrackPoint> {
    let mut sum = [0.0f64; 3];
    strides
        .iter()
        .map(|s| {
            let w = &s.stride;
            sum[0] += w.dn_m;
            sum[1] += w.de_m;
            sum[2] += w.du_m;
            TrackPoint {
                seq: w.seq.get(),
                t_start_s: w.t_start_s,
                t_depart_s: w.t_depart_s,
                t_s: w.t_end_s,
                position: projector.position(sum),
                length_m: w.length_m(),
                heading_rad: projector.heading(w.heading_rad),
                delta_m: projector.rotate([w.dn_m, w.de_m, w.du_m]),
                heading_source: w.heading_source,
                flags: w.flags,
                gait: w.gait,
                agent_time_ms: w.agent_time_ms,
                received_ms: s.received_ms,
            }
        })
        .collect()
}

/// The CSV `strider-agent track` writes, shifted by the anchor: the standing start, then
/// one row per stride with the position at the start of the arrival stance.
pub fn csv(standing: Option<Standing>, points: &[&TrackPoint]) -> Result<String, ApiError> {
    let internal = |e: &dyn std::fmt::Display| ApiError::Internal(format!("writing CSV: {e}"));
    let mut out =
        CsvTrack::new(Vec::with_capacity(96 * (points.len() + 2))).map_err(|e| internal(&e))?;
    if let Some(s) = standing {
        let p = s.position;
        out.standing(s.t_s, [p.north_m, p.east_m, p.up_m])
            .map_err(|e| internal(&e))?;
    }
    for p in points {
        out.stride(&CsvStride {
            t_s: p.t_s,
            position_m: [p.position.north_m, p.position.east_m, p.position.up_m],
            stride: p.seq,
            length_m: p.length_m,
            heading_rad: p.heading_rad,
            delta_m: p.delta_m,
            heading_source: p.heading_source,
            flags: p.flags,
            gait: p.gait,
        })
        .map_err(|e| internal(&e))?;
    }
    let bytes = out.finish().map_err(|e| internal(&e))?;
    String::from_utf8(bytes).map_err(|e| internal(&e))
}

/// A page of the JSON track.
#[derive(Debug, Serialize)]
struct TrackPage<'a> {
    responder: &'a str,
    session_id: i64,
    frame: &'static str,
    north: NorthReference,
    anchor: Anchor,
    #[serde(skip_serializing_if = "Option::is_none")]
    standing_start: Option<Standing>,
    points: &'a [&'a TrackPoint],
    next_cursor: Option<String>,
}

fn json(
    session: &SessionRow,
    standing: Option<Standing>,
    points: &[&TrackPoint],
    query: &TrackQuery,
) -> axum::Json<serde_json::Value> {
    let limit = query.limit.unwrap_or(1000).clamp(1, MAX_LIMIT);
    let page = &points[..points.len().min(limit)];
    let next_cursor = (points.len() > limit)
        .then(|| page.last().map(|p| p.seq.to_string()))
        .flatten();
    let doc = TrackPage {
        responder: &session.responder,
        session_id: session.id,
        frame: "building North-East-Up, metres: the session's anchor plus the rotated sum of strides",
        north: session.north,
        anchor: session.anchor,
        standing_start: standing,
        points: page,
        next_cursor,
    };
    axum::Json(serde_json::to_value(doc).unwrap_or_default())
}

fn geojson(
    session: &SessionRow,
    projector: &Projector,
    standing: Option<Standing>,
    points: &[&TrackPoint],
) -> serde_json::Value {
    let stances: Vec<(f64, Position)> = standing
        .map(|s| (s.t_s, s.position))
        .into_iter()
        .chain(points.iter().map(|p| (p.t_s, p.position)))
        .collect();
    let geographic = projector.geographic();
    let coords: Vec<[f64; 3]> = stances
        .iter()
        .map(|(_, p)| match projector.lat_lon(p) {
            Some((lat, lon)) => [lon, lat, p.up_m],
            None => [p.east_m, p.north_m, p.up_m],
        })
        .collect();
    let frame = if geographic {
        "WGS84 longitude, latitude (degrees), from the building's place on the earth or else the anchor's lat/lon; z = up (m)"
    } else {
        "local metres, not WGS84: x = east, y = north, z = up, in the building frame"
    };
    serde_json::json!({
        "type": "FeatureCollection",
        "features": [{
            "type": "Feature",
            "geometry": { "type": "LineString", "coordinates": coords },
            "properties": {
                "responder": session.responder,
                "session_id": session.id,
                "coordinates": frame,
                "t_s": stances.iter().map(|(t, _)| *t).collect::<Vec<_>>(),
                "floor": stances.iter().map(|(_, p)| p.floor).collect::<Vec<_>>(),
                // each stride's motion class, the standing start's none
                "gait": standing
                    .map(|_| None)
                    .into_iter()
                    .chain(points.iter().map(|p| p.gait.map(Gait::as_str)))
                    .collect::<Vec<_>>(),
                "strides": points.len(),
                "distance_m": points.iter().map(|p| p.length_m).sum::<f64>(),
            }
        }]
    })
}

fn gpx(
    session: &SessionRow,
    projector: &Projector,
    standing: Option<Standing>,
    points: &[&TrackPoint],
) -> Result<String, ApiError> {
    if !projector.geographic() {
        return Err(ApiError::Conflict {
            code: "no-geographic-anchor",
            message: "GPX needs geographic coordinates: place the building on the earth (PUT /api/v1/building with geo) or set lat and lon with PUT /api/v1/sessions/{id}/anchor".into(),
        });
    }
    let stances: Vec<_> = standing
        .map(|s| (s.position, None))
        .into_iter()
        .chain(points.iter().map(|p| (p.position, Some(p.agent_time_ms))))
        .filter_map(|(p, time)| projector.lat_lon(&p).map(|ll| (ll, p.up_m, time)))
        .collect();
    gpx_document(&session.responder, session.id, &stances)
        .map_err(|e| ApiError::Internal(format!("writing GPX: {e}")))
}

/// The GPX 1.1 document of one track: `(lat, lon)`, height (m) and agent time (ms) of each
/// point, written (and escaped) by quick-xml.
fn gpx_document(
    name: &str,
    number: i64,
    points: &[((f64, f64), f64, Option<i64>)],
) -> Result<String, quick_xml::Error> {
    use quick_xml::events::{BytesDecl, BytesEnd, BytesStart, BytesText, Event};
    let mut w = quick_xml::Writer::new(Vec::new());
    let text = |w: &mut quick_xml::Writer<Vec<u8>>, tag: &str, value: &str| {
        w.write_event(Event::Start(BytesStart::new(tag)))?;
        w.write_event(Event::Text(BytesText::new(value)))?;
        w.write_event(Event::End(BytesEnd::new(tag)))
    };
    w.write_event(Event::Decl(BytesDecl::new("1.0", Some("UTF-8"), None)))?;
    w.write_event(Event::Text(BytesText::new("\n")))?;
    w.write_event(Event::Start(BytesStart::new("gpx").with_attributes([
        ("version", "1.1"),
        ("creator", "strider-server"),
        ("xmlns", "http://www.topografix.com/GPX/1/1"),
    ])))?;
    w.write_event(Event::Text(BytesText::new("\n")))?;
    w.write_event(Event::Start(BytesStart::new("trk")))?;
    text(&mut w, "name", name)?;
    text(&mut w, "number", &number.to_string())?;
    w.write_event(Event::Start(BytesStart::new("trkseg")))?;
    for ((lat, lon), up_m, time) in points {
        let (lat, lon) = (format!("{lat:.8}"), format!("{lon:.8}"));
        w.write_event(Event::Start(
            BytesStart::new("trkpt")
                .with_attributes([("lat", lat.as_str()), ("lon", lon.as_str())]),
        ))?;
        text(&mut w, "ele", &format!("{up_m:.3}"))?;
        // an agent clock outside years 0000-9999 has no xsd:dateTime: the point keeps its
        // place, without a time
        if let Some(t) = time.and_then(rfc3339) {
            text(&mut w, "time", &t)?;
        }
        w.write_event(Event::End(BytesEnd::new("trkpt")))?;
        w.write_event(Event::Text(BytesText::new("\n")))?;
    }
    w.write_event(Event::End(BytesEnd::new("trkseg")))?;
    w.write_event(Event::End(BytesEnd::new("trk")))?;
    w.write_event(Event::Text(BytesText::new("\n")))?;
    w.write_event(Event::End(BytesEnd::new("gpx")))?;
    w.write_event(Event::Text(BytesText::new("\n")))?;
    // quick-xml writes UTF-8 from UTF-8 text
    String::from_utf8(w.into_inner())
        .map_err(|e| quick_xml::Error::Io(std::sync::Arc::new(std::io::Error::other(e))))
}

/// First ms of the year 0000 (since the Unix epoch).
const YEAR_0_MS: i64 = -62_167_219_200_000;
/// Last ms of the year 9999.
const YEAR_9999_END_MS: i64 = 253_402_300_799_999;

/// `ms` since the Unix epoch as an RFC 3339 UTC time with milliseconds; `None` outside
/// the years 0000 to 9999, which RFC 3339 (and GPX's xsd:dateTime) cannot write in four
/// digits.
pub fn rfc3339(ms: i64) -> Option<String> {
    const FORMAT: &[time::format_description::BorrowedFormatItem<'_>] = time::macros::format_description!(
        "[year]-[month]-[day]T[hour]:[minute]:[second].[subsecond digits:3]Z"
    );
    if !(YEAR_0_MS..=YEAR_9999_END_MS).contains(&ms) {
        return None;
    }
    let t = time::OffsetDateTime::from_unix_timestamp_nanos(i128::from(ms) * 1_000_000).ok()?;
    t.format(FORMAT).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gpx_is_well_formed_xml_with_names_escaped_and_points_in_order() {
        let doc = gpx_document(
            "a<b & \"c\"",
            7,
            &[
                ((48.137, 11.575), 0.5, Some(0)),
                ((48.1371, 11.5751), -0.25, None),
            ],
        )
        .expect("written");
        let xml = roxmltree::Document::parse(&doc).expect("well-formed");
        let gpx = xml.root_element();
        assert_eq!(gpx.tag_name().name(), "gpx");
        assert_eq!(
            gpx.tag_name().namespace(),
            Some("http://www.topografix.com/GPX/1/1")
        );
        assert_eq!(gpx.attribute("version"), Some("1.1"));
        let name = gpx
            .descendants()
            .find(|n| n.has_tag_name("name"))
            .expect("a name");
        assert_eq!(name.text(), Some("a<b & \"c\""));
        let points: Vec<_> = gpx
            .descendants()
            .filter(|n| n.has_tag_name("trkpt"))
            .collect();
        assert_eq!(points.len(), 2);
        assert_eq!(points[0].attribute("lat"), Some("48.13700000"));
        assert_eq!(points[1].attribute("lon"), Some("11.57510000"));
        let child = |n: &roxmltree::Node<'_, '_>, tag: &str| {
            n.children()
                .find(|c| c.has_tag_name(tag))
                .and_then(|c| c.text().map(String::from))
        };
        assert_eq!(child(&points[0], "ele").as_deref(), Some("0.500"));
        assert_eq!(
            child(&points[0], "time").as_deref(),
            Some("1970-01-01T00:00:00.000Z")
        );
        assert_eq!(child(&points[1], "time"), None);
    }

    #[test]
    fn rfc3339_dates_are_civil() {
        let t = |ms| rfc3339(ms).expect("in range");
        assert_eq!(t(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(t(951_782_400_123), "2000-02-29T00:00:00.123Z");
        assert_eq!(t(1_700_000_000_000), "2023-11-14T22:13:20.000Z");
        assert_eq!(t(YEAR_0_MS), "0000-01-01T00:00:00.000Z");
        assert_eq!(t(YEAR_9999_END_MS), "9999-12-31T23:59:59.999Z");
    }

    #[test]
    fn times_outside_years_0000_to_9999_have_no_rfc3339_form() {
        for ms in [
            YEAR_0_MS - 1,
            YEAR_9999_END_MS + 1,
            -62_000_000_000_000 - 200_000_000_000,
            i64::MAX,
            i64::MIN,
        ] {
            assert_eq!(rfc3339(ms), None, "{ms}");
        }
    }
}
