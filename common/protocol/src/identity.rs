//! Who is who on the bus, without handing a secret to anyone: every worker incarnation and every
//! run has an Ed25519 key pair of its own, and its name on the bus is derived from the public key.
//! A worker's name is `LABEL-FFFFFFFFFFFFFFFF` (16 hex digits of the key's SHA-256), a run's id
//! `OWNER.FFFF...` (32 hex digits; the owner is the coordinator's role on a secured router, whose
//! access control gives each owner the keys `suspension-opt/OWNER.$*/...`). What a participant
//! sends is signed; whoever receives it checks the signature against the key the name certifies,
//! so a party that reads or answers messages learns nothing that lets it speak in another's name.
//!
//! Signatures are domain-separated ([`Purpose`]): a signed pull never verifies as a status, a
//! reply to one pull never as a reply to another (the signed bytes name what they answer).

use ring::signature::{ED25519, Ed25519KeyPair, KeyPair, UnparsedPublicKey};
use serde::{Deserialize, Serialize};
use sha2::Digest;

/// An Ed25519 public key.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct PublicKey(pub [u8; 32]);

impl std::fmt::Debug for PublicKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PublicKey({})", self.fingerprint(8))
    }
}

/// An Ed25519 signature (64 bytes, as two halves: serde's arrays stop at 32).
#[derive(Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Signature(pub [u8; 32], pub [u8; 32]);

impl std::fmt::Debug for Signature {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Signature({:02x}{:02x}..)", self.0[0], self.0[1])
    }
}

/// What a signature is for. The purpose's tag is signed with the message, so a signature made
/// for one purpose verifies for no other.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    /// A worker's pull (its results included).
    Pull,
    /// A coordinator's answer to one pull (a lease, wait, done or refusal).
    Reply,
    /// A run's problem.
    Meta,
    /// A run's status or front, published for viewers (the key expression is signed with it).
    View,
}

impl Purpose {
    fn tag(self) -> &'static [u8] {
        match self {
            Purpose::Pull => b"suspension-opt/4/pull\0",
            Purpose::Reply => b"suspension-opt/4/reply\0",
            Purpose::Meta => b"suspension-opt/4/meta\0",
            Purpose::View => b"suspension-opt/4/view\0",
        }
    }
}

fn tagged(purpose: Purpose, message: &[u8]) -> Vec<u8> {
    let tag = purpose.tag();
    let mut bytes = Vec::with_capacity(tag.len() + message.len());
    bytes.extend_from_slice(tag);
    bytes.extend_from_slice(message);
    bytes
}

/// A key pair: the secret half never leaves the process that made it.
pub struct Identity {
    pair: Ed25519KeyPair,
    public: PublicKey,
}

impl std::fmt::Debug for Identity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Identity({:?})", self.public)
    }
}

impl Identity {
    /// The key pair of a 32-byte secret seed (from the OS's randomness, which the caller reads:
    /// this crate reads none).
    pub fn from_seed(seed: &[u8; 32]) -> Self {
        let pair = Ed25519KeyPair::from_seed_unchecked(seed).expect("any 32 bytes are an Ed25519 seed");
        let public = PublicKey(pair.public_key().as_ref().try_into().expect("Ed25519 public keys are 32 bytes"));
        Self { pair, public }
    }

    pub fn public(&self) -> PublicKey {
        self.public
    }

    /// Signs `message` for `purpose`.
    pub fn sign(&self, purpose: Purpose, message: &[u8]) -> Signature {
        let signature = self.pair.sign(&tagged(purpose, message));
        let bytes = signature.as_ref();
        Signature(bytes[..32].try_into().expect("64 bytes"), bytes[32..].try_into().expect("64 bytes"))
    }
}

impl PublicKey {
    /// Whether `signature` was made by this key's holder over `message` for `purpose`.
    pub fn verifies(&self, purpose: Purpose, message: &[u8], signature: &Signature) -> bool {
        let mut bytes = [0u8; 64];
        bytes[..32].copy_from_slice(&signature.0);
        bytes[32..].copy_from_slice(&signature.1);
        UnparsedPublicKey::new(&ED25519, &self.0).verify(&tagged(purpose, message), &bytes).is_ok()
    }

    /// Lowercase hex of the first `bytes` bytes of the key's SHA-256.
    pub fn fingerprint(&self, bytes: usize) -> String {
        let hash = sha2::Sha256::digest(self.0);
        hash[..bytes.min(32)].iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Hex digits of a worker name's fingerprint.
pub const WORKER_FINGERPRINT_HEX: usize = 16;
/// Hex digits of a run id's fingerprint.
pub const RUN_FINGERPRINT_HEX: usize = 32;
/// Longest owner name, bytes.
pub const MAX_OWNER_BYTES: usize = 32;

/// A worker's name that certifies `key`: `label-` and 16 hex digits of the key's fingerprint.
pub fn worker_name(label: &str, key: &PublicKey) -> String {
    format!("{label}-{}", key.fingerprint(WORKER_FINGERPRINT_HEX / 2))
}

/// Whether `name` was made by [`worker_name`] for `key`.
pub fn name_certifies(name: &str, key: &PublicKey) -> bool {
    name.rsplit_once('-').is_some_and(|(_, f)| f == key.fingerprint(WORKER_FINGERPRINT_HEX / 2))
}

/// An owner name: 1 to 32 bytes of `[A-Za-z0-9_-]` (no `.`, which ends it in a run id, so one
/// owner's key prefix `OWNER.` never covers another's runs).
pub fn valid_owner(owner: &str) -> bool {
    !owner.is_empty()
        && owner.len() <= MAX_OWNER_BYTES
        && owner.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

/// The id of the run whose coordinator holds `key`: `OWNER.` and 32 hex digits of the key's
/// fingerprint. Panics on an invalid owner (callers check it with [`valid_owner`] first).
pub fn run_id(owner: &str, key: &PublicKey) -> String {
    assert!(valid_owner(owner), "invalid owner name {owner:?}");
    format!("{owner}.{}", key.fingerprint(RUN_FINGERPRINT_HEX / 2))
}

/// Whether `run` is a well-formed run id (`OWNER.` and 32 lowercase hex digits).
pub fn valid_run_id(run: &str) -> bool {
    run.split_once('.').is_some_and(|(owner, hex)| {
        valid_owner(owner)
            && hex.len() == RUN_FINGERPRINT_HEX
            && hex.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    })
}

/// The owner part of a run id.
pub fn owner_of(run: &str) -> Option<&str> {
    valid_run_id(run).then(|| run.split_once('.').map(|(o, _)| o)).flatten()
}

/// Whether `run` is the id of the run whose coordinator holds `key`.
pub fn run_certifies(run: &str, key: &PublicKey) -> bool {
    valid_run_id(run) && run.split_once('.').is_some_and(|(_, hex)| hex == key.fingerprint(RUN_FINGERPRINT_HEX / 2))
}

/// What a run attaches (as the Zenoh attachment) to what it publishes for viewers, its status
/// and front, so that a viewer can tell them from forgeries without asking anything: the run's
/// key and its signature over the key expression and the payload. The payload itself stays plain
/// JSON for any client.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Seal {
    pub signer: PublicKey,
    pub signature: Signature,
}

/// Bytes of an encoded [`Seal`], exactly.
pub const SEAL_BYTES: usize = 96;

fn view_message(key_expr: &str, payload: &[u8]) -> Vec<u8> {
    let mut message = Vec::with_capacity(key_expr.len() + 1 + payload.len());
    message.extend_from_slice(key_expr.as_bytes());
    message.push(0);
    message.extend_from_slice(payload);
    message
}

impl Seal {
    /// The seal of `payload` published on `key_expr` by the holder of `identity`.
    pub fn new(identity: &Identity, key_expr: &str, payload: &[u8]) -> Self {
        Self { signer: identity.public(), signature: identity.sign(Purpose::View, &view_message(key_expr, payload)) }
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut bytes = Vec::with_capacity(SEAL_BYTES);
        bytes.extend_from_slice(&self.signer.0);
        bytes.extend_from_slice(&self.signature.0);
        bytes.extend_from_slice(&self.signature.1);
        bytes
    }

    /// A seal from an attachment; `None` unless it is exactly [`SEAL_BYTES`] long.
    pub fn from_bytes(bytes: &[u8]) -> Option<Self> {
        (bytes.len() == SEAL_BYTES).then(|| Self {
            signer: PublicKey(bytes[..32].try_into().expect("checked length")),
            signature: Signature(
                bytes[32..64].try_into().expect("checked length"),
                bytes[64..].try_into().expect("checked length"),
            ),
        })
    }

    /// Whether this seal proves that `payload` on `key_expr` comes from the coordinator of `run`.
    pub fn opens(&self, run: &str, key_expr: &str, payload: &[u8]) -> bool {
        run_certifies(run, &self.signer)
            && self.signer.verifies(Purpose::View, &view_message(key_expr, payload), &self.signature)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn identity(n: u8) -> Identity {
        Identity::from_seed(&[n; 32])
    }

    #[test]
    fn a_signature_verifies_only_for_its_key_message_and_purpose() {
        let (a, b) = (identity(1), identity(2));
        let s = a.sign(Purpose::Pull, b"hello");
        assert!(a.public().verifies(Purpose::Pull, b"hello", &s));
        assert!(!a.public().verifies(Purpose::Pull, b"hellp", &s), "another message");
        assert!(!a.public().verifies(Purpose::Reply, b"hello", &s), "another purpose");
        assert!(!b.public().verifies(Purpose::Pull, b"hello", &s), "another key");
        let mut forged = s;
        forged.1[5] ^= 1;
        assert!(!a.public().verifies(Purpose::Pull, b"hello", &forged), "a flipped bit");
        assert!(!PublicKey([0; 32]).verifies(Purpose::Pull, b"hello", &s), "a key that is no point");
    }

    #[test]
    fn a_seal_opens_only_for_its_run_key_and_payload() {
        let (a, b) = (identity(5), identity(6));
        let run = run_id("coordinator", &a.public());
        let key = format!("suspension-opt/{run}/status");
        let seal = Seal::new(&a, &key, b"{\"seq\":1}");
        let read = Seal::from_bytes(&seal.to_bytes()).expect("96 bytes");
        assert_eq!(read, seal);
        assert!(read.opens(&run, &key, b"{\"seq\":1}"));
        assert!(!read.opens(&run, &key, b"{\"seq\":2}"), "another payload");
        assert!(!read.opens(&run, &key.replace("status", "front"), b"{\"seq\":1}"), "another key");
        assert!(!read.opens(&run_id("coordinator", &b.public()), &key, b"{\"seq\":1}"), "another run");
        let forged = Seal::new(&b, &key, b"{\"seq\":1}");
        assert!(!forged.opens(&run, &key, b"{\"seq\":1}"), "a key the run id does not certify");
        assert!(Seal::from_bytes(&[0; 95]).is_none() && Seal::from_bytes(&[0; 97]).is_none());
    }

    #[test]
    fn names_and_run_ids_certify_only_their_own_key() {
        let (a, b) = (identity(3), identity(4));
        let name = worker_name("host-12", &a.public());
        assert!(name.starts_with("host-12-") && name.len() == 8 + WORKER_FINGERPRINT_HEX);
        assert!(name_certifies(&name, &a.public()) && !name_certifies(&name, &b.public()));
        assert!(!name_certifies("host-12", &a.public()));
        let run = run_id("alice", &a.public());
        assert!(valid_run_id(&run) && run.starts_with("alice.") && run.len() == 6 + RUN_FINGERPRINT_HEX);
        assert!(run_certifies(&run, &a.public()) && !run_certifies(&run, &b.public()));
        assert_eq!(owner_of(&run), Some("alice"));
        for bad in
            ["", "alice", ".0123", "al.ice.0123456789abcdef0123456789abcdef", "a/b.0123456789abcdef0123456789abcdef"]
        {
            assert!(!valid_run_id(bad), "{bad:?}");
        }
        assert!(!valid_run_id(&run.to_uppercase()), "hex is lowercase");
        for bad in ["", "a.b", "a b", "caf\u{e9}", &"x".repeat(33)] {
            assert!(!valid_owner(bad), "{bad:?}");
        }
    }
}
