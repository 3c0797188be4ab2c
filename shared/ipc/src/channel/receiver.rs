//! The receiving side of a channel ([`Receiver`]) and how it waits: polling or blocking on
//! the paired event, as [`WaitMode`] and [`Polling`] say.

use super::nodes::check_signal;
use super::{
    open_err, open_pair, Backlog, IpcError, PubSub, WaitMode, BURST_GAP, NUDGE, SIGNAL_CHECK,
    SPIN_WINDOW,
};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::cell::Cell;
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// When a receiver polls with [`WaitMode::Spin`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Polling {
    /// Whenever it waits, up to [`SPIN_WINDOW`] after its last message.
    Always,
    /// For [`BURST_GAP`] after each wait begins, and from a [`Nudger`]'s nudge until its message
    /// comes; otherwise it blocks. On a machine with more processes than cores this keeps the
    /// stages of a closed loop that are not next off the cores of those that are: a nudge from
    /// a stage upstream says when to start.
    ///
    /// [`Nudger`]: super::Nudger
    WhenNudged,
}

/// The receiving side of a channel: a subscriber and the listener of the paired event.
pub struct Receiver<T: Debug + ZeroCopySend + 'static> {
    name: String,
    service: PubSub<T>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    /// When a wait on this receiver last ended ready (or when it was opened): spinning stops
    /// [`SPIN_WINDOW`] after that, however the caller slices its waits.
    last_ready: Cell<Instant>,
    polling: Polling,
    /// When a nudge came that this receiver's message has not yet followed.
    nudged: Cell<Option<Instant>>,
}

impl<T: Debug + ZeroCopySend + 'static> Debug for Receiver<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Receiver")
            .field("name", &self.name)
            .finish()
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Receiver<T> {
    /// Open (or create) service `name` and a subscriber on it that gets every message
    /// ([`Backlog::Every`]).
    pub fn open(node: &Node<ipc::Service>, name: &str) -> Result<Self, IpcError> {
        Self::open_with(node, name, Backlog::Every)
    }

    /// Open (or create) service `name`, whose receivers keep the `backlog` it says, and a
    /// subscriber on it.
    pub fn open_with(
        node: &Node<ipc::Service>,
        name: &str,
        backlog: Backlog,
    ) -> Result<Self, IpcError> {
        let (service, event) = open_pair::<T>(node, name, backlog)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| open_err(name, e))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| open_err(name, e))?;
        Ok(Self {
            name: name.to_string(),
            service,
            subscriber,
            listener,
            last_ready: Cell::new(Instant::now()),
            polling: Polling::Always,
            nudged: Cell::new(None),
        })
    }

    /// The same receiver, polling as `polling` says.
    pub fn with_polling(mut self, polling: Polling) -> Self {
        self.polling = polling;
        self
    }

    /// Take the pending notifications (blocking for at most `timeout`), and note a nudge among
    /// them. Returns how many there were.
    fn take_events(&self, timeout: Option<Duration>) -> Result<u64, IpcError> {
        let mut nudge = false;
        let taken = match timeout {
            Some(t) => self.listener.timed_wait(|a| nudge |= a.id == NUDGE, t),
            None => self.listener.try_wait(|a| nudge |= a.id == NUDGE),
        };
        let n = match taken {
            Ok(n) => n,
            // Whether the signal asks to terminate is for `check_signal` to say: a SIGCONT,
            // for one, interrupts a wait too.
            Err(ListenerWaitError::InterruptSignal) => 0,
            Err(e) => return Err(self.receive_error(e)),
        };
        if nudge {
            self.nudged.set(Some(Instant::now()));
        }
        Ok(n)
    }

    fn receive_error(&self, cause: impl Into<super::Cause>) -> IpcError {
        IpcError::Receive {
            service: self.name.clone(),
            cause: cause.into(),
        }
    }

    /// The next message if one is there.
    pub fn try_recv(&self) -> Result<Option<T>, IpcError> {
        self.try_recv_map(|v| *v)
    }

    /// What `f` makes of the next message, read in place, if one is there.
    fn try_recv_map<R>(&self, f: impl FnOnce(&T) -> R) -> Result<Option<R>, IpcError> {
        self.subscriber
            .receive()
            .map(|s| s.map(|s| f(&s)))
            .map_err(|e| self.receive_error(e))
    }

    /// Wait for the next message for at most `timeout`, and return what `f` makes of it, read in
    /// place (a large message whose arrays are mostly unused is not copied whole).
    pub fn recv_map<R>(
        &self,
        node: &Node<ipc::Service>,
        mode: WaitMode,
        timeout: Duration,
        mut f: impl FnMut(&T) -> R,
    ) -> Result<R, IpcError> {
        let mut got = None;
        self.wait(node, mode, timeout, || {
            got = self.try_recv_map(&mut f)?;
            Ok(got.is_some())
        })?;
        got.ok_or_else(|| self.receive_error("woken without a message"))
    }

    /// True if a message is waiting.
    pub fn pending(&self) -> Result<bool, IpcError> {
        self.subscriber
            .has_samples()
            .map_err(|e| self.receive_error(e))
    }

    /// Wait for the next message for at most `timeout`.
    pub fn recv(
        &self,
        node: &Node<ipc::Service>,
        mode: WaitMode,
        timeout: Duration,
    ) -> Result<T, IpcError> {
        self.recv_map(node, mode, timeout, |v| *v)
    }

    /// Wait until `ready()` holds, for at most `timeout`, checking it whenever this receiver's
    /// event fires (a send on this channel) or, with
    /// [`WaitMode::Spin`], between polls. `ready` may look at other channels too.
    pub fn wait(
        &self,
        node: &Node<ipc::Service>,
        mode: WaitMode,
        timeout: Duration,
        mut ready: impl FnMut() -> Result<bool, IpcError>,
    ) -> Result<(), IpcError> {
        let start = Instant::now();
        let mut patience = crate::signals::Patience::new(timeout);
        let mut signal_checked = start;
        // Whether the notifications left by messages taken while polling have been drained,
        // so that a block waits for a new one.
        let mut drained = false;
        loop {
            if ready()? {
                self.last_ready.set(Instant::now());
                self.nudged.set(None);
                return Ok(());
            }
            let now = Instant::now();
            let waited = now - start;
            let left = patience.left();
            if left.is_zero() {
                return Err(IpcError::Timeout {
                    service: self.name.clone(),
                    timeout,
                });
            }
            let poll = mode == WaitMode::Spin
                && match self.polling {
                    Polling::Always => now - self.last_ready.get() < SPIN_WINDOW,
                    Polling::WhenNudged => {
                        waited < BURST_GAP
                            || self.nudged.get().is_some_and(|t| now - t < SPIN_WINDOW)
                    }
                };
            if poll {
                std::thread::yield_now();
                if signal_checked.elapsed() >= SIGNAL_CHECK {
                    check_signal(node)?;
                    signal_checked = Instant::now();
                }
            } else if mode == WaitMode::Spin && !drained {
                // A nudge may be among them; look once more before blocking.
                self.take_events(None)?;
                drained = true;
            } else {
                let slice = left.min(SIGNAL_CHECK);
                let woken = self.take_events(Some(slice))?;
                drained = true;
                // A signal that lands outside the wait is seen here, once per silent slice
                // (not before every wait: `Node::wait` sleeps, which costs a wake-up).
                if woken == 0 {
                    check_signal(node)?;
                }
            }
        }
    }

    /// Drain pending event notifications (after a burst of `try_recv`).
    pub fn drain_events(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    /// Publishers currently connected.
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }
}
