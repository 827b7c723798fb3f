//! A track as CSV, the one format that the agent (`strider-agent track`) and the server
//! (`GET .../track?format=csv`) both write: one row per stance, the standing start first,
//! through `csv::Writer`, so that the two outputs agree by construction.

use crate::{Gait, HeadingSource, StrideFlags};
use std::io::Write;

/// The CSV header; it begins exactly `t_s,north_m,east_m,up_m`.
pub const CSV_HEADER: [&str; 13] = [
    "t_s",
    "north_m",
    "east_m",
    "up_m",
    "stride",
    "length_m",
    "heading_deg",
    "dn_m",
    "de_m",
    "du_m",
    "heading_source",
    "flags",
    "gait",
];

/// One stride's row: where the foot arrived (`t_s`, position in metres) and the stride.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CsvStride {
    /// Start of the arrival stance (s).
    pub t_s: f64,
    /// Position north, east, up (m).
    pub position_m: [f64; 3],
    /// The stride's number (seq).
    pub stride: u64,
    /// Horizontal length (m).
    pub length_m: f64,
    /// Heading (rad, clockwise from north).
    pub heading_rad: f64,
    /// Displacement north, east, up (m).
    pub delta_m: [f64; 3],
    /// Where the heading came from.
    pub heading_source: HeadingSource,
    /// Quality flags.
    pub flags: StrideFlags,
    /// Motion class, when known.
    pub gait: Option<Gait>,
}

/// Writes a track as CSV: the header at once, then [`Self::standing`] and [`Self::stride`]
/// rows, with 6-decimal times and 4-decimal metres.
pub struct CsvTrack<W: Write> {
    out: csv::Writer<W>,
}

impl<W: Write> CsvTrack<W> {
    /// A writer that has written the header.
    pub fn new(out: W) -> csv::Result<Self> {
        let mut out = csv::Writer::from_writer(out);
        out.write_record(CSV_HEADER)?;
        Ok(Self { out })
    }

    /// A writer of rows that go on after a header written earlier (a track streamed a
    /// page at a time, one writer per page).
    pub fn continuing(out: W) -> Self {
        Self {
            out: csv::Writer::from_writer(out),
        }
    }

    /// The standing start: at `position_m` from `t_s`, stride 0, no heading.
    pub fn standing(&mut self, t_s: f64, position_m: [f64; 3]) -> csv::Result<()> {
        let [n, e, u] = position_m.map(|v| format!("{v:.4}"));
        let zero = "0.0000";
        self.out.write_record([
            format!("{t_s:.6}").as_str(),
            &n,
            &e,
            &u,
            "0",
            zero,
            "",
            zero,
            zero,
            zero,
            "",
            "",
            "",
        ])
    }

    /// One stride's row.
    pub fn stride(&mut self, s: &CsvStride) -> csv::Result<()> {
        let m = |v: f64| format!("{v:.4}");
        self.out.write_record([
            format!("{:.6}", s.t_s),
            m(s.position_m[0]),
            m(s.position_m[1]),
            m(s.position_m[2]),
            s.stride.to_string(),
            m(s.length_m),
            format!("{:.2}", s.heading_rad.to_degrees()),
            m(s.delta_m[0]),
            m(s.delta_m[1]),
            m(s.delta_m[2]),
            s.heading_source.as_str().to_owned(),
            s.flags.to_string(),
            s.gait.map_or("", Gait::as_str).to_owned(),
        ])
    }

    /// Flushes and hands back the output.
    pub fn finish(self) -> Result<W, std::io::Error> {
        self.out
            .into_inner()
            .map_err(|e| std::io::Error::other(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_have_fixed_decimals_and_empty_fields_for_the_standing_start() {
        let mut w = CsvTrack::new(Vec::new()).unwrap();
        w.standing(1.5, [0.0; 3]).unwrap();
        w.stride(&CsvStride {
            t_s: 2.25,
            position_m: [0.7, -0.1, 0.0],
            stride: 1,
            length_m: 0.7071_4,
            heading_rad: 1.0,
            delta_m: [0.7, -0.1, 0.0],
            heading_source: HeadingSource::Gyroscope,
            flags: StrideFlags::GAP | StrideFlags::UNTRACKED,
            gait: Some(Gait::Walk),
        })
        .unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        assert_eq!(
            text,
            "t_s,north_m,east_m,up_m,stride,length_m,heading_deg,dn_m,de_m,du_m,heading_source,flags,gait\n\
             1.500000,0.0000,0.0000,0.0000,0,0.0000,,0.0000,0.0000,0.0000,,,\n\
             2.250000,0.7000,-0.1000,0.0000,1,0.7071,57.30,0.7000,-0.1000,0.0000,gyroscope,gap|untracked,walk\n"
        );
    }
}
