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

/// The gateway's session: listening on `listen` only.
pub fn gateway_config(listen: SocketAddr) -> Result<zenoh::Config, NetError> {
    let mut c = base()?;
    c.insert_json5("listen/endpoints", &format!(r#"["tcp/{listen}"]"#))
        .map_err(NetError::of)?;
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

/// The proof of the secret in a join: HMAC-SHA3-256 of the run, the gateway's challenge and
/// the worker's nonce, keyed by the secret. The secret itself never crosses the network.
pub fn proof(secret: &[u8], run: &str, challenge: &[u8; 16], nonce: u64) -> [u8; 32] {
    let mut mac = match Hmac::<Sha3_256>::new_from_slice(secret) {
        Ok(m) => m,
        // HMAC takes a key of any length.
        Err(_) => return [0; 32],
    };
    mac.update(b"fimrh-join\0");
    mac.update(run.as_bytes());
    mac.update(b"\0");
    mac.update(challenge);
    mac.update(&nonce.to_le_bytes());
    mac.finalize().into_bytes().into()
}

/// True if `got` is the proof (in constant time).
pub fn proof_matches(
    secret: &[u8],
    run: &str,
    challenge: &[u8; 16],
    nonce: u64,
    got: &[u8],
) -> bool {
    let Ok(mut mac) = Hmac::<Sha3_256>::new_from_slice(secret) else {
        return false;
    };
    mac.update(b"fimrh-join\0");
    mac.update(run.as_bytes());
    mac.update(b"\0");
    mac.update(challenge);
    mac.update(&nonce.to_le_bytes());
    mac.verify_slice(got).is_ok()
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
        let c = [7u8; 16];
        let p = proof(b"secret-1", "r1", &c, 9);
        assert!(proof_matches(b"secret-1", "r1", &c, 9, &p));
        assert!(!proof_matches(b"secret-2", "r1", &c, 9, &p));
        assert!(!proof_matches(b"secret-1", "r2", &c, 9, &p));
        assert!(!proof_matches(b"secret-1", "r1", &c, 8, &p));
        base().expect("the base config");
        worker_config("127.0.0.1:7447".parse().expect("addr")).expect("worker config");
        gateway_config("127.0.0.1:7447".parse().expect("addr")).expect("gateway config");
    }
}
