//! `coordinator bench --part hostile`: what each attack of `coordinator::hostile` costs an honest
//! run, behind a real router (zenohd 1.10.2 from `$ZENOHD` or /var/tmp/zenohd, else this binary's
//! built-in router, named in the output). The run is ZDT1, population 20 x 10 generations, seed
//! 19, with one honest worker process; each line gives its wall time from the worker's start to
//! the coordinator's end against the honest run's, the coordinator's and the worker's peak memory,
//! and whether the front is the honest run's, bit for bit. Not part of `all` (about a minute).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::AtomicU64;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

use common::problems::{Benchmark, ProblemSpec};
use coordinator::hostile;

const RUN: &[&str] =
    &["--problem", "zdt1", "--pop", "20", "--generations", "10", "--seed", "19", "--no-plots", "--quiet"];

/// Child processes killed however the bench ends.
struct Procs(Vec<Child>);

impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Peak resident memory of a live process (VmHWM), bytes.
fn peak_rss(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kb: u64 = status.lines().find(|l| l.starts_with("VmHWM:"))?.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn zenohd() -> Option<PathBuf> {
    std::env::var_os("ZENOHD").map(PathBuf::from).or_else(|| {
        let cached = PathBuf::from("/var/tmp/zenohd/bin/zenohd");
        cached.exists().then_some(cached)
    })
}

fn spawn(program: &Path, args: &[&str]) -> Result<Child> {
    Command::new(program)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .with_context(|| format!("cannot start {}", program.display()))
}

fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// The attacks measured, by name.
#[derive(Clone, Copy, PartialEq)]
enum Attack {
    None,
    Absorbers(usize),
    Flood(usize),
    Held(usize, usize),
    WorkingFakeRuns(usize),
    HeavyFakeRuns(usize),
}

impl Attack {
    fn describe(self) -> String {
        match self {
            Attack::None => "honest run".into(),
            Attack::Absorbers(n) => format!("{n} absorbing identities"),
            Attack::Flood(n) => format!("{n} flooding pullers"),
            Attack::Held(n, b) => format!("{n} held pulls of {} kB", b / 1000),
            Attack::WorkingFakeRuns(n) => format!("{n} fake runs handing out work"),
            Attack::HeavyFakeRuns(n) => format!("{n} fake runs with a heavy problem"),
        }
    }
}

/// One measured run: wall time, coordinator and worker peak memory, the front's bytes.
struct Measured {
    seconds: f64,
    coordinator_peak: u64,
    worker_peak: u64,
    front: Vec<u8>,
}

fn measure(attack: Attack, dir: &Path) -> Result<Measured> {
    let me = std::env::current_exe()?;
    let port = free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut procs = Procs(Vec::new());
    procs.0.push(match zenohd() {
        Some(z) => spawn(
            &z,
            &[
                "--no-multicast-scouting",
                "--cfg",
                &format!("listen/endpoints:[\"{endpoint}\"]"),
                "--cfg",
                "plugins_loading/enabled:false",
            ],
        )?,
        None => spawn(&me, &["router", "--listen", &endpoint])?,
    });
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if Instant::now() > deadline {
            bail!("the router did not listen on {endpoint}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let session = runtime.block_on(async {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", "\"client\"").map_err(|e| anyhow::anyhow!("{e}"))?;
        c.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]")).map_err(|e| anyhow::anyhow!("{e}"))?;
        c.insert_json5("scouting/multicast/enabled", "false").map_err(|e| anyhow::anyhow!("{e}"))?;
        zenoh::open(c).await.map_err(|e| anyhow::anyhow!("{e}"))
    })?;
    // Fake runs are on the bus before the real one, as the worker is.
    let mut kept = Vec::new();
    let mut fakes = Vec::new();
    runtime.block_on(async {
        let zdt1 = ProblemSpec::Benchmark(Benchmark::Zdt1);
        let (count, heavy) = match attack {
            Attack::WorkingFakeRuns(n) => (n, false),
            Attack::HeavyFakeRuns(n) => (n, true),
            _ => (0, false),
        };
        for _ in 0..count {
            let (problem, answers) = if heavy {
                (hostile::heavy_problem(), None)
            } else {
                (zdt1.clone(), Some(hostile::endless_work(vec![0.5; 30])))
            };
            let (run, a) = hostile::fake_run(&session, problem, answers).await;
            fakes.push(run);
            kept.push(a);
        }
    });
    let out = dir.join("out");
    let mut args = vec!["run", "--connect", &endpoint, "--out", out.to_str().context("a UTF-8 path")?];
    args.extend(RUN);
    procs.0.push(spawn(&me, &args)?);
    let coordinator_pid = procs.0[1].id();
    let run = runtime.block_on(async {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            if let Some(run) = hostile::runs(&session).await.into_iter().find(|r| !fakes.contains(r)) {
                return Ok(run);
            }
            if Instant::now() > deadline {
                bail!("the coordinator's run never appeared");
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })?;
    let digest = runtime.block_on(hostile::digest_of(&session, &run)).context("the run's meta")?;
    runtime.block_on(async {
        match attack {
            Attack::Absorbers(n) => {
                kept.push(hostile::absorbers(&session, &run, digest, n, Arc::new(AtomicU64::new(0))).await)
            }
            Attack::Flood(n) => kept.push(hostile::flood(&session, &run, digest, n).await),
            Attack::Held(n, bytes) => kept.push(hostile::held_pulls(&session, &run, digest, n, bytes).await),
            _ => {}
        }
    });
    let worker_binary = me.with_file_name("worker");
    let started = Instant::now();
    procs.0.push(spawn(&worker_binary, &["--connect", &endpoint, "--threads", "1", "--name", "honest"])?);
    let worker_pid = procs.0[2].id();
    let (mut coordinator_peak, mut worker_peak) = (0, 0);
    let deadline = Instant::now() + Duration::from_secs(300);
    loop {
        coordinator_peak = coordinator_peak.max(peak_rss(coordinator_pid).unwrap_or(0));
        worker_peak = worker_peak.max(peak_rss(worker_pid).unwrap_or(0));
        if let Some(status) = procs.0[1].try_wait()? {
            if !status.success() {
                bail!("{}: the coordinator failed ({status})", attack.describe());
            }
            break;
        }
        if Instant::now() > deadline {
            bail!("{}: the run did not end within 300 s", attack.describe());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let seconds = started.elapsed().as_secs_f64();
    drop(kept);
    let front = std::fs::read(out.join("front.csv")).context("front.csv")?;
    Ok(Measured { seconds, coordinator_peak, worker_peak, front })
}

pub(super) fn bench_hostile() -> Result<()> {
    let dir = std::env::temp_dir().join(format!("suspension-bench-hostile-{}", std::process::id()));
    let router = match zenohd() {
        Some(z) => format!("zenohd at {}", z.display()),
        None => "the built-in router (no zenohd installed)".into(),
    };
    println!("## Attacks against an honest run (ZDT1, 20 x 10, one worker; router: {router})");
    println!();
    println!("| attack | wall time | slowdown | coordinator peak | worker peak | front |");
    println!("|---|---|---|---|---|---|");
    let attacks = [
        Attack::None,
        Attack::Absorbers(10),
        Attack::Flood(200),
        Attack::Held(1000, 250_000),
        Attack::WorkingFakeRuns(4),
        Attack::HeavyFakeRuns(1),
        Attack::HeavyFakeRuns(16),
    ];
    let mut honest: Option<Measured> = None;
    for (i, attack) in attacks.into_iter().enumerate() {
        let run_dir = dir.join(format!("{i}"));
        std::fs::create_dir_all(&run_dir)?;
        let m = measure(attack, &run_dir)?;
        let base = honest.as_ref().map_or(m.seconds, |h| h.seconds);
        let same = honest.as_ref().is_none_or(|h| h.front == m.front);
        println!(
            "| {} | {:.2} s | {:.1}x | {:.1} MB | {:.1} MB | {} |",
            attack.describe(),
            m.seconds,
            m.seconds / base.max(1e-3),
            m.coordinator_peak as f64 / 1e6,
            m.worker_peak as f64 / 1e6,
            if same { "identical" } else { "DIFFERS" }
        );
        if attack == Attack::None {
            honest = Some(m);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
