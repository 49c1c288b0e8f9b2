//! The wire protocol between coordinator and workers: messages, the key space, identities and
//! signatures, the limits of every field, and the one encode/decode pair (bincode 2 over serde,
//! with a size limit).
//!
//! Work is pulled, not pushed (Zenoh does not balance queries): a worker sends a [`Pull`] to the
//! run's `pull` queryable, carrying the results of a lease it evaluated; the [`Answer`] (a lease,
//! wait, done, or a typed [`Refusal`]) acknowledges those results. Every message on the wire is
//! [`Signed`] by its sender's key ([`identity`]): a worker's pulls by the key its name certifies,
//! a run's answers and meta by the key its id certifies. So nobody who reads or answers messages
//! can speak for a worker or a run, and an answer names the pull it answers, so it cannot be
//! replayed to another. Every message starts with a magic number and the protocol version,
//! checked before the body is decoded.
//!
//! # Layout
//! - this module: the messages, [`encode`]/[`decode`], [`Signed`] bodies opened and sealed.
//! - [`identity`]: key pairs, worker names and run ids derived from public keys, the [`identity::Seal`]
//!   of what a run publishes for viewers.
//! - [`keys`]: the key space.
//! - [`text`]: names and text from the wire made safe.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

pub mod identity;
pub mod keys;
pub mod text;

use common::problems::{Evaluation, ProblemSpec};
use identity::{Identity, PublicKey, Purpose, Signature};

pub use identity::valid_run_id;
pub use text::{bounded_reason, printable, valid_worker_name};

/// Marks our messages ("SUSP"); bytes that do not start with it are not ours.
pub const MAGIC: u32 = 0x5355_5350;
/// Bumped on any incompatible change of a message (2: random 128-bit lease ids, bounded fields;
/// 3: certified worker names; 4: every message signed, run ids derived from the coordinator's key,
/// typed refusals, heartbeat pulls; 5: external problems in the meta).
pub const PROTOCOL_VERSION: u32 = 5;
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

/// A worker asks for work, hands in the results of a lease, or says it is alive (sent signed by
/// the key its name certifies).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pull {
    /// The run it is meant for (a pull signed for one run means nothing to another).
    pub run: String,
    /// The worker incarnation's name (as in its liveliness token), made by
    /// [`identity::worker_name`] from the key that signs the pull.
    pub worker: String,
    /// Strictly increasing per worker incarnation: a pull seen again (a replay) is refused.
    pub counter: u64,
    /// Evaluation threads the worker has (a claim: clamped to 1..=[`limits::MAX_THREADS`]).
    pub threads: u32,
    /// Digest of the problem the worker evaluates (from the run's meta).
    pub problem_digest: u64,
    /// Wall time per candidate per thread the worker measured, s (0 before it has measured). A
    /// claim: it only sizes a worker's first leases; deadlines come from the coordinator's clock.
    pub seconds_per_candidate: f64,
    /// It wants a lease now. Without, the pull hands in results or only says that the worker is
    /// alive (it keeps one pull out while it serves: its silence is how it is known to be gone).
    pub wants_work: bool,
    pub results: Option<ResultBatch>,
}

/// Why a coordinator refuses a pull.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Refusal {
    /// The worker evaluates another problem than this run's: it cannot serve the run.
    ProblemDiffers,
    /// This pull is not one the coordinator can take; the worker may try again.
    BadRequest(BadRequest),
}

/// What is wrong with a pull.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum BadRequest {
    /// The message on the pull key is not a pull.
    NotAPull,
    /// The worker name is not 1 to 64 bytes of `[A-Za-z0-9._-]`.
    BadName,
    /// The signing key is not the one the name certifies.
    NotNameHolder,
    /// The signature does not verify.
    BadSignature,
    /// The pull names another run.
    WrongRun,
    /// Its counter is not above the last one seen from this worker.
    Replayed,
    /// A number out of range (a negative time per candidate).
    BadNumber,
}

impl Refusal {
    /// A refusal that holds for the whole run (the worker should stop serving it).
    pub fn is_permanent(&self) -> bool {
        matches!(self, Refusal::ProblemDiffers)
    }

    /// A short name per kind, for counting and logs.
    pub fn kind(&self) -> &'static str {
        match self {
            Refusal::ProblemDiffers => "digest",
            Refusal::BadRequest(b) => b.kind(),
        }
    }
}

impl BadRequest {
    pub fn kind(self) -> &'static str {
        match self {
            BadRequest::NotAPull => "unexpected",
            BadRequest::BadName => "bad-name",
            BadRequest::NotNameHolder => "not-name-holder",
            BadRequest::BadSignature => "bad-signature",
            BadRequest::WrongRun => "wrong-run",
            BadRequest::Replayed => "replayed",
            BadRequest::BadNumber => "bad-number",
        }
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::ProblemDiffers => write!(f, "the worker's problem differs from this run's"),
            Refusal::BadRequest(b) => write!(f, "bad request ({})", b.kind()),
        }
    }
}

/// What the coordinator answers to one pull (sent signed by the run's key).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Reply {
    /// Work: candidates of one generation.
    Lease {
        lease: LeaseId,
        items: Vec<WorkItem>,
    },
    /// Nothing to do now; ask again after this long (a worker caps it).
    Wait {
        retry_after_ms: u32,
    },
    /// The run is over.
    Done,
    Refused(Refusal),
}

/// A coordinator's answer to one pull: names the run, the worker and the pull's counter it
/// answers, so that it cannot be passed off as the answer to another pull.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Answer {
    pub run: String,
    pub worker: String,
    pub pull: u64,
    /// The lease whose results the pull carried, now handled: the worker may forget them.
    pub acked: Option<LeaseId>,
    pub reply: Reply,
}

/// What a run is: its problem, for workers to build (sent signed by the run's key).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunMeta {
    pub run: String,
    pub problem: ProblemSpec,
    pub problem_digest: u64,
}

/// A body, its signer's key and the signature over the body's bytes (for the [`Purpose`] of the
/// message that carries it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Signed {
    pub signer: PublicKey,
    pub body: Vec<u8>,
    pub signature: Signature,
}

/// Every message of the protocol, as it travels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// A [`Pull`], signed by the worker.
    Pull(Signed),
    /// An [`Answer`], signed by the run.
    Answer(Signed),
    /// A [`RunMeta`], signed by the run.
    Meta(Signed),
}

impl Message {
    pub fn kind(&self) -> &'static str {
        match self {
            Message::Pull(_) => "pull",
            Message::Answer(_) => "answer",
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
    #[error("the signature does not verify")]
    BadSignature,
    #[error("signed by a key that {0}")]
    WrongSigner(&'static str),
}

impl DecodeError {
    /// A short name per kind of error, for counting.
    pub fn kind(&self) -> &'static str {
        match self {
            DecodeError::TooLarge(_) => "oversized",
            DecodeError::NotOurs => "foreign",
            DecodeError::Version { .. } => "version",
            DecodeError::Malformed(_) => "malformed",
            DecodeError::BadSignature => "bad-signature",
            DecodeError::WrongSigner(_) => "wrong-signer",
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
/// trails it. Signatures are checked when a body is opened ([`Signed::open`]).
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
    decode_whole(&bytes[header_len..])
}

/// Decodes a value from exactly `bytes` (nothing may trail it).
fn decode_whole<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    let (value, len): (T, usize) =
        bincode::serde::decode_from_slice(bytes, config()).map_err(|e| DecodeError::Malformed(e.to_string()))?;
    if len != bytes.len() {
        return Err(DecodeError::Malformed(format!("{} trailing bytes", bytes.len() - len)));
    }
    Ok(value)
}

impl Signed {
    /// Signs `body` for `purpose` with `identity`.
    pub fn seal<T: Serialize>(identity: &Identity, purpose: Purpose, body: &T) -> Self {
        let body = bincode::serde::encode_to_vec(body, config()).expect("bodies always encode");
        let signature = identity.sign(purpose, &body);
        Self { signer: identity.public(), body, signature }
    }

    /// The body, if the signature verifies for `purpose` (checked before anything is decoded).
    pub fn open<T: DeserializeOwned>(&self, purpose: Purpose) -> Result<T, DecodeError> {
        if !self.signer.verifies(purpose, &self.body, &self.signature) {
            return Err(DecodeError::BadSignature);
        }
        decode_whole(&self.body)
    }

    /// The body, decoded without checking the signature: only for counting and logging what
    /// a refused message claimed, never for acting on it.
    pub fn peek<T: DeserializeOwned>(&self) -> Result<T, DecodeError> {
        decode_whole(&self.body)
    }
}

/// An answer as a message: the run signs it.
pub fn answer_message(run_identity: &Identity, answer: &Answer) -> Message {
    Message::Answer(Signed::seal(run_identity, Purpose::Reply, answer))
}

/// A meta as a message: the run signs it.
pub fn meta_message(run_identity: &Identity, meta: &RunMeta) -> Message {
    Message::Meta(Signed::seal(run_identity, Purpose::Meta, meta))
}

/// A pull as a message: the worker signs it.
pub fn pull_message(worker_identity: &Identity, pull: &Pull) -> Message {
    Message::Pull(Signed::seal(worker_identity, Purpose::Pull, pull))
}

/// The meta of run `run` from a meta reply's bytes: decoded, signed by the key the run id
/// certifies, naming that run, its digest matching its problem. Anything else is an error.
pub fn open_meta(run: &str, bytes: &[u8]) -> Result<RunMeta, DecodeError> {
    let Message::Meta(signed) = decode(bytes)? else {
        return Err(DecodeError::Malformed("not a meta message".into()));
    };
    if !identity::run_certifies(run, &signed.signer) {
        return Err(DecodeError::WrongSigner("the run id does not certify"));
    }
    let meta: RunMeta = signed.open(Purpose::Meta)?;
    if meta.run != run {
        return Err(DecodeError::Malformed("the meta names another run".into()));
    }
    if meta.problem_digest != problem_digest(&meta.problem) {
        return Err(DecodeError::Malformed("the problem's digest does not match its content".into()));
    }
    Ok(meta)
}

/// The answer to this worker's pull number `pull` of run `run` from an answer's bytes: decoded,
/// signed by the key the run id certifies, naming that run, worker and pull. Anything else (a
/// forgery, an answer to another pull, another message) is an error, to be ignored and counted.
pub fn open_answer(run: &str, worker: &str, pull: u64, bytes: &[u8]) -> Result<Answer, DecodeError> {
    let Message::Answer(signed) = decode(bytes)? else {
        return Err(DecodeError::Malformed("not an answer".into()));
    };
    if !identity::run_certifies(run, &signed.signer) {
        return Err(DecodeError::WrongSigner("the run id does not certify"));
    }
    let answer: Answer = signed.open(Purpose::Reply)?;
    if answer.run != run || answer.worker != worker || answer.pull != pull {
        return Err(DecodeError::Malformed("an answer to another pull".into()));
    }
    Ok(answer)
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

    fn worker() -> Identity {
        Identity::from_seed(&[7; 32])
    }

    fn run_key() -> Identity {
        Identity::from_seed(&[9; 32])
    }

    fn run() -> String {
        identity::run_id("coordinator", &run_key().public())
    }

    fn pull() -> Pull {
        Pull {
            run: run(),
            worker: identity::worker_name("host-1", &worker().public()),
            counter: 3,
            threads: 2,
            problem_digest: 42,
            seconds_per_candidate: 1e-4,
            wants_work: true,
            results: Some(ResultBatch {
                lease: LeaseId(7 << 100 | 3),
                items: vec![
                    ResultItem {
                        generation: 3,
                        index: 1,
                        evaluation: Ok(Scores { objectives: vec![1.5, -0.0], constraints: vec![f64::MIN_POSITIVE] }),
                    },
                    ResultItem { generation: 3, index: 2, evaluation: Err("simulator failed".into()) },
                ],
            }),
        }
    }

    fn answers() -> Vec<Answer> {
        let answer = |reply| Answer { run: run(), worker: pull().worker, pull: 3, acked: Some(LeaseId(1)), reply };
        vec![
            answer(Reply::Lease {
                lease: LeaseId(u128::MAX),
                items: vec![WorkItem { generation: 3, index: 4, x: vec![0.1, 1e300] }],
            }),
            answer(Reply::Wait { retry_after_ms: 50 }),
            answer(Reply::Done),
            answer(Reply::Refused(Refusal::ProblemDiffers)),
            answer(Reply::Refused(Refusal::BadRequest(BadRequest::Replayed))),
        ]
    }

    fn samples() -> Vec<Message> {
        let meta = RunMeta {
            run: run(),
            problem: ProblemSpec::Benchmark(common::problems::Benchmark::Zdt1),
            problem_digest: problem_digest(&ProblemSpec::Benchmark(common::problems::Benchmark::Zdt1)),
        };
        let mut all = vec![pull_message(&worker(), &pull()), meta_message(&run_key(), &meta)];
        all.extend(answers().iter().map(|a| answer_message(&run_key(), a)));
        all
    }

    #[test]
    fn every_message_round_trips_and_opens_for_its_purpose_only() {
        for m in samples() {
            assert_eq!(decode(&encode(&m)).unwrap(), m, "{}", m.kind());
        }
        let Message::Pull(signed) = pull_message(&worker(), &pull()) else { unreachable!() };
        assert_eq!(signed.open::<Pull>(Purpose::Pull).unwrap(), pull());
        assert_eq!(signed.open::<Pull>(Purpose::Reply).unwrap_err(), DecodeError::BadSignature);
        let mut tampered = signed.clone();
        let last = tampered.body.len() - 1;
        tampered.body[last] ^= 1;
        assert_eq!(tampered.open::<Pull>(Purpose::Pull).unwrap_err(), DecodeError::BadSignature);
    }

    #[test]
    fn an_answer_opens_only_for_the_pull_it_answers_from_the_run_it_names() {
        let (run, name) = (run(), pull().worker);
        for a in answers() {
            let bytes = encode(&answer_message(&run_key(), &a));
            assert_eq!(open_answer(&run, &name, 3, &bytes).unwrap(), a);
            assert!(open_answer(&run, &name, 4, &bytes).is_err(), "another pull of the worker");
            assert!(open_answer(&run, "someone-else", 3, &bytes).is_err(), "another worker");
            let forged = encode(&answer_message(&Identity::from_seed(&[1; 32]), &a));
            assert_eq!(
                open_answer(&run, &name, 3, &forged).unwrap_err().kind(),
                "wrong-signer",
                "signed by a key the run id does not certify"
            );
        }
        let meta_bytes = encode(&samples()[1]);
        assert!(open_meta(&run, &meta_bytes).is_ok());
        assert!(open_meta(&identity::run_id("coordinator", &worker().public()), &meta_bytes).is_err());
        assert!(open_answer(&run, &name, 3, &meta_bytes).is_err(), "a meta is no answer");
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
        huge.extend([0u8, 0, 4, 251, 255, 255, 255, 255]);
        assert!(decode(&huge).is_err());
    }

    proptest::proptest! {
        /// A fuzz of the decoder: any bytes, and any corruption of a real message, decode to a
        /// message or an error, never a panic or a hang; a corrupted signed body never opens.
        #[test]
        fn decoding_arbitrary_bytes_never_panics(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..512), flip in 0usize..512, value in proptest::prelude::any::<u8>()) {
            let _ = decode(&bytes);
            for m in samples() {
                let mut b = encode(&m);
                let i = flip % b.len();
                let changed = b[i] != value;
                b[i] = value;
                if let Ok(Message::Pull(s) | Message::Answer(s) | Message::Meta(s)) = decode(&b) {
                    let purposes = [Purpose::Pull, Purpose::Reply, Purpose::Meta];
                    let opened = purposes.iter().filter(|p| s.open::<serde::de::IgnoredAny>(**p).is_ok()).count();
                    proptest::prop_assert!(opened <= 1);
                    if changed {
                        proptest::prop_assert_eq!(opened, 0, "a corrupted message still verified");
                    }
                }
            }
        }
    }

    #[test]
    fn keys_name_one_run() {
        let run = run();
        assert_eq!(keys::run_of_coordinator(&keys::coordinator(&run)), Some(run.as_str()));
        assert_eq!(keys::run_of_coordinator("suspension-opt/not-a-run/coordinator"), None);
        assert_eq!(keys::worker_of(&keys::worker(&run, "h-1-2")), Some("h-1-2"));
        assert!(!valid_run_id("0123"));
        assert_eq!(keys::run_and_leaf(&keys::front(&run)), Some((run.as_str(), "front")));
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
}
