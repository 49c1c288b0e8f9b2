//! Opening a Zenoh session from command-line options, shared by the coordinator and the worker.

use std::path::PathBuf;

use anyhow::{Context, Result};

/// How a process joins the bus (`--connect`, `--listen`, `--zenoh-config`, `--scout`).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct BusArgs {
    /// Connect as a client to a Zenoh router, e.g. tcp/127.0.0.1:7447 (repeatable: failover).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Listen as a peer on this endpoint, e.g. tcp/0.0.0.0:7448 (repeatable).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// A Zenoh configuration file (json5), for TLS, user/password or anything Zenoh supports.
    /// Flags given here override its mode and endpoints.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Allow multicast scouting (off by default: peers are found only through endpoints).
    #[arg(long)]
    pub scout: bool,
}

impl BusArgs {
    /// True when neither --connect nor --listen was given.
    pub fn is_local(&self) -> bool {
        self.connect.is_empty() && self.listen.is_empty()
    }

    /// The Zenoh configuration these options describe.
    pub fn config(&self) -> Result<zenoh::Config> {
        let mut config = match &self.zenoh_config {
            Some(path) => {
                zenoh::Config::from_file(path).map_err(|e| anyhow::anyhow!("zenoh config {}: {e}", path.display()))?
            }
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config.insert_json5(key, &value).map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))
        };
        let json_list = |items: &[String]| serde_json::to_string(items).expect("strings encode");
        if !self.connect.is_empty() {
            set(&mut config, "mode", "\"client\"".into())?;
            set(&mut config, "connect/endpoints", json_list(&self.connect))?;
        } else if !self.listen.is_empty() || self.zenoh_config.is_none() {
            set(&mut config, "mode", "\"peer\"".into())?;
        }
        // A default peer listens on every interface on a random port: only where asked.
        if !self.listen.is_empty() || self.zenoh_config.is_none() {
            set(&mut config, "listen/endpoints", json_list(&self.listen))?;
        }
        if !self.scout {
            set(&mut config, "scouting/multicast/enabled", "false".into())?;
        }
        // Messages over the protocol's limit are dropped by Zenoh before they are reassembled.
        set(&mut config, "transport/link/rx/max_message_size", common::protocol::ZENOH_MAX_MESSAGE_BYTES.to_string())?;
        Ok(config)
    }

    /// Opens the session; fails with the endpoints named when no router can be reached.
    pub async fn open(&self) -> Result<zenoh::Session> {
        self.open_with(self.config()?).await
    }

    /// Opens a session with a configuration made by [`Self::config`].
    pub async fn open_with(&self, config: zenoh::Config) -> Result<zenoh::Session> {
        zenoh::open(config).await.map_err(|e| anyhow::anyhow!("{e}")).with_context(|| {
            if self.connect.is_empty() {
                "cannot open a Zenoh session".to_string()
            } else {
                format!(
                    "cannot reach a Zenoh router at {} (is it up, and do the credentials of --zenoh-config match?)",
                    self.connect.join(", ")
                )
            }
        })
    }
}

/// Bytes of a Zenoh payload.
pub fn payload_bytes(bytes: &zenoh::bytes::ZBytes) -> std::borrow::Cow<'_, [u8]> {
    bytes.to_bytes()
}

/// Installs the log output: plain lines on stderr, `RUST_LOG` to change what is shown.
pub fn init_logging() {
    init_logging_at("info");
}

/// As [`init_logging`], with this project's default level (`RUST_LOG` still wins).
pub fn init_logging_at(level: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new(format!(
            "{level},zenoh=error,zenoh_transport=error,zenoh_link_tcp=error,zenoh_link_commons=error"
        ))
    });
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(ansi)
        .try_init();
}
