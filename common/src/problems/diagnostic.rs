//! A cheap problem for measuring and testing deployments.

use serde::{Deserialize, Serialize};

use super::{Evaluation, Problem, check_vector, finite_scores};

/// A cheap two-objective problem (f1 = x1, f2 = 1 - x1 + x2 on [0, 1]^n) for measuring and
/// testing deployments: it can burn a fixed CPU time per evaluation, and it can abort the
/// evaluating process on chosen designs, to show what the system does with a design that kills
/// its workers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Diagnostic {
    pub n_vars: usize,
    /// CPU time burnt per evaluation, microseconds.
    pub busy_us: f64,
    /// Wall time per evaluation spent waiting, not computing, microseconds: it stands in for the
    /// compute of a machine of its own, so that one machine can show how many workers scale.
    pub wait_us: f64,
    /// Abort the evaluating process when x1 is below this value.
    pub abort_below: Option<f64>,
}

impl Default for Diagnostic {
    fn default() -> Self {
        Self { n_vars: 2, busy_us: 0.0, wait_us: 0.0, abort_below: None }
    }
}

impl Problem for Diagnostic {
    fn id(&self) -> String {
        "diagnostic".into()
    }

    fn variable_names(&self) -> Vec<String> {
        (1..=self.n_vars).map(|i| format!("x{i}")).collect()
    }

    fn bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, 1.0); self.n_vars]
    }

    fn objective_names(&self) -> Vec<String> {
        vec!["f1".into(), "f2".into()]
    }

    fn constraint_names(&self) -> Vec<String> {
        vec![]
    }

    fn evaluate_batch(&self, xs: &[Vec<f64>]) -> Vec<Evaluation> {
        xs.iter()
            .map(|x| {
                check_vector(x, self.n_vars)?;
                if self.abort_below.is_some_and(|limit| x[0] < limit) {
                    std::process::abort();
                }
                if self.busy_us > 0.0 {
                    // Clamped as the spec's budget is, so a hand-built value cannot panic here.
                    let busy_us = self.busy_us.min(super::budget::MAX_DIAGNOSTIC_BUSY_US);
                    let until = std::time::Instant::now() + std::time::Duration::from_secs_f64(busy_us * 1e-6);
                    while std::time::Instant::now() < until {
                        std::hint::spin_loop();
                    }
                }
                if self.wait_us > 0.0 {
                    let wait_us = self.wait_us.min(super::budget::MAX_DIAGNOSTIC_BUSY_US);
                    std::thread::sleep(std::time::Duration::from_secs_f64(wait_us * 1e-6));
                }
                finite_scores(vec![x[0], 1.0 - x[0] + x[1]], vec![])
            })
            .collect()
    }
}
