//! Everything a simulation needs besides the design: car, road, speed and time grid, and the road
//! sampled once on the half-step grid for every design to reuse.

use serde::{Deserialize, Serialize};

use crate::design::SuspensionKind;
use crate::road::{RoadError, RoadProfile};
use crate::vehicle::{N_CORNERS, VehicleError, VehicleParams};

/// How the equations of motion are stepped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// Classical fixed-step Runge-Kutta 4 (all laws).
    #[default]
    Rk4,
    /// Exact discretisation with the road quadratic over each step through its samples at both
    /// ends and the middle (passive and active only): the matrix exponential of each design, then
    /// one matrix-vector product per step.
    Exact,
}

/// Length and step of a simulation (the `[simulation]` table of a config file).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSettings {
    /// Simulated time, s.
    pub t_end_s: f64,
    /// Fixed step, s; peaks are taken on this grid.
    pub dt_s: f64,
    pub integrator: Integrator,
}

impl Default for SimSettings {
    /// RK4 at 1 ms for 5 s, fit for every law; a study takes its law's own [`SimSettings::default_for`].
    fn default() -> Self {
        Self { t_end_s: 5.0, dt_s: 1e-3, integrator: Integrator::Rk4 }
    }
}

impl SimSettings {
    /// The step a law runs at unless told otherwise, chosen by accuracy per cost (README,
    /// "Accuracy of the peaks"): 2 ms for the linear laws, whose peaks from the dense output are
    /// then nearer the fine solution (0.18 % worst) than the grid samples at 1 ms were (0.23 %), at
    /// half the CPU time; 1 ms for the semi-active law, whose switching damper does not converge
    /// like that.
    pub fn default_dt_s(kind: SuspensionKind) -> f64 {
        match kind {
            SuspensionKind::Passive | SuspensionKind::Active => 2e-3,
            SuspensionKind::SemiActive => 1e-3,
        }
    }

    /// What a law is simulated with when nothing else is given: RK4 (as fast as the exact path
    /// at 1 ms and faster at 2 ms, with the same peaks there) at the law's step.
    pub fn default_for(kind: SuspensionKind) -> Self {
        Self { dt_s: Self::default_dt_s(kind), ..Self::default() }
    }
}

/// Everything a simulation needs besides the design: car, road, speed and time grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    pub vehicle: VehicleParams,
    pub road: RoadProfile,
    pub speed_mps: f64,
    pub sim: SimSettings,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            vehicle: VehicleParams::default(),
            road: RoadProfile::default_double_bump(),
            speed_mps: 20.0,
            sim: SimSettings::default(),
        }
    }
}

impl Scenario {
    pub fn validate(&self) -> Result<(), ScenarioError> {
        self.vehicle.validate()?;
        self.road.validate()?;
        let SimSettings { t_end_s, dt_s, .. } = self.sim;
        if !(self.speed_mps.is_finite() && self.speed_mps > 0.0) {
            return Err(ScenarioError::Speed(self.speed_mps));
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(ScenarioError::Dt(dt_s));
        }
        if !(t_end_s.is_finite() && t_end_s > dt_s) {
            return Err(ScenarioError::TEnd { t_end_s, dt_s });
        }
        if t_end_s / dt_s > 1e8 {
            return Err(ScenarioError::TooManySteps(t_end_s / dt_s));
        }
        Ok(())
    }

    /// Samples the road once for the whole time grid; reuse the result for every design.
    pub fn prepare(&self) -> Result<PreparedScenario, ScenarioError> {
        self.validate()?;
        let n_steps = (self.sim.t_end_s / self.sim.dt_s - 1e-9).ceil() as usize;
        let half = 0.5 * self.sim.dt_s;
        let sampler = crate::road::RoadSampler::new(&self.road);
        let road_half_steps =
            (0..=2 * n_steps).map(|i| sampler.wheel_heights(&self.vehicle, self.speed_mps, i as f64 * half)).collect();
        Ok(PreparedScenario { scenario: self.clone(), n_steps, road_half_steps, comfort: false, dense_peaks: true })
    }
}

/// A scenario with its road sampled on the half-step grid.
#[derive(Clone, Debug)]
///
/// Its fields are private so that the grid and the sampled road always agree: it is made only
/// by [`Scenario::prepare`], which validates the scenario.
pub struct PreparedScenario {
    pub(crate) scenario: Scenario,
    /// Number of steps; the grid is t_k = k dt for k = 0..=n_steps.
    pub(crate) n_steps: usize,
    /// Road heights under the wheels at t = i dt / 2, i = 0..=2 n_steps.
    pub(super) road_half_steps: Vec<[f64; N_CORNERS]>,
    /// Also compute the comfort sums (Wk filter, r.m.s., VDV); about 10 % more work per step.
    pub(crate) comfort: bool,
    /// Refine the peaks between grid samples (module `dense`); off only to measure what that gains.
    pub(crate) dense_peaks: bool,
}

impl PreparedScenario {
    /// The scenario it was prepared from.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Number of steps; the grid is t_k = k dt for k = 0..=n_steps.
    pub fn n_steps(&self) -> usize {
        self.n_steps
    }

    /// Whether the comfort sums (Wk filter, r.m.s., VDV) are computed.
    pub fn comfort(&self) -> bool {
        self.comfort
    }

    /// The same scenario, computing the comfort sums (Wk filter, r.m.s., VDV) or not.
    pub fn with_comfort(self, comfort: bool) -> Self {
        Self { comfort, ..self }
    }

    /// The same scenario with its peaks refined between grid samples (the default) or taken on
    /// the grid alone, as before dense output (for the accuracy table).
    pub fn with_dense_peaks(self, dense_peaks: bool) -> Self {
        Self { dense_peaks, ..self }
    }

    /// Whether peaks are refined between grid samples.
    pub fn dense_peaks(&self) -> bool {
        self.dense_peaks
    }

    pub fn dt_s(&self) -> f64 {
        self.scenario.sim.dt_s
    }

    /// Road heights at grid point k (t = k dt).
    pub fn road_at_step(&self, k: usize) -> [f64; N_CORNERS] {
        self.road_half_steps[2 * k]
    }

    /// Whether step k (from t_k to t_k + dt) sees an exactly flat road at both ends and in the
    /// middle, where the exact path skips its input terms.
    pub fn step_is_flat(&self, k: usize) -> bool {
        self.road_half_steps[2 * k..=2 * k + 2].iter().all(|u| u.iter().all(|&h| h == 0.0))
    }

    /// The number of leading steps whose road input is exactly zero at every point a step reads
    /// (t_k, t_k + dt/2, t_k + dt). A car at rest stays exactly at rest over them, with every output
    /// exactly zero, so a simulation from rest may start at this step instead of 0.
    pub fn quiet_lead_in_steps(&self) -> usize {
        let first_live = self.road_half_steps.iter().position(|u| u.iter().any(|&h| h != 0.0));
        // Step k reads half-steps 2k..=2k+2; it is quiet while 2k + 2 < first_live.
        first_live.map_or(self.n_steps, |i| (i.saturating_sub(1) / 2).min(self.n_steps))
    }
}

/// A scenario that cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
    #[error(transparent)]
    Road(#[from] RoadError),
    #[error("speed must be a finite positive number of m/s, got {0}")]
    Speed(f64),
    #[error("dt must be > 0, got {0}")]
    Dt(f64),
    #[error("t_end must be greater than dt ({dt_s} s), got {t_end_s}")]
    TEnd { t_end_s: f64, dt_s: f64 },
    #[error("t_end / dt = {0} steps is more than 1e8")]
    TooManySteps(f64),
    #[error("the exact integrator needs a linear law; use rk4 for semi-active")]
    ExactNeedsLinearLaw,
}
