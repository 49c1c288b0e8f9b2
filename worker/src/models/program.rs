//! An external program as a model (DAKOTA's fork interface): one run per candidate, or per part
//! of a batch with `--batch`, each in a fresh work directory holding `params.json`; the program
//! writes `results.json` there. Runs go in parallel up to the threads given. Whatever the program
//! does (fails, hangs, writes garbage) fails only its candidates, each with a short reason; the
//! details (its output's last bytes, the work directory) go to the log, at most one line per kind
//! of fault per 10 s.

use std::io::Read;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use common::log_limit::{Level, LogLimiter};
use common::problems::external::{ExternalSpec, Model, ModelInterface};
use common::problems::{Candidate, Evaluation};

use super::command::ModelCommand;
use super::exchange;
use super::process::{self, Ended, Finished};

/// How a program model runs.
#[derive(Clone, Debug)]
pub struct ProgramSettings {
    /// One run per part of a lease (the lease split over the threads), not per candidate.
    pub batch: bool,
    /// Longest run per candidate (a batch's run: times its candidates).
    pub timeout: Duration,
    pub keep_work_dirs: bool,
    /// Where work directories are made.
    pub work_root: PathBuf,
}

/// An external program registered as a model.
pub struct ProgramModel {
    command: ModelCommand,
    settings: ProgramSettings,
    log: Mutex<LogLimiter>,
    start: Instant,
}

/// Work directories made by this process, for unique names.
static WORK_DIRS: AtomicU64 = AtomicU64::new(0);

/// Why a run failed, for the log's rate limit.
#[derive(Clone, Copy)]
enum Fault {
    Setup,
    Start,
    Status,
    Timeout,
    Results,
}

impl Fault {
    fn key(self) -> &'static str {
        match self {
            Fault::Setup => "model-setup",
            Fault::Start => "model-start",
            Fault::Status => "model-status",
            Fault::Timeout => "model-timeout",
            Fault::Results => "model-results",
        }
    }
}

/// A failed run: its reason (the candidates' result) and what the log shows of it.
struct Failure {
    fault: Fault,
    reason: String,
    output: Option<Finished>,
}

impl Failure {
    fn new(fault: Fault, reason: String) -> Self {
        Self { fault, reason, output: None }
    }
}

impl ProgramModel {
    pub fn new(command: ModelCommand, settings: ProgramSettings) -> Self {
        Self { command, settings, log: Mutex::new(LogLimiter::new(Duration::from_secs(10))), start: Instant::now() }
    }

    /// A fresh, empty work directory.
    fn work_dir(&self) -> Result<PathBuf, Failure> {
        for _ in 0..100 {
            let n = WORK_DIRS.fetch_add(1, Ordering::Relaxed);
            let dir = self.settings.work_root.join(format!("so-{}-{}-{n}", self.command.name, std::process::id()));
            match std::fs::create_dir(&dir) {
                Ok(()) => return Ok(dir),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => {
                    let reason = format!("cannot make a work directory in {}: {e}", self.settings.work_root.display());
                    return Err(Failure::new(Fault::Setup, reason));
                }
            }
        }
        Err(Failure::new(Fault::Setup, "cannot make a fresh work directory".into()))
    }

    /// Runs the program once in `dir` with `params` and `env`, within `timeout`; the bytes of its
    /// `results.json` (at most `limit`).
    fn run_in(
        &self,
        dir: &Path,
        params: &str,
        env: &mut Vec<(String, String)>,
        timeout: Duration,
        limit: u64,
    ) -> Result<Vec<u8>, Failure> {
        let (params_path, results_path) = (dir.join("params.json"), dir.join("results.json"));
        std::fs::write(&params_path, params)
            .map_err(|e| Failure::new(Fault::Setup, format!("cannot write params.json: {e}")))?;
        env.push(("SO_PARAMS".into(), params_path.display().to_string()));
        env.push(("SO_RESULTS".into(), results_path.display().to_string()));
        let job = process::Job {
            program: &self.command.program,
            args: &self.command.args,
            dir,
            env: env.as_slice(),
            timeout,
        };
        let finished = process::run(&job)
            .map_err(|e| Failure::new(Fault::Start, format!("cannot start {}: {e}", self.command.program.display())))?;
        let failed = match &finished.ended {
            Ended::TimedOut => {
                Some((Fault::Timeout, format!("the model ran over {timeout:?} and was killed with its process group")))
            }
            Ended::Exited(status) if !status.success() => Some((
                Fault::Status,
                match (status.code(), status.signal()) {
                    (Some(code), _) => format!("the model exited with status {code}"),
                    (None, Some(signal)) => format!("the model was killed by signal {signal}"),
                    _ => format!("the model ended with {status}"),
                },
            )),
            Ended::Exited(_) => None,
        };
        if let Some((fault, reason)) = failed {
            return Err(Failure { fault, reason, output: Some(finished) });
        }
        read_bounded(&results_path, limit).map_err(|reason| Failure {
            fault: Fault::Results,
            reason,
            output: Some(finished),
        })
    }

    /// Removes a work directory unless asked to keep them; what the log says of it.
    fn done_with(&self, dir: &Path) -> String {
        if self.settings.keep_work_dirs {
            return format!("work dir {} (kept)", dir.display());
        }
        match std::fs::remove_dir_all(dir) {
            Ok(()) => format!("work dir {} (removed)", dir.display()),
            Err(e) => format!("work dir {} (cannot remove: {e})", dir.display()),
        }
    }

    /// Logs a failure (rate-limited per kind) and returns its reason.
    fn report(&self, what: &str, failure: Failure, dir: &str) -> String {
        let mut lines = Vec::new();
        let text = || {
            let mut line = format!("model {}: {what}: {}; {dir}", self.command.name, failure.reason);
            if let Some(out) = &failure.output {
                line.push_str(&format!("; stderr: {}; stdout: {}", out.stderr.text(), out.stdout.text()));
            }
            line
        };
        self.log.lock().expect("model log lock").log(
            self.start.elapsed(),
            Level::Warn,
            failure.fault.key(),
            text,
            &mut lines,
        );
        for line in lines {
            tracing::warn!("{}", line.text);
        }
        failure.reason
    }

    /// One candidate, one run.
    fn evaluate_one(&self, spec: &ExternalSpec, c: &Candidate<'_>) -> Evaluation {
        let what = format!("generation {} index {}", c.generation, c.index);
        let dir = self.work_dir().map_err(|f| self.report(&what, f, "no work dir"))?;
        let mut env = exchange::environment(spec, c);
        let limit = exchange::results_limit(1, false);
        let outcome = self.run_in(&dir, &exchange::params(spec, c), &mut env, self.settings.timeout, limit);
        let place = self.done_with(&dir);
        let text = outcome.map_err(|f| self.report(&what, f, &place))?;
        exchange::results(spec, &text)
            .map_err(|reason| self.report(&what, Failure::new(Fault::Results, reason), &place))
    }

    /// Candidates in one run.
    fn evaluate_batch(&self, spec: &ExternalSpec, part: &[Candidate<'_>]) -> Vec<Evaluation> {
        let what = match (part.first(), part.last()) {
            (Some(a), Some(b)) => format!(
                "batch of {} (generation {} index {} to generation {} index {})",
                part.len(),
                a.generation,
                a.index,
                b.generation,
                b.index
            ),
            _ => return Vec::new(),
        };
        let all = |reason: String| -> Vec<Evaluation> { vec![Err(reason); part.len()] };
        let dir = match self.work_dir() {
            Ok(dir) => dir,
            Err(f) => return all(self.report(&what, f, "no work dir")),
        };
        let mut env = vec![("SO_BATCH".to_string(), part.len().to_string())];
        let timeout = self.settings.timeout.saturating_mul(part.len() as u32);
        let limit = exchange::results_limit(part.len(), true);
        let outcome = self.run_in(&dir, &exchange::batch_params(spec, part), &mut env, timeout, limit);
        let place = self.done_with(&dir);
        match outcome {
            Ok(text) => {
                let results = exchange::batch_results(spec, &text, part.len());
                for (c, r) in part.iter().zip(&results) {
                    if let Err(reason) = r {
                        let what = format!("generation {} index {}", c.generation, c.index);
                        self.report(&what, Failure::new(Fault::Results, reason.clone()), &place);
                    }
                }
                results
            }
            Err(f) => all(self.report(&what, f, &place)),
        }
    }
}

/// A regular file's bytes, refused unread when it is larger than `limit`.
fn read_bounded(path: &Path, limit: u64) -> Result<Vec<u8>, String> {
    let meta = std::fs::metadata(path).map_err(|_| "the model wrote no results.json".to_string())?;
    if !meta.is_file() {
        return Err("results.json is not a regular file".into());
    }
    let over = || format!("results.json is over {limit} bytes (not read)");
    if meta.len() > limit {
        return Err(over());
    }
    let mut bytes = Vec::new();
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read results.json: {e}"))?;
    file.take(limit + 1).read_to_end(&mut bytes).map_err(|e| format!("cannot read results.json: {e}"))?;
    if bytes.len() as u64 > limit {
        return Err(over());
    }
    Ok(bytes)
}

impl Model for ProgramModel {
    fn interface(&self) -> Option<&ModelInterface> {
        None
    }

    fn evaluate(&self, spec: &ExternalSpec, candidates: &[Candidate<'_>], threads: usize) -> Vec<Evaluation> {
        let threads = threads.clamp(1, candidates.len().max(1));
        if self.settings.batch {
            let part = candidates.len().div_ceil(threads).max(1);
            return std::thread::scope(|scope| {
                let runs: Vec<_> = candidates
                    .chunks(part)
                    .map(|p| (p.len(), scope.spawn(move || self.evaluate_batch(spec, p))))
                    .collect();
                runs.into_iter()
                    .flat_map(|(n, run)| {
                        run.join().unwrap_or_else(|_| vec![Err("the model runner panicked".into()); n])
                    })
                    .collect()
            });
        }
        // A pool of `threads` runners taking candidates in turn: a slow candidate holds one thread.
        let next = AtomicUsize::new(0);
        let results: Vec<Mutex<Option<Evaluation>>> = candidates.iter().map(|_| Mutex::new(None)).collect();
        std::thread::scope(|scope| {
            for _ in 0..threads {
                scope.spawn(|| {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(c) = candidates.get(i) else { break };
                        *results[i].lock().expect("result slot") = Some(self.evaluate_one(spec, c));
                    }
                });
            }
        });
        results
            .into_iter()
            .map(|slot| slot.into_inner().ok().flatten().unwrap_or_else(|| Err("the model runner panicked".into())))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::problems::Scores;
    use common::problems::external::ExternalVariable;

    fn spec() -> ExternalSpec {
        ExternalSpec {
            name: "m".into(),
            variables: vec![
                ExternalVariable { name: "a".into(), lower: 0.0, upper: 1.0 },
                ExternalVariable { name: "b".into(), lower: -2.0, upper: 2.0 },
            ],
            objectives: vec!["f1".into(), "f2".into()],
            constraints: vec![],
        }
    }

    fn root(test: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("program-model-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn model(script: &str, batch: bool, work_root: &Path, timeout: Duration) -> ProgramModel {
        let command = ModelCommand { name: "m".into(), program: "sh".into(), args: vec!["-c".into(), script.into()] };
        ProgramModel::new(
            command,
            ProgramSettings { batch, timeout, keep_work_dirs: false, work_root: work_root.into() },
        )
    }

    /// f1 = a, f2 = b from the environment; fails, hangs or lies on chosen `b`.
    const SCRIPT: &str = r#"
case "$SO_VAR_b" in
  -1.5) exit 7 ;;
  -1.25) sleep 30 ;;
  -1.0) echo '{"objectives": {"f1": NaN, "f2": 1}}' > results.json; exit 0 ;;
  -0.5) exit 0 ;;
esac
grep -q '"index"' params.json || exit 9
echo "{\"objectives\": {\"f1\": $SO_VAR_a, \"f2\": $SO_VAR_b}}" > "$SO_RESULTS"
"#;

    #[test]
    fn each_candidate_runs_in_its_own_removed_dir_and_fails_alone() {
        let dir = root("single");
        let m = model(SCRIPT, false, &dir, Duration::from_millis(500));
        let xs: Vec<[f64; 2]> = [0.5, -1.5, 0.25, -1.25, -1.0, -0.5, 1.0].iter().map(|&b| [0.125, b]).collect();
        let candidates: Vec<Candidate<'_>> =
            xs.iter().enumerate().map(|(i, x)| Candidate { generation: 2, index: i as u32, x }).collect();
        let r = m.evaluate(&spec(), &candidates, 3);
        assert_eq!(r[0], Ok(Scores { objectives: vec![0.125, 0.5], constraints: vec![] }));
        assert_eq!(r[1], Err("the model exited with status 7".into()));
        assert!(r[2].is_ok() && r[6].is_ok());
        assert!(r[3].as_ref().unwrap_err().contains("ran over 500ms and was killed"), "{:?}", r[3]);
        assert!(r[4].as_ref().unwrap_err().contains("NaN or Infinity"), "{:?}", r[4]);
        assert_eq!(r[5], Err("the model wrote no results.json".into()));
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "work dirs are removed");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_batch_runs_once_per_part_and_its_results_keep_their_order() {
        let dir = root("batch");
        // Counts its runs in the work root's parent, then echoes a as f1 and index as f2.
        let script = format!(
            r#"echo run >> {runs}
python3 -c '
import json
p = json.load(open("params.json"))
r = [{{"objectives": {{"f1": c["variables"]["a"], "f2": c["index"]}}}} for c in p["candidates"]]
r[-1] = {{"error": "last one"}} if len(r) == 3 else r[-1]
json.dump({{"results": r}}, open("results.json", "w"))'"#,
            runs = dir.join("runs.txt").display()
        );
        let work = dir.join("work");
        std::fs::create_dir_all(&work).unwrap();
        let m = model(&script, true, &work, Duration::from_secs(20));
        let xs: Vec<[f64; 2]> = (0..6).map(|i| [i as f64 / 8.0, 0.0]).collect();
        let candidates: Vec<Candidate<'_>> =
            xs.iter().enumerate().map(|(i, x)| Candidate { generation: 1, index: 10 + i as u32, x }).collect();
        let r = m.evaluate(&spec(), &candidates, 2);
        assert_eq!(std::fs::read_to_string(dir.join("runs.txt")).unwrap().lines().count(), 2, "one run per part");
        for (i, result) in r.iter().enumerate() {
            if i % 3 == 2 {
                assert_eq!(result, &Err("the model: last one".into()));
            } else {
                assert_eq!(
                    result,
                    &Ok(Scores { objectives: vec![i as f64 / 8.0, 10.0 + i as f64], constraints: vec![] })
                );
            }
        }
        assert_eq!(std::fs::read_dir(&work).unwrap().count(), 0);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_results_file_over_the_limit_is_refused_unread_and_kept_dirs_stay() {
        let dir = root("big");
        let mut m = model("head -c 2000000 /dev/zero > results.json", false, &dir, Duration::from_secs(20));
        m.settings.keep_work_dirs = true;
        let x = [0.5, 0.5];
        let r = m.evaluate(&spec(), &[Candidate { generation: 1, index: 0, x: &x }], 1);
        assert_eq!(r[0], Err("results.json is over 1048576 bytes (not read)".into()));
        let kept: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
        assert_eq!(kept.len(), 1);
        assert!(kept[0].path().join("params.json").is_file());
        std::fs::remove_dir_all(&dir).ok();
    }
}
