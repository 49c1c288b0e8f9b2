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
//! - [`live`]: the front a run publishes for live viewers, bounded and throttled.
//! - [`dashboard`]: the live dashboard: runs discovered on the bus, served as one web page.
//! - [`latency_proxy`]: a delaying, cuttable TCP proxy on loopback, for tests and the fleet bench.
//! - [`plots`]: SVG and PNG charts.
//! - [`checkpoint`]: complete run state after each generation, for `coordinator resume`.
//! - [`config`]: the run configuration file.
//! - [`models`]: the models this process evaluates external problems with (`--model`).
//!
//! # Example: NSGA-II on ZDT1, evaluated on this process's threads
//! ```
//! use std::sync::Arc;
//!
//! use common::problems::{Benchmark, Problem};
//! use coordinator::evaluator::DirectEvaluator;
//! use coordinator::indicators::igd;
//! use coordinator::optimizer::Nsga2Params;
//! use coordinator::run::optimise;
//!
//! let problem: Arc<dyn Problem> = Arc::new(Benchmark::Zdt1);
//! let params = Nsga2Params { pop_size: 100, generations: 100, seed: 7, ..Nsga2Params::default() };
//! let mut evaluator = DirectEvaluator::new(problem.clone(), 2);
//! let outcome = optimise(problem.as_ref(), params, &mut evaluator, &mut |row| {
//!     // one history row per generation: evaluations so far, hypervolume, ...
//!     assert!(row.evaluations > 0);
//! })?;
//! let front = outcome.front_objectives();
//! // ZDT1's true front is f2 = 1 - sqrt(f1); after 10,000 evaluations the front is close to it.
//! let distance = igd(&front, &problem.pareto_front().expect("ZDT1 knows its front"));
//! assert!(distance < 0.02, "IGD {distance}");
//! # Ok::<(), anyhow::Error>(())
//! ```

pub mod bus;
pub mod checkpoint;
pub mod config;
pub mod dashboard;
pub mod evaluator;
pub mod files;
pub mod hostile;
pub mod jobs;
pub mod latency_proxy;
pub mod live;
pub mod models;
pub mod plots;
pub mod progress;
pub mod report;
pub mod run;
pub mod study;
pub mod tap;
pub mod transport;

// The pure layers are crates of their own (no async runtime, no Zenoh): re-exported under the
// names the rest of the coordinator has always used.
pub use optimizer::{self, indicators};
