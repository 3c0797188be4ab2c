//! Signals: which ones end a process of a run, and how job control stays harmless.
//!
//! - SIGINT, SIGTERM, SIGHUP and SIGQUIT ask the process to stop: the first one is remembered
//!   for good ([`termination`]), so a SIGCONT (or any other signal) that follows cannot hide it.
//!   Every wait of this crate looks at it and returns [`crate::IpcError::Terminated`].
//! - SIGTSTP (Ctrl-Z) stops the process, as it does by default; SIGCONT continues it. Neither is
//!   a request to stop: a wait that a signal interrupts just goes on, and the time a process
//!   spent stopped is not counted as silence of its peers ([`Patience`]).
//!
//! iceoryx2 installs its own handlers the first time a node waits (they catch SIGTSTP, and
//! forget a SIGTERM once a SIGCONT follows it). [`install`] puts these handlers over them right
//! after: [`crate::open_node`] calls it, so every process with a node has them.

use nix::sys::signal::Signal;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// The signals that ask a process of a run to stop.
pub const TERMINATION_SIGNALS: [Signal; 4] = [
    Signal::SIGINT,
    Signal::SIGTERM,
    Signal::SIGHUP,
    Signal::SIGQUIT,
];

/// The number of the termination signal that arrived (0: none yet).
fn flag() -> &'static Arc<AtomicUsize> {
    static FLAG: OnceLock<Arc<AtomicUsize>> = OnceLock::new();
    FLAG.get_or_init(|| Arc::new(AtomicUsize::new(0)))
}

static INSTALLED: AtomicBool = AtomicBool::new(false);

/// True once [`install`] has installed every handler.
pub fn installed() -> bool {
    INSTALLED.load(Ordering::Relaxed)
}

/// Install the handlers of this module (once per process; later calls do nothing). Returns the
/// signals whose handler could not be installed (none on Linux).
pub fn install() -> Vec<Signal> {
    static FAILED: OnceLock<Vec<Signal>> = OnceLock::new();
    FAILED
        .get_or_init(|| {
            let mut failed = Vec::new();
            for s in TERMINATION_SIGNALS {
                let n = s as i32;
                let value = usize::try_from(n).unwrap_or(usize::MAX);
                if signal_hook::flag::register_usize(n, Arc::clone(flag()), value).is_err() {
                    failed.push(s);
                }
            }
            // Ctrl-Z stops the process as the default action would (iceoryx2 catches it).
            let always = Arc::new(AtomicBool::new(true));
            let tstp = Signal::SIGTSTP as i32;
            if signal_hook::flag::register_conditional_default(tstp, always).is_err() {
                failed.push(Signal::SIGTSTP);
            }
            INSTALLED.store(failed.is_empty(), Ordering::Relaxed);
            failed
        })
        .clone()
}

/// The termination signal that arrived, if one did.
pub fn termination() -> Option<Signal> {
    match flag().load(Ordering::Relaxed) {
        0 => None,
        n => Some(
            i32::try_from(n)
                .ok()
                .and_then(|n| Signal::try_from(n).ok())
                .unwrap_or(Signal::SIGTERM),
        ),
    }
}

/// Note that a termination was requested by other means (iceoryx2 saw SIGINT or SIGTERM first).
pub(crate) fn note_termination(signal: Signal) {
    let n = usize::try_from(signal as i32).unwrap_or(usize::MAX);
    let _ = flag().compare_exchange(0, n, Ordering::Relaxed, Ordering::Relaxed);
}

/// Longest step of a wait loop that counts in full towards its patience. The waits of this
/// crate look at their patience many times a second; a longer gap between two looks means the
/// process itself was not running (stopped with SIGSTOP or Ctrl-Z), and only this much of it
/// counts.
pub const MAX_COUNTED_STEP: Duration = Duration::from_millis(500);

/// How long a process has waited for a peer, counting only the time it was itself running: a
/// process stopped (SIGSTOP, Ctrl-Z) and continued does not find its peers silent for the time
/// it was stopped.
#[derive(Debug, Clone, Copy)]
pub struct Patience {
    limit: Duration,
    spent: Duration,
    last: Instant,
}

impl Patience {
    /// Patience of `limit`, starting now.
    pub fn new(limit: Duration) -> Self {
        Self {
            limit,
            spent: Duration::ZERO,
            last: Instant::now(),
        }
    }

    /// The limit.
    pub fn limit(&self) -> Duration {
        self.limit
    }

    /// The waiting counted so far (including the time since the last look, at most
    /// [`MAX_COUNTED_STEP`] of it).
    pub fn spent(&mut self) -> Duration {
        let now = Instant::now();
        self.spent += (now - self.last).min(MAX_COUNTED_STEP);
        self.last = now;
        self.spent
    }

    /// What is left of the limit.
    pub fn left(&mut self) -> Duration {
        self.limit.saturating_sub(self.spent())
    }

    /// True once the limit is spent.
    pub fn exhausted(&mut self) -> bool {
        self.spent() >= self.limit
    }

    /// Start again from zero.
    pub fn reset(&mut self) {
        self.spent = Duration::ZERO;
        self.last = Instant::now();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SIGCONT is not a termination signal. (A termination signal would end the other tests of
    /// this process: the fault tests send them to real processes.)
    #[test]
    fn a_continue_is_not_a_termination() {
        assert!(install().is_empty());
        nix::sys::signal::raise(Signal::SIGCONT).expect("raise");
        assert_eq!(termination(), None);
    }

    /// A gap between two looks longer than a loop's step counts only in part.
    #[test]
    fn patience_counts_a_long_gap_only_in_part() {
        let mut p = Patience::new(Duration::from_secs(3600));
        p.last -= Duration::from_secs(120);
        let spent = p.spent();
        assert!(
            spent <= MAX_COUNTED_STEP + Duration::from_millis(1),
            "{spent:?}"
        );
        assert!(!p.exhausted());
        let mut q = Patience::new(Duration::ZERO);
        assert!(q.exhausted());
    }
}
