//! The worker's queries on the bus: the runs announced, a signed pull and its answer, a
//! coordinator's token. A pull goes to every queryable on the run's key and the first answer
//! signed by the run's key for this very pull is taken, so someone else declaring that key can
//! neither answer for the run nor silence it; what does not verify is counted and ignored.

use std::time::Duration;

use zenoh::query::{ConsolidationMode, QueryTarget};

use protocol::identity::Identity;
use protocol::{Answer, Pull, keys};
use serving::NoAnswer;

use crate::session;

/// The run ids announced on the bus (their coordinators' liveliness tokens).
pub(crate) async fn find_runs(session: &zenoh::Session) -> Vec<String> {
    let Ok(replies) = session.liveliness().get(keys::all_coordinators()).timeout(Duration::from_secs(2)).await else {
        return vec![];
    };
    let mut runs = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result()
            && let Some(run) = keys::run_of_coordinator(sample.key_expr().as_str())
        {
            runs.push(run.to_string());
        }
    }
    runs
}

/// Is the run's coordinator token still on the bus?
pub(crate) async fn coordinator_alive(session: &zenoh::Session, run: &str) -> bool {
    match session.liveliness().get(keys::coordinator(run)).timeout(Duration::from_secs(1)).await {
        Ok(replies) => {
            let mut alive = false;
            while let Ok(reply) = replies.recv_async().await {
                alive |= reply.result().is_ok();
            }
            alive
        }
        Err(_) => false,
    }
}

/// What went wrong on the way, to be logged (rate-limited) by the caller: (reason, text).
pub(crate) type Warning = (&'static str, String);

/// Sends one pull, signed by `identity`, and waits for its answer: the first reply that opens
/// for this pull of this run. Replies that do not are counted in the warnings.
pub(crate) async fn pull(
    session: &zenoh::Session,
    identity: &Identity,
    pull: &Pull,
    timeout: Duration,
) -> (Result<Answer, NoAnswer>, Vec<Warning>) {
    let bytes = protocol::encode(&protocol::pull_message(identity, pull));
    let get = session
        .get(keys::pull(&pull.run))
        .payload(bytes)
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(timeout);
    let mut warnings = Vec::new();
    let Ok(replies) = get.await else { return (Err(NoAnswer::Nothing), warnings) };
    let mut timed_out = false;
    while let Ok(reply) = replies.recv_async().await {
        match reply.result() {
            Ok(sample) => {
                match protocol::open_answer(
                    &pull.run,
                    &pull.worker,
                    pull.counter,
                    &session::payload_bytes(sample.payload()),
                ) {
                    Ok(answer) => return (Ok(answer), warnings),
                    Err(e) => warnings.push(("forged-answer", format!("an answer to a pull that does not open: {e}"))),
                }
            }
            Err(e) => {
                let text = String::from_utf8_lossy(&session::payload_bytes(e.payload())).to_string();
                if text == "Timeout" {
                    timed_out = true;
                } else {
                    // Unsigned: anyone may send it; it decides nothing.
                    warnings.push(("unsigned-error", format!("pull failed: {}", protocol::printable(&text, 200))));
                }
            }
        }
    }
    (Err(if timed_out { NoAnswer::Timeout } else { NoAnswer::Nothing }), warnings)
}
