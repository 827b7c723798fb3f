//! The tilt-compensated compass in a stance, as both engines use it: the field's
//! disagreement with the attitude the gyro carried (the innovation), and the gating that
//! refuses a disturbed field (strength or dip far from what earlier stances agreed on, or a
//! disagreement larger than the gyro can have drifted).

use crate::config::HeadingConfig;
use crate::orientation::wrap_angle;
use crate::stride::NorthReference;
use crate::swing::StanceSums;
use nalgebra::{Rotation3, Vector3};

/// Weight of a newly accepted stance in the magnetic reference (strength and dip).
const MAG_REFERENCE_WEIGHT: f64 = 0.2;

/// The magnetic field that earlier stances agreed on.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FieldReference {
    strength: f64,
    dip_rad: f64,
}

/// What a stance measured of the attitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StanceAttitude {
    /// The navigation-frame rotation that levels the stance's mean specific force.
    pub(crate) tilt: Rotation3<f64>,
    /// The compass's disagreement with the gyro heading (rad, positive clockwise seen from
    /// above), when the stance has a field; and whether the field passed the gates.
    pub(crate) heading: Option<(f64, bool)>,
}

/// The compass's reference field and gates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Compass {
    config: HeadingConfig,
    reference: Option<FieldReference>,
}

impl Compass {
    pub(crate) fn new(config: HeadingConfig) -> Self {
        Self {
            config,
            reference: None,
        }
    }

    /// Sets the reference from the standing start's field strength and dip (rad).
    pub(crate) fn set_reference(&mut self, field: Option<(f64, f64)>) {
        self.reference = field.map(|(strength, dip_rad)| FieldReference { strength, dip_rad });
    }

    /// What north means in the track: true north once the standing start gave the
    /// compass its reference field, else the initial heading.
    pub(crate) fn north(&self) -> NorthReference {
        if self.reference.is_some() {
            NorthReference::True
        } else {
            NorthReference::InitialHeading
        }
    }

    /// The attitude a stance measures: tilt from the mean specific force (it must point
    /// straight up), heading from the mean field; `None` without a quiet sample.
    pub(crate) fn measure(&mut self, sums: &StanceSums) -> Option<StanceAttitude> {
        let f = sums.mean_f()?;
        let tilt =
            Rotation3::rotation_between(&f, &-Vector3::z()).unwrap_or_else(Rotation3::identity);
        let heading = sums.mean_m().map(|m| {
            let m = tilt * m;
            // the field's horizontal part must point to magnetic north, `declination` east
            // of true north; rotating about down by `d` turns the field's azimuth by `d`
            let azimuth = m.y.atan2(m.x);
            let innovation = wrap_angle(self.config.declination_rad - azimuth);
            // a compass that disagrees with the gyro by more than the gyro can drift is
            // wrong (the reference still learns the field's strength and dip)
            let agrees = innovation.abs() <= self.config.max_innovation_rad;
            let trusted = self.field_trusted(&m) && agrees;
            (innovation, trusted)
        });
        Some(StanceAttitude { tilt, heading })
    }

    /// Gating: the field's strength and dip (levelled, NED) must agree with the reference;
    /// an accepted field refines the reference.
    fn field_trusted(&mut self, m_level: &Vector3<f64>) -> bool {
        let Some(reference) = self.reference.as_mut() else {
            return false;
        };
        let strength = m_level.norm();
        if strength == 0.0 {
            return false;
        }
        let dip = (m_level.z / strength).clamp(-1.0, 1.0).asin();
        let h = self.config;
        let ok = (strength / reference.strength - 1.0).abs() <= h.max_strength_deviation
            && (dip - reference.dip_rad).abs() <= h.max_dip_deviation_rad;
        if ok {
            reference.strength += MAG_REFERENCE_WEIGHT * (strength - reference.strength);
            reference.dip_rad += MAG_REFERENCE_WEIGHT * (dip - reference.dip_rad);
        }
        ok
    }
}
