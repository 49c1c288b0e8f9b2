//! Models this process can evaluate external problems with, by name: the registry (a
//! [`ModelSource`] that problems are built from), and external programs as models.
//!
//! # Layout
//! - this module: [`Registry`] and [`ModelOptions`] (`--model`, `--batch`, `--model-timeout-s`,
//!   `--keep-work-dirs`, shared by the worker and `coordinator run`).
//! - [`command`]: `NAME=PROGRAM ARGS` parsed.
//! - [`exchange`]: `params.json`, the environment and `results.json`.
//! - [`process`]: one run of a program: its process group, deadline and output tails.
//! - [`program`]: a program as a [`Model`]: work directories, runs in parallel, faults reported.
//!
//! Any [`Model`] can be registered (a Python function, say): [`Registry::register`].

pub mod command;
pub mod exchange;
pub mod process;
pub mod program;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use common::problems::external::{Model, ModelSource, valid_model_name};

use command::ModelCommand;
use program::{ProgramModel, ProgramSettings};

/// Models by name.
#[derive(Clone, Default)]
pub struct Registry {
    models: BTreeMap<String, Arc<dyn Model>>,
}

impl Registry {
    /// Registers `model` under `name`; a name given twice is refused.
    pub fn register(&mut self, name: &str, model: Arc<dyn Model>) -> Result<(), String> {
        if !valid_model_name(name) {
            return Err(format!(
                "model name `{}` is not 1 to 64 bytes of [A-Za-z0-9_.-]",
                protocol::printable(name, 60)
            ));
        }
        if self.models.insert(name.to_string(), model).is_some() {
            return Err(format!("model {name} is registered twice"));
        }
        Ok(())
    }

    pub fn names(&self) -> Vec<String> {
        self.models.keys().cloned().collect()
    }

    pub fn is_empty(&self) -> bool {
        self.models.is_empty()
    }
}

impl ModelSource for Registry {
    fn model(&self, name: &str) -> Option<Arc<dyn Model>> {
        self.models.get(name).cloned()
    }
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.models.keys()).finish()
    }
}

/// The models a worker serves with (none by default), shareable and printable.
#[derive(Clone)]
pub struct Models(pub Arc<dyn ModelSource>);

impl Default for Models {
    fn default() -> Self {
        Self(Arc::new(common::problems::NoModels))
    }
}

impl std::fmt::Debug for Models {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Models")
    }
}

/// Default `--model-timeout-s`.
pub const DEFAULT_TIMEOUT_S: f64 = 60.0;

/// External programs as models: the options of the worker and of `coordinator run` (there, the
/// `[transport]` keys `models`, `batch`, `model_timeout_s`, `keep_work_dirs`).
#[derive(clap::Args, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ModelOptions {
    /// A model for external problems: `NAME=PROGRAM ARGS`, one argument (quote it; words split as
    /// a shell does), repeatable. The program runs once per candidate in a fresh work directory
    /// holding params.json and writes results.json there.
    #[arg(long = "model", value_name = "NAME=PROGRAM ARGS")]
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub models: Vec<String>,
    /// Run each program once per part of a lease (the lease split over the threads), with
    /// params.json holding {"candidates": [...]} and results.json {"results": [...]}.
    #[arg(long)]
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub batch: bool,
    /// Longest run of a program per candidate, s (with --batch: times its candidates); a program
    /// over it is killed with its process group and its candidates fail (default 60).
    #[arg(long, value_parser = timeout_seconds)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model_timeout_s: Option<f64>,
    /// Keep every work directory (their paths are in the log lines of failures).
    #[arg(long)]
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub keep_work_dirs: bool,
}

/// A number of seconds above 0, at most a day.
fn timeout_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 86_400.0 => Ok(v),
        _ => Err(format!("`{text}` is not a number of seconds above 0 (at most 86400)")),
    }
}

impl ModelOptions {
    /// These options (flags) over `file`'s: each given here wins.
    pub fn over(&self, file: &ModelOptions) -> ModelOptions {
        ModelOptions {
            models: if self.models.is_empty() { file.models.clone() } else { self.models.clone() },
            batch: self.batch || file.batch,
            model_timeout_s: self.model_timeout_s.or(file.model_timeout_s),
            keep_work_dirs: self.keep_work_dirs || file.keep_work_dirs,
        }
    }

    /// The registry of the models named, their relative paths taken from `cwd`.
    pub fn registry(&self, cwd: &std::path::Path) -> Result<Registry, String> {
        let timeout_s = self.model_timeout_s.unwrap_or(DEFAULT_TIMEOUT_S);
        timeout_seconds(&timeout_s.to_string()).map_err(|e| format!("model_timeout_s: {e}"))?;
        let settings = ProgramSettings {
            batch: self.batch,
            timeout: Duration::from_secs_f64(timeout_s),
            keep_work_dirs: self.keep_work_dirs,
            work_root: std::env::temp_dir(),
        };
        let mut registry = Registry::default();
        for text in &self.models {
            let command = ModelCommand::parse(text, cwd)?;
            let name = command.name.clone();
            registry.register(&name, Arc::new(ProgramModel::new(command, settings.clone())))?;
        }
        Ok(registry)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn models_are_registered_once_by_name() {
        let options = ModelOptions { models: vec!["a=sh -c true".into(), "b=true".into()], ..Default::default() };
        let registry = options.registry(std::path::Path::new("/")).unwrap();
        assert_eq!(registry.names(), ["a", "b"]);
        assert!(registry.model("a").is_some() && registry.model("c").is_none());
        let twice = ModelOptions { models: vec!["a=true".into(), "a=false".into()], ..Default::default() };
        assert_eq!(twice.registry(std::path::Path::new("/")).unwrap_err(), "model a is registered twice");
        let bad = ModelOptions { model_timeout_s: Some(-1.0), ..Default::default() };
        assert!(bad.registry(std::path::Path::new("/")).unwrap_err().contains("model_timeout_s"));
    }
}
