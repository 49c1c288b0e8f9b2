//! The scenario keywords of `simulate`, `evaluate` and `optimize` (road, speed, time grid,
//! integrator, vehicle overrides, layout) laid over a run configuration through the CLI's own
//! flags ([`ScenarioFlags::apply`]), so that a keyword means exactly what the flag means.

use std::collections::BTreeMap;

use anyhow::{Context, Result};

use common::design::{CornerLayout, SuspensionKind};
use common::problems::ProblemSpec;
use common::vehicle::VehicleParams;
use coordinator::config::{RunConfig, ScenarioFlags};

/// The scenario keywords as Python passed them.
#[derive(Clone, Debug, Default)]
pub struct ScenarioArgs {
    pub road: Option<String>,
    pub speed_mps: Option<f64>,
    pub t_end_s: Option<f64>,
    pub dt_s: Option<f64>,
    pub integrator: Option<String>,
    /// Table 1 overrides by name (`m_s`, `i_sx`, ...).
    pub vehicle: Option<BTreeMap<String, f64>>,
    /// `symmetric` or `per-corner`.
    pub layout: Option<String>,
}

impl ScenarioArgs {
    /// Lays the keywords over `config`, as `coordinator simulate`/`run` lay their flags.
    pub fn apply(&self, config: &mut RunConfig) -> Result<()> {
        let flags = ScenarioFlags {
            road: self.road.clone(),
            speed: self.speed_mps,
            t_end: self.t_end_s,
            dt: self.dt_s,
            integrator: self.integrator.clone(),
            ..ScenarioFlags::default()
        };
        flags.apply(config)?;
        if let Some(overrides) = &self.vehicle {
            // Over the configuration's vehicle: a key of Table 1 replaces its value, any other is refused.
            let mut table = serde_json::to_value(&config.vehicle)?;
            let fields = table.as_object_mut().context("a vehicle is a table")?;
            for (name, value) in overrides {
                anyhow::ensure!(
                    fields.contains_key(name),
                    "vehicle: unknown parameter `{name}` (Table 1 has {})",
                    fields.keys().cloned().collect::<Vec<_>>().join(", ")
                );
                anyhow::ensure!(value.is_finite(), "vehicle: `{name}` is {value}: values must be finite");
                fields.insert(name.clone(), serde_json::json!(value));
            }
            config.vehicle = serde_json::from_value::<VehicleParams>(table)?;
            config.vehicle.validate().map_err(|e| anyhow::anyhow!("vehicle: {e}"))?;
        }
        if let Some(layout) = &self.layout {
            config.design_space.layout = parse_layout(layout)?;
        }
        Ok(())
    }

    /// The default configuration with these keywords over it.
    pub fn config(&self) -> Result<RunConfig> {
        let mut config = RunConfig::default();
        self.apply(&mut config)?;
        Ok(config)
    }
}

/// `symmetric` or `per-corner`, the names of the config file's `[design_space] layout`.
pub fn parse_layout(name: &str) -> Result<CornerLayout> {
    serde_json::from_value(serde_json::Value::String(name.to_string()))
        .map_err(|_| anyhow::anyhow!("unknown layout `{name}` (expected symmetric or per-corner)"))
}

/// A suspension law by name, the message naming the valid ones.
pub fn parse_kind(name: &str) -> Result<SuspensionKind> {
    Ok(name.parse::<SuspensionKind>()?)
}

/// The problem `coordinator run` would optimise for `kind` under `config`, as data.
pub fn suspension_spec(config: &RunConfig, kind: SuspensionKind) -> Result<ProblemSpec> {
    coordinator::jobs::problem_spec(config, Some(kind), false)
}
