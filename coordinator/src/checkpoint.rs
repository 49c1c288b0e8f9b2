//! Checkpoints: the complete state of a run after a generation, written atomically, so that
//! `coordinator resume DIR` continues it to the same bits as an uninterrupted run.
//!
//! `DIR/state.bin` holds a header (magic, format version), the effective configuration as TOML
//! text, the index of the job (suspension kind) in progress, and the optimizer's [`RunState`]
//! (population, random stream, generation, counters, history), in bincode: exact for every float,
//! infinities included.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::config::RunConfig;
use crate::files::write_atomically;
use crate::run::RunState;

const MAGIC: u64 = 0x5355_5350_434b_5054; // "SUSPCKPT"
const FORMAT: u32 = 2;

#[derive(Serialize, Deserialize)]
struct Stored {
    magic: u64,
    format: u32,
    config_toml: String,
    job: usize,
    state: RunState,
}

/// A checkpoint read back.
pub struct Checkpoint {
    pub config: RunConfig,
    /// The job (suspension kind, in the order of the study) the state belongs to.
    pub job: usize,
    pub state: RunState,
}

pub fn state_path(dir: &Path) -> PathBuf {
    dir.join("state.bin")
}

fn codec() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<{ 1 << 30 }>()
}

/// Writes the state of `job` after a generation.
pub fn save(dir: &Path, config: &RunConfig, job: usize, state: &RunState) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create checkpoint directory {}", dir.display()))?;
    let stored =
        Stored { magic: MAGIC, format: FORMAT, config_toml: toml::to_string(config)?, job, state: state.clone() };
    let bytes = bincode::serde::encode_to_vec(&stored, codec()).context("cannot encode the checkpoint")?;
    write_atomically(&state_path(dir), &bytes)
}

/// Reads a checkpoint, refusing anything that is not a complete one of this format.
pub fn load(dir: &Path) -> Result<Checkpoint> {
    let path = state_path(dir);
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read checkpoint {}", path.display()))?;
    let (stored, used): (Stored, usize) = bincode::serde::decode_from_slice(&bytes, codec())
        .map_err(|e| anyhow::anyhow!("checkpoint {} is corrupt or not a checkpoint: {e}", path.display()))?;
    if stored.magic != MAGIC {
        bail!("{} is not a checkpoint of this program", path.display());
    }
    if stored.format != FORMAT {
        bail!("checkpoint {} has format {}, this program reads format {FORMAT}", path.display(), stored.format);
    }
    if used != bytes.len() {
        bail!("checkpoint {} is corrupt: {} trailing bytes", path.display(), bytes.len() - used);
    }
    let config: RunConfig = toml::from_str(&stored.config_toml)
        .map_err(|e| anyhow::anyhow!("checkpoint {}: its configuration does not parse: {e}", path.display()))?;
    Ok(Checkpoint { config, job: stored.job, state: stored.state })
}
