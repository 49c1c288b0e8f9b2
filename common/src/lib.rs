//! What the coordinator and the workers share: the physics and the problems, pure code, no I/O.
//!
//! # Layout
//! - [`vehicle`]: the fixed vehicle parameters (the paper's Table 1).
//! - [`comfort`]: the ISO 2631-1 Wk weighting, analog and digital.
//! - [`design`]: the design space (Table 2 plus skyhook gains) and the physical design it decodes to.
//! - [`model`]: the 8-DOF full car as matrices M, C, K, B_r, B_a; natural modes; exact discretisation.
//! - [`road`]: deterministic bump roads and the presets R1..R7.
//! - [`simulate`]: the batch simulator (SIMD RK4 for all laws, matrix exponential for linear ones).
//! - [`metrics`]: named metrics of a simulated design, and constraints on them.
//! - [`protocol`]: the coordinator-worker wire protocol and key space (the only bytes in this crate).
//! - [`log_limit`]: log lines rate-limited per reason, for both ends of the bus (pure: the caller
//!   passes the time).
//! - [`problems`]: the `Problem` trait, the suspension problem and the benchmarks (ZDT, BNH, OSY).
//! - [`parallel`]: a batch of designs evaluated on several threads (`--direct` and the workers).

pub mod comfort;
pub mod design;
pub mod log_limit;
pub mod metrics;
pub mod model;
pub mod parallel;
pub mod problems;
pub mod protocol;
pub mod road;
pub mod simulate;
pub mod vehicle;
