//! `coordinator bench`: the speed of the simulator and of the optimizer's own work, as tables.
//! Each figure is the median of several repetitions (this kind of VM drifts by up to 2x).

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::{Args, ValueEnum};

use anyhow::Context;
use common::design::{DesignSpace, SuspensionKind};
use common::metrics::{ConstraintSpec, Metric};
use common::problems::{Diagnostic, Evaluation, Problem, ProblemSpec, Scores, SuspensionSpec};
use common::simulate::{
    Integrator, Scenario, SimSettings, check_integrator, flops_per_simulation, fma_peak_flops, simulate_batch,
};

use coordinator::bus::ProblemShape;
use coordinator::config::RunConfig;
use coordinator::evaluator::{DirectEvaluator, Evaluator};
use coordinator::optimizer::{Candidate, CandidateId};
use coordinator::transport::make_evaluator;

use coordinator::optimizer::random::RandomStream;
use coordinator::optimizer::sorting::non_dominated_ranks;
use coordinator::optimizer::{Nsga2, Nsga2Params};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Part {
    Simulator,
    Optimizer,
    Bus,
    /// The bus's pure state machine, without Zenoh: cost per pull against the number of workers.
    Dispatcher,
    /// Workers behind network latency (a delaying TCP proxy); not part of `all` (about a minute).
    Fleet,
    /// Quality of `--pipeline N` against the default mode at equal evaluations; not part of `all`.
    Pipeline,
    All,
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// What to measure.
    #[arg(long, value_enum, default_value_t = Part::All)]
    part: Part,
    /// Random designs per suspension kind.
    #[arg(long, default_value_t = 2000)]
    designs: usize,
    /// Repetitions of each measurement (the median is shown).
    #[arg(long, default_value_t = 5)]
    repeat: usize,
}

/// Median wall time of `repeat` runs of `f`, in seconds.
fn median_seconds(repeat: usize, mut f: impl FnMut()) -> f64 {
    let mut times: Vec<f64> = (0..repeat.max(1))
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// One-core targets per law (issue 15), evaluations/s.
fn target_per_second(kind: SuspensionKind) -> f64 {
    match kind {
        SuspensionKind::Passive => 20_000.0,
        SuspensionKind::Active => 18_000.0,
        SuspensionKind::SemiActive => 8_000.0,
    }
}

fn bench_simulator(args: &BenchArgs) -> Result<()> {
    let peak = fma_peak_flops(20_000_000, args.repeat);
    let scenario =
        |integrator| Scenario { sim: SimSettings { integrator, ..SimSettings::default() }, ..Scenario::default() };
    let steps = scenario(Integrator::Rk4).prepare()?.n_steps();
    println!(
        "simulator: one thread on {}, road R1, 5 s at dt = 1 ms ({steps} steps), {} random designs per law, median of {}",
        common::simulate::cpu::current().name(),
        args.designs,
        args.repeat
    );
    println!(
        "measured FMA peak of this core: {:.1} Gflop/s (16 independent lane FMAs, best of {})",
        peak / 1e9,
        args.repeat
    );
    println!("| law | integrator | evaluations/s | us/evaluation | Gflop/s | of FMA peak | target |");
    println!("|---|---|---|---|---|---|---|");
    let mut rng = RandomStream::new(2026);
    for kind in SuspensionKind::ALL {
        let space = DesignSpace::paper(kind);
        let designs: Vec<_> = (0..args.designs)
            .map(|_| space.decode(&space.variables().iter().map(|v| rng.uniform(v.lower, v.upper)).collect::<Vec<_>>()))
            .collect();
        for integrator in [Integrator::Rk4, Integrator::Exact] {
            if check_integrator(kind, integrator).is_err() {
                continue;
            }
            let prepared = scenario(integrator).prepare()?;
            let seconds = median_seconds(args.repeat, || {
                assert_eq!(simulate_batch(&prepared, kind, &designs).len(), designs.len());
            });
            let per_second = designs.len() as f64 / seconds;
            let flops = per_second * flops_per_simulation(&prepared, kind);
            println!(
                "| {kind} | {} | {per_second:.0} | {:.1} | {:.1} | {:.0} % | >= {:.0} |",
                integrator_name(integrator),
                1e6 / per_second,
                flops / 1e9,
                100.0 * flops / peak,
                target_per_second(kind)
            );
        }
    }
    Ok(())
}

fn integrator_name(integrator: Integrator) -> &'static str {
    match integrator {
        Integrator::Rk4 => "rk4",
        Integrator::Exact => "exact",
    }
}

/// The optimizer's own time per generation on a trivial problem (F = (x0, 1 - x0 + x1), 30 vars).
fn optimizer_ms_per_generation(pop_size: usize, generations: usize, repeat: usize) -> f64 {
    let seconds = median_seconds(repeat, || {
        let params = Nsga2Params { pop_size, generations, seed: 1, ..Nsga2Params::default() };
        let mut opt = Nsga2::new(params, vec![(0.0, 1.0); 30], 2, 0).expect("valid settings");
        while !opt.is_finished() {
            for c in opt.ask() {
                let f = vec![c.x[0], 1.0 - c.x[0] + c.x[1]];
                let e: Evaluation = Ok(Scores { objectives: f, constraints: vec![] });
                opt.tell(c.id, e).expect("fresh candidate");
            }
        }
    });
    1e3 * seconds / generations as f64
}

fn bench_optimizer(args: &BenchArgs) -> Result<()> {
    println!(
        "optimizer: own work (selection, variation, sorting, survival), trivial 30-variable problem, median of {}",
        args.repeat
    );
    println!("| case | measured | target |");
    println!("|---|---|---|");
    println!(
        "| generation of 100 (250 generations) | {:.3} ms | <= 0.2 ms |",
        optimizer_ms_per_generation(100, 250, args.repeat)
    );
    println!(
        "| generation of 10,000 (10 generations) | {:.1} ms | <= 50 ms |",
        optimizer_ms_per_generation(10_000, 10, args.repeat)
    );
    let mut rng = RandomStream::new(7);
    let points: Vec<[f64; 2]> = (0..100_000).map(|_| [rng.unit(), rng.unit()]).collect();
    let rows: Vec<&[f64]> = points.iter().map(|p| p.as_slice()).collect();
    let seconds = median_seconds(args.repeat, || {
        assert_eq!(non_dominated_ranks(&rows).len(), rows.len());
    });
    println!("| non-dominated sort, 100,000 random 2-objective points | {:.1} ms | <= 20 ms |", 1e3 * seconds);
    Ok(())
}

pub fn run(args: BenchArgs) -> Result<()> {
    if matches!(args.part, Part::Simulator | Part::All) {
        bench_simulator(&args)?;
    }
    if matches!(args.part, Part::Optimizer | Part::All) {
        bench_optimizer(&args)?;
    }
    if matches!(args.part, Part::Dispatcher | Part::All) {
        bench_dispatcher(&args);
    }
    if matches!(args.part, Part::Bus | Part::All) {
        bench_bus(&args)?;
    }
    if args.part == Part::Fleet {
        super::bench_fleet::bench_fleet(args.repeat.min(3))?;
    }
    if args.part == Part::Pipeline {
        super::bench_pipeline::bench_pipeline()?;
    }
    Ok(())
}

/// The dispatcher alone, on a simulated clock: `workers` workers take turns pulling, each handing
/// back its previous one-candidate lease and getting the next, in a generation large enough never
/// to run dry. Returns the median over `repeat` rounds of the time per pull, s.
fn dispatcher_seconds_per_pull(workers: usize, pulls: usize, repeat: usize) -> f64 {
    use coordinator::bus::dispatcher::{Action, DispatchSettings, Dispatcher, Event, ProblemShape, PullId};
    use protocol::identity::{self, Identity};
    use protocol::{Pull, Reply, ResultBatch, ResultItem};
    use rand::SeedableRng;
    let shape = ProblemShape { n_vars: 2, n_objectives: 2, n_constraints: 0 };
    // One candidate per lease, so that every pull does the same work whatever the worker count;
    // allowances that never drop a pull (this measures the work of one).
    let settings = DispatchSettings {
        target_lease_time: Duration::from_nanos(1),
        pulls_per_worker_per_s: 1e9,
        unproven_pulls_per_s: 1e9,
        ..DispatchSettings::default()
    };
    let run = identity::run_id("bench", &Identity::from_seed(&[1; 32]).public());
    let mut times = Vec::new();
    for _ in 0..repeat.max(1) {
        let mut d =
            Dispatcher::new(run.clone(), 1, shape, settings.clone(), rand_chacha::ChaCha20Rng::seed_from_u64(1));
        let mut out = Vec::new();
        let mut now = Duration::ZERO;
        let keys: Vec<Identity> = (0..workers).map(|i| Identity::from_seed(&seed_of(i))).collect();
        let names: Vec<String> =
            keys.iter().enumerate().map(|(i, k)| identity::worker_name(&format!("worker-{i}"), &k.public())).collect();
        for name in &names {
            d.handle(now, Event::WorkerAppeared { name: name.clone() }, &mut out);
        }
        let n_items = (pulls + 2 * workers) as u32;
        let items = (0..n_items).map(|i| protocol::WorkItem { generation: 1, index: i, x: vec![0.5, 0.5] });
        d.handle(now, Event::Generation { generation: 1, items: items.collect(), oldest: 1 }, &mut out);
        let mut carry: Vec<Option<ResultBatch>> = vec![None; workers];
        let mut spent = Duration::ZERO;
        // One warm-up round, so every worker holds a lease; then the measured pulls.
        for k in 0..workers + pulls {
            let w = k % workers;
            let request = Pull {
                run: run.clone(),
                worker: names[w].clone(),
                counter: k as u64 + 1,
                threads: 1,
                problem_digest: 1,
                seconds_per_candidate: 1e-4,
                wants_work: true,
                results: carry[w].take(),
            };
            out.clear();
            now += Duration::from_micros(10);
            let message = protocol::pull_message(&keys[w], &request);
            let bytes = protocol::encode(&message).len();
            let event = Event::Pull { pull: PullId(k as u64), message: Ok(message), bytes };
            let start = Instant::now();
            d.handle(now, event, &mut out);
            if k >= workers {
                spent += start.elapsed();
            }
            for action in out.drain(..) {
                if let Action::Reply { answer, .. } = action
                    && let Reply::Lease { lease, items } = answer.reply
                {
                    let items = items.iter().map(|i| ResultItem {
                        generation: i.generation,
                        index: i.index,
                        evaluation: Ok(Scores { objectives: vec![0.0, 1.0], constraints: vec![] }),
                    });
                    carry[w] = Some(ResultBatch { lease, items: items.collect() });
                }
            }
        }
        times.push(spent.as_secs_f64() / pulls as f64);
    }
    median(times)
}

fn bench_dispatcher(args: &BenchArgs) {
    let pulls = 200_000;
    println!(
        "dispatcher: the bus's state machine alone (no Zenoh), {pulls} pulls each handing back one result and taking one candidate, median of {}",
        args.repeat
    );
    println!("| workers | us per pull | against 10 workers | log(workers) / log(10) |");
    println!("|---|---|---|---|");
    let mut base = None;
    for workers in [10, 100, 1_000, 10_000] {
        let seconds = dispatcher_seconds_per_pull(workers, pulls, args.repeat);
        let ratio = seconds / *base.get_or_insert(seconds);
        let bound = (workers as f64).ln() / 10f64.ln();
        println!("| {workers} | {:.2} | {ratio:.2}x | {bound:.0}x |", 1e6 * seconds);
    }
    println!();
    println!(
        "dispatcher at its worker cap, every worker holding a pull and 100 of them a lease (the flood a hostile bus can make), median of {}",
        args.repeat
    );
    println!("| workers (cap) | us per new token | us per tick |");
    println!("|---|---|---|");
    for cap in [1_024, 16_384] {
        let (token, tick) = dispatcher_costs_at_the_cap(cap, args.repeat);
        println!("| {cap} | {:.2} | {:.1} |", 1e6 * token, 1e6 * tick);
    }
}

/// At `cap` workers, each holding a pull (the first 100 with a lease): the median time for one more
/// token to appear (someone must be evicted) and for one tick of the clock, s.
fn dispatcher_costs_at_the_cap(cap: usize, repeat: usize) -> (f64, f64) {
    use coordinator::bus::dispatcher::{DispatchSettings, Dispatcher, Event, ProblemShape, PullId};
    use protocol::identity::{self, Identity};
    use protocol::{Pull, WorkItem};
    use rand::SeedableRng;
    let shape = ProblemShape { n_vars: 2, n_objectives: 2, n_constraints: 0 };
    let settings = DispatchSettings { max_workers: cap, unproven_pulls_per_s: 1e9, ..DispatchSettings::default() };
    let run = identity::run_id("bench", &Identity::from_seed(&[1; 32]).public());
    let (mut tokens, mut ticks) = (Vec::new(), Vec::new());
    for _ in 0..repeat.max(1) {
        let mut d =
            Dispatcher::new(run.clone(), 1, shape, settings.clone(), rand_chacha::ChaCha20Rng::seed_from_u64(1));
        let mut out = Vec::new();
        let mut now = Duration::ZERO;
        let items = (0..100).map(|i| WorkItem { generation: 1, index: i, x: vec![0.5, 0.5] });
        d.handle(now, Event::Generation { generation: 1, items: items.collect(), oldest: 1 }, &mut out);
        for i in 0..cap {
            let key = Identity::from_seed(&seed_of(i));
            let name = identity::worker_name(&format!("s-{i}"), &key.public());
            d.handle(now, Event::WorkerAppeared { name: name.clone() }, &mut out);
            let request = Pull {
                run: run.clone(),
                worker: name,
                counter: 1,
                threads: 1,
                problem_digest: 1,
                seconds_per_candidate: 1e-3,
                wants_work: true,
                results: None,
            };
            let message = protocol::pull_message(&key, &request);
            let bytes = protocol::encode(&message).len();
            d.handle(now, Event::Pull { pull: PullId(i as u64), message: Ok(message), bytes }, &mut out);
        }
        let newcomers = 1_000;
        let start = Instant::now();
        for i in 0..newcomers {
            let name =
                identity::worker_name(&format!("newcomer-{i}"), &Identity::from_seed(&seed_of(cap + i)).public());
            d.handle(now, Event::WorkerAppeared { name }, &mut out);
            out.clear();
        }
        tokens.push(start.elapsed().as_secs_f64() / newcomers as f64);
        let n_ticks = 20;
        let start = Instant::now();
        for _ in 0..n_ticks {
            now += Duration::from_millis(100);
            d.handle(now, Event::Tick, &mut out);
            out.clear();
        }
        ticks.push(start.elapsed().as_secs_f64() / n_ticks as f64);
    }
    (median(tokens), median(ticks))
}

/// A fixed key seed per bench worker.
fn seed_of(i: usize) -> [u8; 32] {
    let mut seed = [7u8; 32];
    seed[..8].copy_from_slice(&(i as u64).to_le_bytes());
    seed
}

/// Candidates of one generation for a problem, with deterministic positions.
fn candidates(bounds: &[(f64, f64)], n: usize, generation: u32, rng: &mut RandomStream) -> Vec<Candidate> {
    (0..n)
        .map(|i| Candidate {
            id: CandidateId { generation, index: i as u32 },
            x: bounds.iter().map(|&(lo, hi)| rng.uniform(lo, hi)).collect(),
        })
        .collect()
}

/// Seconds to evaluate `batches` generations of `n` candidates through `evaluator`.
fn time_batches(evaluator: &mut dyn Evaluator, bounds: &[(f64, f64)], n: usize, batches: usize) -> Result<Vec<f64>> {
    let mut rng = RandomStream::new(99);
    let mut times = Vec::with_capacity(batches);
    for g in 0..batches {
        let cands = candidates(bounds, n, g as u32 + 1, &mut rng);
        let start = Instant::now();
        let mut got = 0;
        evaluator.evaluate(&cands, &mut |_, _| got += 1)?;
        anyhow::ensure!(got == n, "the evaluator returned {got} of {n} results");
        times.push(start.elapsed().as_secs_f64());
    }
    Ok(times)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The bus: a router in this process, this process as coordinator (its evaluator made as a study
/// makes it), one worker process.
fn bench_bus(args: &BenchArgs) -> Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let router = runtime.block_on(super::router::open_router(std::slice::from_ref(&endpoint), None))?;
    let worker_binary = std::env::current_exe()?.with_file_name("worker");
    let mut worker = std::process::Command::new(&worker_binary)
        .args(["--connect", &endpoint, "--threads", "1"])
        .env("RUST_LOG", "warn")
        .spawn()
        .with_context(|| format!("cannot start {}", worker_binary.display()))?;
    let mut config = RunConfig::default();
    config.transport.bus.connect = vec![endpoint];
    let measure = |spec: ProblemSpec, n: usize, batches: usize| -> Result<(Vec<f64>, Vec<f64>)> {
        let problem: Arc<dyn Problem> = Arc::from(spec.build()?);
        let bounds = problem.bounds();
        let shape = ProblemShape {
            n_vars: bounds.len(),
            n_objectives: problem.objective_names().len(),
            n_constraints: problem.constraint_names().len(),
        };
        let mut zenoh_eval = make_evaluator(&config, problem.clone(), &spec, shape, None)?;
        // Warm up: the worker finds the run, builds the problem, measures its speed.
        time_batches(zenoh_eval.as_mut(), &bounds, n, 3)?;
        // Bus and direct batches alternate, so that the VM's drift hits both alike.
        let mut direct = DirectEvaluator::new(problem, 1);
        let (mut bus_times, mut direct_times) = (Vec::new(), Vec::new());
        for _ in 0..batches {
            bus_times.extend(time_batches(zenoh_eval.as_mut(), &bounds, n, 1)?);
            direct_times.extend(time_batches(&mut direct, &bounds, n, 1)?);
        }
        zenoh_eval.finish();
        Ok((bus_times, direct_times))
    };
    let zero_cost = ProblemSpec::Diagnostic(Diagnostic { n_vars: 2, busy_us: 0.0, wait_us: 0.0, abort_below: None });
    println!("bus: coordinator and router in this process, one worker process with 1 thread, loopback TCP");
    println!("| case | bus | direct, 1 thread | target |");
    println!("|---|---|---|---|");
    let (bus, _) = measure(zero_cost.clone(), 20_000, args.repeat.max(3))?;
    println!(
        "| zero-cost problem, generations of 20,000 | {:.0} evaluations/s | - | >= 200,000/s |",
        20_000.0 / median(bus)
    );
    let (bus, direct) = measure(zero_cost, 100, 50 * args.repeat.max(3))?;
    let (b, d) = (median(bus), median(direct));
    println!(
        "| zero-cost problem, one generation of 100 (latency) | {:.3} ms | {:.3} ms | bus adds {:.3} ms |",
        1e3 * b,
        1e3 * d,
        1e3 * (b - d)
    );
    let (bus, direct) = measure(paper_passive(), 2_000, 4 * args.repeat.max(3))?;
    let (b, d) = (2_000.0 / median(bus), 2_000.0 / median(direct));
    println!(
        "| suspension (passive), generations of 2,000 | {b:.0} evaluations/s | {d:.0} evaluations/s | bus >= 95 % of direct: {:.1} % |",
        100.0 * b / d
    );
    let _ = worker.kill();
    let _ = worker.wait();
    drop(router);
    Ok(())
}

/// The paper's passive suspension problem (its road, objectives and constraints), as data.
pub(super) fn paper_passive() -> ProblemSpec {
    ProblemSpec::Suspension(Box::new(SuspensionSpec {
        kind: SuspensionKind::Passive,
        scenario: Scenario::default(),
        design_space: Default::default(),
        objectives: vec![Metric::MAX_SEAT_ACC, Metric::MAX_ROLL],
        constraints: ConstraintSpec::paper(),
        robust: None,
    }))
}
