//! The tracker's strides and vocabularies in the wire's types (`strider-protocol`): the
//! tracker and the protocol know nothing of each other, and this is the one place that
//! maps one onto the other. Every match is exhaustive, so a value added on one side fails
//! to compile here until it is mapped.

use strider_protocol as wire;
use strider_tracker as tracker;

/// The wire form of a tracker stride: `seq` is the session's sequence number and
/// `agent_time_ms` the agent's clock when it emitted the stride.
pub fn stride(s: &tracker::Stride, seq: wire::Seq, agent_time_ms: i64) -> wire::WireStride {
    wire::WireStride {
        seq,
        agent_time_ms,
        t_start_s: s.t_start_s,
        t_depart_s: s.t_depart_s,
        t_end_s: s.t_end_s,
        dn_m: s.delta_m.x,
        de_m: s.delta_m.y,
        du_m: s.delta_m.z,
        heading_rad: s.heading_rad,
        heading_source: heading_source(s.heading_source),
        flags: flags(s.flags),
        gait: Some(gait(s.gait)),
    }
}

/// The same flags: the wire's bits are the tracker's (checked by name in the tests).
pub fn flags(f: tracker::StrideFlags) -> wire::StrideFlags {
    wire::StrideFlags::from_bits_retain(f.bits())
}

/// Where the heading came from.
pub fn heading_source(h: tracker::HeadingSource) -> wire::HeadingSource {
    match h {
        tracker::HeadingSource::Magnetometer => wire::HeadingSource::Magnetometer,
        tracker::HeadingSource::Gyroscope => wire::HeadingSource::Gyroscope,
    }
}

/// What north means.
pub fn north(n: tracker::NorthReference) -> wire::NorthReference {
    match n {
        tracker::NorthReference::True => wire::NorthReference::True,
        tracker::NorthReference::InitialHeading => wire::NorthReference::InitialHeading,
    }
}

/// How the foot moved.
pub fn gait(g: tracker::Gait) -> wire::Gait {
    match g {
        tracker::Gait::Walk => wire::Gait::Walk,
        tracker::Gait::Run => wire::Gait::Run,
        tracker::Gait::Crawl => wire::Gait::Crawl,
        tracker::Gait::Shuffle => wire::Gait::Shuffle,
        tracker::Gait::Stairs => wire::Gait::Stairs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_tracker_flag_is_the_wire_flag_of_the_same_meaning() {
        use tracker::StrideFlags as T;
        use wire::StrideFlags as W;
        let pairs = [
            (T::GAP, W::GAP),
            (T::SWING_TIMEOUT, W::SWING_TIMEOUT),
            (T::UNTRACKED, W::UNTRACKED),
            (T::MAG_REJECTED, W::MAG_REJECTED),
            (T::TIME_ANOMALY, W::TIME_ANOMALY),
            (T::GYRO_CORRECTION_SKIPPED, W::GYRO_CORRECTION_SKIPPED),
            (T::MOVING_START, W::MOVING_START),
            (T::LONG_SWING, W::LONG_SWING),
        ];
        let mut all = T::NONE;
        for (t, w) in pairs {
            assert_eq!(flags(t), w);
            all |= t;
        }
        // eight flags, every bit of the byte: none left unmapped
        assert_eq!(all.bits(), u8::MAX);
    }

    #[test]
    fn every_value_keeps_its_name() {
        for g in tracker::Gait::ALL {
            assert_eq!(gait(g).as_str(), g.as_str());
        }
        for h in [
            tracker::HeadingSource::Magnetometer,
            tracker::HeadingSource::Gyroscope,
        ] {
            assert_eq!(heading_source(h).as_str(), h.as_str());
        }
        for n in [
            tracker::NorthReference::True,
            tracker::NorthReference::InitialHeading,
        ] {
            assert_eq!(north(n).as_str(), n.as_str());
        }
    }

    #[test]
    fn the_wire_accepts_every_stride_the_tracker_may_emit() {
        assert_eq!(
            wire::MAX_STRIDE_COMPONENT_M,
            tracker::stride::MAX_STRIDE_COMPONENT_M
        );
    }
}
