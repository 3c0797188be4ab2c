//! The frames after the join, bound to the session that joined.
//!
//! A join that proves the secret gives both ends a key of their own for that session
//! ([`crate::net::session_key`]: the secret, the run, the gateway's challenge and the worker's
//! nonce). Every frame after it (the welcome, problems, jobs, answers, heartbeats, the end) is
//! sealed with that key by ChaCha20-Poly1305 (RFC 8439): its body is encrypted, and its header and
//! a counter are authenticated with it. A peer that did not join cannot read a job, cannot answer
//! one, and cannot replay a frame it saw: each direction numbers its frames from 1, and the
//! receiver takes each number once, within a window of the last [`WINDOW`] numbers (two threads
//! of one sender may overtake each other on the way out).
//!
//! A sealed frame is the plain frame's 7-byte header, the counter (u64, little-endian), then the
//! encrypted body and its 16-byte tag. The nonce is the direction (u32) and the counter, so the
//! two directions of one key never share a nonce.

use crate::frame::{Header, Reader};
use chacha20poly1305::aead::{Aead, KeyInit, Payload};
use chacha20poly1305::{ChaCha20Poly1305, Key, Nonce};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, PoisonError};

/// How far behind the newest counter a frame may arrive and still be taken (once).
pub const WINDOW: u64 = 64;

/// The header's length, and the counter's.
const HEADER: usize = 7;
const COUNTER: usize = 8;
const TAG: usize = 16;

/// Which end of a session this is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// The gateway: it sends to the worker and hears the worker.
    Gateway,
    /// The remote worker.
    Worker,
}

impl End {
    /// The nonce's direction word of what this end sends.
    fn sends(self) -> u32 {
        match self {
            End::Gateway => 0,
            End::Worker => 1,
        }
    }
    fn hears(self) -> u32 {
        1 - self.sends()
    }
}

/// The frame numbers taken so far: the newest, and a bit for each of the [`WINDOW`] before it.
#[derive(Debug, Default, Clone, Copy)]
struct Window {
    newest: u64,
    seen: u64,
}

impl Window {
    /// True if `n` may be taken (new, and not too old).
    fn fresh(&self, n: u64) -> bool {
        if n == 0 {
            return false;
        }
        if n > self.newest {
            return true;
        }
        let back = self.newest - n;
        back < WINDOW && self.seen & (1 << back) == 0
    }

    /// Mark `n` taken (after [`Window::fresh`] said it may be).
    fn take(&mut self, n: u64) {
        if n > self.newest {
            let ahead = n - self.newest;
            self.seen = if ahead >= WINDOW {
                0
            } else {
                self.seen << ahead
            };
            self.seen |= 1;
            self.newest = n;
        } else {
            self.seen |= 1 << (self.newest - n);
        }
    }
}

/// One end of a joined session: its key, the next number it sends, the numbers it has taken.
pub struct Session {
    cipher: ChaCha20Poly1305,
    end: End,
    next: AtomicU64,
    taken: Mutex<Window>,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the key.
        f.debug_struct("Session")
            .field("end", &self.end)
            .field("next", &self.next)
            .finish_non_exhaustive()
    }
}

fn nonce(direction: u32, counter: u64) -> [u8; 12] {
    let mut n = [0u8; 12];
    n[..4].copy_from_slice(&direction.to_le_bytes());
    n[4..].copy_from_slice(&counter.to_le_bytes());
    n
}

impl Session {
    /// The `end` of the session whose key is `key`.
    pub fn new(key: &[u8; 32], end: End) -> Self {
        Self {
            cipher: ChaCha20Poly1305::new(Key::from_slice(key)),
            end,
            next: AtomicU64::new(1),
            taken: Mutex::new(Window::default()),
        }
    }

    /// `frame` (a plain frame from [`crate::frame::Writer`]) sealed for the other end.
    pub fn seal(&self, frame: &[u8]) -> Vec<u8> {
        let (header, body) = frame.split_at(HEADER.min(frame.len()));
        let n = self.next.fetch_add(1, Ordering::Relaxed);
        let mut aad = [0u8; HEADER + COUNTER];
        aad[..header.len()].copy_from_slice(header);
        aad[HEADER..].copy_from_slice(&n.to_le_bytes());
        let sealed = self
            .cipher
            .encrypt(
                Nonce::from_slice(&nonce(self.end.sends(), n)),
                Payload {
                    msg: body,
                    aad: &aad,
                },
            )
            // Encryption fails only for a body over 2^38 bytes; frames are at most MAX_FRAME.
            .unwrap_or_default();
        let mut out = Vec::with_capacity(aad.len() + sealed.len());
        out.extend_from_slice(&aad);
        out.extend_from_slice(&sealed);
        out
    }

    /// The header and the body of `frame`, a frame the other end sealed; Err (the reason) if it
    /// is not one: another key's, altered, cut, or a number already taken.
    pub fn open(&self, frame: &[u8]) -> Result<(Header, Vec<u8>), String> {
        if frame.len() < HEADER + COUNTER + TAG {
            return Err("a sealed frame cut short".into());
        }
        let (header, _) = Reader::open(&frame[..HEADER])?;
        let mut c = [0u8; COUNTER];
        c.copy_from_slice(&frame[HEADER..HEADER + COUNTER]);
        let n = u64::from_le_bytes(c);
        let mut taken = self.taken.lock().unwrap_or_else(PoisonError::into_inner);
        if !taken.fresh(n) {
            return Err(format!("frame number {n} again, or too old (a replay)"));
        }
        let body = self
            .cipher
            .decrypt(
                Nonce::from_slice(&nonce(self.end.hears(), n)),
                Payload {
                    msg: &frame[HEADER + COUNTER..],
                    aad: &frame[..HEADER + COUNTER],
                },
            )
            .map_err(|_| "a frame that is not sealed with this session's key".to_string())?;
        taken.take(n);
        Ok((header, body))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{Kind, Writer};

    fn pair() -> (Session, Session) {
        let key = [7u8; 32];
        (
            Session::new(&key, End::Gateway),
            Session::new(&key, End::Worker),
        )
    }

    fn job_frame(x: u64) -> Vec<u8> {
        Writer::new(Kind::Job).u64(x).u32(5).finish()
    }

    #[test]
    fn a_sealed_frame_opens_once_at_the_other_end_only() {
        let (g, w) = pair();
        let plain = job_frame(42);
        let sealed = g.seal(&plain);
        // The body is not in the clear.
        assert!(!sealed.windows(8).any(|b| b == 42u64.to_le_bytes()));
        let (h, body) = w.open(&sealed).expect("opens");
        assert_eq!(h.kind, Kind::Job);
        assert_eq!(body, plain[HEADER..]);
        // A replay is refused.
        assert!(w.open(&sealed).is_err());
        // The sender's own end cannot open it (the directions differ), nor can another key.
        let g2 = Session::new(&[7u8; 32], End::Gateway);
        assert!(g2.open(&g.seal(&plain)).is_err());
        let other = Session::new(&[8u8; 32], End::Worker);
        assert!(other.open(&g.seal(&plain)).is_err());
    }

    #[test]
    fn every_altered_byte_is_refused() {
        let (g, w) = pair();
        let sealed = g.seal(&job_frame(1));
        for i in 0..sealed.len() {
            let mut bad = sealed.clone();
            bad[i] ^= 0x01;
            assert!(w.open(&bad).is_err(), "byte {i} altered");
        }
        for n in 0..sealed.len() {
            assert!(w.open(&sealed[..n]).is_err(), "cut at {n}");
        }
        // A refused frame does not use up its number.
        assert!(w.open(&sealed).is_ok());
    }

    #[test]
    fn frames_that_overtake_each_other_are_taken_once_each() {
        let (g, w) = pair();
        let frames: Vec<Vec<u8>> = (0..200).map(|i| g.seal(&job_frame(i))).collect();
        // Reordered within the window: all taken.
        for i in [3usize, 1, 0, 2, 5, 4] {
            assert!(w.open(&frames[i]).is_ok(), "frame {i}");
        }
        for i in 0..6 {
            assert!(w.open(&frames[i]).is_err(), "frame {i} again");
        }
        // Far ahead, then one from more than the window back: refused as too old.
        assert!(w.open(&frames[150]).is_ok());
        assert!(w.open(&frames[150 - WINDOW as usize]).is_err());
        assert!(w.open(&frames[151 - WINDOW as usize]).is_ok());
        assert!(w.open(&frames[149]).is_ok());
        assert!(w.open(&frames[149]).is_err());
    }

    /// The window against a brute-force reference: a set of every number taken, and the rule
    /// "new, and within WINDOW of the newest".
    #[test]
    fn the_window_matches_a_set_of_every_number_taken() {
        let mut seed = 0x9e37_79b9_u64;
        let mut win = Window::default();
        let mut taken = std::collections::BTreeSet::new();
        for _ in 0..20_000 {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let newest = taken.iter().next_back().copied().unwrap_or(0u64);
            let n = (newest + 40).saturating_sub((seed >> 33) % 120);
            let expect = n != 0 && !taken.contains(&n) && n + WINDOW > newest;
            assert_eq!(win.fresh(n), expect, "n = {n}, newest = {newest}");
            if expect {
                win.take(n);
                taken.insert(n);
            }
        }
    }
}
