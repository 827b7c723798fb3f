//! A responder's track: stored strides projected through the session's anchor, filtered
//! and paged, rendered as JSON, CSV (the same rows `strider-agent track` writes), GeoJSON
//! or GPX (written by quick-xml, which escapes what it writes).
//!
//! Every format reads the track a page at a time by keyset (seq) from the positions stored
//! with the strides ([`crate::store::strides`]): a page costs the same at the start of a
//! ten-million-stride session as at its end, and a whole export holds one page in memory.

use crate::building::Geo;
use crate::error::ApiError;
use crate::positions::Projector;
use crate::store::{SessionRow, StoredStride, Sums, strides};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use strider_protocol::live::Position;
use strider_protocol::track::{CsvStride, CsvTrack};
use strider_protocol::{Anchor, Gait, HeadingSource, NorthReference, StrideFlags};

/// Output formats.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
#[derive(utoipa::ToSchema)]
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
#[derive(Debug, Clone, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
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
    /// Page size for JSON (default 1000).
    #[param(minimum = 1, maximum = 10_000)]
    pub limit: Option<usize>,
    /// Continue after this cursor (a `next_cursor` of an earlier page).
    pub cursor: Option<String>,
}

/// Largest page of the JSON track (and of the events).
pub const MAX_LIMIT: usize = 10_000;

impl TrackQuery {
    /// Refuses what the query parser lets through but selects nothing sensible: times that
    /// are not finite numbers, seqs beyond 2^63-1, ranges whose end comes before their start, a page size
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
        for (name, seq) in [("from_seq", self.from_seq), ("to_seq", self.to_seq)] {
            if let Some(seq) = seq.filter(|&s| s > i64::MAX as u64) {
                return invalid(format!("{name} must be a seq, 0 to 2^63-1, got {seq}"));
            }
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
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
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
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct Standing {
    /// When the standing start began (s).
    pub t_s: f64,
    /// Where (the anchor).
    pub position: Position,
}

/// Rows read from the store per query, for every format: what a response holds in memory
/// at once, however long the track.
pub const PAGE_ROWS: usize = 1000;

/// Reads a session's track a page at a time, in seq order, with each stride's running
/// sums: stored ones as they are, and for the strides stored above a gap (which have
/// none yet) added on from the last stride below them, exactly as the writer will once
/// the gap closes.
#[derive(Debug, Clone)]
pub struct Reader {
    read: crate::store::Db,
    session_id: i64,
    /// The last seq read.
    after: u64,
    /// The highest seq to read.
    through: u64,
    times: (Option<f64>, Option<f64>),
    /// The sums after the last row read, while no row between it and the next one can
    /// have been left out (the time filter leaves out only rows that have their sums).
    carry: Option<Sums>,
    done: bool,
}

impl Reader {
    /// A reader of session `session_id`'s strides with seq in `(after, through]` whose
    /// arrival stance lies within `times` (s).
    pub fn new(
        read: crate::store::Db,
        session_id: i64,
        after: u64,
        through: u64,
        times: (Option<f64>, Option<f64>),
    ) -> Self {
        Self {
            read,
            session_id,
            after,
            through,
            times,
            carry: None,
            done: after >= through,
        }
    }

    fn in_times(&self, t_s: f64) -> bool {
        self.times.0.is_none_or(|f| t_s >= f) && self.times.1.is_none_or(|t| t_s <= t)
    }

    /// The next strides (at most `limit` read), with their sums; `None` at the end.
    pub async fn next(
        &mut self,
        limit: usize,
    ) -> Result<Option<Vec<(StoredStride, Sums)>>, ApiError> {
        if self.done {
            return Ok(None);
        }
        let limit = limit.max(1);
        let rows = strides::page(
            self.read.acquire().await?.conn(),
            self.session_id,
            self.after,
            self.through,
            self.times,
            limit,
        )
        .await?;
        self.done = rows.len() < limit;
        let filtered = self.times != (None, None);
        let mut out = Vec::with_capacity(rows.len());
        for row in rows {
            let seq = row.stride.seq.get();
            self.after = seq;
            let sums = match row.sums {
                Some(sums) => {
                    self.carry = (!filtered).then_some(sums);
                    sums
                }
                None => {
                    let base = match self.carry {
                        Some(c) => c,
                        None => self.sums_before(seq).await?,
                    };
                    let sums = base.after(&row.stride);
                    self.carry = Some(sums);
                    if !self.in_times(row.stride.t_end_s) {
                        continue;
                    }
                    sums
                }
            };
            out.push((row, sums));
        }
        Ok(Some(out))
    }

    /// The sums after every stored stride below `seq`: the last ones stored, plus the
    /// strides between it and `seq`, which have none (only strides above a gap).
    async fn sums_before(&self, seq: u64) -> Result<Sums, ApiError> {
        let (at, sums) =
            strides::sums_below(self.read.acquire().await?.conn(), self.session_id, seq).await?;
        let between = strides::range(
            self.read.acquire().await?.conn(),
            self.session_id,
            at,
            seq - 1,
            usize::MAX,
        )
        .await?;
        Ok(between.iter().fold(sums, |s, b| s.after(&b.stride)))
    }
}

/// Renders the track `query` selects of `session`, reading it page by page: the JSON page
/// is at most `limit` points; CSV, GeoJSON and GPX are streamed, one page of rows in
/// memory at a time. The track ends at the highest seq stored when the request came.
pub async fn render(
    read: crate::store::Db,
    session: SessionRow,
    query: TrackQuery,
    storey_height_m: f64,
    geo: Option<Geo>,
) -> Result<Response, ApiError> {
    let cursor = match &query.cursor {
        None => 0,
        Some(c) => c.parse::<u64>().map_err(|_| {
            ApiError::bad_request("invalid-cursor", "cursor is not one this server issued")
        })?,
    };
    let projector = Projector::new(session.anchor, storey_height_m).with_building(geo);
    let through = query
        .to_seq
        .map_or(session.max_seq, |t| t.min(session.max_seq));
    let after = cursor.max(query.from_seq.map_or(0, |f| f.saturating_sub(1)));
    let reader = Reader::new(
        read.clone(),
        session.id,
        after,
        through,
        (query.from_t, query.to_t),
    );
    let first = strides::first(read.acquire().await?.conn(), session.id).await?;
    let standing = first
        .filter(|f| {
            f.stride.seq.get() <= through
                && cursor == 0
                && query.from_seq.is_none_or(|f| f <= 1)
                && query.from_t.is_none_or(|t| f.stride.t_start_s >= t)
        })
        .map(|f| Standing {
            t_s: f.stride.t_start_s,
            position: projector.position([0.0; 3]),
        });
    let track = Track {
        session,
        projector,
        standing,
    };
    let (content_type, body) = match query.format {
        Format::Json => return json(track, reader, &query).await,
        Format::Csv => ("text/csv; charset=utf-8", stream(Csv::new(track, reader))),
        Format::Geojson => ("application/geo+json", stream(GeoJson::new(track, reader))),
        Format::Gpx => ("application/gpx+xml", stream(Gpx::new(track, reader)?)),
    };
    Ok(([(axum::http::header::CONTENT_TYPE, content_type)], body).into_response())
}

/// What every format writes besides the strides.
#[derive(Debug, Clone)]
struct Track {
    session: SessionRow,
    projector: Projector,
    standing: Option<Standing>,
}

impl Track {
    fn point(&self, (s, sums): &(StoredStride, Sums)) -> TrackPoint {
        let w = &s.stride;
        let p = &self.projector;
        TrackPoint {
            seq: w.seq.get(),
            t_start_s: w.t_start_s,
            t_depart_s: w.t_depart_s,
            t_s: w.t_end_s,
            position: p.position(sums.position()),
            length_m: w.length_m(),
            heading_rad: p.heading(w.heading_rad),
            delta_m: p.rotate([w.dn_m, w.de_m, w.du_m]),
            heading_source: w.heading_source,
            flags: w.flags,
            gait: w.gait,
            agent_time_ms: w.agent_time_ms,
            received_ms: s.received_ms,
        }
    }
}

/// A body written a piece at a time.
trait Chunks: Send + 'static {
    /// The next piece; `None` at the end.
    fn next(&mut self) -> impl Future<Output = Result<Option<Vec<u8>>, ApiError>> + Send;
}

/// A streamed body of `chunks`. An error half-way (the status line is gone by then) is
/// logged and ends the body early, which the client sees as a broken transfer, never as a
/// complete track.
fn stream(chunks: impl Chunks) -> axum::body::Body {
    axum::body::Body::from_stream(futures_util::stream::try_unfold(
        chunks,
        |mut c| async move {
            match c.next().await {
                Ok(Some(bytes)) => Ok(Some((bytes, c))),
                Ok(None) => Ok(None),
                Err(e) => {
                    tracing::error!(error = %e, "a streamed track failed half-way");
                    Err(std::io::Error::other(e.to_string()))
                }
            }
        },
    ))
}

fn csv_error(e: &dyn std::fmt::Display) -> ApiError {
    ApiError::Internal(format!("writing CSV: {e}"))
}

/// The CSV `strider-agent track` writes, shifted by the anchor: the standing start, then
/// one row per stride with the position at the start of the arrival stance.
struct Csv {
    track: Track,
    reader: Reader,
    started: bool,
}

impl Csv {
    fn new(track: Track, reader: Reader) -> Self {
        Self {
            track,
            reader,
            started: false,
        }
    }
}

impl Chunks for Csv {
    async fn next(&mut self) -> Result<Option<Vec<u8>>, ApiError> {
        if !self.started {
            self.started = true;
            let mut out = CsvTrack::new(Vec::new()).map_err(|e| csv_error(&e))?;
            if let Some(s) = self.track.standing {
                let p = s.position;
                out.standing(s.t_s, [p.north_m, p.east_m, p.up_m])
                    .map_err(|e| csv_error(&e))?;
            }
            return Ok(Some(out.finish().map_err(|e| csv_error(&e))?));
        }
        let Some(rows) = self.reader.next(PAGE_ROWS).await? else {
            return Ok(None);
        };
        let mut out = CsvTrack::continuing(Vec::with_capacity(96 * rows.len()));
        for row in &rows {
            let p = self.track.point(row);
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
            .map_err(|e| csv_error(&e))?;
        }
        Ok(Some(out.finish().map_err(|e| csv_error(&e))?))
    }
}

/// A page of the JSON track.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub(crate) struct TrackPage<'a> {
    responder: &'a str,
    session_id: i64,
    frame: &'static str,
    north: NorthReference,
    anchor: Anchor,
    #[serde(skip_serializing_if = "Option::is_none")]
    standing_start: Option<Standing>,
    points: &'a [TrackPoint],
    next_cursor: Option<String>,
}

async fn json(track: Track, mut reader: Reader, query: &TrackQuery) -> Result<Response, ApiError> {
    let limit = query.limit.unwrap_or(1000).clamp(1, MAX_LIMIT);
    // one point more than the page: whether there is a next page
    let mut points = Vec::with_capacity(limit + 1);
    while points.len() <= limit {
        let Some(rows) = reader.next(limit + 1 - points.len()).await? else {
            break;
        };
        points.extend(rows.iter().map(|r| track.point(r)));
    }
    let next_cursor = (points.len() > limit).then(|| points[limit - 1].seq.to_string());
    points.truncate(limit);
    let session = &track.session;
    let doc = TrackPage {
        responder: &session.responder,
        session_id: session.id,
        frame: "building North-East-Up, metres: the session's anchor plus the rotated sum of strides",
        north: session.north,
        anchor: session.anchor,
        standing_start: track.standing,
        points: &points,
        next_cursor,
    };
    Ok(axum::Json(doc).into_response())
}

/// A GeoJSON FeatureCollection of one LineString, streamed in four passes over the track
/// (its coordinates, then the times, floors and motion classes of its properties), each
/// a page at a time.
struct GeoJson {
    track: Track,
    template: Reader,
    reader: Reader,
    /// Which array is being written: coordinates, t_s, floor, gait; 4: done.
    pass: usize,
    /// The pass's opening is written.
    begun: bool,
    /// An element of the pass's array is written.
    wrote: bool,
    /// Strides and their distance, counted in the first pass.
    strides: u64,
    distance_m: f64,
}

impl GeoJson {
    fn new(track: Track, reader: Reader) -> Self {
        Self {
            track,
            template: reader.clone(),
            reader,
            pass: 0,
            begun: false,
            wrote: false,
            strides: 0,
            // as `Iterator::sum` of f64 begins
            distance_m: -0.0,
        }
    }

    /// What comes before the current pass's first element.
    fn opening(&self) -> String {
        match self.pass {
            0 => r#"{"type":"FeatureCollection","features":[{"type":"Feature","geometry":{"type":"LineString","coordinates":["#.into(),
            1 => {
                let s = &self.track.session;
                let frame = if self.track.projector.geographic() {
                    "WGS84 longitude, latitude (degrees), from the building's place on the earth or else the anchor's lat/lon; z = up (m)"
                } else {
                    "local metres, not WGS84: x = east, y = north, z = up, in the building frame"
                };
                let props = serde_json::json!({
                    "responder": s.responder,
                    "session_id": s.id,
                    "coordinates": frame,
                })
                .to_string();
                // the members alone: the arrays follow them in the same object
                let members = props.trim_start_matches('{').trim_end_matches('}');
                format!(r#"]}},"properties":{{{members},"t_s":["#)
            }
            2 => r#"],"floor":["#.into(),
            _ => r#"],"gait":["#.into(),
        }
    }

    /// Writes one element of the current pass's array.
    fn element(&mut self, out: &mut Vec<u8>, t_s: f64, position: &Position, gait: Option<Gait>) {
        if self.wrote {
            out.push(b',');
        }
        self.wrote = true;
        let written = match self.pass {
            0 => {
                let p = position;
                let c = match self.track.projector.lat_lon(p) {
                    Some((lat, lon)) => [lon, lat, p.up_m],
                    None => [p.east_m, p.north_m, p.up_m],
                };
                serde_json::to_writer(&mut *out, &c)
            }
            1 => serde_json::to_writer(&mut *out, &t_s),
            2 => serde_json::to_writer(&mut *out, &position.floor),
            _ => serde_json::to_writer(&mut *out, &gait.map(Gait::as_str)),
        };
        // numbers and names into a Vec: nothing can fail
        debug_assert!(written.is_ok(), "{written:?}");
    }
}

impl Chunks for GeoJson {
    async fn next(&mut self) -> Result<Option<Vec<u8>>, ApiError> {
        let mut out = Vec::new();
        loop {
            if self.pass == 4 {
                return Ok((!out.is_empty()).then_some(out));
            }
            if !self.begun {
                self.begun = true;
                out.extend_from_slice(self.opening().as_bytes());
                if let Some(s) = self.track.standing {
                    self.element(&mut out, s.t_s, &s.position, None);
                }
            }
            if let Some(rows) = self.reader.next(PAGE_ROWS).await? {
                for row in &rows {
                    let p = self.track.point(row);
                    self.element(&mut out, p.t_s, &p.position, p.gait);
                    if self.pass == 0 {
                        self.strides += 1;
                        self.distance_m += p.length_m;
                    }
                }
                return Ok(Some(out));
            }
            self.pass += 1;
            self.reader = self.template.clone();
            (self.begun, self.wrote) = (false, false);
            if self.pass == 4 {
                let distance = serde_json::to_string(&self.distance_m)
                    .map_err(|e| ApiError::Internal(format!("writing GeoJSON: {e}")))?;
                out.extend_from_slice(
                    format!(
                        r#"],"strides":{},"distance_m":{distance}}}}}]}}"#,
                        self.strides
                    )
                    .as_bytes(),
                );
            }
        }
    }
}

/// GPX 1.1 of the track (it needs geographic coordinates), streamed a page at a time.
struct Gpx {
    track: Track,
    reader: Reader,
    started: bool,
    finished: bool,
}

impl Gpx {
    fn new(track: Track, reader: Reader) -> Result<Self, ApiError> {
        if !track.projector.geographic() {
            return Err(ApiError::Conflict {
                code: "no-geographic-anchor",
                message: "GPX needs geographic coordinates: place the building on the earth (PUT /api/v1/building with geo) or set lat and lon with PUT /api/v1/sessions/{id}/anchor".into(),
            });
        }
        Ok(Self {
            track,
            reader,
            started: false,
            finished: false,
        })
    }

    fn points<'a>(
        &self,
        stances: impl Iterator<Item = (Position, Option<i64>)> + 'a,
    ) -> Vec<((f64, f64), f64, Option<i64>)> {
        stances
            .filter_map(|(p, time)| {
                self.track
                    .projector
                    .lat_lon(&p)
                    .map(|ll| (ll, p.up_m, time))
            })
            .collect()
    }
}

fn gpx_error(e: &quick_xml::Error) -> ApiError {
    ApiError::Internal(format!("writing GPX: {e}"))
}

impl Chunks for Gpx {
    async fn next(&mut self) -> Result<Option<Vec<u8>>, ApiError> {
        if self.finished {
            return Ok(None);
        }
        if !self.started {
            self.started = true;
            let s = &self.track.session;
            let mut out = gpx_head(&s.responder, s.id).map_err(|e| gpx_error(&e))?;
            let standing = self.points(self.track.standing.map(|s| (s.position, None)).into_iter());
            out.extend(gpx_points(&standing).map_err(|e| gpx_error(&e))?);
            return Ok(Some(out));
        }
        match self.reader.next(PAGE_ROWS).await? {
            Some(rows) => {
                let points = self.points(rows.iter().map(|r| {
                    let p = self.track.point(r);
                    (p.position, Some(p.agent_time_ms))
                }));
                Ok(Some(gpx_points(&points).map_err(|e| gpx_error(&e))?))
            }
            None => {
                self.finished = true;
                Ok(Some(gpx_tail().map_err(|e| gpx_error(&e))?))
            }
        }
    }
}

type XmlWriter = quick_xml::Writer<Vec<u8>>;

fn text(w: &mut XmlWriter, tag: &str, value: &str) -> Result<(), quick_xml::Error> {
    use quick_xml::events::{BytesEnd, BytesStart, BytesText, Event};
    w.write_event(Event::Start(BytesStart::new(tag)))?;
    w.write_event(Event::Text(BytesText::new(value)))?;
    w.write_event(Event::End(BytesEnd::new(tag)))?;
    Ok(())
}

/// A GPX 1.1 document's opening, up to its track segment (quick-xml escapes the name).
fn gpx_head(name: &str, number: i64) -> Result<Vec<u8>, quick_xml::Error> {
    use quick_xml::events::{BytesDecl, BytesStart, BytesText, Event};
    let mut w = quick_xml::Writer::new(Vec::new());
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
    Ok(w.into_inner())
}

/// Track points: `(lat, lon)`, height (m) and agent time (ms) of each.
fn gpx_points(points: &[((f64, f64), f64, Option<i64>)]) -> Result<Vec<u8>, quick_xml::Error> {
    use quick_xml::events::{BytesEnd, BytesStart, BytesText, Event};
    let mut w = quick_xml::Writer::new(Vec::with_capacity(128 * points.len()));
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
    Ok(w.into_inner())
}

/// The document's end, after its last point.
fn gpx_tail() -> Result<Vec<u8>, quick_xml::Error> {
    use quick_xml::events::{BytesEnd, BytesText, Event};
    let mut w = quick_xml::Writer::new(Vec::new());
    w.write_event(Event::End(BytesEnd::new("trkseg")))?;
    w.write_event(Event::End(BytesEnd::new("trk")))?;
    w.write_event(Event::Text(BytesText::new("\n")))?;
    w.write_event(Event::End(BytesEnd::new("gpx")))?;
    w.write_event(Event::Text(BytesText::new("\n")))?;
    Ok(w.into_inner())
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
        let mut doc = gpx_head("a<b & \"c\"", 7).expect("written");
        doc.extend(
            gpx_points(&[
                ((48.137, 11.575), 0.5, Some(0)),
                ((48.1371, 11.5751), -0.25, None),
            ])
            .expect("written"),
        );
        doc.extend(gpx_tail().expect("written"));
        let doc = String::from_utf8(doc).expect("UTF-8");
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
