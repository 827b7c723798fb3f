//! Building strides, as both engines do: the position as output (North-East-Up, turned by
//! the frame's yaw when there is no compass), deltas that sum to the track, and the level
//! hold of the vertical.

use crate::stride::{HeadingSource, NorthReference, Stride, StrideFlags};
use nalgebra::Vector3;

/// Strides shorter than this (m) do not fix the initial heading of a track without compass.
const MIN_HEADING_STRIDE_M: f64 = 0.2;

/// What an engine knows of a stride when it ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StrideEnd {
    /// The foot's position at the arrival stance (NED, m, from the standing start).
    pub(crate) position_ned: Vector3<f64>,
    /// When the arrival stance began (s).
    pub(crate) t_end_s: f64,
    pub(crate) heading_source: HeadingSource,
    pub(crate) innovation: Option<f64>,
    pub(crate) north: NorthReference,
}

/// The strides emitted so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Output {
    /// The last position output (NEU, m).
    last_output: Vector3<f64>,
    /// The last position emitted (NED, m), before the output frame's yaw.
    last_ned: Vector3<f64>,
    /// Rotation of the output frame about the vertical (rad): without a compass, the first
    /// stride's direction becomes north.
    frame_yaw: Option<f64>,
    next_index: u64,
    /// When the current stride's departure stance began, and when the foot left it (s).
    pub(crate) stride_start_t: f64,
    pub(crate) depart_t: f64,
    /// Flags gathered for the current stride.
    pub(crate) flags: StrideFlags,
}

impl Output {
    pub(crate) fn new() -> Self {
        Self {
            last_output: Vector3::zeros(),
            last_ned: Vector3::zeros(),
            frame_yaw: None,
            next_index: 1,
            stride_start_t: 0.0,
            depart_t: 0.0,
            flags: StrideFlags::NONE,
        }
    }

    /// With a compass, north is true north from the start: the frame is not turned.
    pub(crate) fn fix_north(&mut self) {
        self.frame_yaw = Some(0.0);
    }

    /// The last position emitted (NED, m).
    pub(crate) fn last_ned(&self) -> &Vector3<f64> {
        &self.last_ned
    }

    /// The level hold: when a stride to `position` (NED) changes the height by no more than
    /// `band_m` (m), the height it should keep (that of the last stride's end). Flat floors
    /// then stay flat instead of drifting a centimetre a stride; stairs (0.3 m a stride,
    /// 0.12 m for a first or last step) and ramps steeper than about 1 in 14 are kept.
    pub(crate) fn level_height(&self, position: &Vector3<f64>, band_m: f64) -> Option<f64> {
        (band_m > 0.0 && (position.z - self.last_ned.z).abs() <= band_m).then_some(self.last_ned.z)
    }

    /// Builds the stride ending at `end`.
    pub(crate) fn emit(&mut self, end: StrideEnd) -> Stride {
        let displacement = end.position_ned - self.last_ned;
        if self.frame_yaw.is_none() && displacement.xy().norm() >= MIN_HEADING_STRIDE_M {
            self.frame_yaw = Some(displacement.y.atan2(displacement.x));
        }
        self.last_ned = end.position_ned;
        // the delta is the change of the position as output, so that summing the deltas
        // gives the positions back even across the moment the frame's yaw is fixed
        let position = self.in_output_frame(&end.position_ned);
        let delta = position - self.last_output;
        self.last_output = position;
        let stride = Stride {
            index: self.next_index,
            t_start_s: self.stride_start_t,
            t_depart_s: self.depart_t,
            t_end_s: end.t_end_s,
            delta_m: delta,
            position_m: position,
            heading_rad: delta.y.atan2(delta.x),
            heading_source: end.heading_source,
            heading_innovation_rad: end.innovation,
            north: end.north,
            flags: self.flags,
        };
        self.next_index += 1;
        // the next stride starts here; until its swing begins (never, if tracking is lost
        // first) it departs here too, so that its times never decrease
        self.stride_start_t = end.t_end_s;
        self.depart_t = end.t_end_s;
        self.flags = StrideFlags::NONE;
        stride
    }

    /// NED to the output's North-East-Up, turned by the frame's yaw.
    fn in_output_frame(&self, ned: &Vector3<f64>) -> Vector3<f64> {
        let (s, c) = (-self.frame_yaw.unwrap_or(0.0)).sin_cos();
        Vector3::new(c * ned.x - s * ned.y, s * ned.x + c * ned.y, -ned.z)
    }
}
