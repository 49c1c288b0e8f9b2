//! `coordinator bench --part fleet`: what network latency costs a run. The passive suspension,
//! population 200 x 30 generations, two worker processes with one thread each reaching the router
//! through [`LatencyProxy`] at 0, 1, 5 and 25 ms one way; the coordinator reaches the router
//! directly. In the default mode and pipelined (`--pipeline N`: generations bred ahead); time
//! against the same mode at 0 ms, the lower bound of the default mode (a round trip per
//! generation), and whether each mode's front is the same bits at every delay.

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};

use common::problems::{Diagnostic, Problem, ProblemSpec};

use coordinator::bus::ProblemShape;
use coordinator::config::RunConfig;
use coordinator::latency_proxy::LatencyProxy;
use coordinator::optimizer::Nsga2Params;
use coordinator::run::optimise;
use coordinator::transport::make_evaluator;

const POPULATION: usize = 200;
const GENERATIONS: usize = 30;
const DELAYS_MS: [u64; 4] = [0, 1, 5, 25];
/// The default mode, then pipelines of these depths.
const PIPELINES: [usize; 5] = [0, 1, 2, 4, 8];

/// Kills the worker processes however the bench ends.
struct Workers(Vec<std::process::Child>);

impl Drop for Workers {
    fn drop(&mut self) {
        for child in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

pub(super) fn bench_fleet(repeat: usize) -> Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let router_address = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?;
    let endpoint = format!("tcp/{router_address}");
    let router = runtime.block_on(super::router::open_router(std::slice::from_ref(&endpoint), None))?;
    let proxy = LatencyProxy::start(router_address, Duration::ZERO)?;
    let workers = spawn_workers(2, &proxy.endpoint(), "fleet")?;
    let spec = super::bench::paper_passive();
    let problem: Arc<dyn Problem> = Arc::from(spec.build()?);
    let shape = ProblemShape {
        n_vars: problem.bounds().len(),
        n_objectives: problem.objective_names().len(),
        n_constraints: problem.constraint_names().len(),
    };
    let mut config = RunConfig::default();
    config.transport.bus.connect = vec![endpoint.clone()];
    // One run: the wall time of generations 2 to the last (from the initial population's
    // survival on: without the workers finding the run, which takes up to their 0.25 s poll),
    // and its front.
    let run = |delay_ms: u64, pipeline: usize| -> Result<(f64, Vec<Vec<f64>>)> {
        let params =
            Nsga2Params { pop_size: POPULATION, generations: GENERATIONS, seed: 1, pipeline, ..Nsga2Params::default() };
        proxy.set_delay(Duration::from_millis(delay_ms));
        let mut evaluator = make_evaluator(&config, problem.clone(), &spec, shape, None)?;
        let outcome = optimise(problem.as_ref(), params.clone(), evaluator.as_mut(), &mut |_| {})?;
        let (first, last) = (outcome.history.first(), outcome.history.last());
        let seconds = last.zip(first).map_or(0.0, |(l, f)| l.elapsed_s - f.elapsed_s);
        Ok((seconds, outcome.front_objectives()))
    };
    // Warm up: the workers join and measure their speed.
    run(0, 0)?;
    println!(
        "fleet: passive suspension, pop {POPULATION} x {GENERATIONS} generations, 2 worker processes x 1 thread \
         through a TCP proxy (one-way delay), coordinator and router in this process; wall time of generations \
         2-{GENERATIONS}, median of {}; each mode against itself at 0 ms",
        repeat.max(1)
    );
    let modes: Vec<String> =
        PIPELINES.iter().map(|&p| if p == 0 { "default".to_string() } else { format!("--pipeline {p}") }).collect();
    println!("| one-way delay | {} | default bound: + one round trip per generation | same front |", modes.join(" | "));
    println!("|---|{}---|---|", "---|".repeat(PIPELINES.len()));
    let mut base = vec![None; PIPELINES.len()];
    let mut reference_fronts = vec![None; PIPELINES.len()];
    for delay in DELAYS_MS {
        let mut cells = Vec::new();
        let mut same = true;
        for (m, &pipeline) in PIPELINES.iter().enumerate() {
            let mut times = Vec::new();
            for _ in 0..repeat.max(1) {
                let (seconds, front) = run(delay, pipeline)?;
                times.push(seconds);
                let reference = reference_fronts[m].get_or_insert_with(|| front.clone());
                same &= *reference == front;
            }
            times.sort_by(f64::total_cmp);
            let median = times[times.len() / 2];
            let zero = *base[m].get_or_insert(median);
            cells.push(format!("{median:.2} s ({:.2}x)", median / zero));
        }
        let zero = base[0].expect("the default mode ran first");
        let bound = zero + (GENERATIONS - 1) as f64 * 2.0 * delay as f64 * 1e-3;
        println!(
            "| {delay} ms | {} | {bound:.2} s ({:.2}x) | {} |",
            cells.join(" | "),
            bound / zero,
            if same { "yes" } else { "NO" }
        );
    }
    drop(workers);
    drop(proxy);
    bench_scaling(&endpoint, repeat)?;
    drop(router);
    Ok(())
}

/// `n` worker processes with one thread each on `endpoint`, named `PREFIX0`, `PREFIX1`, ...
fn spawn_workers(n: usize, endpoint: &str, prefix: &str) -> Result<Workers> {
    let worker_binary = std::env::current_exe()?.with_file_name("worker");
    let mut workers = Workers(Vec::with_capacity(n));
    for i in 0..n {
        let child = std::process::Command::new(&worker_binary)
            .args(["--connect", endpoint, "--threads", "1", "--name", &format!("{prefix}{i}")])
            .env("RUST_LOG", "error")
            .spawn()
            .with_context(|| format!("cannot start {}", worker_binary.display()))?;
        workers.0.push(child);
    }
    Ok(workers)
}

/// Evaluations per generation and generations of the scaling table.
const SCALING_POPULATION: usize = 256;
const SCALING_GENERATIONS: usize = 10;
/// What one evaluation takes on its worker: waited, not computed, so that this 2-core machine
/// can stand in for many (the coordinator's and the workers' own work is real).
const SCALING_WAIT_US: f64 = 500.0;

/// Efficiency against the number of workers, on loopback: the time of generations 2 to the last
/// with one worker over N times the time with N (a sleep overshoots its time by a few tens of
/// microseconds, so one worker, not the nominal wait, is the baseline).
fn bench_scaling(endpoint: &str, repeat: usize) -> Result<()> {
    let spec = ProblemSpec::Diagnostic(Diagnostic { wait_us: SCALING_WAIT_US, ..Diagnostic::default() });
    let problem: Arc<dyn Problem> = Arc::from(spec.build()?);
    let shape = ProblemShape { n_vars: 2, n_objectives: 2, n_constraints: 0 };
    let mut config = RunConfig::default();
    config.transport.bus.connect = vec![endpoint.to_string()];
    println!(
        "\nscaling: {SCALING_POPULATION} x {SCALING_GENERATIONS} generations of a problem whose evaluation waits \
         {SCALING_WAIT_US} us on its worker (one thread each), loopback; time of generations 2-{SCALING_GENERATIONS} \
         and efficiency = time with 1 worker / (workers x time), median of {}",
        repeat.max(1)
    );
    println!("| workers | default | --pipeline 2 |");
    println!("|---|---|---|");
    let mut one_worker = [None; 2];
    for n in [1, 4, 16, 64] {
        let _workers = spawn_workers(n, endpoint, &format!("scale{n}-"))?;
        let mut cells = Vec::new();
        for (m, pipeline) in [0, 2].into_iter().enumerate() {
            let mut times = Vec::new();
            for _ in 0..repeat.max(1) {
                let params = Nsga2Params {
                    pop_size: SCALING_POPULATION,
                    generations: SCALING_GENERATIONS,
                    seed: 1,
                    pipeline,
                    ..Nsga2Params::default()
                };
                let mut evaluator = make_evaluator(&config, problem.clone(), &spec, shape, None)?;
                // Every worker serves the run before it starts (they find a new run within 0.25 s).
                let joined = std::time::Instant::now();
                while evaluator.workers().unwrap_or(0) < n {
                    anyhow::ensure!(
                        joined.elapsed() < Duration::from_secs(30),
                        "only {:?} of {n} workers joined",
                        evaluator.workers()
                    );
                    std::thread::sleep(Duration::from_millis(20));
                }
                let outcome = optimise(problem.as_ref(), params, evaluator.as_mut(), &mut |_| {})?;
                let (first, last) = (outcome.history.first(), outcome.history.last());
                times.push(last.zip(first).map_or(0.0, |(l, f)| l.elapsed_s - f.elapsed_s));
            }
            times.sort_by(f64::total_cmp);
            let median = times[times.len() / 2];
            let base = *one_worker[m].get_or_insert(median);
            cells.push(format!("{median:.3} s ({:.0} %)", 100.0 * base / (n as f64 * median)));
        }
        println!("| {n} | {} |", cells.join(" | "));
    }
    Ok(())
}
