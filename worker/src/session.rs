//! Joining the bus: the options that say how (the same fields are command-line flags of both
//! binaries and keys of a run configuration's `[transport]` table), the one place a Zenoh
//! configuration is made from them, and opening the session.

use std::path::PathBuf;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

/// How a process joins the bus (`--connect`, `--listen`, `--zenoh-config`, `--scout`).
#[derive(clap::Args, Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BusOptions {
    /// Connect as a client to a Zenoh router, e.g. tcp/127.0.0.1:7447 (repeatable: failover).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Listen on this endpoint, e.g. tcp/127.0.0.1:7448 (repeatable).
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

/// What the session is on the bus.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// A client of a router with `--connect`, else a peer (in-process, or listening).
    ClientOrPeer,
    /// A router (`coordinator router`).
    Router,
}

impl BusOptions {
    /// True when neither --connect nor --listen was given.
    pub fn is_local(&self) -> bool {
        self.connect.is_empty() && self.listen.is_empty()
    }

    /// These options over `other`: its endpoints unless these name some, its config file unless
    /// this names one, scouting if either allows it.
    pub fn over(&self, other: &BusOptions) -> BusOptions {
        let endpoints_given = !self.is_local();
        BusOptions {
            connect: if endpoints_given { self.connect.clone() } else { other.connect.clone() },
            listen: if endpoints_given { self.listen.clone() } else { other.listen.clone() },
            zenoh_config: self.zenoh_config.clone().or_else(|| other.zenoh_config.clone()),
            scout: self.scout || other.scout,
        }
    }

    /// The Zenoh configuration of a session in `role`: the file's (if any), the mode and endpoints
    /// of these options over it, multicast scouting off unless asked for, and Zenoh's receive limit
    /// set to the protocol's (larger messages are dropped before they are reassembled).
    pub fn zenoh_config(&self, role: Role) -> Result<zenoh::Config> {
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
        match role {
            Role::Router => {
                set(&mut config, "mode", "\"router\"".into())?;
                set(&mut config, "listen/endpoints", json_list(&self.listen))?;
            }
            Role::ClientOrPeer => {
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
            }
        }
        if !self.scout {
            set(&mut config, "scouting/multicast/enabled", "false".into())?;
        }
        set(&mut config, "transport/link/rx/max_message_size", protocol::ZENOH_MAX_MESSAGE_BYTES.to_string())?;
        Ok(config)
    }

    /// Who this process is on a secured router, as the owner part of the run ids it makes: the user
    /// name of `--zenoh-config`'s user/password, else the common name of its client certificate
    /// (mutual TLS), else `open` (no credentials: an open router has no roles). A name that cannot
    /// be an owner is an error naming it.
    pub fn owner(&self) -> Result<String> {
        let Some(path) = &self.zenoh_config else { return Ok("open".into()) };
        let config =
            zenoh::Config::from_file(path).map_err(|e| anyhow::anyhow!("zenoh config {}: {e}", path.display()))?;
        let text = |key: &str| config.get_json(key).ok().and_then(|j| serde_json::from_str::<String>(&j).ok());
        let owner = match (text("transport/auth/usrpwd/user"), text("transport/link/tls/connect_certificate")) {
            (Some(user), _) => user,
            (None, Some(certificate)) => certificate_common_name(std::path::Path::new(&certificate))?,
            (None, None) => return Ok("open".into()),
        };
        anyhow::ensure!(
            protocol::identity::valid_owner(&owner),
            "the credentials of {} name `{}`, which cannot own runs (1 to {} bytes of [A-Za-z0-9_-]); give --owner",
            path.display(),
            protocol::printable(&owner, 40),
            protocol::identity::MAX_OWNER_BYTES
        );
        Ok(owner)
    }

    /// Opens a client or peer session; fails with the endpoints named when no router can be reached.
    pub async fn open(&self) -> Result<zenoh::Session> {
        self.open_with(self.zenoh_config(Role::ClientOrPeer)?).await
    }

    /// The endpoints beyond this host that would be used without any authentication (no
    /// `--zenoh-config`): there anyone who reaches the bus can pose as a run or read its traffic.
    pub fn open_endpoints_beyond_loopback(&self) -> Vec<String> {
        if self.zenoh_config.is_some() {
            return Vec::new();
        }
        self.connect.iter().chain(&self.listen).filter(|e| !is_loopback_endpoint(e)).cloned().collect()
    }

    /// Warns once when [`Self::open_endpoints_beyond_loopback`] names any.
    pub fn warn_if_unauthenticated(&self) {
        let open = self.open_endpoints_beyond_loopback();
        if !open.is_empty() {
            tracing::warn!(
                "{} without --zenoh-config: the bus is unauthenticated, so anyone who reaches it can pose as a run or a worker and read or alter results; use a secured router (README, Security)",
                open.join(", ")
            );
        }
    }

    /// Opens a session, retrying an unreachable router (workers and engines may start before it)
    /// with a backoff from 0.5 s to 5 s and one log line per attempt, until `give_up_after` (then
    /// the last error) or for ever with `None`. A bad configuration is the caller's to refuse
    /// first ([`Self::zenoh_config`]).
    pub async fn open_retrying(
        &self,
        config: zenoh::Config,
        give_up_after: Option<std::time::Duration>,
    ) -> Result<zenoh::Session> {
        let deadline = give_up_after.map(|d| std::time::Instant::now() + d);
        let mut backoff = std::time::Duration::from_millis(500);
        loop {
            match self.open_with(config.clone()).await {
                Ok(session) => return Ok(session),
                Err(e) if deadline.is_none_or(|d| std::time::Instant::now() + backoff < d) => {
                    tracing::warn!("waiting for the router: {e:#}; retrying in {:.1} s", backoff.as_secs_f64());
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(std::time::Duration::from_secs(5));
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Opens a session with a configuration made by [`Self::zenoh_config`].
    pub async fn open_with(&self, config: zenoh::Config) -> Result<zenoh::Session> {
        self.warn_if_unauthenticated();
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

/// The common name of the first certificate in a PEM file.
fn certificate_common_name(path: &std::path::Path) -> Result<String> {
    let bytes =
        std::fs::read(path).with_context(|| format!("cannot read the client certificate {}", path.display()))?;
    let (_, pem) = x509_parser::pem::parse_x509_pem(&bytes)
        .map_err(|e| anyhow::anyhow!("{} is not a PEM certificate: {e}", path.display()))?;
    let certificate = pem.parse_x509().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let name = certificate.subject().iter_common_name().next().and_then(|cn| cn.as_str().ok().map(str::to_string));
    name.ok_or_else(|| anyhow::anyhow!("the certificate {} has no common name", path.display()))
}

/// True for a Zenoh endpoint on this host only: `PROTO/127.x.y.z:PORT`, `PROTO/localhost:PORT`,
/// `PROTO/[::1]:PORT`, or a unix socket.
pub fn is_loopback_endpoint(endpoint: &str) -> bool {
    let Some((protocol, address)) = endpoint.split_once('/') else { return false };
    if protocol.starts_with("unixsock") {
        return true;
    }
    let address = address.split(['?', '#']).next().unwrap_or_default();
    let host = match address.rsplit_once(':') {
        Some((host, _port)) => host,
        None => address,
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Bytes of a Zenoh payload.
pub fn payload_bytes(bytes: &zenoh::bytes::ZBytes) -> std::borrow::Cow<'_, [u8]> {
    bytes.to_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_endpoints_are_told_from_others() {
        for local in
            ["tcp/127.0.0.1:7447", "tcp/127.3.2.1:1", "tcp/localhost:7447", "tcp/[::1]:7447", "unixsock-stream//tmp/z"]
        {
            assert!(is_loopback_endpoint(local), "{local}");
        }
        for open in ["tcp/0.0.0.0:7447", "tcp/10.0.0.5:7447", "tls/router.example:7447", "tcp/[::]:7447", "garbage"] {
            assert!(!is_loopback_endpoint(open), "{open}");
        }
        let options = BusOptions { connect: vec!["tcp/10.0.0.5:7447".into()], ..BusOptions::default() };
        assert_eq!(options.open_endpoints_beyond_loopback(), vec!["tcp/10.0.0.5:7447".to_string()]);
        let secured = BusOptions { zenoh_config: Some("router.json5".into()), ..options };
        assert!(secured.open_endpoints_beyond_loopback().is_empty());
    }
}
