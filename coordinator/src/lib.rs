//! The coordinator: owns the optimisation. It asks NSGA-II for candidates, has them evaluated
//! (on its own threads, or by workers over the bus), tells the results back, and writes results.
//!
//! # Layout
//! - [`optimizer`]: NSGA-II as a pure ask/tell state machine, with its sorting and operators.
//! - [`indicators`]: hypervolume and IGD.
//! - [`evaluator`]: the seam between the run loop and where evaluations happen.
//! - [`bus`]: the Zenoh evaluator: leases to pulling workers, failure handling, exactly-once results.
//! - [`run`]: the run loop and what a run leaves behind.
//! - [`jobs`]: a study planned from its configuration: one job per suspension kind (or benchmark).
//! - [`study`]: the jobs run one after the other, with progress, status, checkpoints, a stop flag.
//! - [`progress`]: the progress bar or lines of a run.
//! - [`transport`]: the evaluator the configuration asks for.
//! - [`report`]: the result files as typed rows; the chosen designs, figures and `report.md`.
//! - [`files`]: the one atomic way every file is written.
//! - [`plots`]: SVG and PNG charts.
//! - [`checkpoint`]: complete run state after each generation, for `coordinator resume`.
//! - [`config`]: the run configuration file.
//! - [`cli`]: the command line.

pub mod bus;
pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod evaluator;
pub mod files;
pub mod indicators;
pub mod jobs;
pub mod optimizer;
pub mod plots;
pub mod progress;
pub mod report;
pub mod run;
pub mod study;
pub mod transport;
