//! The error-state Kalman filter of the filter engine: a strap-down INS (position,
//! velocity, attitude; NED) with accelerometer and gyro biases as its nominal state, and
//! the covariance of 15 error states
//!
//! ```text
//!   dx = [ dp (3) | dv (3) | dtheta (3, navigation frame) | dba (3) | dbg (3) ]
//! ```
//!
//! with `R_true = exp([dtheta]x) R`, `b_true = b + db`. Between samples
//! `dp' = dv`, `dv' = -[R f]x dtheta - R dba`, `dtheta' = -R dbg`, the biases random walks.
//! Covariance propagation uses the block structure of the transition matrix (a few 3 x 3
//! blocks), not a dense 15 x 15 product; a gyro axis on its rail adds attitude noise about
//! that axis. Updates: 3-row blocks (zero velocity, zero rate), the tilt from a stance's
//! gravity, and scalar states (heading, height). The backward pass of
//! [`smoothed_position_correction`] is the modified Bryson-Frazier form of the
//! Rauch-Tung-Striebel smoother, which needs no matrix inverse.

use crate::config::FilterConfig;
use crate::mechanization::increment;
use crate::swing::SwingSample;
use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

pub(crate) type Mat15 = SMatrix<f64, 15, 15>;
type Vec15 = SVector<f64, 15>;

/// Offsets of the error states.
pub(crate) const P: usize = 0;
pub(crate) const V: usize = 3;
pub(crate) const TH: usize = 6;
pub(crate) const BA: usize = 9;
pub(crate) const BG: usize = 12;

/// The filter proper: nominal state, error covariance, propagation and updates.
#[derive(Debug, Clone)]
pub(crate) struct Filter {
    pub(crate) p: Vector3<f64>,
    pub(crate) v: Vector3<f64>,
    /// Attitude, body to NED.
    pub(crate) r: Rotation3<f64>,
    pub(crate) ba: Vector3<f64>,
    pub(crate) bg: Vector3<f64>,
    pub(crate) cov: Mat15,
    /// Gravity's acceleration in NED, `[0, 0, |g|]`.
    pub(crate) g: Vector3<f64>,
    /// The last propagation's navigation-frame specific force and attitude, for the
    /// smoother.
    pub(crate) last_a: Vector3<f64>,
    pub(crate) last_r: Matrix3<f64>,
    /// Time, and time-weighted specific force and attitude, not yet in the covariance.
    pending_dt: f64,
    pending_a: Vector3<f64>,
    pending_r: Matrix3<f64>,
    /// Attitude noise from saturated gyro axes not yet in the covariance (rad^2, NED).
    pending_q: Matrix3<f64>,
    /// The noise model.
    config: FilterConfig,
    /// Corrections of the attitude so far.
    corrections: u64,
}

/// The attitude is re-orthonormalised after this many corrections (each is an exact
/// rotation, so only rounding accumulates: about 1e-16 a correction).
const RENORMALISE_EVERY: u64 = 64;

/// One step of the forward pass, as the backward pass needs it.
// the steps live in a vector allocated once; boxing the large variant would allocate in
// every stance sample
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Step {
    /// Propagation over `dt` with navigation specific force `a` and attitude `r`.
    Propagate {
        dt: f64,
        a: Vector3<f64>,
        r: Matrix3<f64>,
    },
    /// A 3-row update of the block at `offset`: its gain and `S^-1 nu`.
    Update {
        offset: usize,
        k: SMatrix<f64, 15, 3>,
        s_inv_nu: Vector3<f64>,
    },
}

impl Filter {
    pub(crate) fn new(
        g: f64,
        r: Rotation3<f64>,
        bg: Vector3<f64>,
        c: &FilterConfig,
        bias_known: bool,
    ) -> Self {
        let mut cov = Mat15::zeros();
        let tilt = c.initial_tilt_sigma_rad.powi(2);
        let gb = if bias_known {
            c.initial_gyro_bias_sigma_rad_s
        } else {
            c.unknown_gyro_bias_sigma_rad_s
        }
        .powi(2);
        for i in 0..3 {
            cov[(V + i, V + i)] = 1e-6;
            cov[(BA + i, BA + i)] = c.initial_accel_bias_sigma_m_s2.powi(2);
            cov[(BG + i, BG + i)] = gb;
        }
        cov[(TH, TH)] = tilt;
        cov[(TH + 1, TH + 1)] = tilt;
        // without a compass the initial heading defines north. With one it was measured by
        // the compass over the standing start's stillest second, a better measurement than
        // a stance's: held as tight, later stances correct the gyro's drift instead of
        // deciding the heading again (given a stance's uncertainty, gd39's disturbed
        // corridor pulled it to 0.89 % against 0.30 %, with the noise settings of the time)
        cov[(TH + 2, TH + 2)] = c.initial_heading_sigma_rad.powi(2);
        Self {
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            r,
            ba: Vector3::zeros(),
            bg,
            cov,
            g: Vector3::new(0.0, 0.0, g),
            last_a: Vector3::zeros(),
            last_r: Matrix3::identity(),
            pending_dt: 0.0,
            pending_a: Vector3::zeros(),
            pending_r: Matrix3::zeros(),
            pending_q: Matrix3::zeros(),
            config: *c,
            corrections: 0,
        }
    }

    /// Propagates over `dt` with specific force `f` and the interval's mean rate `w` (both
    /// as measured, body frame); the velocity only when `moving` (lost: attitude only).
    pub(crate) fn propagate(&mut self, x: &SwingSample, c: &FilterConfig) {
        let (f, w, dt) = (&x.f, &x.w, x.dt);
        let w = w - self.bg;
        let f = f - self.ba;
        let r0 = *self.r.matrix();
        self.r *= increment(&w, dt);
        let a = self.r * f;
        let v0 = self.v;
        self.v += (a + self.g) * dt;
        self.p += (v0 + self.v) * (0.5 * dt);
        self.last_a = a;
        self.last_r = r0;
        // the covariance follows in steps of about `covariance_step_s` (the mean specific
        // force and attitude over the step), and before every update
        self.pending_dt += dt;
        self.pending_a += a * dt;
        self.pending_r += r0 * dt;
        if x.sat != 0 && c.saturation_sigma_rad_s > 0.0 {
            let q = c.saturation_sigma_rad_s.powi(2) * dt * dt;
            for k in 0..3 {
                if x.sat & (1 << k) != 0 {
                    let axis = r0.column(k).into_owned();
                    self.pending_q += axis * axis.transpose() * q;
                }
            }
        }
        if self.pending_dt >= c.covariance_step_s {
            self.flush();
        }
    }

    /// Brings the covariance up to the nominal state's time.
    pub(crate) fn flush(&mut self) {
        let t = self.pending_dt;
        if t > 0.0 {
            let (a, r) = (self.pending_a / t, self.pending_r / t);
            propagate_covariance(&mut self.cov, &a, &r, t, &self.config);
            let mut th = self.cov.fixed_view_mut::<3, 3>(TH, TH);
            th += self.pending_q;
            self.pending_q = Matrix3::zeros();
            self.pending_dt = 0.0;
            self.pending_a = Vector3::zeros();
            self.pending_r = Matrix3::zeros();
        }
    }

    /// The error covariance now.
    pub(crate) fn covariance(&mut self) -> &Mat15 {
        self.flush();
        &self.cov
    }

    /// A 3-row update of the block at `offset` (`H` selects it) with residual `nu` and
    /// noise variance `var` on each row; applies the correction.
    pub(crate) fn update3(&mut self, offset: usize, nu: &Vector3<f64>, var: f64) -> Step {
        self.flush();
        let pht: SMatrix<f64, 15, 3> = self.cov.fixed_view::<15, 3>(0, offset).into_owned();
        let mut s: Matrix3<f64> = pht.fixed_view::<3, 3>(offset, 0).into_owned();
        s += Matrix3::identity() * var;
        let s_inv = s.try_inverse().unwrap_or_else(Matrix3::zeros);
        let k = pht * s_inv;
        let dx = k * nu;
        // P = (I - K H) P = P - K (H P), symmetric: the upper triangle, mirrored
        let hp: SMatrix<f64, 3, 15> = self.cov.fixed_view::<3, 15>(offset, 0).into_owned();
        for i in 0..15 {
            let ki = k.row(i);
            for j in i..15 {
                let x = self.cov[(i, j)] - ki.dot(&hp.column(j).transpose());
                self.cov[(i, j)] = x;
                self.cov[(j, i)] = x;
            }
        }
        self.inject(&dx);
        Step::Update {
            offset,
            k,
            s_inv_nu: s_inv * nu,
        }
    }

    /// An update of the tilt from a stance's mean navigation-frame specific force
    /// `a = R (f - ba)` (the bias the filter knows removed), which must be gravity's
    /// reaction `[0, 0, -g]`: `nu = -g - a = -[a]x dtheta` in its horizontal rows (the
    /// vertical row says nothing of the attitude), noise `var` each.
    ///
    /// The full model also has `- R dba`; with those columns in `H` the filter explains a
    /// stance's tilt by accelerometer bias instead of attitude error, and the heading and
    /// track suffer (docs/accuracy.md, "Earlier studies"): the tilt update leaves the bias
    /// to the zero-velocity updates, which observe it through the velocity.
    pub(crate) fn update_tilt(&mut self, a: &Vector3<f64>, var: f64) {
        self.flush();
        let up = Vector3::new(0.0, 0.0, -self.g.z);
        let nu_full = up - a;
        let ax = -a.cross_matrix();
        let mut h = SMatrix::<f64, 2, 15>::zeros();
        h.fixed_view_mut::<2, 3>(0, TH)
            .copy_from(&ax.fixed_view::<2, 3>(0, 0));
        let nu = nalgebra::Vector2::new(nu_full.x, nu_full.y);
        let pht = self.cov * h.transpose();
        let s = h * pht + nalgebra::Matrix2::identity() * var;
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let k = pht * s_inv;
        self.cov -= k * h * self.cov;
        symmetrise(&mut self.cov);
        self.inject(&(k * nu));
    }

    /// A scalar update of error state `index` with residual `nu` and variance `var`.
    pub(crate) fn update1(&mut self, index: usize, nu: f64, var: f64) {
        self.flush();
        let s = self.cov[(index, index)] + var;
        if s <= 0.0 {
            return;
        }
        let k: Vec15 = self.cov.column(index) / s;
        let hp = self.cov.row(index).into_owned();
        self.cov -= k * hp;
        symmetrise(&mut self.cov);
        self.inject(&(k * nu));
    }

    /// A scalar update of error state `index` that leaves the position alone: a
    /// measurement of the heading now (a straight stride along a corridor) says nothing of
    /// where the foot was, and the optimal gain would move it by the whole leg's length
    /// times the innovation. The covariance follows the suboptimal gain (Joseph form).
    pub(crate) fn update1_keep_position(&mut self, index: usize, nu: f64, var: f64) {
        self.flush();
        let s = self.cov[(index, index)] + var;
        if s <= 0.0 {
            return;
        }
        let mut k: Vec15 = self.cov.column(index) / s;
        k.fixed_rows_mut::<3>(P).fill(0.0);
        // P = (I - k h) P (I - k h)^T + k var k^T, h selecting `index`
        let pk = self.cov.column(index).into_owned();
        let hph = self.cov[(index, index)];
        let m =
            self.cov - k * pk.transpose() - pk * k.transpose() + k * k.transpose() * (hph + var);
        self.cov = m;
        symmetrise(&mut self.cov);
        self.inject(&(k * nu));
    }

    /// Moves an estimated error into the nominal state.
    fn inject(&mut self, dx: &Vec15) {
        self.p += dx.fixed_rows::<3>(P);
        self.v += dx.fixed_rows::<3>(V);
        let dtheta: Vector3<f64> = dx.fixed_rows::<3>(TH).into_owned();
        self.r = Rotation3::from_scaled_axis(dtheta) * self.r;
        // exact rotations compose to a rotation; rounding is taken out now and then
        self.corrections += 1;
        if self.corrections.is_multiple_of(RENORMALISE_EVERY) {
            crate::orientation::renormalize(&mut self.r);
        }
        self.ba += dx.fixed_rows::<3>(BA);
        self.bg += dx.fixed_rows::<3>(BG);
    }

    /// The attitude's uncertainty grows by the gyro's noise over `dt` (s) while it is
    /// carried without the rest of the state (lost).
    pub(crate) fn grow_attitude(&mut self, dt: f64) {
        self.flush();
        let q = self.config.gyro_noise.powi(2) * dt;
        for j in TH..TH + 3 {
            self.cov[(j, j)] += q;
        }
    }

    /// After a gap the rotation over it is unknown: the attitude is uncertain again (by
    /// `sigma` rad on each axis), and no longer correlated with anything.
    pub(crate) fn lose_attitude(&mut self, sigma: f64) {
        self.flush();
        for i in 0..15 {
            for j in TH..TH + 3 {
                self.cov[(i, j)] = 0.0;
                self.cov[(j, i)] = 0.0;
            }
        }
        for j in TH..TH + 3 {
            self.cov[(j, j)] = sigma * sigma;
        }
    }

    /// A velocity reset after a gap: zero, and uncertain again.
    pub(crate) fn restart_velocity(&mut self) {
        self.flush();
        self.v = Vector3::zeros();
        for i in 0..15 {
            for j in V..V + 3 {
                self.cov[(i, j)] = 0.0;
                self.cov[(j, i)] = 0.0;
            }
        }
        for j in V..V + 3 {
            self.cov[(j, j)] = 1.0;
        }
    }
}

fn symmetrise(m: &mut Mat15) {
    for i in 0..15 {
        for j in (i + 1)..15 {
            let x = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = x;
            m[(j, i)] = x;
        }
    }
}

/// `P <- Phi P Phi^T + Q` over a step of `dt` with `F` held constant, where
/// `Phi = exp(F dt) = I + F dt + F^2 dt^2 / 2 + F^3 dt^3 / 6` exactly (F is nilpotent:
/// `F^4 = 0`), by blocks: `F[p,v] = I`, `F[v,theta] = A = -[a]x`, `F[v,ba] = B = -R`,
/// `F[theta,bg] = C = -R`; so `F^2[p,theta] = A`, `F^2[p,ba] = B`, `F^2[v,bg] = A C` and
/// `F^3[p,bg] = A C`.
fn propagate_covariance(
    cov: &mut Mat15,
    a: &Vector3<f64>,
    r: &Matrix3<f64>,
    dt: f64,
    c: &FilterConfig,
) {
    let ax = -a.cross_matrix();
    let b = -r;
    let ac = ax * b;
    let (t1, t2, t3) = (dt, dt * dt / 2.0, dt * dt * dt / 6.0);
    // [A B] and [AC; B] as single products: a few larger ones run faster than many small
    let mut ab = SMatrix::<f64, 3, 6>::zeros();
    ab.fixed_view_mut::<3, 3>(0, 0).copy_from(&ax);
    ab.fixed_view_mut::<3, 3>(0, 3).copy_from(&b);
    let mut acb = SMatrix::<f64, 6, 3>::zeros();
    acb.fixed_view_mut::<3, 3>(0, 0).copy_from(&ac);
    acb.fixed_view_mut::<3, 3>(3, 0).copy_from(&b);
    // M = Phi P, by rows, in place: each block row is read before any is written
    {
        let pv = cov.fixed_view::<3, 15>(V, 0).into_owned();
        // rows TH and BA are adjacent: [pth; pba]
        let x = ab * cov.fixed_view::<6, 15>(TH, 0);
        let yz = acb * cov.fixed_view::<3, 15>(BG, 0);
        let y = yz.fixed_view::<3, 15>(0, 0).into_owned();
        let z = yz.fixed_view::<3, 15>(3, 0).into_owned();
        let mut rows_p = cov.fixed_view_mut::<3, 15>(P, 0);
        rows_p += pv * t1 + x * t2 + y * t3;
        let mut rows_v = cov.fixed_view_mut::<3, 15>(V, 0);
        rows_v += x * t1 + y * t2;
        let mut rows_th = cov.fixed_view_mut::<3, 15>(TH, 0);
        rows_th += z * t1;
    }
    // P' = M Phi^T, by columns, in place likewise
    {
        let mv = cov.fixed_view::<15, 3>(0, V).into_owned();
        let x = cov.fixed_view::<15, 6>(0, TH) * ab.transpose();
        let yz = cov.fixed_view::<15, 3>(0, BG) * acb.transpose();
        let y = yz.fixed_view::<15, 3>(0, 0).into_owned();
        let z = yz.fixed_view::<15, 3>(0, 3).into_owned();
        let mut cols_p = cov.fixed_view_mut::<15, 3>(0, P);
        cols_p += mv * t1 + x * t2 + y * t3;
        let mut cols_v = cov.fixed_view_mut::<15, 3>(0, V);
        cols_v += x * t1 + y * t2;
        let mut cols_th = cov.fixed_view_mut::<15, 3>(0, TH);
        cols_th += z * t1;
    }
    let qa = c.accel_noise.powi(2) * dt;
    let qg = c.gyro_noise.powi(2) * dt;
    let qba = c.accel_bias_walk.powi(2) * dt;
    let qbg = c.gyro_bias_walk.powi(2) * dt;
    for i in 0..3 {
        cov[(V + i, V + i)] += qa;
        cov[(TH + i, TH + i)] += qg;
        cov[(BA + i, BA + i)] += qba;
        cov[(BG + i, BG + i)] += qbg;
    }
}

/// The backward pass (modified Bryson-Frazier) over `steps`, which followed the state whose
/// updated covariance rows for position are `rows`: the smoothed position correction.
pub(crate) fn smoothed_position_correction(
    rows: &SMatrix<f64, 3, 15>,
    steps: &[Step],
) -> Vector3<f64> {
    let mut lambda = Vec15::zeros();
    for step in steps.iter().rev() {
        match *step {
            Step::Update {
                offset,
                k,
                s_inv_nu,
            } => {
                // lambda <- (I - K H)^T lambda - H^T S^-1 nu
                let kt_l = k.transpose() * lambda;
                let mut block = lambda.fixed_rows_mut::<3>(offset);
                block -= kt_l + s_inv_nu;
            }
            Step::Propagate { dt, a, r } => {
                // lambda <- Phi^T lambda, Phi = exp(F dt) as in `propagate_covariance`
                let l = lambda;
                let lp = l.fixed_rows::<3>(P).into_owned();
                let lv = l.fixed_rows::<3>(V).into_owned();
                let lth = l.fixed_rows::<3>(TH).into_owned();
                let (t1, t2, t3) = (dt, dt * dt / 2.0, dt * dt * dt / 6.0);
                let at = a.cross_matrix(); // A^T = (-[a]x)^T = [a]x
                let bt = -r.transpose(); // B^T = C^T = -R^T
                let act = (-a.cross_matrix() * -r).transpose();
                let mut v = lambda.fixed_rows_mut::<3>(V);
                v += lp * t1;
                let mut th = lambda.fixed_rows_mut::<3>(TH);
                th += at * (lv * t1 + lp * t2);
                let mut ba = lambda.fixed_rows_mut::<3>(BA);
                ba += bt * (lv * t1 + lp * t2);
                let mut bg = lambda.fixed_rows_mut::<3>(BG);
                bg += bt * lth * t1 + act * (lv * t2 + lp * t3);
            }
        }
    }
    -(rows * lambda)
}

/// The velocity (NED) of a sensor `height` above the point a foot rolls about, the foot
/// turning at `w` (body frame) with attitude `r`: `(R w) x up` times the height.
pub(crate) fn roll_velocity(r: &Rotation3<f64>, w: &Vector3<f64>, height: f64) -> Vector3<f64> {
    let up = Vector3::new(0.0, 0.0, -1.0);
    (r * w).cross(&up) * height
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_foot_pitching_nose_down_carries_the_sensor_above_it_forward() {
        // facing east (body x east, z down): nose down is a negative rate about body y
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let v = roll_velocity(&r, &Vector3::new(0.0, -0.5, 0.0), 0.1);
        approx::assert_relative_eq!(v, Vector3::new(0.0, 0.05, 0.0), epsilon = 1e-12);
        // turning about the vertical moves nothing over the pivot
        let v = roll_velocity(&r, &Vector3::new(0.0, 0.0, 1.0), 0.1);
        approx::assert_relative_eq!(v, Vector3::zeros(), epsilon = 1e-12);
    }

    fn config() -> FilterConfig {
        FilterConfig::default()
    }

    #[test]
    fn block_propagation_equals_the_dense_product_with_the_exact_transition() {
        let c = config();
        let mut cov = Mat15::identity() * 0.01;
        for i in 0..15 {
            for j in 0..15 {
                if i != j {
                    cov[(i, j)] = 0.001 * ((i * 7 + j * 3) % 5) as f64;
                }
            }
        }
        symmetrise(&mut cov);
        let a = Vector3::new(0.3, -1.2, -9.7);
        let r = *Rotation3::from_euler_angles(0.1, -0.2, 0.7).matrix();
        for dt in [0.005, 0.02] {
            let mut f = Mat15::zeros();
            f.fixed_view_mut::<3, 3>(P, V)
                .copy_from(&Matrix3::identity());
            f.fixed_view_mut::<3, 3>(V, TH)
                .copy_from(&-a.cross_matrix());
            f.fixed_view_mut::<3, 3>(V, BA).copy_from(&-r);
            f.fixed_view_mut::<3, 3>(TH, BG).copy_from(&-r);
            let phi = (f * dt).exp();
            let mut dense = phi * cov * phi.transpose();
            for i in 0..3 {
                dense[(V + i, V + i)] += c.accel_noise.powi(2) * dt;
                dense[(TH + i, TH + i)] += c.gyro_noise.powi(2) * dt;
                dense[(BA + i, BA + i)] += c.accel_bias_walk.powi(2) * dt;
                dense[(BG + i, BG + i)] += c.gyro_bias_walk.powi(2) * dt;
            }
            let mut blocks = cov;
            propagate_covariance(&mut blocks, &a, &r, dt, &c);
            let err = (dense - blocks).abs().max();
            assert!(err < 1e-14, "dt {dt}: {err}");
        }
    }

    #[test]
    fn the_backward_pass_equals_the_rts_smoother() {
        // a short run of propagations and zero-velocity updates; the smoothed position at
        // the first state by the inverse-free pass must equal the classic RTS form
        // x_s(0) = x(0) + A0 (x_s(1) - x_pred(1)) + ..., computed here by brute force as the
        // change of the first state's estimate when the later measurements are known:
        // for a linear-Gaussian model it is P0 Phi^T ... (the joint Gaussian's conditional).
        let c = config();
        let r = *Rotation3::from_euler_angles(0.05, 0.02, 0.3).matrix();
        let a = Vector3::new(0.1, 0.0, -9.8);
        let mut f = Filter::new(
            9.8,
            Rotation3::from_matrix_unchecked(r),
            Vector3::zeros(),
            &c,
            true,
        );
        f.cov[(V, V)] = 0.04;
        f.cov[(V + 1, V + 1)] = 0.04;
        f.cov[(P, V)] = 0.001;
        f.cov[(V, P)] = 0.001;
        let rows: SMatrix<f64, 3, 15> = f.cov.fixed_view::<3, 15>(P, 0).into_owned();
        let p0 = f.cov;
        // joint covariance of x0 and the measured velocities, by brute force
        let dt = 0.01;
        let mut f_mat = Mat15::zeros();
        f_mat
            .fixed_view_mut::<3, 3>(P, V)
            .copy_from(&Matrix3::identity());
        f_mat
            .fixed_view_mut::<3, 3>(V, TH)
            .copy_from(&-a.cross_matrix());
        f_mat.fixed_view_mut::<3, 3>(V, BA).copy_from(&-r);
        f_mat.fixed_view_mut::<3, 3>(TH, BG).copy_from(&-r);
        let phi = (f_mat * dt).exp();
        let var = 1e-4;
        let nus = [
            Vector3::new(0.02, -0.01, 0.0),
            Vector3::new(0.01, 0.0, 0.005),
        ];
        // forward: propagate, update, propagate, update
        let mut steps = Vec::new();
        let mut cov = p0;
        let mut gains = Vec::new();
        for nu in &nus {
            propagate_covariance(&mut cov, &a, &r, dt, &c);
            steps.push(Step::Propagate { dt, a, r });
            let pht: SMatrix<f64, 15, 3> = cov.fixed_view::<15, 3>(0, V).into_owned();
            let s = pht.fixed_view::<3, 3>(V, 0).into_owned() + Matrix3::identity() * var;
            let s_inv = s.try_inverse().expect("S");
            let k = pht * s_inv;
            let hp: SMatrix<f64, 3, 15> = cov.fixed_view::<3, 15>(V, 0).into_owned();
            cov -= k * hp;
            gains.push((k, s_inv));
            steps.push(Step::Update {
                offset: V,
                k,
                s_inv_nu: s_inv * nu,
            });
        }
        let fast = smoothed_position_correction(&rows, &steps);
        // brute force: z_i = H x_i + n, x_1 = Phi x_0 + w_0, x_2 = Phi x_1 + w_1. With the
        // innovations nu_i, E[x0 | z] - E[x0] = sum_i Cov(x0, nu_i) S_i^-1 nu_i where the
        // innovations are independent; Cov(x0, nu_1) = P0 Phi^T H^T, and
        // Cov(x0, nu_2) = P0 Phi^T (I - K1 H)^T Phi^T H^T.
        let h = |m: &Mat15| -> SMatrix<f64, 15, 3> { m.fixed_view::<15, 3>(0, V).into_owned() };
        let (k1, s1) = gains[0];
        let (_, s2) = gains[1];
        let mut ikh = Mat15::identity();
        let k1h: Mat15 = {
            let mut m = Mat15::zeros();
            m.fixed_view_mut::<15, 3>(0, V).copy_from(&k1);
            m
        };
        ikh -= k1h;
        let c1 = h(&(p0 * phi.transpose()));
        let c2 = h(&(p0 * phi.transpose() * ikh.transpose() * phi.transpose()));
        let brute: Vec15 = c1 * (s1 * nus[0]) + c2 * (s2 * nus[1]);
        let brute_p: Vector3<f64> = brute.fixed_rows::<3>(P).into_owned();
        assert!((fast - brute_p).norm() < 1e-12, "{fast} vs {brute_p}");
        assert!(
            fast.norm() > 1e-6,
            "the later measurements move the first position"
        );
    }

    #[test]
    fn a_heading_update_that_keeps_the_position_corrects_only_the_heading_and_what_follows_it() {
        let c = config();
        let mut f = Filter::new(9.8, Rotation3::identity(), Vector3::zeros(), &c, true);
        // after a straight leg, position and heading are correlated
        f.cov[(TH + 2, TH + 2)] = 0.01;
        f.cov[(P + 1, P + 1)] = 1.0;
        f.cov[(P + 1, TH + 2)] = 0.08;
        f.cov[(TH + 2, P + 1)] = 0.08;
        f.cov[(BG + 2, BG + 2)] = 1e-4;
        f.cov[(BG + 2, TH + 2)] = -5e-4;
        f.cov[(TH + 2, BG + 2)] = -5e-4;
        let mut full = f.clone();
        f.update1_keep_position(TH + 2, 0.05, 0.01);
        full.update1(TH + 2, 0.05, 0.01);
        // the full update moves the position by the correlation; this one does not
        assert!(full.p.y.abs() > 0.1, "{}", full.p.y);
        assert_eq!(f.p, Vector3::zeros());
        // the heading and the vertical gyro bias move as in the full update
        let (yaw, yaw_full) = (f.r.euler_angles().2, full.r.euler_angles().2);
        assert!(
            (yaw - yaw_full).abs() < 1e-12 && yaw > 0.02,
            "{yaw} {yaw_full}"
        );
        assert!((f.bg.z - full.bg.z).abs() < 1e-12 && f.bg.z < 0.0);
        // the covariance stays symmetric and positive on its diagonal
        for i in 0..15 {
            assert!(f.cov[(i, i)] >= 0.0);
            for j in 0..15 {
                assert!((f.cov[(i, j)] - f.cov[(j, i)]).abs() < 1e-15);
            }
        }
        assert!(f.cov[(TH + 2, TH + 2)] < 0.01);
    }

    #[test]
    fn a_zero_velocity_update_pulls_velocity_to_zero_and_moves_position_by_correlation() {
        let c = config();
        let mut f = Filter::new(9.8, Rotation3::identity(), Vector3::zeros(), &c, true);
        f.v = Vector3::new(0.1, 0.0, 0.0);
        f.cov[(V, V)] = 0.01;
        f.cov[(P, P)] = 0.01;
        f.cov[(P, V)] = 0.005;
        f.cov[(V, P)] = 0.005;
        let nu = -f.v;
        let _ = f.update3(V, &nu, 1e-6);
        assert!(f.v.norm() < 1e-4);
        // position moves by P_pv / P_vv times the velocity correction: -0.05 m
        assert!((f.p.x + 0.05).abs() < 1e-3, "{}", f.p.x);
    }
}
