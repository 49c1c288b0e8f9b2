//! The run configuration file (TOML): one place that turns a file into validated settings.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use common::design::{DesignSpaceConfig, SuspensionKind};
use common::problems::Benchmark;
use common::problems::external::{ExternalSpec, ExternalVariable, valid_model_name};
use worker::models::ModelOptions;
use worker::session::BusOptions;

use crate::bus::DispatchSettings;
use crate::report::pick::Pick;
use common::road::{PRESETS, RoadProfile};
use common::simulate::{Integrator, Scenario, SimSettings};
use common::vehicle::VehicleParams;

/// Command-line flags that override the scenario of a config file (shared by `simulate` and `run`).
#[derive(clap::Args, Debug, Default, Clone)]
pub struct ScenarioFlags {
    /// Road: preset R1..R7, ISO 8608 class iso8608:A..H, or a road TOML file (overrides the config file).
    #[arg(long)]
    pub road: Option<String>,
    /// Seed of an ISO 8608 road's random phases.
    #[arg(long)]
    pub road_seed: Option<u64>,
    /// Length of an ISO 8608 road's rough section, m (flat after it).
    #[arg(long, allow_hyphen_values = true)]
    pub road_length: Option<f64>,
    /// Vehicle speed, m/s.
    #[arg(long, allow_hyphen_values = true)]
    pub speed: Option<f64>,
    /// Simulated time, s.
    #[arg(long = "t-end", allow_hyphen_values = true)]
    pub t_end: Option<f64>,
    /// Fixed time step, s.
    #[arg(long, allow_hyphen_values = true)]
    pub dt: Option<f64>,
    /// Integrator: rk4 (all laws) or exact (passive, active).
    #[arg(long)]
    pub integrator: Option<String>,
}

impl ScenarioFlags {
    /// Writes the flags that were given over `config`.
    pub fn apply(&self, config: &mut RunConfig) -> Result<()> {
        if let Some(road) = &self.road {
            config.road.name = road.clone();
            // a road file named on the command line is relative to the working directory
            config.base_dir = PathBuf::new();
        }
        if let Some(v) = self.speed {
            config.road.speed_mps = v;
        }
        if let Some(seed) = self.road_seed {
            config.road.seed = seed;
        }
        if let Some(length) = self.road_length {
            config.road.length_m = length;
        }
        if let Some(t) = self.t_end {
            config.simulation.t_end_s = t;
        }
        if let Some(dt) = self.dt {
            config.simulation.dt_s = Some(dt);
        }
        if let Some(name) = &self.integrator {
            config.simulation.integrator = serde_json::from_value(serde_json::Value::String(name.clone()))
                .map_err(|_| anyhow::anyhow!("unknown integrator `{name}` (expected rk4 or exact)"))?;
        }
        Ok(())
    }
}

/// Reads the config file if one is given, else the defaults; then applies the flags.
pub fn load_config(path: Option<&Path>, flags: &ScenarioFlags) -> Result<RunConfig> {
    let mut config = match path {
        Some(path) => RunConfig::load(path)?,
        None => RunConfig::default(),
    };
    flags.apply(&mut config)?;
    Ok(config)
}

/// Which road to drive and how fast (the `[road]` table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoadConfig {
    /// A preset name (R1..R7), an ISO 8608 random road `iso8608:A`..`iso8608:H`, or the path of
    /// a road TOML file (relative to the config file).
    pub name: String,
    pub speed_mps: f64,
    /// Seed of an ISO 8608 road's phases.
    pub seed: u64,
    /// Length of an ISO 8608 road's rough section, m.
    pub length_m: f64,
}

impl Default for RoadConfig {
    fn default() -> Self {
        Self { name: "R1".into(), speed_mps: 20.0, seed: 1, length_m: 1000.0 }
    }
}

/// What to optimise (the `[problem]` table).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProblemConfig {
    pub name: ProblemName,
    /// For the suspension problem: one law, or all three with the same seed.
    pub suspension: SuspensionChoice,
    /// For `external:NAME`: the variables with their bounds, the objective and constraint names.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub external: Option<ExternalConfig>,
}

/// The interface of an external problem (the `[problem.external]` table; the flags
/// `--variables`, `--objectives`, `--constraints` of `external:NAME`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExternalConfig {
    pub variables: Vec<ExternalVariable>,
    pub objectives: Vec<String>,
    /// `g <= 0` is feasible; empty for an unconstrained problem.
    pub constraints: Vec<String>,
}

impl ExternalConfig {
    /// `name=lower:upper` items (`a=0:1,b=-2:2`).
    pub fn parse_variables(items: &[String]) -> Result<Vec<ExternalVariable>> {
        items
            .iter()
            .map(|item| {
                let bad = || {
                    anyhow::anyhow!("variable `{}` is not name=lower:upper (e.g. a=0:1)", protocol::printable(item, 60))
                };
                let (name, range) = item.split_once('=').ok_or_else(bad)?;
                let (lower, upper) = range.split_once(':').ok_or_else(bad)?;
                let number = |t: &str| t.trim().parse::<f64>().map_err(|_| bad());
                Ok(ExternalVariable { name: name.trim().to_string(), lower: number(lower)?, upper: number(upper)? })
            })
            .collect()
    }

    /// Names from a comma-separated flag; `none` alone is no name.
    pub fn parse_names(items: &[String]) -> Vec<String> {
        if items.len() == 1 && items[0].trim() == "none" {
            return vec![];
        }
        items.iter().map(|i| i.trim().to_string()).collect()
    }

    /// The problem as data, validated (every bad name, bound or count named).
    pub fn spec(&self, model: &str) -> Result<ExternalSpec> {
        let spec = ExternalSpec {
            name: model.to_string(),
            variables: self.variables.clone(),
            objectives: self.objectives.clone(),
            constraints: self.constraints.clone(),
        };
        spec.validate().map_err(|e| anyhow::anyhow!("external problem {model}: {e}"))?;
        Ok(spec)
    }
}

/// Which problem a run optimises: `suspension` (the default), a benchmark by name,
/// `diagnostic` (a cheap problem for testing deployments), or `external:NAME` (a model registered
/// under NAME where it is evaluated).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum ProblemName {
    #[default]
    Suspension,
    Benchmark(Benchmark),
    Diagnostic,
    External(String),
}

/// A problem name that is none of [`ProblemName`]'s.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown problem `{0}` (expected zdt1, zdt2, zdt3, zdt4, zdt6, bnh, osy, suspension, diagnostic or external:NAME, NAME 1 to 64 bytes of [A-Za-z0-9_.-])"
)]
pub struct UnknownProblem(String);

impl std::str::FromStr for ProblemName {
    type Err = UnknownProblem;
    fn from_str(name: &str) -> Result<Self, UnknownProblem> {
        match name {
            "suspension" => Ok(Self::Suspension),
            "diagnostic" => Ok(Self::Diagnostic),
            _ => match name.strip_prefix("external:") {
                Some(model) if valid_model_name(model) => Ok(Self::External(model.to_string())),
                _ => Benchmark::from_name(name)
                    .map(Self::Benchmark)
                    .ok_or_else(|| UnknownProblem(protocol::printable(name, 80))),
            },
        }
    }
}

impl std::fmt::Display for ProblemName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Suspension => f.write_str("suspension"),
            Self::Benchmark(b) => f.write_str(b.name()),
            Self::Diagnostic => f.write_str("diagnostic"),
            Self::External(model) => write!(f, "external:{model}"),
        }
    }
}

impl TryFrom<String> for ProblemName {
    type Error = UnknownProblem;
    fn try_from(name: String) -> Result<Self, UnknownProblem> {
        name.parse()
    }
}

impl From<ProblemName> for String {
    fn from(name: ProblemName) -> String {
        name.to_string()
    }
}

/// The suspension laws a study optimises: `all` (the default) or one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum SuspensionChoice {
    #[default]
    All,
    One(SuspensionKind),
}

impl SuspensionChoice {
    pub fn kinds(self) -> Vec<SuspensionKind> {
        match self {
            Self::All => SuspensionKind::ALL.to_vec(),
            Self::One(kind) => vec![kind],
        }
    }
}

impl std::str::FromStr for SuspensionChoice {
    type Err = common::design::UnknownSuspension;
    fn from_str(name: &str) -> Result<Self, Self::Err> {
        if name == "all" { Ok(Self::All) } else { name.parse().map(Self::One) }
    }
}

impl TryFrom<String> for SuspensionChoice {
    type Error = common::design::UnknownSuspension;
    fn try_from(name: String) -> Result<Self, Self::Error> {
        name.parse()
    }
}

impl From<SuspensionChoice> for String {
    fn from(choice: SuspensionChoice) -> String {
        match choice {
            SuspensionChoice::All => "all".into(),
            SuspensionChoice::One(kind) => kind.name().into(),
        }
    }
}

/// Objectives and constraints of the suspension problem (the `[objectives]` table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObjectivesConfig {
    /// Metrics to minimise, by name.
    pub objectives: Vec<common::metrics::Metric>,
    /// Constraints `metric - limit <= 0`.
    pub constraints: Vec<common::metrics::ConstraintSpec>,
}

impl Default for ObjectivesConfig {
    fn default() -> Self {
        use common::metrics::{ConstraintSpec, Metric};
        Self { objectives: vec![Metric::MAX_SEAT_ACC, Metric::MAX_ROLL], constraints: ConstraintSpec::paper() }
    }
}

/// Robust design (the `[robust]` table): each design is also scored on more roads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustConfig {
    /// `worst` or `mean` turns robust design on (each kind is then optimised twice: on the road
    /// alone, and on the road plus `roads`); absent, it is off.
    pub aggregate: Option<common::problems::Aggregate>,
    /// Roads scored besides the main one (presets, `iso8608:C:SEED`, or road files).
    pub roads: Vec<String>,
    /// Roads neither design was tuned on, for the report's comparison.
    pub held_out: Vec<String>,
}

impl Default for RobustConfig {
    fn default() -> Self {
        let s = |v: &[&str]| v.iter().map(|r| r.to_string()).collect();
        Self {
            aggregate: None,
            roads: s(&["iso8608:C:1", "iso8608:C:2", "iso8608:C:3"]),
            held_out: s(&["R2", "R5", "R7", "iso8608:C:101", "iso8608:D:102"]),
        }
    }
}

/// Where evaluations run: the `[transport]` table of a config file, and the same options as flags
/// of `coordinator run` (a flag given overrides the file: [`TransportConfig::over`]).
#[derive(clap::Args, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TransportConfig {
    /// How to join the bus; empty `connect` and `listen` is the in-process mode.
    #[command(flatten)]
    #[serde(flatten)]
    pub bus: BusOptions,
    /// Evaluate on this process's threads, without Zenoh.
    #[arg(long, conflicts_with_all = ["connect", "listen"])]
    pub direct: bool,
    /// Evaluation threads in this process (default: one per core).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub threads: Option<usize>,
    /// Shortest lease deadline, ms (default 2000): a worker that has not answered by then loses
    /// its lease.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lease_floor_ms: Option<u64>,
    /// Watchdog: a generation without any result for this long, s, has all its leases re-queued
    /// (default: ten times the last generation's duration, at least 30 s).
    #[arg(long, value_parser = positive_seconds)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stall_timeout_s: Option<f64>,
    /// Workers the coordinator tracks at once (default 16384); more tokens wait for room.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_workers: Option<usize>,
    /// With `--connect`: wait up to this many seconds for an unreachable router (one log line
    /// per attempt) instead of failing at once; the cluster engines' files set it, since they
    /// start the router and the coordinator together.
    #[arg(long, env = "COORDINATOR_WAIT_FOR_ROUTER_S", value_parser = positive_seconds)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wait_for_router_s: Option<f64>,
    /// The owner part of this coordinator's run ids (`OWNER.HEX`): on a secured router, its role
    /// (the access control gives each owner the keys `suspension-opt/OWNER.$*/...`). Default: the
    /// user name of `--zenoh-config`'s user/password, else the common name of its client
    /// certificate, else `open`.
    #[arg(long, env = "COORDINATOR_OWNER", value_parser = owner_name)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub owner: Option<String>,
    /// Evaluate this fraction of candidates (chosen by the run's seed) on a second worker, and
    /// every result of a worker new to the run until enough of its results were confirmed; a
    /// disagreement goes to a third worker, the majority is recorded, and the odd worker's results
    /// are no longer taken alone. 0 (the default) trusts every worker with its own leases.
    #[arg(long, value_parser = fraction)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub verify: Option<f64>,
    /// External programs as models of external problems, evaluated in this process (`--direct`
    /// or the in-process mode).
    #[command(flatten)]
    #[serde(flatten)]
    pub models: ModelOptions,
    /// Keys of the table this program does not know: refused when the file is read.
    #[arg(skip)]
    #[serde(flatten, skip_serializing)]
    pub unknown: std::collections::BTreeMap<String, toml::Value>,
}

/// An owner name of a run id (1 to 32 bytes of `[A-Za-z0-9_-]`).
fn owner_name(text: &str) -> Result<String, String> {
    if protocol::identity::valid_owner(text) {
        Ok(text.to_string())
    } else {
        Err(format!(
            "`{}` is not an owner name: 1 to {} bytes of [A-Za-z0-9_-]",
            protocol::printable(text, 40),
            protocol::identity::MAX_OWNER_BYTES
        ))
    }
}

/// A fraction in [0, 1].
fn fraction(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("`{text}` is not a fraction from 0 to 1")),
    }
}

/// A finite number of seconds above zero.
fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1e6 => Ok(v),
        _ => Err(format!("`{text}` is not a number of seconds above 0 (at most 1e6)")),
    }
}

impl TransportConfig {
    /// These options (flags) over `file`'s: each given here wins.
    pub fn over(&self, file: &TransportConfig) -> TransportConfig {
        TransportConfig {
            bus: self.bus.over(&file.bus),
            direct: self.direct || file.direct,
            threads: self.threads.or(file.threads),
            lease_floor_ms: self.lease_floor_ms.or(file.lease_floor_ms),
            stall_timeout_s: self.stall_timeout_s.or(file.stall_timeout_s),
            max_workers: self.max_workers.or(file.max_workers),
            wait_for_router_s: self.wait_for_router_s.or(file.wait_for_router_s),
            owner: self.owner.clone().or_else(|| file.owner.clone()),
            verify: self.verify.or(file.verify),
            models: self.models.over(&file.models),
            unknown: file.unknown.clone(),
        }
    }

    /// Evaluation threads in this process (0: one per core).
    pub fn threads(&self) -> usize {
        self.threads.unwrap_or(0)
    }

    /// The dispatcher's settings these options ask for.
    /// The dispatcher's settings; `seed` (the run's) picks the candidates `verify` checks.
    pub fn dispatch_settings(&self, seed: u64) -> DispatchSettings {
        let defaults = DispatchSettings::default();
        DispatchSettings {
            verify_fraction: self.verify.unwrap_or(0.0),
            verify_seed: seed,
            lease_floor: self.lease_floor_ms.map_or(defaults.lease_floor, std::time::Duration::from_millis),
            stall_timeout: self.stall_timeout_s.map(std::time::Duration::from_secs_f64),
            max_workers: self.max_workers.unwrap_or(defaults.max_workers),
            client_of_router: !self.bus.connect.is_empty(),
            ..defaults
        }
    }
}

/// What is written (the `[output]` table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    pub dir: PathBuf,
    pub pick: Pick,
    /// Write SVG and PNG plots.
    pub plots: bool,
    /// Write the complete state here after every generation, for `coordinator resume`.
    pub checkpoint: Option<PathBuf>,
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self { dir: PathBuf::from("out"), pick: Pick::Knee, plots: true, checkpoint: None }
    }
}

/// The `[simulation]` table. A step not given is the law's own ([`SimSettings::default_dt_s`]:
/// 2 ms for passive and active, 1 ms for semi-active); the integrator is RK4 unless given.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulationConfig {
    /// Simulated time, s.
    pub t_end_s: f64,
    /// Fixed step, s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt_s: Option<f64>,
    pub integrator: Integrator,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        let SimSettings { t_end_s, integrator, .. } = SimSettings::default();
        Self { t_end_s, dt_s: None, integrator }
    }
}

impl SimulationConfig {
    /// What `kind` is simulated with.
    pub fn settings(&self, kind: SuspensionKind) -> SimSettings {
        SimSettings {
            t_end_s: self.t_end_s,
            dt_s: self.dt_s.unwrap_or(SimSettings::default_dt_s(kind)),
            integrator: self.integrator,
        }
    }
}

/// Everything a run is described by. Every table is optional; an unknown key is an error.
/// `coordinator run --print-config` prints the effective one; it is saved next to the results.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    pub problem: ProblemConfig,
    pub optimizer: crate::optimizer::Nsga2Params,
    pub vehicle: VehicleParams,
    pub road: RoadConfig,
    pub simulation: SimulationConfig,
    pub design_space: DesignSpaceConfig,
    pub objectives: ObjectivesConfig,
    pub robust: RobustConfig,
    pub diagnostic: common::problems::Diagnostic,
    pub transport: TransportConfig,
    pub output: OutputConfig,
    /// Directory the config was read from, to resolve relative paths.
    #[serde(skip)]
    pub base_dir: PathBuf,
}

/// Reads and parses a TOML file into `T`, naming the file (and, through toml, the key) on error.
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {what} {}", path.display()))?;
    toml::from_str(&text).map_err(|e| anyhow::anyhow!("{what} {}: {e}", path.display()))
}

impl RunConfig {
    pub fn load(path: &Path) -> Result<Self> {
        let mut config: RunConfig = read_toml(path, "config file")?;
        if let Some(key) = config.transport.unknown.keys().next() {
            bail!("config file {}: unknown key `{key}` in [transport]", path.display());
        }
        // The same bounds as the flags' (a file's value reaches `Duration`, which panics on them).
        for (key, value) in [
            ("stall_timeout_s", config.transport.stall_timeout_s),
            ("wait_for_router_s", config.transport.wait_for_router_s),
        ] {
            if let Some(v) = value {
                positive_seconds(&v.to_string())
                    .map_err(|e| anyhow::anyhow!("config file {}: [transport] {key}: {e}", path.display()))?;
            }
        }
        config.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Ok(config)
    }

    /// Resolves the road: a preset by name, an ISO 8608 class, else a road file.
    pub fn road_profile(&self) -> Result<RoadProfile> {
        self.named_road(&self.road.name)
    }

    /// Any road by name, as `[road] name` is read.
    pub fn named_road(&self, name: &str) -> Result<RoadProfile> {
        if let Some(road) = RoadProfile::iso8608(name, self.road.seed) {
            let mut road = road?;
            if let Some(random) = road.random.as_mut() {
                random.length_m = self.road.length_m;
            }
            road.validate()?;
            return Ok(road);
        }
        load_road(name, &self.base_dir)
    }

    /// The scenario of one law (car, road, speed, time grid), validated.
    pub fn scenario(&self, kind: SuspensionKind) -> Result<Scenario> {
        let scenario = Scenario {
            vehicle: self.vehicle.clone(),
            road: self.road_profile()?,
            speed_mps: self.road.speed_mps,
            sim: self.simulation.settings(kind),
        };
        scenario.validate()?;
        Ok(scenario)
    }
}

/// A road preset (`R1`..`R7`) or a TOML file of bumps.
pub fn load_road(name: &str, base_dir: &Path) -> Result<RoadProfile> {
    if let Some(road) = RoadProfile::preset(name) {
        return Ok(road);
    }
    let looks_like_file = name.ends_with(".toml") || name.contains('/') || name.contains('\\');
    if !looks_like_file {
        bail!(
            "unknown road preset `{name}`; presets are {}, iso8608:A to iso8608:H, or a road file FILE.toml",
            PRESETS.join(", ")
        );
    }
    let path = base_dir.join(name);
    let road: RoadProfile = read_toml(&path, "road file")?;
    road.validate().map_err(|e| anyhow::anyhow!("road file {}: {e}", path.display()))?;
    Ok(road)
}
