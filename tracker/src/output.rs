//! Building strides, as both engines do: the position as output (North-East-Up, turned by
//! the frame's yaw when there is no compass), deltas that sum to the track, and the level
//! hold of the vertical.

use crate::gait::StrideMotion;
use crate::history::History;
use crate::stride::{HeadingSource, MAX_STRIDE_COMPONENT_M, NorthReference, Stride, StrideFlags};
use nalgebra::Vector3;

/// Strides shorter than this (m) do not fix the initial heading of a track without compass.
const MIN_HEADING_STRIDE_M: f64 = 0.2;
/// The level band widens by this much height per metre of a stride beyond ...
pub(crate) const LEVEL_SLOPE: f64 = 0.15;
/// ... this length (m): no stride on a stair goes further.
pub(crate) const STAIR_STRIDE_M: f64 = 1.2;
/// A swing this many times longer than the recent swings' median is flagged
/// [`StrideFlags::LONG_SWING`] ...
const LONG_SWING_FACTOR: f64 = 1.8;
/// ... once this many swings make the median.
const LONG_SWING_HISTORY: usize = 3;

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
    /// The swing's largest angular rate (rad/s).
    pub(crate) swing_peak_rad_s: f64,
    /// The level band (m): a stride that climbs more is a stair's.
    pub(crate) level_band_m: f64,
}

/// The strides emitted so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Output {
    /// The last position output (NEU, m).
    last_output: Vector3<f64>,
    /// The engine's position at the last stride (NED, m), before the output frame's yaw.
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
    /// The recent strides' swing durations (s).
    swings: History,
    swings_seen: usize,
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
            swings: History::new(),
            swings_seen: 0,
        }
    }

    /// With a compass, north is true north from the start: the frame is not turned.
    pub(crate) fn fix_north(&mut self) {
        self.frame_yaw = Some(0.0);
    }

    /// The engine's position at the last stride (NED, m).
    pub(crate) fn last_ned(&self) -> &Vector3<f64> {
        &self.last_ned
    }

    /// The level hold: when a stride to `position` (NED) changes the height by no more than
    /// `band_m` (m), the height it should keep (that of the last stride's end). Flat floors
    /// then stay flat instead of drifting a centimetre a stride; stairs (0.3 m a stride,
    /// 0.12 m for a first or last step) and ramps steeper than about 1 in 14 are kept.
    pub(crate) fn level_height(&self, position: &Vector3<f64>, band_m: f64) -> Option<f64> {
        let d = position - self.last_ned;
        // a stride longer than a stair's is on a floor or a ramp: the band widens with it
        let band = band_m.max(LEVEL_SLOPE * (d.xy().norm() - STAIR_STRIDE_M).max(0.0));
        (band_m > 0.0 && d.z.abs() <= band).then_some(self.last_ned.z)
    }

    /// Builds the stride ending at `end`. Its times are in order whatever the engine says
    /// (start <= departure <= end), and no axis of its delta exceeds
    /// [`MAX_STRIDE_COMPONENT_M`]: the protocol refuses any other stride.
    pub(crate) fn emit(&mut self, end: StrideEnd) -> Stride {
        let displacement = end.position_ned - self.last_ned;
        let finite = displacement.iter().all(|c| c.is_finite());
        if finite {
            self.last_ned = end.position_ned;
        }
        let yaw_before = self.frame_yaw;
        if finite && self.frame_yaw.is_none() && displacement.xy().norm() >= MIN_HEADING_STRIDE_M {
            self.frame_yaw = Some(displacement.y.atan2(displacement.x));
        }
        // the output moves by the stride turned into the output frame: strides before the
        // frame is fixed (all under `MIN_HEADING_STRIDE_M`) stay where they were put
        let mut delta = self.in_output_frame(&displacement);
        if !delta.iter().all(|c| c.abs() <= MAX_STRIDE_COMPONENT_M) {
            // no foot goes that far between two stances: the integration ran away (a
            // swing closed uncorrected), or broke; hold the position, go on from the
            // engine's, and let a later stride fix the frame
            self.frame_yaw = yaw_before;
            self.flags.insert(StrideFlags::UNTRACKED);
            delta = Vector3::zeros();
        }
        let position = self.last_output + delta;
        self.last_output = position;
        let t_start_s = self.stride_start_t;
        let t_end_s = end.t_end_s.max(t_start_s);
        let t_depart_s = self.depart_t.clamp(t_start_s, t_end_s);
        self.watch_swing(t_end_s - t_depart_s);
        let motion = StrideMotion {
            duration_s: t_end_s - t_start_s,
            stance_s: t_depart_s - t_start_s,
            length_m: delta.xy().norm(),
            climb_m: delta.z,
            peak_rate_rad_s: end.swing_peak_rad_s,
        };
        let stride = Stride {
            index: self.next_index,
            t_start_s,
            t_depart_s,
            t_end_s,
            delta_m: delta,
            position_m: position,
            heading_rad: delta.y.atan2(delta.x),
            heading_source: end.heading_source,
            heading_innovation_rad: end.innovation,
            north: end.north,
            gait: motion.gait(end.level_band_m),
            flags: self.flags,
        };
        self.next_index += 1;
        // the next stride starts here; until its swing begins (never, if tracking is lost
        // first) it departs here too
        self.stride_start_t = t_end_s;
        self.depart_t = t_end_s;
        self.flags = StrideFlags::NONE;
        stride
    }

    /// Flags a swing of `swing_s` (s) far longer than the recent ones, then remembers it
    /// (a stride of a tracked swing only: after a gap or a timeout there was none).
    fn watch_swing(&mut self, swing_s: f64) {
        if self.flags.contains(StrideFlags::UNTRACKED) {
            return;
        }
        if self.swings_seen >= LONG_SWING_HISTORY
            && let Some(m) = self.swings.median()
            && swing_s > LONG_SWING_FACTOR * m
        {
            self.flags.insert(StrideFlags::LONG_SWING);
        }
        self.swings.push(swing_s);
        self.swings_seen += 1;
    }

    /// NED to the output's North-East-Up, turned by the frame's yaw.
    fn in_output_frame(&self, ned: &Vector3<f64>) -> Vector3<f64> {
        let (s, c) = (-self.frame_yaw.unwrap_or(0.0)).sin_cos();
        Vector3::new(c * ned.x - s * ned.y, s * ned.x + c * ned.y, -ned.z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn end(n: f64, e: f64) -> StrideEnd {
        StrideEnd {
            position_ned: Vector3::new(n, e, 0.0),
            t_end_s: 0.0,
            heading_source: HeadingSource::Magnetometer,
            innovation: None,
            north: NorthReference::True,
            swing_peak_rad_s: 7.0,
            level_band_m: 0.1,
        }
    }

    #[test]
    fn a_runaway_stride_is_held_and_the_next_one_measured_from_where_the_engine_is() {
        let mut out = Output::new();
        out.fix_north();
        let first = out.emit(end(1.2, 0.0));
        assert_eq!(first.delta_m, Vector3::new(1.2, 0.0, 0.0));
        assert!(first.flags.is_empty());
        // an uncorrected swing that ran 11.3 m east
        let runaway = out.emit(end(1.2, 11.3));
        assert_eq!(runaway.delta_m, Vector3::zeros());
        assert_eq!(runaway.position_m, first.position_m);
        assert!(runaway.flags.contains(StrideFlags::UNTRACKED));
        // the engine goes on from there: its next stride counts, not the jump
        let next = out.emit(end(2.6, 11.3));
        assert!(next.flags.is_empty());
        assert!((next.delta_m - Vector3::new(1.4, 0.0, 0.0)).norm() < 1e-12);
        assert!((next.position_m - Vector3::new(2.6, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn a_stride_of_exactly_the_limit_is_followed_and_a_non_finite_one_held() {
        let mut out = Output::new();
        out.fix_north();
        let far = out.emit(end(MAX_STRIDE_COMPONENT_M, 0.0));
        assert!(far.flags.is_empty() && far.delta_m.x == MAX_STRIDE_COMPONENT_M);
        let broken = out.emit(end(f64::NAN, 0.0));
        assert!(broken.flags.contains(StrideFlags::UNTRACKED));
        assert_eq!(broken.position_m, far.position_m);
        assert!(broken.delta_m.iter().all(|c| c.is_finite()));
        // and it does not poison what follows
        let next = out.emit(end(MAX_STRIDE_COMPONENT_M + 1.0, 0.0));
        assert!(next.flags.is_empty(), "{next:?}");
        assert!((next.delta_m - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn the_limit_holds_on_the_delta_as_output_in_a_turned_frame() {
        // without a compass the first stride fixes north: here 45 degrees east of the
        // engine's, so 8 m north and 8 m east come out as 11.3 m along one axis
        let mut out = Output::new();
        let first = out.emit(end(1.0, 1.0));
        assert!((first.delta_m - Vector3::new(2f64.sqrt(), 0.0, 0.0)).norm() < 1e-12);
        let runaway = out.emit(end(9.0, 9.0));
        assert!(
            runaway.flags.contains(StrideFlags::UNTRACKED),
            "{runaway:?}"
        );
        assert_eq!(runaway.delta_m, Vector3::zeros());
        // a runaway first stride does not fix the frame either
        let mut out = Output::new();
        let runaway = out.emit(end(0.0, 12.0));
        assert!(runaway.flags.contains(StrideFlags::UNTRACKED));
        let first = out.emit(end(1.0, 12.0));
        assert!(
            (first.delta_m - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12,
            "{first:?}"
        );
    }

    #[test]
    fn shuffles_before_the_frame_is_fixed_do_not_swing_the_track_when_it_is() {
        // 35 shuffles of 0.15 m along the engine's -x, then strides of 1.4 m along it: the
        // first of those fixes north to -x, and the track goes on from where it stood
        let mut out = Output::new();
        let mut x = 0.0;
        for _ in 0..35 {
            x -= 0.15;
            let s = out.emit(end(x, 0.0));
            assert!(s.flags.is_empty());
        }
        let before = out.last_output;
        assert!((before - Vector3::new(-5.25, 0.0, 0.0)).norm() < 1e-9);
        for k in 1..=20 {
            x -= 1.4;
            let s = out.emit(end(x, 0.0));
            assert!(s.flags.is_empty(), "{s:?}");
            assert!(
                (s.delta_m - Vector3::new(1.4, 0.0, 0.0)).norm() < 1e-9,
                "{s:?}"
            );
            let expected = before + Vector3::new(1.4 * f64::from(k), 0.0, 0.0);
            assert!((s.position_m - expected).norm() < 1e-9, "{s:?}");
        }
    }

    #[test]
    fn times_come_out_in_order_whatever_the_engine_says() {
        let mut out = Output::new();
        out.fix_north();
        out.stride_start_t = 3.0;
        out.depart_t = 1.0;
        let mut late = end(1.0, 0.0);
        late.t_end_s = 2.95;
        let s = out.emit(late);
        assert_eq!((s.t_start_s, s.t_depart_s, s.t_end_s), (3.0, 3.0, 3.0));
        let mut next = end(2.0, 0.0);
        next.t_end_s = 4.0;
        let s = out.emit(next);
        assert_eq!((s.t_start_s, s.t_depart_s, s.t_end_s), (3.0, 3.0, 4.0));
    }
}
