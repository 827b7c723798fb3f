//! Smooth scalar profiles on the unit interval, with analytic derivatives.
//!
//! Every motion in the simulator is built from these: a *transition* that goes from 0 to 1
//! with zero first, second and third derivatives at both ends (the septic "minimum snap"
//! polynomial), and *bumps* that start and end at 0 with zero first and second derivatives.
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
        Jet { v, d1: 0.0, d2: 0.0 }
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

/// The septic transition `35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷` from 0 to 1: zero velocity,
/// acceleration and jerk at both ends; peak rate 2.1875 at τ = ½.
pub(crate) fn transition(tau: f64) -> Jet {
    let t = tau.clamp(0.0, 1.0);
    let t2 = t * t;
    let t3 = t2 * t;
    let t4 = t3 * t;
    let t5 = t4 * t;
    let t6 = t5 * t;
    let t7 = t6 * t;
    Jet {
        v: 35.0 * t4 - 84.0 * t5 + 70.0 * t6 - 20.0 * t7,
        d1: 140.0 * t3 - 420.0 * t4 + 420.0 * t5 - 140.0 * t6,
        d2: 420.0 * t2 - 1680.0 * t3 + 2100.0 * t4 - 840.0 * t5,
    }
}

/// The bump `τᵃ (1 − τ)ᵇ`, scaled so that its peak (at τ = a / (a + b)) is 1. With `a, b >= 3`
/// its value and first two derivatives vanish at both ends.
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

/// A zero-mean wobble: `τ³(1 − τ)³(τ − ½)`, scaled to a peak magnitude of 1 (one swing left,
/// one right). Value and first two derivatives vanish at both ends.
pub(crate) fn wobble(tau: f64) -> Jet {
    // With x = τ − ½ the wobble is (¼ − x²)³ x, whose peak is at x² = 1/28: (3/14)³ / √28.
    let norm = 28f64.sqrt() / (3.0f64 / 14.0).powi(3);
    let b = bump(tau, 3, 3).scale(1.0 / 64.0);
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
        numeric_derivatives(|t| bump(t, 3, 5));
        numeric_derivatives(|t| bump(t, 6, 3));
        numeric_derivatives(wobble);
    }

    #[test]
    fn profiles_are_flat_at_both_ends() {
        for f in [transition as fn(f64) -> Jet, |t| bump(t, 3, 3), wobble] {
            for t in [0.0, 1.0] {
                let j = f(t);
                assert!(j.d1.abs() < 1e-12 && j.d2.abs() < 1e-12);
            }
        }
        assert!((transition(1.0).v - 1.0).abs() < 1e-12);
        assert!((bump(3.0 / 8.0, 3, 5).v - 1.0).abs() < 1e-12);
        let peak = (0..10_001)
            .map(|i| wobble(f64::from(i) / 10_000.0).v.abs())
            .fold(0.0, f64::max);
        assert!((peak - 1.0).abs() < 1e-6, "{peak}");
    }
}
