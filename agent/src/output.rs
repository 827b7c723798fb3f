//! Writing tracks: CSV (one row per stance, the standing start first), JSON (every stride
//! with all fields) and GeoJSON (a LineString in local metres).

use crate::track::Track;
use crate::wire;
use serde::Serialize;
use std::io::Write;
use strider_protocol::track::{CsvStride, CsvTrack};
use strider_tracker::{NorthReference, StandingStart, Stride};

/// Output formats of `track`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// One row per stance: `t_s,north_m,east_m,up_m,...`.
    Csv,
    /// Every stride with all its fields.
    Json,
    /// A GeoJSON LineString in local metres.
    Geojson,
}

/// What north means, in words, for outputs.
pub fn north_name(n: NorthReference) -> &'static str {
    match n {
        NorthReference::True => "true north (magnetometer and declination)",
        NorthReference::InitialHeading => "the direction of the first stride (no magnetometer)",
    }
}

/// Writes `track` in `format`.
pub fn write(track: &Track, format: Format, out: &mut dyn Write) -> std::io::Result<()> {
    match format {
        Format::Csv => write_csv(track, out),
        Format::Json => write_json(track, out),
        Format::Geojson => write_geojson(track, out),
    }
}

fn write_csv(track: &Track, out: &mut dyn Write) -> std::io::Result<()> {
    let mut csv = CsvTrack::new(out)?;
    csv.standing(track.standing.t_s, [0.0; 3])?;
    for s in &track.strides {
        csv.stride(&CsvStride {
            t_s: s.t_end_s,
            position_m: s.position_m.into(),
            stride: s.index,
            length_m: s.length_m(),
            heading_rad: s.heading_rad,
            delta_m: s.delta_m.into(),
            heading_source: wire::heading_source(s.heading_source),
            flags: wire::flags(s.flags),
            gait: Some(wire::gait(s.gait)),
        })?;
    }
    csv.finish()?;
    Ok(())
}

#[derive(Serialize)]
struct StandingJson {
    t_s: f64,
    end_s: f64,
    gravity_m_s2: f64,
    gyro_bias_rad_s: [f64; 3],
    gyro_noise_rad_s: f64,
}

impl From<&StandingStart> for StandingJson {
    fn from(s: &StandingStart) -> Self {
        Self {
            t_s: s.t_s,
            end_s: s.end_s,
            gravity_m_s2: s.gravity_m_s2,
            gyro_bias_rad_s: s.gyro_bias_rad_s.into(),
            gyro_noise_rad_s: s.gyro_noise_rad_s,
        }
    }
}

#[derive(Serialize)]
struct TrackJson<'a> {
    frame: &'static str,
    north: &'static str,
    standing_start: StandingJson,
    samples: u64,
    duration_s: f64,
    distance_m: f64,
    strides: &'a [Stride],
}

fn write_json(track: &Track, out: &mut dyn Write) -> std::io::Result<()> {
    let doc = TrackJson {
        frame: "local North-East-Up, metres, from the standing start",
        north: north_name(track.north),
        standing_start: (&track.standing).into(),
        samples: track.samples,
        duration_s: track.duration_s,
        distance_m: track.distance_m(),
        strides: &track.strides,
    };
    serde_json::to_writer_pretty(&mut *out, &doc)?;
    writeln!(out)
}

fn write_geojson(track: &Track, out: &mut dyn Write) -> std::io::Result<()> {
    // GeoJSON positions are [x, y, z]: here x = east, y = north, z = up, in metres
    let coords: Vec<[f64; 3]> = track.stances().map(|(_, p)| [p[1], p[0], p[2]]).collect();
    let times: Vec<f64> = track.stances().map(|(t, _)| t).collect();
    let doc = serde_json::json!({
        "type": "FeatureCollection",
        "features": [{
            "type": "Feature",
            "geometry": { "type": "LineString", "coordinates": coords },
            "properties": {
                "coordinates": "local metres, not WGS84: x = east, y = north, z = up, from the standing start",
                "north": north_name(track.north),
                "t_s": times,
                "strides": track.strides.len(),
                "distance_m": track.distance_m(),
            }
        }]
    });
    serde_json::to_writer_pretty(&mut *out, &doc)?;
    writeln!(out)
}
