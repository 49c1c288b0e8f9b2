//! The key space: one namespace per run, so runs sharing a router never mix.

/// Root of every key this project uses.
pub const ROOT: &str = "suspension-opt";

/// Liveliness token of a run's coordinator; its presence announces the run.
pub fn coordinator(run: &str) -> String {
    format!("{ROOT}/{run}/coordinator")
}

/// Matches the coordinator token of every run.
pub fn all_coordinators() -> String {
    format!("{ROOT}/*/coordinator")
}

/// The run id in a coordinator token's key, if it is one.
pub fn run_of_coordinator(key: &str) -> Option<&str> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let run = rest.strip_suffix("/coordinator")?;
    crate::valid_run_id(run).then_some(run)
}

/// Queryable (coordinator) that hands out work and takes results.
pub fn pull(run: &str) -> String {
    format!("{ROOT}/{run}/pull")
}

/// Queryable (coordinator) with the run's problem.
pub fn meta(run: &str) -> String {
    format!("{ROOT}/{run}/meta")
}

/// Liveliness token of one worker incarnation serving a run.
pub fn worker(run: &str, worker: &str) -> String {
    format!("{ROOT}/{run}/worker/{worker}")
}

/// Matches every worker token of a run.
pub fn all_workers(run: &str) -> String {
    format!("{ROOT}/{run}/worker/*")
}

/// The worker id in a worker token's key.
pub fn worker_of(key: &str) -> Option<&str> {
    key.rsplit_once("/worker/").map(|(_, w)| w)
}

/// Where the coordinator publishes the run's progress as JSON.
pub fn status(run: &str) -> String {
    format!("{ROOT}/{run}/status")
}

/// Where the coordinator publishes the run's current front as JSON (at most once a second,
/// when it changed), and answers queries with the latest one.
pub fn front(run: &str) -> String {
    format!("{ROOT}/{run}/front")
}

/// Matches the key `leaf` (`status`, `front`) of every run.
pub fn of_every_run(leaf: &str) -> String {
    format!("{ROOT}/*/{leaf}")
}

/// The run id and the leaf of a key `ROOT/RUN/LEAF`, if the run id is valid.
pub fn run_and_leaf(key: &str) -> Option<(&str, &str)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let (run, leaf) = rest.split_once('/')?;
    crate::valid_run_id(run).then_some((run, leaf))
}
