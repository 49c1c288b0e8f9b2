//! `coordinator bench`: the speed of the simulator and of the optimizer's own work, as tables.
//! Each figure is the median of several repetitions (this kind of VM drifts by up to 2x).

use std::time::Instant;

use anyhow::Result;
use clap::{Args, ValueEnum};

use common::design::{DesignSpace, SuspensionKind};
use common::problems::{Evaluation, Scores};
use common::simulate::{Scenario, simulate_batch};

use crate::optimizer::random::RandomStream;
use crate::optimizer::sorting::non_dominated_ranks;
use crate::optimizer::{Nsga2, Nsga2Params};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Part {
    Simulator,
    Optimizer,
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

/// Flops of one RK4 step of one design, counted from the kernel (a fused multiply-add counts 2).
const FLOPS_PER_STEP: f64 = 640.0;

fn bench_simulator(args: &BenchArgs) -> Result<()> {
    let prepared = Scenario::default().prepare().map_err(anyhow::Error::msg)?;
    println!(
        "simulator: one thread, road R1, 5 s at dt = 1 ms ({} RK4 steps), {} random designs per kind, median of {}",
        prepared.n_steps, args.designs, args.repeat
    );
    println!("| suspension | evaluations/s | us/evaluation | Gflop/s |");
    println!("|---|---|---|---|");
    let mut rng = RandomStream::new(2026);
    for kind in SuspensionKind::ALL {
        let space = DesignSpace::paper(kind);
        let designs: Vec<_> = (0..args.designs)
            .map(|_| space.decode(&space.variables().iter().map(|v| rng.uniform(v.lower, v.upper)).collect::<Vec<_>>()))
            .collect();
        let seconds = median_seconds(args.repeat, || {
            assert_eq!(simulate_batch(&prepared, kind, &designs).len(), designs.len());
        });
        let per_second = designs.len() as f64 / seconds;
        println!(
            "| {kind} | {per_second:.0} | {:.1} | {:.1} |",
            1e6 / per_second,
            per_second * prepared.n_steps as f64 * FLOPS_PER_STEP / 1e9
        );
    }
    Ok(())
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
    Ok(())
}
