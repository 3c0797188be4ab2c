//! Pub-sub services paired with event services, opened with the QoS the runtime needs.

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::{NodeState, NodeView, NodeWaitFailure};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;
use std::cell::{Cell, RefCell};
use std::collections::HashSet;
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// How a receiver waits for its next message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitMode {
    /// Poll the subscriber, yielding the CPU between polls (lowest latency: on a free core a
    /// message is seen within microseconds, and a process that computes on the same core gets
    /// the CPU back at once, so spinning never starves it); after [`SPIN_WINDOW`] of silence,
    /// block on the event like [`WaitMode::Event`].
    Spin,
    /// Block on the paired event service: no CPU while idle.
    Event,
}

impl WaitMode {
    /// The name on the command line (`spin`, `event`).
    pub fn name(self) -> &'static str {
        match self {
            WaitMode::Spin => "spin",
            WaitMode::Event => "event",
        }
    }
}

impl std::str::FromStr for WaitMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [WaitMode::Spin, WaitMode::Event]
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown wait mode `{s}`, expected `spin` or `event`"))
    }
}

/// Silence after which a spinning receiver stops polling and blocks. Longer than a planning
/// step of the usual configs (dp at T = 5 takes about 50 ms here), so a closed loop keeps
/// polling from step to step, while an idle process stops using the CPU after this long.
///
/// A receiver never busy-waits without yielding: on a machine with more processes than cores
/// (2 cores here), a pure spin right after a send kept the receiver of that send off the core
/// for the whole spin (50 µs per hop, measured).
pub const SPIN_WINDOW: Duration = Duration::from_millis(200);
/// A receiver that polls only when nudged ([`Polling::WhenNudged`]) still polls this long after
/// each wait begins: the next job of a search, or the next move of a team, follows at once.
pub const BURST_GAP: Duration = Duration::from_micros(100);
/// The event id of a nudge ([`Nudger`]); a message's own notification has id 0.
const NUDGE: EventId = EventId::new(2);
/// Longest a blocked receiver sleeps before it checks for a termination signal.
const SIGNAL_CHECK: Duration = Duration::from_millis(50);
/// Longest a send waits for a full receiver before it gives up on that receiver.
const SEND_PATIENCE: Duration = Duration::from_secs(10);
/// Most samples a sender loans ahead of its sends ([`Sender::prepare`]): one per agent.
const MAX_SPARE: usize = crate::MAX_AGENTS;
/// Samples a subscriber buffers on a [`Backlog::Every`] channel.
const BUFFER: usize = 1024;
/// Most publishers (and notifiers) per service.
const MAX_PUBLISHERS: usize = 80;
/// Most subscribers (and listeners) per service.
const MAX_SUBSCRIBERS: usize = 80;
/// Most nodes per service. Every process of a run opens the control event; a process that was
/// killed keeps its place until its resources are cleaned up, so there is room for restarts
/// beyond the [`crate::MAX_WORKERS`] workers and the three stages (iceoryx2's default is 20).
const MAX_NODES: usize = 80;

/// Failures of the IPC layer; each names the service or node.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IpcError {
    /// The node could not be created.
    #[error("cannot create node `{name}`: {reason}")]
    Node {
        /// Node name.
        name: String,
        /// Why.
        reason: String,
    },
    /// A service or port could not be opened.
    #[error("cannot open service `{service}`: {reason}")]
    Open {
        /// Service name.
        service: String,
        /// Why.
        reason: String,
    },
    /// Sending failed.
    #[error("cannot send on `{service}`: {reason}")]
    Send {
        /// Service name.
        service: String,
        /// Why.
        reason: String,
    },
    /// Receiving failed.
    #[error("cannot receive on `{service}`: {reason}")]
    Receive {
        /// Service name.
        service: String,
        /// Why.
        reason: String,
    },
    /// Nothing arrived in time.
    #[error("nothing arrived on `{service}` within {timeout:?}")]
    Timeout {
        /// Service name.
        service: String,
        /// The deadline.
        timeout: Duration,
    },
    /// SIGINT or SIGTERM.
    #[error("stopped by a termination signal")]
    Terminated,
}

fn open_err(service: &str, e: impl Debug) -> IpcError {
    IpcError::Open {
        service: service.to_string(),
        reason: format!("{e:?}"),
    }
}

fn send_err(service: &str, e: impl Debug) -> IpcError {
    IpcError::Send {
        service: service.to_string(),
        reason: format!("{e:?}"),
    }
}

/// Notify the listeners of `notifier`'s event (service `name`) with event `id`.
fn notify_id(notifier: &Notifier<ipc::Service>, id: EventId, name: &str) -> Result<(), IpcError> {
    notifier
        .notify_with_custom_event_id(id)
        .map(|_| ())
        .map_err(|e| send_err(name, e))
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| open_err(name, e))
}

/// Create the node of a role (stale resources of dead nodes are removed by iceoryx2 on
/// creation).
pub fn open_node(name: &str) -> Result<Node<ipc::Service>, IpcError> {
    quiet_defaults();
    let node_name = NodeName::new(name).map_err(|e| IpcError::Node {
        name: name.to_string(),
        reason: format!("{e:?}"),
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::Node {
            name: name.to_string(),
            reason: format!("{e:?}"),
        })
}

/// iceoryx2 warns that it runs on its default config, which is intended here (its own tools see
/// the runtime with the same defaults); keep its log to errors unless IOX2_LOG_LEVEL says
/// otherwise.
fn quiet_defaults() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// Err(Terminated) if a termination signal arrived.
fn check_signal(node: &Node<ipc::Service>) -> Result<(), IpcError> {
    match node.wait(Duration::ZERO) {
        Ok(()) => Ok(()),
        Err(NodeWaitFailure::Interrupt | NodeWaitFailure::TerminationRequest) => {
            Err(IpcError::Terminated)
        }
    }
}

/// What a receiver that falls behind is left with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backlog {
    /// Every message, in order: a send to a receiver that holds `BUFFER` (1024) unread
    /// messages waits for it, for at most `SEND_PATIENCE` (10 s), and then fails.
    Every,
    /// Only the newest message: a send replaces a message its receiver has not read, and never
    /// waits. For a channel where only the latest message matters (the planner's problems), so
    /// that a receiver that stopped reading cannot stall its sender.
    Newest,
}

type PubSub<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// Open (or create) the pub-sub service `name` and its event service. Both sides of a channel
/// must ask for the same `backlog` (iceoryx2 refuses to open it otherwise).
fn open_pair<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    backlog: Backlog,
) -> Result<(PubSub<T>, EventService), IpcError> {
    let sn = service_name(name)?;
    let (buffer, overflow) = match backlog {
        Backlog::Every => (BUFFER, false),
        Backlog::Newest => (1, true),
    };
    let pubsub = node
        .service_builder(&sn)
        .publish_subscribe::<T>()
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .subscriber_max_buffer_size(buffer)
        .history_size(0)
        .enable_safe_overflow(overflow)
        .open_or_create()
        .map_err(|e| open_err(name, e))?;
    Ok((pubsub, open_event(node, name)?))
}

/// Open (or create) the event service `name` with the runtime's port limits.
fn open_event(node: &Node<ipc::Service>, name: &str) -> Result<EventService, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(MAX_PUBLISHERS)
        .max_listeners(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| open_err(name, e))
}

/// The sending side of a channel: a publisher and the notifier of the paired event.
pub struct Sender<T: Debug + ZeroCopySend + 'static> {
    /// Samples loaned ahead of their sends ([`Sender::prepare`]); dropped (returned) first.
    spare: RefCell<Vec<SampleMut<ipc::Service, T, ()>>>,
    name: String,
    service: PubSub<T>,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
}

impl<T: Debug + ZeroCopySend + 'static> Debug for Sender<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sender").field("name", &self.name).finish()
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Sender<T> {
    /// Open (or create) service `name` and a publisher on it, delivering every message
    /// ([`Backlog::Every`]). A send to a full receiver retries for at most `SEND_PATIENCE` and
    /// then fails, so a dead subscriber cannot hang the sender.
    pub fn open(node: &Node<ipc::Service>, name: &str) -> Result<Self, IpcError> {
        Self::open_with(node, name, Backlog::Every)
    }

    /// Open (or create) service `name`, whose receivers keep the `backlog` it says, and a
    /// publisher on it.
    pub fn open_with(
        node: &Node<ipc::Service>,
        name: &str,
        backlog: Backlog,
    ) -> Result<Self, IpcError> {
        let (service, event) = open_pair::<T>(node, name, backlog)?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(MAX_SPARE + 1)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(|info: &BackpressureInfo| {
                if info.elapsed_time < SEND_PATIENCE {
                    std::thread::yield_now();
                    BackpressureAction::Retry
                } else {
                    BackpressureAction::DiscardDataAndFail
                }
            })
            .create()
            .map_err(|e| open_err(name, e))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| open_err(name, e))?;
        Ok(Self {
            spare: RefCell::new(Vec::with_capacity(MAX_SPARE)),
            name: name.to_string(),
            service,
            publisher,
            notifier,
        })
    }

    fn send_error(&self, e: impl Debug) -> IpcError {
        send_err(&self.name, e)
    }

    /// A fresh sample that holds `value`.
    fn loan(&self, value: T) -> Result<SampleMut<ipc::Service, T, ()>, IpcError> {
        Ok(self
            .publisher
            .loan_uninit()
            .map_err(|e| self.send_error(e))?
            .write_payload(value))
    }

    /// Send a copy of `value` (into a sample loaned by [`Sender::prepare`] if one is left) and
    /// notify the receivers.
    pub fn send(&self, value: &T) -> Result<(), IpcError> {
        let spare = self.spare.borrow_mut().pop();
        let sample = match spare {
            Some(mut sample) => {
                *sample.payload_mut() = *value;
                sample
            }
            None => self.loan(*value)?,
        };
        self.publish(sample)
    }

    fn publish(&self, sample: SampleMut<ipc::Service, T, ()>) -> Result<(), IpcError> {
        sample.send().map_err(|e| self.send_error(e))?;
        self.notifier.notify().map_err(|e| self.send_error(e))?;
        Ok(())
    }

    /// Subscribers currently connected.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// The nodes of the connected subscribers whose processes are alive (a killed process's
    /// subscriber stays connected until its stale resources are cleaned up).
    pub fn live_subscribers(&self, live: &LiveNodes) -> Vec<UniqueNodeId> {
        let mut ids = Vec::new();
        self.service.dynamic_config().list_subscribers(|d| {
            if live.0.contains(&d.node_id) {
                ids.push(d.node_id);
            }
            CallbackProgression::Continue
        });
        ids
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl<T: Debug + ZeroCopySend + Copy + Default + 'static> Sender<T> {
    /// Loan samples ahead of the sends, until `n` (at most one per agent) are waiting. A send then
    /// only writes and publishes: the loan costs 2–3 µs when the caches are cold after a long
    /// compute (measured here), which is better spent before that compute than after it, on the
    /// way to the receiver.
    pub fn prepare(&self, n: usize) -> Result<(), IpcError> {
        let mut spare = self.spare.borrow_mut();
        while spare.len() < n.min(MAX_SPARE) {
            spare.push(self.loan(T::default())?);
        }
        Ok(())
    }

    /// Build the message in place, in a sample that holds `T::default()` until `build` writes
    /// it (loaned by [`Sender::prepare`] if one is left), and send it: a large message whose
    /// arrays are mostly unused is neither built elsewhere nor copied.
    pub fn send_with(&self, build: impl FnOnce(&mut T)) -> Result<(), IpcError> {
        let spare = self.spare.borrow_mut().pop();
        let mut sample = match spare {
            Some(sample) => sample,
            None => self.loan(T::default())?,
        };
        build(sample.payload_mut());
        self.publish(sample)
    }
}

/// When a receiver polls with [`WaitMode::Spin`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Polling {
    /// Whenever it waits, up to [`SPIN_WINDOW`] after its last message.
    Always,
    /// For [`BURST_GAP`] after each wait begins, and from a [`Nudger`]'s nudge until its message
    /// comes; otherwise it blocks. On a machine with more processes than cores this keeps the
    /// stages of a closed loop that are not next off the cores of those that are: a nudge from
    /// a stage upstream says when to start.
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
            Err(e) => return Err(self.receive_error(format!("{e:?}"))),
        };
        if nudge {
            self.nudged.set(Some(Instant::now()));
        }
        Ok(n)
    }

    fn receive_error(&self, reason: String) -> IpcError {
        IpcError::Receive {
            service: self.name.clone(),
            reason,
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
            .map_err(|e| self.receive_error(format!("{e:?}")))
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
        got.ok_or_else(|| self.receive_error("woken without a message".into()))
    }

    /// True if a message is waiting.
    pub fn pending(&self) -> Result<bool, IpcError> {
        self.subscriber
            .has_samples()
            .map_err(|e| self.receive_error(format!("{e:?}")))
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
            if waited >= timeout {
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
                let slice = (timeout - waited).min(SIGNAL_CHECK);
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

/// Nudges the receivers of a channel: "your next message comes soon, start polling" (see
/// [`Polling::WhenNudged`]). It is a notifier on the channel's event, so any process can nudge
/// any channel.
pub struct Nudger {
    name: String,
    notifier: Notifier<ipc::Service>,
}

impl Debug for Nudger {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Nudger").field("name", &self.name).finish()
    }
}

impl Nudger {
    /// Open (or create) the event of channel `name` and a notifier on it.
    pub fn open(node: &Node<ipc::Service>, name: &str) -> Result<Self, IpcError> {
        let notifier = open_event(node, name)?
            .notifier_builder()
            .create()
            .map_err(|e| open_err(name, e))?;
        Ok(Self {
            name: name.to_string(),
            notifier,
        })
    }

    /// Nudge every receiver of the channel.
    pub fn nudge(&self) -> Result<(), IpcError> {
        notify_id(&self.notifier, NUDGE, &self.name)
    }
}

/// The run's control event (shutdown).
pub struct Control {
    name: String,
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
}

impl Debug for Control {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Control").field("name", &self.name).finish()
    }
}

impl Control {
    /// Open the control event service.
    pub fn open(node: &Node<ipc::Service>, name: &str) -> Result<Self, IpcError> {
        let event = open_event(node, name)?;
        Ok(Self {
            name: name.to_string(),
            notifier: event
                .notifier_builder()
                .create()
                .map_err(|e| open_err(name, e))?,
            listener: event
                .listener_builder()
                .create()
                .map_err(|e| open_err(name, e))?,
        })
    }

    /// Tell everyone to shut down.
    pub fn shutdown(&self) -> Result<(), IpcError> {
        notify_id(&self.notifier, crate::SHUTDOWN_EVENT, &self.name)
    }

    /// Block until a shutdown is announced (Err(Timeout) after `timeout`).
    pub fn wait_shutdown(
        &self,
        node: &Node<ipc::Service>,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        let start = Instant::now();
        loop {
            let mut seen = false;
            self.listener
                .timed_wait(|a| seen |= a.id == crate::SHUTDOWN_EVENT, SIGNAL_CHECK)
                .map_err(|e| IpcError::Receive {
                    service: self.name.clone(),
                    reason: format!("{e:?}"),
                })?;
            if seen {
                return Ok(());
            }
            check_signal(node)?;
            if start.elapsed() > timeout {
                return Err(IpcError::Timeout {
                    service: self.name.clone(),
                    timeout,
                });
            }
        }
    }

    /// True if a shutdown was announced since the last call.
    pub fn shutdown_requested(&self) -> bool {
        let mut seen = false;
        let _ = self
            .listener
            .try_wait(|a| seen |= a.id == crate::SHUTDOWN_EVENT);
        seen
    }
}

/// The nodes on this host whose processes are alive, at one moment.
#[derive(Debug, Clone, Default)]
pub struct LiveNodes(HashSet<UniqueNodeId>);

impl LiveNodes {
    /// Look at every node on this host.
    pub fn scan() -> Self {
        let mut ids = HashSet::new();
        for_each_node(|state| {
            if let NodeState::Alive(view) = state {
                ids.insert(*view.id());
            }
        });
        Self(ids)
    }
}

/// How many nodes on this host are dead (their processes ended without cleaning up).
pub fn dead_nodes() -> usize {
    let mut n = 0;
    for_each_node(|state| n += usize::from(matches!(state, NodeState::Dead(_))));
    n
}

/// Call `f` with the state of every node on this host (cost: one directory listing and one
/// liveness check per node).
fn for_each_node(mut f: impl FnMut(NodeState<ipc::Service>)) {
    quiet_defaults();
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        f(state);
        CallbackProgression::Continue
    });
}

/// Remove the resources of every dead node on this host (what iceoryx2 also does when a node
/// is created); returns how many were removed.
pub fn cleanup_dead_nodes(node: &Node<ipc::Service>) -> u64 {
    node.try_cleanup_dead_nodes().cleanups
}

/// Wait until `ready()` holds, checking every millisecond, for at most `timeout`.
pub fn wait_until(
    node: &Node<ipc::Service>,
    what: &str,
    timeout: Duration,
    mut ready: impl FnMut() -> bool,
) -> Result<(), IpcError> {
    let start = Instant::now();
    while !ready() {
        if start.elapsed() > timeout {
            return Err(IpcError::Timeout {
                service: what.to_string(),
                timeout,
            });
        }
        check_signal(node)?;
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Estimate, Measurement, Move};

    fn service(what: &str) -> String {
        format!("fimrh/test-channel-{}/{what}", std::process::id())
    }

    /// A sample built in place holds zeros wherever the builder wrote nothing, even in a chunk
    /// that carried a full message before; copies sent through loaned samples arrive in order.
    #[test]
    fn in_place_sends_start_from_zero_and_loaned_copies_keep_their_order() {
        let node = open_node("fimrh-test-channel").expect("node");
        let name = service("estimates");
        let tx = Sender::<Estimate>::open(&node, &name).expect("sender");
        let rx = Receiver::<Estimate>::open(&node, &name).expect("receiver");
        let full = Estimate {
            step: 1,
            sensors: MAX_SENSORS_U32,
            params: [[7.0; 5]; crate::MAX_SENSORS],
            information: [[3.0; 25]; crate::MAX_SENSORS],
            ..Estimate::default()
        };
        for round in 0..4u64 {
            tx.send(&full).expect("send");
            let got = rx.recv(&node, WaitMode::Spin, Duration::from_secs(5));
            assert_eq!(
                got.expect("full").information[crate::MAX_SENSORS - 1][24],
                3.0
            );
            tx.prepare(1).expect("prepare");
            tx.send_with(|e| {
                e.step = 2 + round;
                e.sensors = 2;
                e.params[1] = [1.0, 2.0, 3.0, 4.0, 5.0];
            })
            .expect("send_with");
            let got = rx
                .recv(&node, WaitMode::Event, Duration::from_secs(5))
                .expect("built");
            assert_eq!(got.step, 2 + round);
            assert_eq!(got.params[1], [1.0, 2.0, 3.0, 4.0, 5.0]);
            assert_eq!(got.params[0], [0.0; 5]);
            assert!(got.params[2..].iter().all(|p| *p == [0.0; 5]));
            assert!(got.information.iter().flatten().all(|v| *v == 0.0));
        }

        let name = service("measurements");
        let tx = Sender::<Measurement>::open(&node, &name).expect("sender");
        let rx = Receiver::<Measurement>::open(&node, &name).expect("receiver");
        tx.prepare(3).expect("prepare");
        for step in 0..5 {
            tx.send(&Measurement {
                step,
                ..Measurement::default()
            })
            .expect("send");
        }
        for step in 0..5 {
            let m = rx.recv(&node, WaitMode::Spin, Duration::from_secs(5));
            assert_eq!(m.expect("measurement").step, step);
        }
        assert!(rx.try_recv().expect("try_recv").is_none());
    }

    const MAX_SENSORS_U32: u32 = crate::MAX_SENSORS as u32;

    /// On a [`Backlog::Newest`] channel a receiver that does not read holds only the newest
    /// message, and sends to it never wait: far more sends than an [`Backlog::Every`] receiver
    /// buffers go through at once. Both sides must ask for the same backlog.
    #[test]
    fn a_receiver_that_stops_reading_keeps_the_newest_message_and_never_stalls_its_sender() {
        let node = open_node("fimrh-test-backlog").expect("node");
        let name = service("problems");
        let tx = Sender::<Move>::open_with(&node, &name, Backlog::Newest).expect("sender");
        let idle = Receiver::<Move>::open_with(&node, &name, Backlog::Newest).expect("receiver");
        let reading = Receiver::<Move>::open_with(&node, &name, Backlog::Newest).expect("reader");
        let sends = 3 * BUFFER as u64;
        for step in 0..sends {
            tx.send(&Move {
                step,
                ..Move::default()
            })
            .expect("a send to a receiver that does not read");
            let m = reading.recv(&node, WaitMode::Spin, Duration::from_secs(5));
            assert_eq!(m.expect("the reading receiver").step, step);
        }
        let newest = idle.try_recv().expect("try_recv").expect("the newest");
        assert_eq!(newest.step, sends - 1);
        assert!(idle.try_recv().expect("try_recv").is_none());
        assert!(
            Receiver::<Move>::open(&node, &name).is_err(),
            "a receiver that asks for every message of a Newest channel"
        );
    }

    /// How often a spinning wait of `wait` on `rx` that times out looks for its message after
    /// its first millisecond (a poll, or a wake-up when it blocks).
    fn looks_in_silent_wait(
        node: &Node<ipc::Service>,
        rx: &Receiver<Move>,
        wait: Duration,
    ) -> usize {
        let start = Instant::now();
        let mut looks = 0;
        let r = rx.wait(node, WaitMode::Spin, wait, || {
            looks += usize::from(start.elapsed() > Duration::from_millis(1));
            Ok(false)
        });
        assert!(matches!(r, Err(IpcError::Timeout { .. })), "{r:?}");
        looks
    }

    /// A receiver that polls only when nudged blocks while it is not (it looks once per
    /// SIGNAL_CHECK slice), polls once nudged, and gets its message either way; one that always
    /// polls polls. (Polls are counted, not CPU time: on a loaded machine a yielding poller may
    /// run only once per scheduler tick, 4 ms here, which still makes dozens of polls.)
    #[test]
    fn a_receiver_polls_when_nudged_and_blocks_otherwise() {
        let node = open_node("fimrh-test-nudge").expect("node");
        let name = service("moves");
        let tx = Sender::<Move>::open(&node, &name).expect("sender");
        let nudger = Nudger::open(&node, &name).expect("nudger");
        let nudged = Receiver::<Move>::open(&node, &name)
            .expect("receiver")
            .with_polling(Polling::WhenNudged);
        let always = Receiver::<Move>::open(&node, &name).expect("receiver");
        // Shorter than SPIN_WINDOW, which the always-polling receiver counts from its opening.
        let wait = Duration::from_millis(150);
        let slices = (wait.as_millis() / SIGNAL_CHECK.as_millis()) as usize;

        let spun = looks_in_silent_wait(&node, &always, wait);
        let blocked = looks_in_silent_wait(&node, &nudged, wait);
        assert!(
            blocked <= slices + 2,
            "un-nudged: {blocked} looks in {wait:?}"
        );
        assert!(
            spun > 10 * (slices + 2),
            "always polling: {spun} looks in {wait:?}"
        );
        nudger.nudge().expect("nudge");
        let polled = looks_in_silent_wait(&node, &nudged, wait);
        assert!(
            polled > 10 * (slices + 2),
            "nudged: {polled} looks in {wait:?}"
        );

        // A message wakes a blocked receiver, and a nudge does not stand in for one.
        tx.send(&Move {
            step: 9,
            ..Move::default()
        })
        .expect("send");
        for rx in [&nudged, &always] {
            let m = rx.recv(&node, WaitMode::Spin, Duration::from_secs(5));
            assert_eq!(m.expect("move").step, 9);
        }
        nudger.nudge().expect("nudge");
        assert!(nudged.try_recv().expect("try_recv").is_none());
    }
}
