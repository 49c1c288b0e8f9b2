//! Helpers for the end-to-end tests: the built binaries, child processes with their logs, free
//! loopback ports, a real zenohd 1.10.2 (installed once per machine if missing, cached). Every
//! wait has a deadline; a child is killed when its handle is dropped.

#[path = "browser.rs"]
pub mod browser;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Path of a workspace binary built in the same profile as the running test.
pub fn binary(name: &str) -> PathBuf {
    let mut dir = std::env::current_exe().expect("test executable path");
    dir.pop();
    if dir.ends_with("deps") {
        dir.pop();
    }
    let path = dir.join(name);
    assert!(path.exists(), "{} is not built; run the tests with `cargo test --workspace`", path.display());
    path
}

/// A fresh directory for one test's files.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// A loopback TCP port nobody listens on right now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("addr").port()
}

/// A child process whose stderr goes to a log file.
pub struct Proc {
    pub name: String,
    child: Child,
    pub log: PathBuf,
}

impl Proc {
    pub fn spawn(binary_name: &str, args: &[&str], dir: &Path, name: &str) -> Proc {
        Self::spawn_path(&binary(binary_name), args, dir, name)
    }

    /// As [`Proc::spawn`], with more environment variables.
    pub fn spawn_with_env(binary_name: &str, args: &[&str], env: &[(&str, &str)], dir: &Path, name: &str) -> Proc {
        Self::spawn_path_with_env(&binary(binary_name), args, env, dir, name)
    }

    /// As [`Proc::spawn`], for any executable.
    pub fn spawn_path(program: &Path, args: &[&str], dir: &Path, name: &str) -> Proc {
        Self::spawn_path_with_env(program, args, &[], dir, name)
    }

    fn spawn_path_with_env(program: &Path, args: &[&str], env: &[(&str, &str)], dir: &Path, name: &str) -> Proc {
        let log = dir.join(format!("{name}.log"));
        let file = std::fs::File::create(&log).expect("log file");
        let binary_name = program.display().to_string();
        let child = Command::new(program)
            .args(args)
            .envs(env.iter().copied())
            .env("RUST_LOG", "info,zenoh=error,worker=debug")
            .stdout(Stdio::null())
            .stderr(file)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {binary_name}: {e}"));
        Proc { name: name.to_string(), child, log }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Waits until the log contains `needle` `count` times.
    pub fn wait_for_log_n(&self, needle: &str, count: usize, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        while self.log_text().matches(needle).count() < count {
            assert!(
                Instant::now() < deadline,
                "{}: no `{needle}` (x{count}) within {timeout:?}; log:\n{}",
                self.name,
                self.log_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn wait_for_log(&self, needle: &str, timeout: Duration) {
        self.wait_for_log_n(needle, 1, timeout)
    }

    pub fn signal(&self, signal: &str) {
        let status =
            Command::new("kill").arg(format!("-{signal}")).arg(self.pid().to_string()).status().expect("kill runs");
        assert!(status.success(), "kill -{signal} {}", self.pid());
    }

    /// Waits for the process to exit; its exit code.
    pub fn wait(&mut self, timeout: Duration) -> Option<i32> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return status.code();
            }
            assert!(
                Instant::now() < deadline,
                "{} did not exit within {timeout:?}; log:\n{}",
                self.name,
                self.log_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn is_running(&mut self) -> bool {
        self.child.try_wait().expect("try_wait").is_none()
    }

    /// Peak resident memory of the process so far (VmHWM), bytes; None once it has exited.
    pub fn peak_rss(&self) -> Option<u64> {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.pid())).ok()?;
        let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
        let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb * 1024)
    }

    /// Waits for the process to exit while sampling its peak memory; (exit code, peak bytes).
    pub fn wait_sampling_memory(&mut self, timeout: Duration) -> (Option<i32>, u64) {
        let deadline = Instant::now() + timeout;
        let mut peak = 0;
        loop {
            if let Some(p) = self.peak_rss() {
                peak = peak.max(p);
            }
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return (status.code(), peak);
            }
            assert!(Instant::now() < deadline, "{} did not exit within {timeout:?}", self.name);
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A router on a loopback port (the coordinator's built-in router: a router-mode Zenoh session).
pub fn router(port: u16, dir: &Path, name: &str) -> Proc {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let p = Proc::spawn("coordinator", &["router", "--listen", &endpoint], dir, name);
    p.wait_for_log("router listening", Duration::from_secs(20));
    p
}

/// Owned arguments as the `&str`s `Proc::spawn` and `direct_front` take.
pub fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

pub fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// Reads a run's front.json.
pub fn front_json(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("front.json")).expect("front.json");
    serde_json::from_str(&text).expect("front.json parses")
}

pub fn front_csv(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("front.csv")).expect("front.csv")
}

/// Runs `coordinator run --direct` with `args` into `out`, to compare against.
pub fn direct_front(args: &[&str], out: &Path) -> String {
    let mut all = vec!["run", "--direct", "--quiet", "--out", out.to_str().unwrap()];
    all.extend(args);
    let status = Command::new(binary("coordinator")).args(&all).status().expect("coordinator runs");
    assert!(status.success(), "direct run failed");
    front_csv(out)
}

/// zenohd 1.10.2, if it is to be used: `$ZENOHD`, else this machine's cached install
/// (`deploy/zenoh/install-zenohd.sh`, cargo install --locked), made first when
/// `SUSPENSION_REQUIRE_ZENOHD` is set (`.ci/run` sets it, after installing it). Without either,
/// None: a first `cargo test` on a fresh machine does not wait ~10 minutes for the install, and
/// the tests use the built-in router instead (the same Zenoh 1.10.2 router, as `coordinator
/// router`), saying so once.
pub fn zenohd_binary() -> Option<PathBuf> {
    static PATH: std::sync::OnceLock<Option<PathBuf>> = std::sync::OnceLock::new();
    PATH.get_or_init(|| {
        if let Some(p) = std::env::var_os("ZENOHD") {
            return Some(PathBuf::from(p));
        }
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/zenoh/install-zenohd.sh");
        let required = std::env::var_os("SUSPENSION_REQUIRE_ZENOHD").is_some();
        let out = Command::new("bash")
            .arg(script)
            .env("ZENOHD_INSTALL", if required { "yes" } else { "no" })
            .stderr(Stdio::inherit())
            .output()
            .expect("bash runs");
        if out.status.success() {
            return Some(PathBuf::from(String::from_utf8(out.stdout).expect("a path").trim()));
        }
        assert!(!required, "installing zenohd 1.10.2 failed");
        eprintln!(
            "zenohd 1.10.2 is not installed here: these tests use the built-in router (coordinator router); \
             deploy/zenoh/install-zenohd.sh installs zenohd (~10 minutes), and .ci/run uses it"
        );
        None
    })
    .clone()
}

/// A router on a loopback endpoint, with an optional configuration file: zenohd 1.10.2 where
/// [`zenohd_binary`] has one, else the built-in router; ready when its port accepts connections.
pub fn zenohd(endpoint: &str, config: Option<&Path>, dir: &Path, name: &str) -> Proc {
    let p = match zenohd_binary() {
        Some(binary) => {
            let listen = format!("listen/endpoints:[\"{endpoint}\"]");
            let mut args: Vec<String> = vec!["--no-multicast-scouting".into(), "--cfg".into(), listen];
            if let Some(c) = config {
                args.extend(["-c".into(), c.display().to_string()]);
            } else {
                args.extend(["--cfg".into(), "plugins_loading/enabled:false".into()]);
            }
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            Proc::spawn_path(&binary, &args, dir, name)
        }
        None => {
            let mut args = vec!["router".to_string(), "--listen".into(), endpoint.into()];
            if let Some(c) = config {
                args.extend(["--zenoh-config".into(), c.display().to_string()]);
            }
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            Proc::spawn("coordinator", &args, dir, name)
        }
    };
    let port: u16 = endpoint.rsplit(':').next().and_then(|p| p.parse().ok()).expect("endpoint with a port");
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "the router did not listen on {endpoint}; log:\n{}", p.log_text());
        std::thread::sleep(Duration::from_millis(20));
    }
    p
}

/// A shipped file of `deploy/`, with `/run/secrets/` (where containers mount their secrets)
/// pointing into `secrets` instead, written into `dir`; its path.
pub fn shipped_config(name: &str, secrets: &Path, dir: &Path) -> PathBuf {
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/zenoh").join(name);
    let text = std::fs::read_to_string(&source).unwrap_or_else(|e| panic!("{}: {e}", source.display()));
    let path = dir.join(name);
    std::fs::write(&path, text.replace("/run/secrets/", &format!("{}/", secrets.display()))).expect("config");
    path
}
