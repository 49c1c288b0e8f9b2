//! `coordinator bench`: throughput of the simulator (and, later, the optimizer), as a table.

use std::time::Instant;

use anyhow::Result;
use clap::Args;

use common::design::{DesignSpace, SuspensionKind};
use common::simulate::{Scenario, simulate_batch};

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Designs per suspension kind.
    #[arg(long, default_value_t = 2000)]
    designs: usize,
}

/// Deterministic pseudo-random designs spread over the design space.
fn spread_designs(space: &DesignSpace, n: usize) -> Vec<Vec<f64>> {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    (0..n)
        .map(|_| {
            space
                .variables()
                .iter()
                .map(|v| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    v.lower + (v.upper - v.lower) * (state >> 11) as f64 / (1u64 << 53) as f64
                })
                .collect()
        })
        .collect()
}

pub fn run(args: BenchArgs) -> Result<()> {
    let prepared = Scenario::default().prepare().map_err(anyhow::Error::msg)?;
    println!(
        "simulator, one thread, road R1, 5 s at dt = 1 ms, RK4, {} designs per kind",
        args.designs
    );
    println!("| suspension | evaluations/s | us/evaluation |");
    println!("|---|---|---|");
    for kind in SuspensionKind::ALL {
        let space = DesignSpace::paper(kind);
        let designs: Vec<_> = spread_designs(&space, args.designs)
            .iter()
            .map(|x| space.decode(x))
            .collect();
        simulate_batch(&prepared, kind, &designs[..designs.len().min(64)]);
        let start = Instant::now();
        let responses = simulate_batch(&prepared, kind, &designs);
        let seconds = start.elapsed().as_secs_f64();
        assert_eq!(responses.len(), designs.len());
        println!(
            "| {kind} | {:.0} | {:.1} |",
            designs.len() as f64 / seconds,
            1e6 * seconds / designs.len() as f64
        );
    }
    Ok(())
}
