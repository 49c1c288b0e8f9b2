//! `coordinator bench --part fleet`: what network latency costs a run. The passive suspension,
//! population 200 x 30 generations, two worker processes with one thread each reaching the router
//! through [`LatencyProxy`] at 0, 1, 5 and 25 ms one way; the coordinator reaches the router
//! directly. In the default mode and pipelined (`--pipeline N`: generations bred ahead); time
//! against the same mode at 0 ms, the lower bound of the default mode (a round trip per
//! generation), and whether each mode's front is the same bits at every delay.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use common::problems::Problem;

use crate::bus::ProblemShape;
use crate::config::RunConfig;
use crate::latency_proxy::LatencyProxy;
use crate::optimizer::Nsga2Params;
use crate::run::optimise;
use crate::transport::make_evaluator;

const POPULATION: usize = 200;
const GENERATIONS: usize = 30;
const DELAYS_MS: [u64; 4] = [0, 1, 5, 25];
/// The default mode, then pipelines of these depths.
const PIPELINES: [usize; 4] = [0, 1, 2, 4];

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
    let worker_binary = std::env::current_exe()?.with_file_name("worker");
    let workers = Workers(
        (0..2)
            .map(|i| {
                std::process::Command::new(&worker_binary)
                    .args(["--connect", &proxy.endpoint(), "--threads", "1", "--name", &format!("fleet{i}")])
                    .env("RUST_LOG", "error")
                    .spawn()
                    .with_context(|| format!("cannot start {}", worker_binary.display()))
            })
            .collect::<Result<Vec<_>>>()?,
    );
    let spec = super::bench::paper_passive();
    let problem: Arc<dyn Problem> = Arc::from(spec.build()?);
    let shape = ProblemShape {
        n_vars: problem.bounds().len(),
        n_objectives: problem.objective_names().len(),
        n_constraints: problem.constraint_names().len(),
    };
    let mut config = RunConfig::default();
    config.transport.bus.connect = vec![endpoint];
    // One run: its wall time and its front.
    let run = |delay_ms: u64, pipeline: usize| -> Result<(f64, Vec<Vec<f64>>)> {
        let params =
            Nsga2Params { pop_size: POPULATION, generations: GENERATIONS, seed: 1, pipeline, ..Nsga2Params::default() };
        proxy.set_delay(Duration::from_millis(delay_ms));
        let mut evaluator = make_evaluator(&config, problem.clone(), &spec, shape)?;
        let start = Instant::now();
        let outcome = optimise(problem.as_ref(), params.clone(), evaluator.as_mut(), &mut |_| {})?;
        let seconds = start.elapsed().as_secs_f64();
        evaluator.finish();
        Ok((seconds, outcome.front_objectives()))
    };
    // Warm up: the workers join and measure their speed.
    run(0, 0)?;
    println!(
        "fleet: passive suspension, pop {POPULATION} x {GENERATIONS} generations, 2 worker processes x 1 thread \
         through a TCP proxy (one-way delay), coordinator and router in this process; median of {}; \
         each mode against itself at 0 ms",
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
        let bound = zero + GENERATIONS as f64 * 2.0 * delay as f64 * 1e-3;
        println!(
            "| {delay} ms | {} | {bound:.2} s ({:.2}x) | {} |",
            cells.join(" | "),
            bound / zero,
            if same { "yes" } else { "NO" }
        );
    }
    drop(workers);
    drop(proxy);
    drop(router);
    Ok(())
}
