//! Log output of both binaries: plain lines on stderr, `RUST_LOG` to change what is shown.

/// Installs the log output at `info`.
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
