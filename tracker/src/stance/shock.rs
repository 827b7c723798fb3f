//! The landing's shock as rate: a foot landing is struck, not still, and a specific force
//! far from gravity's counts against a stance. Gravity's magnitude is followed through the
//! stances, not assumed.

/// How fast the gravity estimates follow the stances (1/s).
pub(super) const GRAVITY_RATE_PER_S: f64 = 0.5;

/// The magnitude of the specific force a still foot reads (m/s^2), followed through the
/// stances: devices read 9.5 to 9.9, so it is measured, not assumed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct Gravity {
    value: Option<f64>,
    last_t: Option<f64>,
}

impl Gravity {
    /// Takes one reading `norm` (m/s^2) at `t_s`, learning from it in stance; returns the
    /// estimate.
    pub(super) fn learn(&mut self, t_s: f64, norm: f64, stance: bool) -> f64 {
        let dt = self.last_t.map_or(0.0, |t0| (t_s - t0).max(0.0));
        self.last_t = Some(t_s);
        let g = match self.value {
            None => norm,
            Some(g) if stance => g + (norm - g) * (GRAVITY_RATE_PER_S * dt).min(1.0),
            Some(g) => g,
        };
        self.value = Some(g);
        g
    }
}
