//! The Zenoh side: the session settings, the key names of a run, the join handshake's proof.

use hmac::{Hmac, Mac};
use sha3::Sha3_256;
use std::net::SocketAddr;
use std::time::Duration;

/// How long a host goes unheard before its peer counts it gone: the lease each side announces
/// (Zenoh times a link out by the lease the *other* side announced), with 4 keep-alives in it.
/// A killed worker's socket closes at once; a cut link is noticed within this.
pub const LEASE: Duration = Duration::from_millis(300);

/// Errors of the network side.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// Zenoh refused a setting or an operation.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

impl NetError {
    pub(crate) fn of(e: impl std::fmt::Display) -> Self {
        NetError::Zenoh(e.to_string())
    }
}

/// The settings both ends share: peer mode, no scouting (only the endpoints given are used),
/// the short lease, and a quick reconnection after a cut.
fn base() -> Result<zenoh::Config, NetError> {
    let mut c = zenoh::Config::default();
    let lease = LEASE.as_millis().to_string();
    for (key, value) in [
        ("mode", r#""peer""#),
        ("scouting/multicast/enabled", "false"),
        ("scouting/gossip/enabled", "false"),
        ("transport/link/tx/lease", lease.as_str()),
        ("transport/link/tx/keep_alive", "4"),
        ("listen/endpoints", "[]"),
        ("connect/endpoints", "[]"),
    ] {
        c.insert_json5(key, value).map_err(NetError::of)?;
    }
    Ok(c)
}

/// How long the gateway waits for a new link to finish Zenoh's opening handshake before it
/// drops it. A link that sends nothing holds one of [`ACCEPT_PENDING`] places for this long, so
/// idle connections from an outsider cannot keep a worker out for longer.
pub const ACCEPT_TIMEOUT: Duration = Duration::from_secs(2);
/// Links that may be in Zenoh's opening handshake at once on the gateway.
pub const ACCEPT_PENDING: usize = 1024;

/// The gateway's session: listening on `listen` only.
pub fn gateway_config(listen: SocketAddr) -> Result<zenoh::Config, NetError> {
    let mut c = base()?;
    c.insert_json5("listen/endpoints", &format!(r#"["tcp/{listen}"]"#))
        .map_err(NetError::of)?;
    let accept_ms = ACCEPT_TIMEOUT.as_millis().to_string();
    let pending = ACCEPT_PENDING.to_string();
    for (key, value) in [
        ("transport/unicast/accept_timeout", accept_ms.as_str()),
        ("transport/unicast/accept_pending", pending.as_str()),
    ] {
        c.insert_json5(key, value).map_err(NetError::of)?;
    }
    Ok(c)
}

/// A remote worker's session: connecting to `join` only, and trying again every 200 ms to 1 s
/// while the link is down.
pub fn worker_config(join: SocketAddr) -> Result<zenoh::Config, NetError> {
    let mut c = base()?;
    c.insert_json5("connect/endpoints", &format!(r#"["tcp/{join}"]"#))
        .map_err(NetError::of)?;
    c.insert_json5(
        "connect/retry",
        "{period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2}",
    )
    .map_err(NetError::of)?;
    Ok(c)
}

/// The Zenoh keys of run `run`.
#[derive(Debug, Clone)]
pub struct Keys {
    root: String,
}

impl Keys {
    /// The keys of run `run`.
    pub fn new(run: &str) -> Self {
        Self {
            root: format!("fimrh/{run}/pool"),
        }
    }
    /// The gateway's join queryable.
    pub fn join(&self) -> String {
        format!("{}/join", self.root)
    }
    /// gateway → the worker in slot `k`: problems, jobs, the end.
    pub fn slot(&self, k: usize) -> String {
        format!("{}/slot/{k}", self.root)
    }
    /// the worker in slot `k` → gateway: answers.
    pub fn results(&self, k: usize) -> String {
        format!("{}/results/{k}", self.root)
    }
    /// Every slot's answers.
    pub fn all_results(&self) -> String {
        format!("{}/results/*", self.root)
    }
    /// The liveliness token of the worker `nonce` in slot `k`.
    pub fn worker(&self, k: usize, nonce: u64) -> String {
        format!("{}/worker/{k}/{nonce:016x}", self.root)
    }
    /// Every worker's token.
    pub fn all_workers(&self) -> String {
        format!("{}/worker/*/*", self.root)
    }
    /// The gateway's liveliness token.
    pub fn gateway(&self) -> String {
        format!("{}/gateway", self.root)
    }
    /// Slot and nonce of a worker token's key.
    pub fn parse_worker(&self, key: &str) -> Option<(usize, u64)> {
        let rest = key.strip_prefix(&format!("{}/worker/", self.root))?;
        let (k, n) = rest.split_once('/')?;
        Some((k.parse().ok()?, u64::from_str_radix(n, 16).ok()?))
    }
    /// Slot of a results key.
    pub fn parse_results(&self, key: &str) -> Option<usize> {
        key.strip_prefix(&format!("{}/results/", self.root))?
            .parse()
            .ok()
    }
}

/// HMAC-SHA3-256 keyed by `key` of a label and `parts`.
fn mac(key: &[u8], label: &[u8], parts: &[&[u8]]) -> Hmac<Sha3_256> {
    // HMAC takes a key of any length, so this never fails; the fallback keeps it total.
    let mut m = Hmac::<Sha3_256>::new_from_slice(key)
        .unwrap_or_else(|_| Hmac::<Sha3_256>::new(&Default::default()));
    m.update(label);
    for p in parts {
        m.update(p);
    }
    m
}

/// The length of a join challenge: when it was made (u64), 8 random bytes, a 16-byte tag.
pub const CHALLENGE: usize = 32;

/// A join challenge, made at `made_ms` (milliseconds on the gateway's own clock) for the worker
/// `nonce`: the gateway keeps nothing per challenge, and checks it with [`challenge_age`], so
/// that no number of joins started can fill a table.
pub fn challenge(gateway_key: &[u8; 32], made_ms: u64, nonce: u64) -> [u8; CHALLENGE] {
    let mut c = [0u8; CHALLENGE];
    c[..8].copy_from_slice(&made_ms.to_le_bytes());
    c[8..16].copy_from_slice(&rand::random::<[u8; 8]>());
    let tag = mac(
        gateway_key,
        b"fimrh-challenge\0",
        &[&c[..16], &nonce.to_le_bytes()],
    )
    .finalize()
    .into_bytes();
    c[16..].copy_from_slice(&tag[..16]);
    c
}

/// When `c` was made (its `made_ms`), if it is a challenge of this gateway for `nonce`.
pub fn challenge_made(gateway_key: &[u8; 32], c: &[u8; CHALLENGE], nonce: u64) -> Option<u64> {
    mac(
        gateway_key,
        b"fimrh-challenge\0",
        &[&c[..16], &nonce.to_le_bytes()],
    )
    .verify_truncated_left(&c[16..])
    .ok()?;
    let mut made = [0u8; 8];
    made.copy_from_slice(&c[..8]);
    Some(u64::from_le_bytes(made))
}

fn join_parts<'a>(run: &'a str, challenge: &'a [u8], nonce: &'a [u8; 8]) -> [&'a [u8]; 4] {
    [run.as_bytes(), b"\0", challenge, nonce]
}

/// The proof of the secret in a join: HMAC-SHA3-256 of the run, the gateway's challenge and
/// the worker's nonce, keyed by the secret. The secret itself never crosses the network.
pub fn proof(secret: &[u8], run: &str, challenge: &[u8], nonce: u64) -> [u8; 32] {
    let n = nonce.to_le_bytes();
    mac(secret, b"fimrh-join\0", &join_parts(run, challenge, &n))
        .finalize()
        .into_bytes()
        .into()
}

/// True if `got` is the proof (in constant time).
pub fn proof_matches(secret: &[u8], run: &str, challenge: &[u8], nonce: u64, got: &[u8]) -> bool {
    let n = nonce.to_le_bytes();
    mac(secret, b"fimrh-join\0", &join_parts(run, challenge, &n))
        .verify_slice(got)
        .is_ok()
}

/// The key of the session a join opens ([`crate::seal`]): like the proof, but under another
/// label, so that the proof, which crosses the network, tells nothing of the key.
pub fn session_key(secret: &[u8], run: &str, challenge: &[u8], nonce: u64) -> [u8; 32] {
    let n = nonce.to_le_bytes();
    mac(secret, b"fimrh-session\0", &join_parts(run, challenge, &n))
        .finalize()
        .into_bytes()
        .into()
}

/// Read a secret: the first line of `path`, trimmed; at least 8 characters.
pub fn read_secret(path: &std::path::Path) -> Result<String, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read the secret file {}: {e}", path.display()))?;
    let s = text.lines().next().unwrap_or("").trim().to_string();
    if s.len() < 8 {
        return Err(format!(
            "the secret file {} must hold a secret of at least 8 characters on its first line",
            path.display()
        ));
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_parse_back_and_proofs_need_the_secret() {
        let k = Keys::new("r1");
        assert_eq!(k.parse_worker(&k.worker(3, 0xabc)), Some((3, 0xabc)));
        assert_eq!(k.parse_results(&k.results(5)), Some(5));
        assert_eq!(k.parse_worker("fimrh/r1/pool/worker/x/1"), None);
        let c = [7u8; CHALLENGE];
        let p = proof(b"secret-1", "r1", &c, 9);
        assert!(proof_matches(b"secret-1", "r1", &c, 9, &p));
        assert!(!proof_matches(b"secret-2", "r1", &c, 9, &p));
        assert!(!proof_matches(b"secret-1", "r2", &c, 9, &p));
        assert!(!proof_matches(b"secret-1", "r1", &c, 8, &p));
        // The session key is not the proof, and depends on everything the proof does.
        let k = session_key(b"secret-1", "r1", &c, 9);
        assert_ne!(k, p);
        assert_ne!(k, session_key(b"secret-2", "r1", &c, 9));
        assert_ne!(k, session_key(b"secret-1", "r1", &c, 8));
        base().expect("the base config");
        worker_config("127.0.0.1:7447".parse().expect("addr")).expect("worker config");
        gateway_config("127.0.0.1:7447".parse().expect("addr")).expect("gateway config");
    }

    #[test]
    fn challenges_are_checked_without_a_table() {
        let key = [3u8; 32];
        let c = challenge(&key, 1234, 77);
        assert_eq!(challenge_made(&key, &c, 77), Some(1234));
        // Another nonce, another gateway, or any altered byte: not ours.
        assert_eq!(challenge_made(&key, &c, 78), None);
        assert_eq!(challenge_made(&[4u8; 32], &c, 77), None);
        for i in 0..CHALLENGE {
            let mut d = c;
            d[i] ^= 0x80;
            assert_eq!(challenge_made(&key, &d, 77), None, "byte {i}");
        }
        // Two challenges of one instant differ.
        assert_ne!(challenge(&key, 1234, 77), c);
    }
}
