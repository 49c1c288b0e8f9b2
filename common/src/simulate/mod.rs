//! The simulator: many designs at once in SIMD lanes, stepped by fixed-step RK4 of the
//! force-by-force equations (all laws; the default) or by the exact discretisation of the linear
//! laws (passive, active; as fast, and exact for any step).
//!
//! # Layout
//! - [`scenario`]: car, road, speed and time grid; the road sampled once per scenario.
//! - [`accuracy`]: the peaks at coarse steps against a fine-step solution (the accuracy table).
//! - `lanes`: one value per SIMD lane, with element-wise arithmetic.
//! - `dense`: the peaks between grid samples, from the cubic Hermite the integrator implies.
//! - `kernel`: the equations of motion force by force, the RK4 kernel and its CPU dispatch.
//! - `linear`: the exact path of the linear laws, lane by lane, and its CPU dispatch.
//! - `peak` and `work`: independent FMA chains (the work `coordinator bench` times as the core's
//!   peak) and the flops of one simulation, for the bench's Gflop/s.
//! - [`cpu`]: which vector unit the kernels run on (the widest, or forced by `SUSPENSION_SIMD`).
//! - `exact`: the exact integrator one design at a time through [`crate::model`]'s matrices: the
//!   independent reference both kernels are checked against.
//!
//! The RK4 kernel keeps one design per lane (structure of arrays), so a design's arithmetic does not
//! depend on its lane, its batch or the CPU's vector width: the same design gives the same bits in
//! every batch, on every worker. Products are fused only where written (`mul_add`, rounded once
//! as IEEE 754 requires), never by the compiler, which keeps that true across CPUs.

pub mod accuracy;
pub mod cpu;
mod dense;
mod exact;
mod kernel;
mod lanes;
mod linear;
mod peak;
pub mod scenario;
mod work;

use serde::{Deserialize, Serialize};

use crate::design::{SuspensionDesign, SuspensionKind};
use crate::model::N_STATE;
use crate::vehicle::{N_CORNERS, VehicleParams};
pub use peak::{FMA_CHAINS, fma_chain_flops, run_fma_chains};
pub use scenario::{Integrator, PreparedScenario, Scenario, ScenarioError, SimSettings};
pub use work::flops_per_simulation;

/// Designs simulated together, one per SIMD lane.
pub const LANES: usize = 8;

/// Named output channels sampled at every step.
pub mod channel {
    pub const SEAT_ACC: usize = 0;
    pub const BODY_ACC: usize = 1;
    pub const PITCH_ACC: usize = 2;
    pub const ROLL: usize = 3;
    pub const PITCH: usize = 4;
    /// Suspension deflection z_sij - z_ij per corner.
    pub const SUSPENSION: [usize; 4] = [5, 6, 7, 8];
    /// Tyre deflection z_ij - z_pij per corner.
    pub const TYRE: [usize; 4] = [9, 10, 11, 12];
    /// Largest power any actuator feeds into the car, -F_a V_r (W); never > 0 for semi-active.
    pub const ACTUATOR_POWER: usize = 13;
    pub const COUNT: usize = 14;
    /// Column names of a trace, with units.
    pub const NAMES: [&str; COUNT] = [
        "seat_acc_mps2",
        "body_acc_mps2",
        "pitch_acc_radps2",
        "roll_rad",
        "pitch_rad",
        "susp_defl_11_m",
        "susp_defl_12_m",
        "susp_defl_21_m",
        "susp_defl_22_m",
        "tyre_defl_11_m",
        "tyre_defl_12_m",
        "tyre_defl_21_m",
        "tyre_defl_22_m",
        "actuator_power_w",
    ];
}
use channel::COUNT as N_CHANNELS;

/// Sums over the time grid behind the comfort metrics (ISO 2631-1).
pub mod sums {
    /// Sum of seat acceleration squared.
    pub const SEAT_ACC_SQ: usize = 0;
    /// Sum of the Wk-weighted seat acceleration squared.
    pub const WEIGHTED_SQ: usize = 1;
    /// Sum of the Wk-weighted seat acceleration to the fourth.
    pub const WEIGHTED_4: usize = 2;
    /// Sums of tyre deflection squared, per corner.
    pub const TYRE_SQ: [usize; 4] = [3, 4, 5, 6];
    pub const COUNT: usize = 7;
}

/// Peaks of the output channels over the simulated time: max |value| (max value for actuator
/// power), refined between grid samples where the step resolves the design (module `dense`); and
/// (when the scenario asks for comfort metrics) the sums behind r.m.s. and VDV values over the
/// grid. All NaN when the simulation did not stay finite.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Response {
    pub peaks: [f64; N_CHANNELS],
    /// None when the scenario did not ask for them.
    pub sums: Option<[f64; sums::COUNT]>,
    /// Grid points summed.
    pub samples: usize,
    pub dt_s: f64,
    /// Bracketed peaks that kept their sampled value: the step did not resolve the design, or the
    /// interpolant peaked implausibly high (a jump between samples).
    #[serde(default)]
    pub peak_fallbacks: u32,
}

/// Time histories of one simulation.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    pub t_s: Vec<f64>,
    pub channels: Vec<[f64; N_CHANNELS]>,
    pub states: Vec<[f64; N_STATE]>,
}

/// Simulates many designs from rest; results in the order of `designs`.
///
/// Panics if `prep.scenario.sim.integrator` is `Exact` with the semi-active law; callers check
/// that combination with [`check_integrator`] when reading the configuration.
pub fn simulate_batch(prep: &PreparedScenario, kind: SuspensionKind, designs: &[SuspensionDesign]) -> Vec<Response> {
    if designs.is_empty() {
        return Vec::new();
    }
    match prep.scenario.sim.integrator {
        Integrator::Rk4 => kernel::simulate(prep, kind, designs),
        Integrator::Exact => linear::simulate(prep, kind, designs),
    }
}

/// The exact integrator one design at a time through [`crate::model::FullCarModel`]'s matrices
/// and a general matrix exponential: the independent reference the lane kernels are checked
/// against (linear laws only; every metric, comfort sums included).
pub fn simulate_reference(prep: &PreparedScenario, kind: SuspensionKind, design: &SuspensionDesign) -> Response {
    exact::simulate_exact(prep, kind, design)
}

/// Refuses an integrator that cannot step the given law.
pub fn check_integrator(kind: SuspensionKind, integrator: Integrator) -> Result<(), ScenarioError> {
    if kind == SuspensionKind::SemiActive && integrator == Integrator::Exact {
        return Err(ScenarioError::ExactNeedsLinearLaw);
    }
    Ok(())
}

/// Simulates one design from the state `x0` and records its time histories (every metric,
/// comfort sums included, whatever the scenario asks for).
pub fn simulate_traced(
    prep: &PreparedScenario,
    kind: SuspensionKind,
    design: &SuspensionDesign,
    x0: &[f64; N_STATE],
) -> (Response, Trace) {
    let mut trace = Trace::default();
    let comfortable;
    let prep = if prep.comfort {
        prep
    } else {
        comfortable = PreparedScenario { comfort: true, ..prep.clone() };
        &comfortable
    };
    let response = match prep.scenario.sim.integrator {
        Integrator::Rk4 => kernel::simulate_traced(prep, kind, design, x0, &mut trace),
        Integrator::Exact => linear::simulate_traced(prep, kind, design, x0, &mut trace),
    };
    (response, trace)
}

/// x' of one design at state `x` with road heights `road`, through the simulator's own kernel
/// (for tests and for checking the kernel against the matrices of [`crate::model::FullCarModel`]).
pub fn state_derivative(
    kind: SuspensionKind,
    vehicle: &VehicleParams,
    design: &SuspensionDesign,
    x: &[f64; N_STATE],
    road: &[f64; N_CORNERS],
) -> [f64; N_STATE] {
    kernel::derivative(kind, vehicle, design, x, road)
}
