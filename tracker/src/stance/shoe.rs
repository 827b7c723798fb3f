//! The SHOE detector of Skog, Händel, Nilsson and Rantakokko, "Zero-velocity detection —
//! an algorithm evaluation" (IEEE Trans. Biomed. Eng., 2010): a likelihood-ratio test over
//! a short window of accelerometer and gyro samples (their Section III).

use super::shock::GRAVITY_RATE_PER_S;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Settings of the SHOE detector (Skog et al. 2010, the "SHOE" test of their Section III).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ShoeConfig {
    /// Length of the window the statistic is taken over (s): the paper's `W` samples are
    /// the samples of the last `window_s`.
    pub window_s: f64,
    /// Accelerometer noise standard deviation `sigma_a` (m/s^2).
    pub sigma_accel_m_s2: f64,
    /// Gyro noise standard deviation `sigma_g` (rad/s).
    pub sigma_gyro_rad_s: f64,
    /// Stance when the statistic is under this (dimensionless).
    pub gamma: f64,
    /// The highest sample rate the window is sized for (Hz); at higher rates the window
    /// holds fewer samples than `window_s` would.
    pub max_rate_hz: f64,
}

impl Default for ShoeConfig {
    fn default() -> Self {
        Self {
            window_s: 0.025,
            sigma_accel_m_s2: 0.01,
            sigma_gyro_rad_s: 0.1f64.to_radians(),
            gamma: 3e5,
            max_rate_hz: 1000.0,
        }
    }
}

/// The SHOE test's window of samples and its gravity estimate. Fixed capacity.
#[derive(Debug, Clone)]
pub(super) struct ShoeWindow {
    config: ShoeConfig,
    /// (t_s, specific force m/s^2, angular rate rad/s), oldest first from `start`.
    samples: Vec<(f64, Vector3<f64>, Vector3<f64>)>,
    start: usize,
    len: usize,
    pub(super) gravity: Option<f64>,
    last_t: Option<f64>,
}

impl ShoeWindow {
    pub(super) fn new(config: ShoeConfig) -> Self {
        let capacity = (config.window_s * config.max_rate_hz).ceil().max(1.0) as usize + 1;
        Self {
            config,
            samples: vec![(0.0, Vector3::zeros(), Vector3::zeros()); capacity],
            start: 0,
            len: 0,
            gravity: None,
            last_t: None,
        }
    }

    pub(super) fn push(&mut self, t_s: f64, accel: &Vector3<f64>, omega: &Vector3<f64>) {
        let cap = self.samples.len();
        if self.len == cap {
            self.start = (self.start + 1) % cap;
            self.len -= 1;
        }
        self.samples[(self.start + self.len) % cap] = (t_s, *accel, *omega);
        self.len += 1;
        while self.len > 1 && t_s - self.samples[self.start].0 >= self.config.window_s {
            self.start = (self.start + 1) % cap;
            self.len -= 1;
        }
    }

    fn iter(&self) -> impl Iterator<Item = &(f64, Vector3<f64>, Vector3<f64>)> {
        let cap = self.samples.len();
        (0..self.len).map(move |i| &self.samples[(self.start + i) % cap])
    }

    /// The statistic `T` of the SHOE test (dimensionless):
    /// `T = 1/W sum_k (|a_k - g mean_a/|mean_a||^2 / sigma_a^2 + |w_k|^2 / sigma_g^2)`,
    /// the accelerometer term left out when `with_accel` is false.
    pub(super) fn statistic(&self, with_accel: bool) -> f64 {
        let w = self.len as f64;
        let gyro: f64 = self.iter().map(|(_, _, g)| g.norm_squared()).sum::<f64>()
            / self.config.sigma_gyro_rad_s.powi(2);
        if !with_accel {
            return gyro / w;
        }
        let mean_a = self.iter().map(|(_, a, _)| *a).sum::<Vector3<f64>>() / w;
        let g = self.gravity.unwrap_or_else(|| mean_a.norm());
        let up = mean_a.try_normalize(1e-9).unwrap_or_else(Vector3::zeros) * g;
        let accel: f64 = self
            .iter()
            .map(|(_, a, _)| (a - up).norm_squared())
            .sum::<f64>()
            / self.config.sigma_accel_m_s2.powi(2);
        (accel + gyro) / w
    }

    /// Follows the magnitude of the specific force while the foot stands (m/s^2): devices
    /// read 9.5-9.9 at rest, so it is measured, not assumed.
    pub(super) fn learn_gravity(&mut self, t_s: f64, standing: bool) {
        let dt = self.last_t.map_or(0.0, |t0| (t_s - t0).max(0.0));
        self.last_t = Some(t_s);
        let w = self.len as f64;
        let norm = (self.iter().map(|(_, a, _)| *a).sum::<Vector3<f64>>() / w).norm();
        self.gravity = match self.gravity {
            None => Some(norm),
            Some(g) if standing => Some(g + (norm - g) * (GRAVITY_RATE_PER_S * dt).min(1.0)),
            Some(g) => Some(g),
        };
    }

    pub(super) fn clear(&mut self) {
        self.start = 0;
        self.len = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shoe_window_holds_its_duration_of_samples() {
        let mut w = ShoeWindow::new(ShoeConfig::default());
        assert_eq!(w.samples.len(), 26);
        for i in 0..100 {
            w.push(i as f64 / 200.0, &Vector3::zeros(), &Vector3::zeros());
        }
        assert_eq!(w.len, 5, "0.025 s at 200 Hz");
        for i in 0..2000 {
            w.push(
                1.0 + i as f64 / 2000.0,
                &Vector3::zeros(),
                &Vector3::zeros(),
            );
        }
        assert_eq!(w.len, 26, "capped at the capacity sized for 1000 Hz");
    }
}
