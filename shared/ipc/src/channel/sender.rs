//! The sending side of a channel ([`Sender`]): a publisher, the notifier of the paired event,
//! and the samples it loans ahead of its sends.
//!
//! A sender tells its subscribers apart: participants (a subscriber whose node's name starts with
//! [`PARTICIPANT_PREFIX`]) get every message, and a send waits for a participant whose buffer is
//! full; observers (every other subscriber: iceoryx2's CLI, a Python client) get what their
//! buffer has room for, and a send never waits for them. So an observer that stops reading can
//! neither stall nor change a run.

use super::nodes::{node_names, LiveNodes};
use super::{open_err, open_pair, send_err, Backlog, IpcError, PubSub, MAX_SPARE, SEND_PATIENCE};
use crate::PARTICIPANT_PREFIX;
use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;
use std::cell::RefCell;
use std::collections::{HashMap, HashSet};
use std::fmt::Debug;
use std::sync::{Arc, Mutex};

/// The sending side of a channel: a publisher and the notifier of the paired event.
pub struct Sender<T: Debug + ZeroCopySend + 'static> {
    /// Samples loaned ahead of their sends ([`Sender::prepare`]); dropped (returned) first.
    spare: RefCell<Vec<SampleMut<ipc::Service, T, ()>>>,
    name: String,
    service: PubSub<T>,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    subscribers: RefCell<Subscribers>,
}

/// The subscribers a sender has seen, each classified once.
#[derive(Debug, Default)]
struct Subscribers {
    /// Subscriber port id → participant?
    known: HashMap<u128, bool>,
    /// The participants' subscriber port ids, shared with the backpressure handler.
    participants: Arc<Mutex<HashSet<u128>>>,
    /// Participants connected at the last look.
    connected: usize,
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
        let subscribers = Subscribers::default();
        let participants = Arc::clone(&subscribers.participants);
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(MAX_SPARE + 1)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |info: &BackpressureInfo| {
                // Every subscriber is looked at before each send, so one that is not known as a
                // participant here is an observer (a subscriber that connected since cannot
                // have filled its buffer yet).
                let participant = participants
                    .lock()
                    .map_or(true, |p| p.contains(&info.receiver_port_id));
                if !participant {
                    BackpressureAction::DiscardData
                } else if info.elapsed_time < SEND_PATIENCE {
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
            subscribers: RefCell::new(subscribers),
        })
    }

    /// Look at the connected subscribers: classify the new ones (by their node's name, which
    /// costs a look at every node of the host, once per new subscriber set), and count the
    /// participants.
    fn look(&self) {
        let mut subs = self.subscribers.borrow_mut();
        let mut unknown = Vec::new();
        let mut connected = 0;
        self.service.dynamic_config().list_subscribers(|d| {
            match subs.known.get(&d.subscriber_id.value()) {
                Some(true) => connected += 1,
                Some(false) => {}
                None => unknown.push((d.subscriber_id.value(), d.node_id)),
            }
            CallbackProgression::Continue
        });
        if !unknown.is_empty() {
            let names = node_names();
            let mut added = Vec::new();
            for (id, node) in unknown {
                let participant = names
                    .get(&node)
                    .is_some_and(|n| n.starts_with(PARTICIPANT_PREFIX));
                subs.known.insert(id, participant);
                if participant {
                    connected += 1;
                    added.push(id);
                }
            }
            if let Ok(mut p) = subs.participants.lock() {
                p.extend(added);
            }
        }
        subs.connected = connected;
    }

    fn send_error(&self, e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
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
        self.look();
        sample.send().map_err(|e| self.send_error(e))?;
        self.notifier.notify().map_err(|e| self.send_error(e))?;
        Ok(())
    }

    /// Participants currently subscribed (observers are not counted).
    pub fn subscribers(&self) -> usize {
        self.look();
        self.subscribers.borrow().connected
    }

    /// The nodes of the connected participants whose processes are alive (a killed process's
    /// subscriber stays connected until its stale resources are cleaned up).
    pub fn live_subscribers(&self, live: &LiveNodes) -> Vec<UniqueNodeId> {
        self.look();
        let subs = self.subscribers.borrow();
        let mut ids = Vec::new();
        self.service.dynamic_config().list_subscribers(|d| {
            let participant = subs.known.get(&d.subscriber_id.value()) == Some(&true);
            if participant && live.0.contains(&d.node_id) {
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
    /// only writes and publishes: a loan is slow when the caches are cold after a long compute,
    /// and that time is better spent before the compute than after it, on the way to the
    /// receiver.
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
