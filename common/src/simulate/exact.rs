//! Exact discretisation of a linear law, one design at a time (the road quadratic over each step
//! through its samples at both ends and the middle, nalgebra's matrix exponential of
//! [`FullCarModel`]'s state space): an independent path through
//! the model's matrices, the reference the RK4 kernel and the lane-wise exact path are checked
//! against. Its peaks are refined between samples by the rule of `dense` (the same cubic), with
//! the outputs' time derivatives taken from the matrices, not from the kernel's forces.

use super::dense::{bracket_peak, is_proven, road_slopes, tyre_corner};
use super::lanes::V;
use crate::design::{SuspensionDesign, SuspensionKind};
use crate::model::{FullCarModel, Mat16, Mat16x4, N_DOF, N_STATE, Vec16, dof};
use crate::vehicle::N_CORNERS;

use super::{N_CHANNELS, PreparedScenario, Response, channel, sums};

/// Exact discretisation of a linear law from rest: an independent path through the matrices of
/// [`FullCarModel`], used as the reference for both kernels.
pub(super) fn simulate_exact(prep: &PreparedScenario, kind: SuspensionKind, design: &SuspensionDesign) -> Response {
    let model = FullCarModel::new(&prep.scenario.vehicle, design);
    let (a, b) = model.state_space(kind);
    let (phi, gamma_now, gamma_mid, gamma_next) = discretise_quadratic_hold(&a, &b, prep.dt_s());
    let damping = model.closed_loop_damping(kind);
    let mut x = Vec16::zeros();
    let mut outs = Vec::with_capacity(prep.n_steps + 1);
    let mut rates = Vec::with_capacity(prep.n_steps + 1);
    let mut seat_acc = Vec::with_capacity(prep.n_steps + 1);
    let mut tyre_sq = [0.0f64; N_CORNERS];
    for k in 0..=prep.n_steps {
        let u = nalgebra::Vector4::from(prep.road_at_step(k));
        let q = x.fixed_rows::<N_DOF>(0).into_owned();
        let v = x.fixed_rows::<N_DOF>(N_DOF).into_owned();
        let forces = model.road_input * u - model.stiffness * q - damping * v;
        let acc = forces.component_div(&model.mass.diagonal());
        let mut out = [0.0; N_CHANNELS];
        out[channel::SEAT_ACC] = acc[dof::SEAT];
        out[channel::BODY_ACC] = acc[dof::BODY];
        out[channel::PITCH_ACC] = acc[dof::PITCH];
        out[channel::ROLL] = q[dof::ROLL];
        out[channel::PITCH] = q[dof::PITCH];
        let corner_z = model.corner_rows * q;
        let corner_v = model.corner_rows * v;
        for i in 0..N_CORNERS {
            let w = dof::WHEELS[i];
            out[channel::SUSPENSION[i]] = corner_z[i] - q[w];
            out[channel::TYRE[i]] = q[w] - u[i];
            let actuator = if kind == SuspensionKind::Active { model.gains[i] * corner_v[i] } else { 0.0 };
            out[channel::ACTUATOR_POWER] = out[channel::ACTUATOR_POWER].max(-actuator * (corner_v[i] - v[w]));
        }
        // Time derivatives: q' = v, v' = acc, acc' = M^-1 (B_r u' - K v - C acc) (the rows read
        // here have no road input); tyre deflections without the road's slope, as in `dense`.
        let jerk = (-(model.stiffness * v) - damping * acc).component_div(&model.mass.diagonal());
        let corner_a = model.corner_rows * acc;
        let mut rate = [0.0; N_CHANNELS];
        rate[channel::SEAT_ACC] = jerk[dof::SEAT];
        rate[channel::BODY_ACC] = jerk[dof::BODY];
        rate[channel::PITCH_ACC] = jerk[dof::PITCH];
        rate[channel::ROLL] = v[dof::ROLL];
        rate[channel::PITCH] = v[dof::PITCH];
        let mut power = 0.0;
        for i in 0..N_CORNERS {
            let w = dof::WHEELS[i];
            rate[channel::SUSPENSION[i]] = corner_v[i] - v[w];
            rate[channel::TYRE[i]] = v[w];
            if kind == SuspensionKind::Active {
                let g = model.gains[i];
                let p = -(g * corner_v[i]) * (corner_v[i] - v[w]);
                if p > power {
                    power = p;
                    rate[channel::ACTUATOR_POWER] =
                        -(g * corner_a[i] * (corner_v[i] - v[w]) + g * corner_v[i] * (corner_a[i] - acc[w]));
                }
            }
        }
        outs.push(out);
        rates.push(rate);
        seat_acc.push(out[channel::SEAT_ACC]);
        for (i, &c) in channel::TYRE.iter().enumerate() {
            tyre_sq[i] += out[c] * out[c];
        }
        if k < prep.n_steps {
            let u_mid = nalgebra::Vector4::from(prep.road_half_steps[2 * k + 1]);
            let u_next = nalgebra::Vector4::from(prep.road_at_step(k + 1));
            x = phi * x + gamma_now * u + gamma_mid * u_mid + gamma_next * u_next;
        }
    }
    let proven = is_proven(&model, kind, prep.dt_s());
    let (mut peaks, peak_fallbacks) = dense_peaks(prep, &outs, &rates, proven);
    let weighted = crate::comfort::filter(&seat_acc, &crate::comfort::wk_digital(prep.dt_s()));
    let mut sums = [0.0; sums::COUNT];
    sums[sums::SEAT_ACC_SQ] = seat_acc.iter().map(|a| a * a).sum();
    sums[sums::WEIGHTED_SQ] = weighted.iter().map(|a| a * a).sum();
    sums[sums::WEIGHTED_4] = weighted.iter().map(|a| a.powi(4)).sum();
    for i in 0..N_CORNERS {
        sums[sums::TYRE_SQ[i]] = tyre_sq[i];
    }
    if !x.iter().all(|v| v.is_finite()) {
        peaks = [f64::NAN; N_CHANNELS];
        sums = [f64::NAN; sums::COUNT];
    }
    Response { peaks, sums: Some(sums), samples: prep.n_steps + 1, dt_s: prep.dt_s(), peak_fallbacks }
}

/// The peaks of the sampled outputs, each bracketed running peak refined by the cubic through
/// its neighbours (where `proven`), in grid order as the kernels do it; and the fallbacks.
fn dense_peaks(
    prep: &PreparedScenario,
    outs: &[[f64; N_CHANNELS]],
    rates: &[[f64; N_CHANNELS]],
    proven: bool,
) -> ([f64; N_CHANNELS], u32) {
    let h = prep.dt_s();
    let mut peaks = [0.0f64; N_CHANNELS];
    let mut grew = [[false; N_CHANNELS]; 2];
    let mut fallbacks = 0;
    for (k, out) in outs.iter().enumerate() {
        for c in 0..N_CHANNELS {
            let z = if c == channel::ACTUATOR_POWER { out[c] } else { out[c].abs() };
            grew[k % 2][c] = z > peaks[c];
            peaks[c] = peaks[c].max(z);
        }
        if k < 2 || !prep.dense_peaks {
            continue;
        }
        let m = k - 1;
        for c in (0..N_CHANNELS).filter(|&c| grew[m % 2][c] && !grew[k % 2][c]) {
            if !proven {
                fallbacks += 1;
                continue;
            }
            let sign = if c == channel::ACTUATOR_POWER { 1.0 } else { 1.0f64.copysign(outs[m][c]) };
            let (mut left, mut right) = ([rates[m - 1][c], rates[m][c]], [rates[m][c], rates[m + 1][c]]);
            if let Some(corner) = tyre_corner(c) {
                let (before, after) = (
                    road_slopes(&prep.road_half_steps, m - 1, corner, h),
                    road_slopes(&prep.road_half_steps, m, corner, h),
                );
                left = [left[0] - before[0], left[1] - before[1]];
                right = [right[0] - after[0], right[1] - after[1]];
            }
            let z = [m - 1, m, m + 1].map(|j| V::splat(sign * outs[j][c]));
            let scaled = |r: [f64; 2]| r.map(|r| V::splat(r * (sign * h)));
            let (best, rejected) = bracket_peak(z, scaled(left), scaled(right));
            if rejected[0] {
                fallbacks += 1;
            } else {
                peaks[c] = peaks[c].max(best.0[0]);
            }
        }
    }
    (peaks, fallbacks)
}

/// Φ, Γ_now, Γ_mid, Γ_next of x' = A x + B u over a step h with u quadratic through u(0),
/// u(h/2), u(h): van Loan's augmented exponential e^M, M = [[A h, B h, 0, 0], [0, 0, I, 0],
/// [0, 0, 0, I], [0, 0, 0, 0]], whose first block row is [Φ, Γ_1, Γ_2, Γ_3] with Γ_j = Ψ_j B h,
/// Ψ_j = Σ_k (A h)^k / (k + j)!; the quadratic's coefficients then weigh them (see `linear`).
pub(super) fn discretise_quadratic_hold(a: &Mat16, b: &Mat16x4, h: f64) -> (Mat16, Mat16x4, Mat16x4, Mat16x4) {
    let n = N_STATE + 3 * N_CORNERS;
    let mut aug = nalgebra::DMatrix::<f64>::zeros(n, n);
    for i in 0..N_STATE {
        for j in 0..N_STATE {
            aug[(i, j)] = a[(i, j)] * h;
        }
        for j in 0..N_CORNERS {
            aug[(i, N_STATE + j)] = b[(i, j)] * h;
        }
    }
    for j in 0..2 * N_CORNERS {
        aug[(N_STATE + j, N_STATE + N_CORNERS + j)] = 1.0;
    }
    let e = aug.exp();
    let block = |k: usize| Mat16x4::from_fn(|i, j| e[(i, N_STATE + k * N_CORNERS + j)]);
    let (g1, g2, g3) = (block(0), block(1), block(2));
    (Mat16::from_fn(|i, j| e[(i, j)]), g1 - g2 * 3.0 + g3 * 4.0, g2 * 4.0 - g3 * 8.0, g3 * 4.0 - g2)
}
