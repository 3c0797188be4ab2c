//! Notifiers and listeners on event services alone: the [`Nudger`] of a channel's receivers,
//! and the run's [`Control`] event (shutdown).

use super::nodes::check_signal;
use super::{notify_id, open_err, open_event, IpcError, NUDGE, SIGNAL_CHECK};
use crate::signals::Patience;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::time::Duration;

/// Nudges the receivers of a channel: "your next message comes soon, start polling" (see
/// [`Polling::WhenNudged`]). It is a notifier on the channel's event, so any process can nudge
/// any channel.
///
/// [`Polling::WhenNudged`]: super::Polling::WhenNudged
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
        self.wait_shutdown_or(node, timeout, || false)
    }

    /// Block until a shutdown is announced or `over()` says the run is over without it (for
    /// instance: the process that announces it has left). Err(Timeout) after `timeout`.
    pub fn wait_shutdown_or(
        &self,
        node: &Node<ipc::Service>,
        timeout: Duration,
        mut over: impl FnMut() -> bool,
    ) -> Result<(), IpcError> {
        let mut patience = Patience::new(timeout);
        loop {
            let mut seen = false;
            match self
                .listener
                .timed_wait(|a| seen |= a.id == crate::SHUTDOWN_EVENT, SIGNAL_CHECK)
            {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => {
                    return Err(IpcError::Receive {
                        service: self.name.clone(),
                        cause: Box::new(e),
                    })
                }
            }
            if seen || over() {
                return Ok(());
            }
            check_signal(node)?;
            if patience.exhausted() {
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
