//! The floating-point work of one simulation on the lane kernels, counted from their source (a
//! fused multiply-add counts 2; max, abs and moves count nothing): the numerator of the Gflop/s
//! that `coordinator bench --part simulator` sets against the measured FMA peak.

use crate::design::SuspensionKind;

use super::{Integrator, PreparedScenario};

/// One right-hand side with outputs: per corner 19 (two lever sums, two differences, spring and
/// damper, tyre, wheel acceleration), seat 13, body and angular accelerations 26; plus the
/// actuator per corner (skyhook 3: force and power, Redfield 4: and its sign test).
fn rhs_flops(kind: SuspensionKind) -> f64 {
    let actuator = match kind {
        SuspensionKind::Passive => 0.0,
        SuspensionKind::Active => 3.0,
        SuspensionKind::SemiActive => 4.0,
    };
    4.0 * (19.0 + actuator) + 13.0 + 26.0
}

/// Flops of one simulation of `kind` from rest with `prep`'s integrator, lead-in skip included.
pub fn flops_per_simulation(prep: &PreparedScenario, kind: SuspensionKind) -> f64 {
    let lead_in = prep.quiet_lead_in_steps();
    let steps = (prep.n_steps() - lead_in) as f64;
    let rhs = rhs_flops(kind);
    match prep.scenario().sim.integrator {
        // Four right-hand sides, three stage states (16 FMAs each) and the weighted sum (16 x 6).
        Integrator::Rk4 => steps * (4.0 * rhs + 3.0 * 32.0 + 96.0) + rhs,
        // Outputs, then Φ x (256 FMAs), plus Γ u (three road points: 192 FMAs) where the road is
        // not flat.
        Integrator::Exact => {
            let live = (lead_in..prep.n_steps()).filter(|&k| !prep.step_is_flat(k)).count() as f64;
            steps * (rhs + 512.0) + live * 384.0 + rhs
        }
    }
}
