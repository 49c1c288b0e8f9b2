//! Exact discretisation of a linear law, one design at a time (first-order hold of the road,
//! nalgebra's matrix exponential of [`FullCarModel`]'s state space): an independent path through
//! the model's matrices, the reference the RK4 kernel and the lane-wise exact path are checked
//! against.

use crate::design::{SuspensionDesign, SuspensionKind};
use crate::model::{FullCarModel, N_DOF, Vec16, discretise_first_order_hold, dof};
use crate::vehicle::N_CORNERS;

use super::{N_CHANNELS, PreparedScenario, Response, channel, sums};

/// Exact discretisation of a linear law from rest: an independent path through the matrices of
/// [`FullCarModel`], used as the reference for both kernels.
pub(super) fn simulate_exact(prep: &PreparedScenario, kind: SuspensionKind, design: &SuspensionDesign) -> Response {
    let model = FullCarModel::new(&prep.scenario.vehicle, design);
    let (a, b) = model.state_space(kind);
    let (phi, gamma_now, gamma_next) = discretise_first_order_hold(&a, &b, prep.dt_s());
    let damping = model.closed_loop_damping(kind);
    let mut x = Vec16::zeros();
    let mut peaks = [0.0f64; N_CHANNELS];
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
        for c in 0..N_CHANNELS {
            let value = if c == channel::ACTUATOR_POWER { out[c] } else { out[c].abs() };
            peaks[c] = peaks[c].max(value);
        }
        seat_acc.push(out[channel::SEAT_ACC]);
        for (i, &c) in channel::TYRE.iter().enumerate() {
            tyre_sq[i] += out[c] * out[c];
        }
        if k < prep.n_steps {
            let u_next = nalgebra::Vector4::from(prep.road_at_step(k + 1));
            x = phi * x + gamma_now * u + gamma_next * u_next;
        }
    }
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
    Response { peaks, sums: Some(sums), samples: prep.n_steps + 1, dt_s: prep.dt_s() }
}
