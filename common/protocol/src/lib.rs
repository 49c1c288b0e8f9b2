//! The wire protocol between coordinator and workers: messages, the key space, and the one
//! encode/decode pair (bincode 2 over serde, with a size limit).
//!
//! Work is pulled, not pushed (Zenoh does not balance queries): a worker sends a [`PullRequest`]
//! to the run's `pull` queryable, carrying the results of its previous lease; the reply (a
//! [`LeaseReply`], [`WaitReply`] or [`DoneReply`]) acknowledges those results. Every message starts
//! with a magic number and the protocol version, checked before the body is decoded.

use serde::{Deserialize, Serialize};

pub mod identity;

use common::problems::{Evaluation, ProblemSpec};

/// Marks our messages ("SUSP"); bytes that do not start with it are not ours.
pub const MAGIC: u32 = 0x5355_5350;
/// Bumped on any incompatible change of a message (2: random 128-bit lease ids, bounded fields).
pub const PROTOCOL_VERSION: u32 = 3;
/// No message is decoded from more bytes than this; Zenoh's own receive limit is set just above
/// it on both ends ([`ZENOH_MAX_MESSAGE_BYTES`]), so larger messages are dropped before they are
/// reassembled.
pub const MAX_MESSAGE_BYTES: usize = 256 << 10;
/// Zenoh's reassembly limit (`transport/link/rx/max_message_size`): the protocol's limit plus room
/// for Zenoh's own framing (key expression, attachments).
pub const ZENOH_MAX_MESSAGE_BYTES: usize = MAX_MESSAGE_BYTES + (16 << 10);

/// Bounds on what one message may carry. Anything beyond them is refused, never trusted.
pub mod limits {
    /// Longest worker name, bytes (names are `[A-Za-z0-9._-]`).
    pub const MAX_NAME_BYTES: usize = 64;
    /// Most candidates in one lease.
    pub const MAX_LEASE_ITEMS: usize = 1024;
    /// Longest failure reason a worker may report, bytes (longer ones are cut).
    pub const MAX_REASON_BYTES: usize = 200;
    /// Most evaluation threads a worker may claim.
    pub const MAX_THREADS: u32 = 1024;
    /// Longest per-candidate time a worker may claim, s (longer claims are clamped).
    pub const MAX_SECONDS_PER_CANDIDATE: f64 = 600.0;
}

/// The key space: one namespace per run, so runs sharing a router never mix.
pub mod keys {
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
        super::valid_run_id(run).then_some(run)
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
        super::valid_run_id(run).then_some((run, leaf))
    }
}

pub use identity::valid_run_id;

/// A worker name: 1 to 64 bytes of `[A-Za-z0-9._-]`, so it is safe in a key expression and a log.
pub fn valid_worker_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= limits::MAX_NAME_BYTES
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.')
}

/// A worker's name made to certify a secret `key`: `label-` and 16 hex digits of the key's
/// SHA-256. The dispatcher takes pulls under a name only with the key it certifies, so nobody who
/// has merely seen a name (in a liveliness token) can pull, hand in or hold leases under it.
pub fn certified_name(label: &str, key: u128) -> String {
    format!("{label}-{}", key_digest(key))
}

/// Whether `name` was made by [`certified_name`] for `key`.
pub fn name_certifies(name: &str, key: u128) -> bool {
    name.rsplit_once('-').is_some_and(|(_, digest)| digest == key_digest(key))
}

fn key_digest(key: u128) -> String {
    use sha2::Digest;
    let hash = sha2::Sha256::digest(key.to_le_bytes());
    hash[..8].iter().map(|b| format!("{b:02x}")).collect()
}

/// Text from the wire made safe for a log line: at most `max_chars` characters, control and
/// non-ASCII characters escaped, and the original length named when it was cut.
pub fn printable(text: &str, max_chars: usize) -> String {
    let mut out: String = text.chars().take(max_chars).flat_map(char::escape_default).collect();
    if text.chars().nth(max_chars).is_some() {
        out.push_str(&format!("... ({} bytes)", text.len()));
    }
    out
}

/// A failure reason cut to [`limits::MAX_REASON_BYTES`] at a character boundary.
pub fn bounded_reason(mut reason: String) -> String {
    if reason.len() > limits::MAX_REASON_BYTES {
        let mut end = limits::MAX_REASON_BYTES;
        while !reason.is_char_boundary(end) {
            end -= 1;
        }
        reason.truncate(end);
    }
    reason
}

/// A lease's id: 128 random bits, so that results can only be handed in by the worker the lease
/// was sent to (nobody else has seen the id).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct LeaseId(pub u128);

impl std::fmt::Display for LeaseId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:032x}", self.0)
    }
}

/// One candidate to evaluate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorkItem {
    pub generation: u32,
    pub index: u32,
    pub x: Vec<f64>,
}

/// The result of one candidate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResultItem {
    pub generation: u32,
    pub index: u32,
    pub evaluation: Evaluation,
}

/// The results of one lease.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResultBatch {
    pub lease: LeaseId,
    pub items: Vec<ResultItem>,
}

/// A worker asks for work (and hands in its last results).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PullRequest {
    /// The worker incarnation's id (as in its liveliness token), made by [`certified_name`].
    pub worker: String,
    /// The secret the name certifies: proof that this pull comes from the worker of that name.
    pub key: u128,
    /// Evaluation threads the worker has (a claim: clamped to 1..=[`limits::MAX_THREADS`]).
    pub threads: u32,
    /// Digest of the problem the worker evaluates (from the run's meta).
    pub problem_digest: u64,
    /// Wall time per candidate per thread the worker measured, s (0 before it has measured). A
    /// claim: it only sizes a worker's first leases; deadlines come from the coordinator's clock.
    pub seconds_per_candidate: f64,
    pub results: Option<ResultBatch>,
}

/// Work for a worker.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LeaseReply {
    /// The lease whose results the request carried, now handled: the worker may forget them.
    pub acked: Option<LeaseId>,
    pub lease: LeaseId,
    pub items: Vec<WorkItem>,
}

/// Nothing to do now; ask again.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WaitReply {
    pub acked: Option<LeaseId>,
    pub retry_after_ms: u32,
}

/// The run is over.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DoneReply {
    pub acked: Option<LeaseId>,
}

/// What a run is: its problem, for workers to build.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunMeta {
    pub run: String,
    pub problem: ProblemSpec,
    pub problem_digest: u64,
}

/// Every message of the protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Message {
    Pull(PullRequest),
    Lease(LeaseReply),
    Wait(WaitReply),
    Done(DoneReply),
    Meta(RunMeta),
}

impl Message {
    pub fn kind(&self) -> &'static str {
        match self {
            Message::Pull(_) => "pull",
            Message::Lease(_) => "lease",
            Message::Wait(_) => "wait",
            Message::Done(_) => "done",
            Message::Meta(_) => "meta",
        }
    }
}

/// Why bytes are not a message we can use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("message of {0} bytes is over the {MAX_MESSAGE_BYTES}-byte limit")]
    TooLarge(usize),
    #[error("not a message of this protocol (no magic number)")]
    NotOurs,
    #[error("protocol version {got}, but this program speaks version {PROTOCOL_VERSION}")]
    Version { got: u32 },
    #[error("malformed message: {0}")]
    Malformed(String),
}

impl DecodeError {
    /// A short name per kind of error, for counting.
    pub fn kind(&self) -> &'static str {
        match self {
            DecodeError::TooLarge(_) => "oversized",
            DecodeError::NotOurs => "foreign",
            DecodeError::Version { .. } => "version",
            DecodeError::Malformed(_) => "malformed",
        }
    }
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_MESSAGE_BYTES>()
}

/// Encodes a message with its header.
pub fn encode(message: &Message) -> Vec<u8> {
    bincode::serde::encode_to_vec((MAGIC, PROTOCOL_VERSION, message), config()).expect("messages always encode")
}

/// Decodes one message: checks size, magic and version first, then the body, then that nothing
/// trails it.
pub fn decode(bytes: &[u8]) -> Result<Message, DecodeError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError::TooLarge(bytes.len()));
    }
    let ((magic, version), header_len): ((u32, u32), usize) =
        bincode::serde::decode_from_slice(bytes, config()).map_err(|_| DecodeError::NotOurs)?;
    if magic != MAGIC {
        return Err(DecodeError::NotOurs);
    }
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::Version { got: version });
    }
    let (message, body_len): (Message, usize) = bincode::serde::decode_from_slice(&bytes[header_len..], config())
        .map_err(|e| DecodeError::Malformed(e.to_string()))?;
    if header_len + body_len != bytes.len() {
        return Err(DecodeError::Malformed(format!("{} trailing bytes", bytes.len() - header_len - body_len)));
    }
    Ok(message)
}

/// A stable 64-bit digest (FNV-1a) of a problem's encoding: workers and coordinator compare it to
/// be sure they evaluate the same problem.
pub fn problem_digest(problem: &ProblemSpec) -> u64 {
    let bytes = bincode::serde::encode_to_vec(problem, config()).expect("problems always encode");
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::problems::Scores;

    fn samples() -> Vec<Message> {
        vec![
            Message::Pull(PullRequest {
                worker: certified_name("host-1", 77),
                key: 77,
                threads: 2,
                problem_digest: 42,
                seconds_per_candidate: 1e-4,
                results: Some(ResultBatch {
                    lease: LeaseId(7 << 100 | 3),
                    items: vec![
                        ResultItem {
                            generation: 3,
                            index: 1,
                            evaluation: Ok(Scores {
                                objectives: vec![1.5, -0.0],
                                constraints: vec![f64::MIN_POSITIVE],
                            }),
                        },
                        ResultItem { generation: 3, index: 2, evaluation: Err("simulator failed".into()) },
                    ],
                }),
            }),
            Message::Lease(LeaseReply {
                acked: Some(LeaseId(7 << 100 | 3)),
                lease: LeaseId(u128::MAX),
                items: vec![WorkItem { generation: 3, index: 4, x: vec![0.1, 1e300] }],
            }),
            Message::Wait(WaitReply { acked: None, retry_after_ms: 50 }),
            Message::Done(DoneReply { acked: Some(LeaseId(1)) }),
            Message::Meta(RunMeta {
                run: "open.0123456789abcdef0123456789abcdef".into(),
                problem: ProblemSpec::Benchmark(common::problems::Benchmark::Zdt1),
                problem_digest: 9,
            }),
        ]
    }

    #[test]
    fn every_message_round_trips() {
        for m in samples() {
            assert_eq!(decode(&encode(&m)).unwrap(), m, "{}", m.kind());
        }
    }

    #[test]
    fn bad_bytes_are_classified_never_panic() {
        assert_eq!(decode(&[]).unwrap_err().kind(), "foreign");
        assert_eq!(decode(b"hello world, not ours").unwrap_err().kind(), "foreign");
        assert_eq!(decode(&vec![0u8; MAX_MESSAGE_BYTES + 1]).unwrap_err().kind(), "oversized");
        let other_version = bincode::serde::encode_to_vec((MAGIC, 99u32, &samples()[2]), config()).unwrap();
        let err = decode(&other_version).unwrap_err();
        assert_eq!(err.kind(), "version");
        assert!(
            err.to_string().contains("version 99") && err.to_string().contains(&format!("version {PROTOCOL_VERSION}"))
        );
        for m in samples() {
            let bytes = encode(&m);
            for cut in [bytes.len() - 1, bytes.len() / 2, 6.min(bytes.len() - 1)] {
                assert!(decode(&bytes[..cut]).is_err(), "{} truncated at {cut}", m.kind());
            }
            let mut longer = bytes.clone();
            longer.push(0);
            assert_eq!(decode(&longer).unwrap_err().kind(), "malformed");
        }
        // a length field claiming more than the limit is refused without allocating it
        let mut huge = bincode::serde::encode_to_vec((MAGIC, PROTOCOL_VERSION), config()).unwrap();
        huge.extend([4u8, 251, 255, 255, 255, 255]);
        assert!(decode(&huge).is_err());
    }

    proptest::proptest! {
        /// A fuzz of the decoder: any bytes, and any corruption of a real message, decode to a
        /// message or an error, never a panic or a hang.
        #[test]
        fn decoding_arbitrary_bytes_never_panics(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..512), flip in 0usize..512, value in proptest::prelude::any::<u8>()) {
            let _ = decode(&bytes);
            for m in samples() {
                let mut b = encode(&m);
                let i = flip % b.len();
                b[i] = value;
                let _ = decode(&b);
            }
        }
    }

    #[test]
    fn keys_name_one_run() {
        let run = "open.0123456789abcdef0123456789abcdef";
        assert_eq!(keys::run_of_coordinator(&keys::coordinator(run)), Some(run));
        assert_eq!(keys::run_of_coordinator("suspension-opt/not-a-run/coordinator"), None);
        assert_eq!(keys::worker_of(&keys::worker(run, "h-1-2")), Some("h-1-2"));
        assert!(!valid_run_id("0123"));
        assert_eq!(keys::run_and_leaf(&keys::front(run)), Some((run, "front")));
        assert_eq!(keys::run_and_leaf("suspension-opt/zz/status"), None);
        assert_eq!(keys::of_every_run("status"), "suspension-opt/*/status");
    }

    #[test]
    fn names_and_reasons_from_the_wire_are_bounded() {
        assert!(valid_worker_name("host-1.a_b-00ff"));
        for bad in ["", "a/b", "a*", "with space", "caf\u{e9}", &"x".repeat(65)] {
            assert!(!valid_worker_name(bad), "{bad:?}");
        }
        assert_eq!(printable("ok\n\u{1b}[31m", 40), "ok\\n\\u{1b}[31m");
        let long = "y".repeat(1 << 20);
        let shown = printable(&long, 64);
        assert!(shown.len() < 100 && shown.ends_with("(1048576 bytes)"), "{shown}");
        let reason = bounded_reason("\u{e9}".repeat(500));
        assert!(reason.len() <= limits::MAX_REASON_BYTES && reason.chars().all(|c| c == '\u{e9}'));
        assert_eq!(LeaseId(255).to_string(), format!("{}ff", "0".repeat(30)));
    }

    #[test]
    fn a_name_certifies_only_its_own_key() {
        let name = certified_name("host-12", 0xfeed);
        assert!(valid_worker_name(&name) && name.starts_with("host-12-") && name.len() == 8 + 16);
        assert!(name_certifies(&name, 0xfeed));
        assert!(!name_certifies(&name, 0xfeee));
        assert!(!name_certifies("host-12", 0xfeed));
        assert!(!name_certifies(&certified_name("other", 0xfeed).replace("other", "host-12x"), 0xfee));
    }
}
