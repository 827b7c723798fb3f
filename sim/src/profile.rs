//! Smooth scalar profiles on the unit interval, with analytic derivatives.
//!
//! Every motion in the simulator is built from these: a *transition* that goes from 0 to 1
//! with zero derivatives up to the fourth at both ends (a nonic polynomial), and *bumps* that
//! start and end at 0 with zero derivatives up to the third. So positions are C⁴ and angular
//! rates C³ across phase boundaries, and integrators see their full order of accuracy.
//! Position profiles use value, first and second derivative; attitude profiles value and first
//! derivative. All functions take the normalised time `tau` in `[0, 1]` (clamped).

/// A scalar and its first two derivatives with respect to normalised time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Jet {
    /// Value.
    pub(crate) v: f64,
    /// First derivative (per unit of normalised time).
    pub(crate) d1: f64,
    /// Second derivative (per unit of normalised time squared).
    pub(crate) d2: f64,
}

impl Jet {
    /// A constant.
    pub(crate) fn constant(v: f64) -> Self {
        Jet {
            v,
            d1: 0.0,
            d2: 0.0,
        }
    }

    /// `self * k`.
    pub(crate) fn scale(self, k: f64) -> Self {
        Jet {
            v: self.v * k,
            d1: self.d1 * k,
            d2: self.d2 * k,
        }
    }

    /// `self + other`.
    pub(crate) fn add(self, other: Jet) -> Self {
        Jet {
            v: self.v + other.v,
            d1: self.d1 + other.d1,
            d2: self.d2 + other.d2,
        }
    }

    /// Converts derivatives from normalised time to seconds for a phase lasting `duration_s`.
    pub(crate) fn per_second(self, duration_s: f64) -> Self {
        Jet {
            v: self.v,
            d1: self.d1 / duration_s,
            d2: self.d2 / (duration_s * duration_s),
        }
    }
}

/// The nonic transition `τ⁵(126 − 420τ + 540τ² − 315τ³ + 70τ⁴)` from 0 to 1, whose rate is
/// `630 τ⁴(1 − τ)⁴`: derivatives up to the fourth vanish at both ends; peak rate 2.46 at τ = ½.
pub(crate) fn transition(tau: f64) -> Jet {
    let t = tau.clamp(0.0, 1.0);
    let u = 1.0 - t;
    let t2 = t * t;
    let t3 = t2 * t;
    let t4 = t3 * t;
    let t5 = t4 * t;
    Jet {
        v: t5 * (126.0 - 420.0 * t + 540.0 * t2 - 315.0 * t3 + 70.0 * t4),
        d1: 630.0 * t4 * u.powi(4),
        d2: 2520.0 * t3 * u.powi(3) * (u - t),
    }
}

/// The bump `τᵃ (1 − τ)ᵇ`, scaled so that its peak (at τ = a / (a + b)) is 1. With `a, b >= 4`
/// its value and first three derivatives vanish at both ends.
pub(crate) fn bump(tau: f64, a: i32, b: i32) -> Jet {
    let t = tau.clamp(0.0, 1.0);
    let (af, bf) = (f64::from(a), f64::from(b));
    let peak_at = af / (af + bf);
    let norm = 1.0 / (peak_at.powi(a) * (1.0 - peak_at).powi(b));
    let u = 1.0 - t;
    // f = t^a u^b; f' = t^(a-1) u^(b-1) (a u - b t);
    // f'' = t^(a-2) u^(b-2) [a(a-1) u² - 2ab t u + b(b-1) t²].
    let v = t.powi(a) * u.powi(b);
    let d1 = t.powi(a - 1) * u.powi(b - 1) * (af * u - bf * t);
    let d2 = t.powi(a - 2)
        * u.powi(b - 2)
        * (af * (af - 1.0) * u * u - 2.0 * af * bf * t * u + bf * (bf - 1.0) * t * t);
    Jet { v, d1, d2 }.scale(norm)
}

/// A zero-mean wobble: `τ⁴(1 − τ)⁴(τ − ½)`, scaled to a peak magnitude of 1 (one swing left,
/// one right). Value and first three derivatives vanish at both ends.
pub(crate) fn wobble(tau: f64) -> Jet {
    // With x = τ − ½ the wobble is (¼ − x²)⁴ x, whose peak is at x² = 1/36: (2/9)⁴ / 6.
    let norm = 6.0 / (2.0f64 / 9.0).powi(4);
    let b = bump(tau, 4, 4).scale(1.0 / 256.0);
    let t = tau.clamp(0.0, 1.0);
    let c = Jet {
        v: t - 0.5,
        d1: 1.0,
        d2: 0.0,
    };
    Jet {
        v: b.v * c.v,
        d1: b.d1 * c.v + b.v * c.d1,
        d2: b.d2 * c.v + 2.0 * b.d1 * c.d1 + b.v * c.d2,
    }
    .scale(norm)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numeric_derivatives(f: impl Fn(f64) -> Jet) {
        let h = 1e-5;
        for i in 1..100 {
            let t = f64::from(i) / 100.0;
            let d1 = (f(t + h).v - f(t - h).v) / (2.0 * h);
            let d2 = (f(t + h).d1 - f(t - h).d1) / (2.0 * h);
            assert!((d1 - f(t).d1).abs() < 1e-6 * (1.0 + d1.abs()), "d1 at {t}");
            assert!((d2 - f(t).d2).abs() < 1e-5 * (1.0 + d2.abs()), "d2 at {t}");
        }
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        numeric_derivatives(transition);
        numeric_derivatives(|t| bump(t, 4, 6));
        numeric_derivatives(|t| bump(t, 7, 4));
        numeric_derivatives(wobble);
    }

    #[test]
    fn profiles_are_flat_at_both_ends() {
        for f in [transition as fn(f64) -> Jet, |t| bump(t, 4, 4), wobble] {
            for t in [0.0, 1.0] {
                let j = f(t);
                assert!(j.d1.abs() < 1e-12 && j.d2.abs() < 1e-12);
            }
        }
        assert!((transition(1.0).v - 1.0).abs() < 1e-12);
        assert!((bump(0.4, 4, 6).v - 1.0).abs() < 1e-12);
        let peak = (0..10_001)
            .map(|i| wobble(f64::from(i) / 10_000.0).v.abs())
            .fold(0.0, f64::max);
        assert!((peak - 1.0).abs() < 1e-6, "{peak}");
    }
}
