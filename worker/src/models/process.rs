//! Running one program to its end or its deadline: in its own process group (so that a timeout
//! kills whatever it started, and so does its end: nothing it left behind keeps running), stdin
//! closed, stdout and stderr drained and only their last bytes kept. The leader is reaped only
//! after its group was killed, so the group's id cannot have been reused by then.

use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The last bytes of an output stream, and how many there were.
#[derive(Clone, Debug, Default)]
pub struct Tail {
    kept: Vec<u8>,
    pub total: u64,
}

/// Bytes of each stream kept for the log.
pub const TAIL_BYTES: usize = 4096;

impl Tail {
    fn push(&mut self, bytes: &[u8]) {
        self.total += bytes.len() as u64;
        self.kept.extend_from_slice(bytes);
        if self.kept.len() > 2 * TAIL_BYTES {
            self.kept.drain(..self.kept.len() - TAIL_BYTES);
        }
    }

    /// The kept text, at most [`TAIL_BYTES`], control characters escaped.
    pub fn text(&self) -> String {
        let start = self.kept.len().saturating_sub(TAIL_BYTES);
        let text = String::from_utf8_lossy(&self.kept[start..]);
        let cut = if self.total > TAIL_BYTES as u64 {
            format!("[last {TAIL_BYTES} of {} bytes] ", self.total)
        } else {
            String::new()
        };
        cut + &protocol::printable(text.trim_end(), TAIL_BYTES)
    }
}

/// How a run ended.
#[derive(Debug)]
pub enum Ended {
    Exited(ExitStatus),
    /// Killed with its process group at its deadline.
    TimedOut,
}

/// A finished run: how it ended and the tails of its output.
#[derive(Debug)]
pub struct Finished {
    pub ended: Ended,
    pub stdout: Tail,
    pub stderr: Tail,
}

/// What to run.
pub struct Job<'a> {
    pub program: &'a Path,
    pub args: &'a [String],
    pub dir: &'a Path,
    pub env: &'a [(String, String)],
    pub timeout: Duration,
}

/// How long output is drained after the group was killed (a process that left the group with
/// `setsid` may hold the pipes; it is not waited for).
const DRAIN_GRACE: Duration = Duration::from_secs(1);

/// Drains `stream` into a shared tail on a thread of its own; the receiver hears when it is done.
fn drain(mut stream: impl Read + Send + 'static) -> (Arc<Mutex<Tail>>, mpsc::Receiver<()>) {
    let tail = Arc::new(Mutex::new(Tail::default()));
    let (done, finished) = mpsc::channel();
    let shared = tail.clone();
    std::thread::spawn(move || {
        let mut buffer = [0u8; 16 << 10];
        while let Ok(n @ 1..) = stream.read(&mut buffer) {
            shared.lock().expect("tail lock").push(&buffer[..n]);
        }
        let _ = done.send(());
    });
    (tail, finished)
}

/// Waits until process `pid` has exited, without reaping it.
fn wait_exited(pid: libc::pid_t) {
    loop {
        // SAFETY: waitid only writes the siginfo it is given; WNOWAIT leaves the child waitable.
        let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
        let r = unsafe { libc::waitid(libc::P_PID, pid as libc::id_t, &mut info, libc::WEXITED | libc::WNOWAIT) };
        if r == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::EINTR) {
            return;
        }
    }
}

/// Runs `job` to its end or its deadline.
pub fn run(job: &Job<'_>) -> std::io::Result<Finished> {
    let mut child = Command::new(job.program)
        .args(job.args)
        .current_dir(job.dir)
        .envs(job.env.iter().map(|(k, v)| (k, v)))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()?;
    let pid = child.id() as libc::pid_t;
    let (stdout, stdout_done) = drain(child.stdout.take().expect("piped stdout"));
    let (stderr, stderr_done) = drain(child.stderr.take().expect("piped stderr"));
    let (exited, exit) = mpsc::channel();
    std::thread::spawn(move || {
        wait_exited(pid);
        let _ = exited.send(());
    });
    let timed_out = exit.recv_timeout(job.timeout).is_err();
    // The leader is not reaped yet, so `-pid` is still its group: kill what it started (or, on a
    // timeout, all of it).
    // SAFETY: kill has no memory effects.
    unsafe { libc::kill(-pid, libc::SIGKILL) };
    if timed_out {
        let _ = exit.recv();
    }
    let status = child.wait()?;
    for done in [&stdout_done, &stderr_done] {
        let _ = done.recv_timeout(DRAIN_GRACE);
    }
    let take = |tail: &Arc<Mutex<Tail>>| tail.lock().expect("tail lock").clone();
    let ended = if timed_out { Ended::TimedOut } else { Ended::Exited(status) };
    Ok(Finished { ended, stdout: take(&stdout), stderr: take(&stderr) })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str, timeout: Duration) -> Finished {
        let args = ["-c".to_string(), script.to_string()];
        let dir = std::env::temp_dir();
        run(&Job { program: Path::new("sh"), args: &args, dir: &dir, env: &[], timeout }).expect("sh starts")
    }

    #[test]
    fn a_program_ends_with_its_status_and_its_output_tails() {
        let f = sh("echo out; echo err >&2; exit 3", Duration::from_secs(10));
        assert!(matches!(f.ended, Ended::Exited(s) if s.code() == Some(3)));
        assert_eq!((f.stdout.text(), f.stderr.text()), ("out".to_string(), "err".to_string()));
        let f = sh("head -c 3000000 /dev/zero | tr '\\0' x; printf END", Duration::from_secs(20));
        assert_eq!(f.stdout.total, 3_000_003);
        let text = f.stdout.text();
        assert!(
            text.starts_with("[last 4096 of 3000003 bytes]") && text.ends_with("xEND") && text.len() < 4200,
            "{}",
            text.len()
        );
    }

    #[test]
    fn a_hung_program_is_killed_with_everything_it_started() {
        let marker = std::env::temp_dir().join(format!("process-group-{}", std::process::id()));
        let script = format!("(sleep 2; touch {}) & sleep 60", marker.display());
        let f = sh(&script, Duration::from_millis(300));
        assert!(matches!(f.ended, Ended::TimedOut));
        std::thread::sleep(Duration::from_secs(3));
        assert!(!marker.exists(), "the background child outlived its group's kill");
        // A program that exits leaves nothing running either.
        let f = sh(&format!("(sleep 2; touch {}) & exit 0", marker.display()), Duration::from_secs(10));
        assert!(matches!(f.ended, Ended::Exited(s) if s.success()));
        std::thread::sleep(Duration::from_secs(3));
        assert!(!marker.exists(), "a child left behind by a finished program kept running");
    }

    #[test]
    fn a_missing_program_is_an_error_to_report() {
        let dir = std::env::temp_dir();
        let job = Job {
            program: Path::new("/nonexistent/model"),
            args: &[],
            dir: &dir,
            env: &[],
            timeout: Duration::from_secs(1),
        };
        assert_eq!(run(&job).unwrap_err().kind(), std::io::ErrorKind::NotFound);
    }
}
