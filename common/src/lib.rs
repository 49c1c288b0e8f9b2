//! What the coordinator and the workers share: the physics and the problems, pure code, no I/O.
//! (The wire protocol is the `protocol` crate, built on this one: the physics cannot know it.)
//!
//! # Layout
//! - [`vehicle`]: the fixed vehicle parameters (the paper's Table 1).
//! - [`comfort`]: the ISO 2631-1 Wk weighting, analog and digital.
//! - [`design`]: the design space (Table 2 plus skyhook gains) and the physical design it decodes to.
//! - [`model`]: the 8-DOF full car as matrices M, C, K, B_r, B_a; natural modes; exact discretisation.
//! - [`road`]: deterministic bump roads and the presets R1..R7.
//! - [`simulate`]: the batch simulator (SIMD RK4 for all laws, matrix exponential for linear ones).
//! - [`metrics`]: named metrics of a simulated design, and constraints on them.
//! - [`log_limit`]: log lines rate-limited per reason, for both ends of the bus (pure: the caller
//!   passes the time).
//! - [`problems`]: the `Problem` trait, the suspension problem and the benchmarks (ZDT, BNH, OSY).
//! - [`parallel`]: a batch of designs evaluated on several threads (`--direct` and the workers).
//!
//! # Example: simulate one passive design over the paper's double bump
//! ```
//! use common::design::{DesignSpace, SuspensionKind};
//! use common::metrics::{ConstraintSpec, Metric};
//! use common::simulate::{Scenario, simulate_batch};
//!
//! // The paper's car at 20 m/s over the double bump, 5 s at dt = 1 ms; the road is sampled once.
//! let scenario = Scenario::default().prepare()?;
//! // The middle of the paper's design space (Table 2), decoded to springs and dampers.
//! let space = DesignSpace::paper(SuspensionKind::Passive);
//! let x: Vec<f64> = space.variables().iter().map(|v| 0.5 * (v.lower + v.upper)).collect();
//! space.validate(&x)?;
//! let design = space.decode(&x);
//! let response = simulate_batch(&scenario, SuspensionKind::Passive, &[design])[0];
//! let seat = Metric::MAX_SEAT_ACC.value(&response); // m/s^2
//! let roll = Metric::MAX_ROLL.value(&response); // rad
//! assert!(seat > 0.0 && roll > 0.0);
//! // The paper's constraints as g <= 0: tyre deflection <= 0.05 m, suspension travel <= 0.127 m.
//! for constraint in ConstraintSpec::paper() {
//!     println!("{}: g = {:.4}", constraint.name, constraint.value(&response));
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod comfort;
pub mod design;
pub mod log_limit;
pub mod metrics;
pub mod model;
pub mod parallel;
pub mod problems;
pub mod road;
pub mod simulate;
pub mod vehicle;
