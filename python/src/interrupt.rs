//! Waiting for a thread of ours with the GIL released while answering Ctrl-C: what `optimize` (the
//! study's thread) and `serve` (the worker's thread) share. The first Ctrl-C asks the thread to
//! stop and the wait goes on until it says it is done; a second raises `KeyboardInterrupt` at once
//! (the thread is left to end on its own).

use std::sync::Mutex;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::Duration;

use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError};
use pyo3::prelude::*;

/// How often the waiting thread looks at Python's signals: Ctrl-C is answered within this.
pub const POLL: Duration = Duration::from_millis(100);

/// What the caller makes of a message from its thread.
pub enum Step<R> {
    /// Wait on.
    Wait,
    /// The thread is done: this is what the wait returns.
    Done(R),
}

/// Waits for `messages` from the thread called `what`, handing each to `handle` (with the GIL)
/// until it returns [`Step::Done`]; Python's signals are checked at least every [`POLL`]. On the
/// first Ctrl-C (or a `KeyboardInterrupt` that `handle` returns: raised in a callback) `stop` is
/// called and the wait goes on; on a second, or any other exception from a signal handler, the
/// exception is raised at once. Returns what the thread ended with and whether Ctrl-C was pressed.
pub fn wait<M: Send, R>(
    py: Python<'_>,
    what: &str,
    messages: Receiver<M>,
    mut handle: impl FnMut(M) -> PyResult<Step<R>>,
    mut stop: impl FnMut() -> PyResult<()>,
) -> PyResult<(R, bool)> {
    // In a mutex: the receiver is not Sync, and the wait runs on this thread with the GIL released.
    let messages = Mutex::new(messages);
    let mut interrupted = false;
    loop {
        let mut signal = None;
        match py.detach(|| messages.lock().unwrap_or_else(|p| p.into_inner()).recv_timeout(POLL)) {
            Ok(message) => match handle(message) {
                Ok(Step::Done(end)) => return Ok((end, interrupted)),
                Ok(Step::Wait) => {}
                // Ctrl-C seen by Python while it ran a callback: handled below.
                Err(e) if e.is_instance_of::<PyKeyboardInterrupt>(py) => signal = Some(e),
                Err(e) => return Err(e),
            },
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                return Err(PyRuntimeError::new_err(format!("{what}'s thread ended without a word")));
            }
        }
        if let Some(e) = signal.or_else(|| py.check_signals().err()) {
            if !e.is_instance_of::<PyKeyboardInterrupt>(py) || interrupted {
                return Err(e);
            }
            interrupted = true;
            stop()?;
        }
    }
}
