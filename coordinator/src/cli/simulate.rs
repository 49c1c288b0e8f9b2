//! `coordinator simulate`: one design, one road, JSON on stdout, optional CSV trace.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use common::design::{DesignSpace, SuspensionKind};
use common::model::N_STATE;
use common::simulate::{check_integrator, simulate_traced};

use coordinator::config::{ScenarioFlags, load_config};
use coordinator::report::files::write_trace;
use coordinator::report::summary::DesignSummary;

#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Suspension law: passive, active or semi-active.
    #[arg(long, value_parser = clap::value_parser!(String))]
    suspension: String,
    /// The design, every variable once: k_front=21500,c_front=1250,...
    #[arg(long)]
    design: String,
    #[command(flatten)]
    scenario: ScenarioFlags,
    /// Run configuration file (vehicle, road, simulation, design space).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write the time histories to this CSV file.
    #[arg(long)]
    trace: Option<PathBuf>,
}

pub fn run(args: SimulateArgs) -> Result<()> {
    let kind: SuspensionKind = args.suspension.parse()?;
    let config = load_config(args.config.as_deref(), &args.scenario)?;
    let space = DesignSpace::new(kind, &config.design_space)?;
    let x = space.parse_assignments(&args.design)?;
    let design = space.decode(&x);
    let scenario = config.scenario(kind)?;
    check_integrator(kind, scenario.sim.integrator)?;
    let prepared = scenario.prepare()?;
    let (response, trace) = simulate_traced(&prepared, kind, &design, &[0.0; N_STATE]);
    if let Some(path) = &args.trace {
        write_trace(path, &trace).with_context(|| format!("cannot write trace {}", path.display()))?;
    }
    // The objectives and constraints of the config file (the paper's by default); every metric too.
    let summary = DesignSummary::new(&response, &config.objectives.objectives, &config.objectives.constraints);
    let mut json = serde_json::to_value(&summary)?;
    // Which integrator and step gave these numbers, and how many peaks kept their grid value.
    json["simulation"] = serde_json::json!({
        "integrator": scenario.sim.integrator,
        "dt_s": scenario.sim.dt_s,
        "t_end_s": scenario.sim.t_end_s,
        "dense_peaks": prepared.dense_peaks(),
        "peak_fallbacks": response.peak_fallbacks,
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(())
}
