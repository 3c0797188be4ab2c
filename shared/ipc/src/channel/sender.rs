//! The sending side of a channel ([`Sender`]): a publisher, the notifier of the paired event,
//! and the samples it loans ahead of its sends.

use super::nodes::LiveNodes;
use super::{open_err, open_pair, send_err, Backlog, IpcError, PubSub, MAX_SPARE, SEND_PATIENCE};
use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;
use std::cell::RefCell;
use std::fmt::Debug;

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
