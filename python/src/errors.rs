//! How Rust errors and panics reach Python: bad input is a `ValueError` (its message names the
//! variable, road, kind or bound, as the CLI's does), a failure while running is a `RuntimeError`,
//! and a panic is caught here and raised as a `RuntimeError`, never PyO3's `PanicException`.

use std::panic::{AssertUnwindSafe, catch_unwind};

use pyo3::PyErr;
use pyo3::exceptions::{PyRuntimeError, PyValueError};

/// Bad input: the message says which value and why.
pub fn value_error(error: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(error.to_string())
}

/// `anyhow`'s chain of contexts as one line, as the CLI prints it.
pub fn bad_input(error: anyhow::Error) -> PyErr {
    PyValueError::new_err(format!("{error:#}"))
}

/// A failure while running (a router unreachable, a file that cannot be written).
pub fn failure(error: anyhow::Error) -> PyErr {
    PyRuntimeError::new_err(format!("{error:#}"))
}

/// Runs `body`, turning a panic into a `RuntimeError` that carries the panic's message.
pub fn no_panic<T>(what: &str, body: impl FnOnce() -> pyo3::PyResult<T>) -> pyo3::PyResult<T> {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(result) => result,
        Err(payload) => Err(PyRuntimeError::new_err(format!("{what}: internal error: {}", panic_message(&*payload)))),
    }
}

/// The text of a panic's payload (`panic!` gives a `&str` or a `String`).
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".to_string()
    }
}
