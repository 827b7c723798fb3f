//! The magnetic field along the walk: a uniform Earth field plus indoor disturbances.
//!
//! The Earth field has a strength (Gauss), an inclination (dip, degrees, positive pointing
//! down) and a declination (degrees, magnetic north east of true north). A
//! [`Disturbance`] is a circle in the plan inside which the field's horizontal part is
//! turned by `angle_deg` (clockwise) and the whole field scaled by `strength`, fading
//! smoothly (raised cosine) to nothing over `edge_m` outside the circle, at any height.

use crate::SimError;
use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The undisturbed Earth field.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EarthField {
    /// Total intensity (Gauss).
    pub strength_gauss: f64,
    /// Inclination (dip) below the horizontal (degrees, positive down).
    pub inclination_deg: f64,
    /// Declination: magnetic north east of true north (degrees).
    pub declination_deg: f64,
}

impl Default for EarthField {
    fn default() -> Self {
        EarthField {
            strength_gauss: 0.5,
            inclination_deg: 60.0,
            declination_deg: 0.0,
        }
    }
}

impl EarthField {
    /// The field in North-East-Down (Gauss).
    pub fn ned(&self) -> Vector3<f64> {
        let (i, d) = (
            self.inclination_deg.to_radians(),
            self.declination_deg.to_radians(),
        );
        self.strength_gauss * Vector3::new(i.cos() * d.cos(), i.cos() * d.sin(), i.sin())
    }

    /// Checks: strength 0.05-2 G, inclination within ±90°, declination within ±180°.
    pub fn validate(&self) -> Result<(), SimError> {
        if !(self.strength_gauss.is_finite() && (0.05..=2.0).contains(&self.strength_gauss)) {
            return Err(SimError::InvalidParameter {
                name: "field strength (Gauss)",
                value: self.strength_gauss,
                expected: "0.05 to 2",
            });
        }
        if !(self.inclination_deg.is_finite() && self.inclination_deg.abs() <= 90.0) {
            return Err(SimError::InvalidParameter {
                name: "inclination (deg)",
                value: self.inclination_deg,
                expected: "-90 to 90",
            });
        }
        if !(self.declination_deg.is_finite() && self.declination_deg.abs() <= 180.0) {
            return Err(SimError::InvalidParameter {
                name: "declination (deg)",
                value: self.declination_deg,
                expected: "-180 to 180",
            });
        }
        Ok(())
    }
}

fn default_edge() -> f64 {
    1.0
}

/// A region of bent field (steel, wiring, machinery).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    /// Centre, north of the start (m).
    pub north_m: f64,
    /// Centre, east of the start (m).
    pub east_m: f64,
    /// Radius of the fully disturbed circle (m).
    pub radius_m: f64,
    /// Width of the fringe over which the disturbance fades out (m).
    #[serde(default = "default_edge")]
    pub edge_m: f64,
    /// Rotation of the horizontal field inside, clockwise seen from above (degrees).
    pub angle_deg: f64,
    /// Factor on the field's magnitude inside.
    pub strength: f64,
}

impl Disturbance {
    /// How much of the disturbance acts at this North-East-Down position: 1 inside the
    /// circle, 0 beyond the fringe, a raised cosine between.
    fn weight(&self, p: &Vector3<f64>) -> f64 {
        let d = ((p.x - self.north_m).powi(2) + (p.y - self.east_m).powi(2)).sqrt();
        if d <= self.radius_m {
            1.0
        } else if d >= self.radius_m + self.edge_m {
            0.0
        } else {
            0.5 * (1.0 + (PI * (d - self.radius_m) / self.edge_m).cos())
        }
    }

    /// Checks: finite, radius and fringe positive, strength 0.05-10.
    pub fn validate(&self) -> Result<(), SimError> {
        let finite = [
            self.north_m,
            self.east_m,
            self.radius_m,
            self.edge_m,
            self.angle_deg,
            self.strength,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite || self.radius_m < 0.0 || self.edge_m <= 0.0 {
            return Err(SimError::InvalidParameter {
                name: "disturbance radius/edge (m)",
                value: self.radius_m,
                expected: "finite, radius >= 0 and edge > 0",
            });
        }
        if !(0.05..=10.0).contains(&self.strength) {
            return Err(SimError::InvalidParameter {
                name: "disturbance strength factor",
                value: self.strength,
                expected: "0.05 to 10",
            });
        }
        Ok(())
    }
}

/// The field at a North-East-Down position (Gauss).
pub(crate) fn field_at(
    earth: &Vector3<f64>,
    disturbances: &[Disturbance],
    p: &Vector3<f64>,
) -> Vector3<f64> {
    let mut m = *earth;
    for d in disturbances {
        let w = d.weight(p);
        if w > 0.0 {
            let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), w * d.angle_deg.to_radians());
            m = (turn * m) * (1.0 + w * (d.strength - 1.0));
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_field_dips_sixty_degrees_towards_true_north() {
        let m = EarthField::default().ned();
        assert!((m.norm() - 0.5).abs() < 1e-12);
        assert!((m.x - 0.25).abs() < 1e-12 && m.y.abs() < 1e-12);
        assert!((m.z - 0.5 * 60f64.to_radians().sin()).abs() < 1e-12);
    }

    #[test]
    fn a_disturbance_bends_the_field_inside_and_not_outside() {
        let earth = EarthField::default().ned();
        let d = Disturbance {
            north_m: 10.0,
            east_m: 0.0,
            radius_m: 2.0,
            edge_m: 1.0,
            angle_deg: 90.0,
            strength: 2.0,
        };
        let inside = field_at(&earth, &[d], &Vector3::new(10.0, 1.0, 0.0));
        assert!((inside.norm() - 1.0).abs() < 1e-12);
        assert!(inside.x.abs() < 1e-12 && inside.y > 0.49, "{inside}");
        let outside = field_at(&earth, &[d], &Vector3::new(10.0, 3.5, 0.0));
        assert!((outside - earth).norm() < 1e-15);
    }
}
