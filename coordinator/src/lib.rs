//! The coordinator: owns the optimisation. It asks NSGA-II for candidates, has them evaluated
//! (on its own threads, or by workers over the bus), tells the results back, and writes results.
//!
//! # Layout
//! - [`optimizer`]: NSGA-II as a pure ask/tell state machine, with its sorting and operators.
//! - [`indicators`]: hypervolume and IGD.
//! - [`evaluator`]: the seam between the run loop and where evaluations happen.
//! - [`bus`]: the Zenoh evaluator: leases to pulling workers, failure handling, exactly-once results.
//! - [`run`]: the run loop and the result files.
//! - [`study`]: runs per suspension kind, the chosen designs, progress, Ctrl-C, `report.md`.
//! - [`plots`]: SVG and PNG plots.
//! - [`checkpoint`]: complete run state after each generation, for `coordinator resume`.
//! - [`config`]: the run configuration file.
//! - [`cli`]: the command line.

pub mod bus;
pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod evaluator;
pub mod indicators;
pub mod optimizer;
pub mod plots;
pub mod run;
pub mod study;
