//! The protocol's one description: its version, the compile-time limits, the layout of every
//! message and the services a run opens with their settings. `fimrh protocol layout` prints
//! [`describe`] as JSON, the Python client builds its ctypes mirrors from that JSON, and
//! docs/protocol.md explains it.
//!
//! To change the protocol, change the message types in `messages.rs`, the services here, and
//! [`PROTOCOL_VERSION`]; then regenerate the Python client's copy of the description
//! (`fimrh protocol layout > clients/python/fimrh/client/protocol.json`; a test compares them).

use crate::{
    Estimate, Job, JobResult, Measurement, Move, Problem, WirePlan, MAX_AGENTS, MAX_DEPTH,
    MAX_HORIZON, MAX_SENSORS, MAX_WORKERS,
};
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
use serde::Serialize;
use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of};

/// The protocol's version: raised on every change of a message, a service or a rule. Every
/// service of a run carries it as the attribute [`ATTR_PROTOCOL`], and a process that asks for
/// another version cannot open the run's services.
pub const PROTOCOL_VERSION: u32 = 1;

/// The attribute that holds [`PROTOCOL_VERSION`] on every service of a run.
pub const ATTR_PROTOCOL: &str = "fimrh.protocol";

/// A subscriber is a participant of a run (every message reaches it; a send waits for it when
/// its buffer is full) if the name of its iceoryx2 node starts with this. Any other subscriber
/// is an observer: a send never waits for it, and a message its full buffer has no room for is
/// not delivered to it.
pub const PARTICIPANT_PREFIX: &str = "fimrh-";

/// The compile-time limits, as (attribute key, value): the array sizes of the messages and the
/// most workers a run's services are sized for. Every service carries them as attributes.
pub fn limits() -> [(&'static str, usize); 5] {
    [
        ("fimrh.max_sensors", MAX_SENSORS),
        ("fimrh.max_agents", MAX_AGENTS),
        ("fimrh.max_horizon", MAX_HORIZON),
        ("fimrh.max_depth", MAX_DEPTH),
        ("fimrh.max_workers", MAX_WORKERS),
    ]
}

/// Every attribute of a run's services: the protocol version, then the limits.
pub fn attributes() -> Vec<(&'static str, String)> {
    let mut v = vec![(ATTR_PROTOCOL, PROTOCOL_VERSION.to_string())];
    v.extend(limits().iter().map(|&(k, n)| (k, n.to_string())));
    v
}

/// One field of a message.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FieldLayout {
    /// The Rust field name.
    pub name: &'static str,
    /// Byte offset in the message.
    pub offset: usize,
    /// Bytes.
    pub size: usize,
    /// The element type: `u8`, `u32`, `u64`, `f64`, or a message type name (`fimrh::WirePlan`).
    pub element: &'static str,
    /// Array dimensions, outermost first; empty for a single value.
    pub shape: Vec<usize>,
}

/// One message type.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MessageLayout {
    /// The iceoryx2 type name every process must use (`#[type_name]`).
    pub type_name: String,
    /// The Rust type.
    pub rust: &'static str,
    /// `size_of`.
    pub size: usize,
    /// `align_of`.
    pub align: usize,
    /// The fields in declaration order (`#[repr(C)]`: offsets increase).
    pub fields: Vec<FieldLayout>,
}

/// The type of a message field, as the layout names it.
pub trait WireField {
    /// The element type (see [`FieldLayout::element`]).
    const ELEMENT: &'static str;
    /// Append the array dimensions, outermost first.
    fn shape(_dims: &mut Vec<usize>) {}
}

impl WireField for u8 {
    const ELEMENT: &'static str = "u8";
}
impl WireField for u32 {
    const ELEMENT: &'static str = "u32";
}
impl WireField for u64 {
    const ELEMENT: &'static str = "u64";
}
impl WireField for f64 {
    const ELEMENT: &'static str = "f64";
}
impl WireField for WirePlan {
    const ELEMENT: &'static str = "fimrh::WirePlan";
}
impl<T: WireField, const N: usize> WireField for [T; N] {
    const ELEMENT: &'static str = T::ELEMENT;
    fn shape(dims: &mut Vec<usize>) {
        dims.push(N);
        T::shape(dims);
    }
}

/// The layout of a field of `S` at `offset`, its type taken from the accessor `_get`.
fn field<S, F: WireField>(name: &'static str, offset: usize, _get: fn(&S) -> &F) -> FieldLayout {
    let mut shape = Vec::new();
    F::shape(&mut shape);
    FieldLayout {
        name,
        offset,
        size: size_of::<F>(),
        element: F::ELEMENT,
        shape,
    }
}

/// The iceoryx2 type name of `T` (what its `#[type_name]` says).
pub fn type_name<T: ZeroCopySend>() -> String {
    TypeDetail::new::<T>(TypeVariant::FixedSize)
        .type_name()
        .to_string()
}

/// The layout of message `$t` with every field listed: the compiler refuses a list that misses
/// a field (the destructuring below) or names one that does not exist.
macro_rules! layout {
    ($t:ident { $($f:ident),* $(,)? }) => {{
        #[allow(dead_code)]
        fn every_field_is_listed(m: &$t) {
            let $t { $($f: _),* } = m;
        }
        MessageLayout {
            type_name: type_name::<$t>(),
            rust: stringify!($t),
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$(field(stringify!($f), offset_of!($t, $f), |m: &$t| &m.$f)),*],
        }
    }};
}

/// Every message type, nested types first.
pub fn messages() -> Vec<MessageLayout> {
    vec![
        layout!(Measurement {
            step,
            agent,
            sensors,
            position,
            rss,
            noise_var,
            sent_ns
        }),
        layout!(Estimate {
            step,
            sensors,
            agents,
            positions,
            params,
            noise_var,
            information,
            trace,
            seconds,
            sent_ns
        }),
        layout!(Move {
            step,
            agent,
            index,
            u,
            cost,
            sent_ns
        }),
        layout!(Problem {
            seq,
            step,
            agent,
            sensors,
            agents,
            keep_away_len,
            positions,
            keep_away,
            params,
            noise_var,
            information
        }),
        layout!(WirePlan { cost, moves, len }),
        layout!(Job {
            seq,
            id,
            prefix_len,
            prefix,
            incumbent,
            budget_ns
        }),
        layout!(JobResult {
            seq,
            id,
            worker,
            best,
            leaves,
            leaves_skipped,
            subtrees_pruned,
            finished,
            lower_bound
        }),
    ]
}

/// What a receiver that falls behind is left with, as the protocol names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BacklogName {
    /// Every message in order ([`crate::Backlog::Every`]).
    Every,
    /// The newest only ([`crate::Backlog::Newest`]).
    Newest,
}

/// One service of a run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ServiceLayout {
    /// The name after `fimrh/<run id>/`; `{k}` stands for a worker index.
    pub name: &'static str,
    /// The payload's type name; none for an event service alone.
    pub payload: Option<String>,
    /// The role that publishes (or, for the control event, notifies).
    pub from: &'static str,
    /// The roles that subscribe (or listen).
    pub to: Vec<&'static str>,
    /// The backlog; none for an event service alone.
    pub backlog: Option<BacklogName>,
    /// `subscriber_max_buffer_size`; none for an event service alone.
    pub buffer: Option<usize>,
    /// `enable_safe_overflow`; none for an event service alone.
    pub safe_overflow: Option<bool>,
}

/// The settings every participant opens a service with (both the pub-sub and the event
/// service of a name). An opener that sets a limit above these cannot open the service; one
/// that sets none (an observer) can.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Settings {
    /// `max_publishers` (and `max_notifiers`).
    pub max_publishers: usize,
    /// `max_subscribers` (and `max_listeners`).
    pub max_subscribers: usize,
    /// `max_nodes`.
    pub max_nodes: usize,
    /// `history_size`.
    pub history_size: usize,
}

/// The event ids on the event service beside each pub-sub service, and on the control event.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct EventIds {
    /// A message was sent (the sender notifies after each send).
    pub message: usize,
    /// The run is over (on the control event).
    pub shutdown: usize,
    /// "Your next message comes soon" (see the channel's `Nudger`).
    pub nudge: usize,
}

/// The node name each role's process uses.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct NodeNames {
    /// The world.
    pub world: &'static str,
    /// The estimator.
    pub estimator: &'static str,
    /// The planner coordinator.
    pub coordinator: &'static str,
    /// Worker k: this with `{k}` replaced.
    pub worker: &'static str,
    /// The launcher.
    pub launcher: &'static str,
}

/// The whole description (what `fimrh protocol layout` prints).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Description {
    /// [`PROTOCOL_VERSION`].
    pub version: u32,
    /// The iceoryx2 version the runtime is built with (clients must use the same).
    pub iceoryx2: &'static str,
    /// Service names start with this, `<run id>` replaced.
    pub root: &'static str,
    /// The attributes every service carries (version and limits), key to value.
    pub attributes: BTreeMap<&'static str, String>,
    /// The limits by name (`max_sensors`, …).
    pub limits: BTreeMap<&'static str, usize>,
    /// See [`PARTICIPANT_PREFIX`].
    pub participant_prefix: &'static str,
    /// The node name of each role.
    pub nodes: NodeNames,
    /// See [`EventIds`].
    pub events: EventIds,
    /// See [`Settings`].
    pub settings: Settings,
    /// Every service of a run.
    pub services: Vec<ServiceLayout>,
    /// Every message type.
    pub messages: Vec<MessageLayout>,
}

/// The iceoryx2 version the runtime uses.
pub const ICEORYX2_VERSION: &str = "0.10.0";

/// The protocol, described whole.
pub fn describe() -> Description {
    use crate::channel::{BUFFER, MAX_NODES, MAX_PUBLISHERS, MAX_SUBSCRIBERS};
    let every = |name, payload: String, from, to: Vec<&'static str>| ServiceLayout {
        name,
        payload: Some(payload),
        from,
        to,
        backlog: Some(BacklogName::Every),
        buffer: Some(BUFFER),
        safe_overflow: Some(false),
    };
    let services = vec![
        every(
            "measurements",
            type_name::<Measurement>(),
            "world",
            vec!["estimator"],
        ),
        every(
            "estimates",
            type_name::<Estimate>(),
            "estimator",
            vec!["coordinator"],
        ),
        every("moves", type_name::<Move>(), "coordinator", vec!["world"]),
        ServiceLayout {
            name: "planner/problems",
            payload: Some(type_name::<Problem>()),
            from: "coordinator",
            to: vec!["worker"],
            backlog: Some(BacklogName::Newest),
            buffer: Some(1),
            safe_overflow: Some(true),
        },
        every(
            "planner/jobs/{k}",
            type_name::<Job>(),
            "coordinator",
            vec!["worker"],
        ),
        every(
            "planner/results",
            type_name::<JobResult>(),
            "worker",
            vec!["coordinator"],
        ),
        ServiceLayout {
            name: "control",
            payload: None,
            from: "coordinator",
            to: vec!["world", "estimator", "coordinator", "worker", "launcher"],
            backlog: None,
            buffer: None,
            safe_overflow: None,
        },
    ];
    Description {
        version: PROTOCOL_VERSION,
        iceoryx2: ICEORYX2_VERSION,
        root: "fimrh/<run id>/",
        attributes: attributes().into_iter().collect(),
        limits: limits()
            .iter()
            .map(|&(k, n)| (k.trim_start_matches("fimrh."), n))
            .collect(),
        participant_prefix: PARTICIPANT_PREFIX,
        nodes: NodeNames {
            world: crate::node::WORLD,
            estimator: crate::node::ESTIMATOR,
            coordinator: crate::node::COORDINATOR,
            worker: "fimrh-worker-{k}",
            launcher: crate::node::LAUNCHER,
        },
        events: EventIds {
            message: 0,
            shutdown: crate::SHUTDOWN_EVENT.as_value(),
            nudge: crate::channel::NUDGE.as_value(),
        },
        settings: Settings {
            max_publishers: MAX_PUBLISHERS,
            max_subscribers: MAX_SUBSCRIBERS,
            max_nodes: MAX_NODES,
            history_size: 0,
        },
        services,
        messages: messages(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every message's fields tile it in order: each starts at or after the end of the one
    /// before, at an offset its element's alignment allows, the gaps are padding below the
    /// message's alignment, and the sizes are what `repr(C)` gives.
    #[test]
    fn fields_tile_every_message_in_order() {
        let all = messages();
        let align_of_element = |e: &str| match e {
            "u8" => 1,
            "u32" => 4,
            "u64" | "f64" | "fimrh::WirePlan" => 8,
            other => panic!("unknown element {other}"),
        };
        for m in &all {
            let mut end = 0;
            for f in &m.fields {
                let a = align_of_element(f.element);
                assert!(f.offset >= end, "{}.{} overlaps", m.rust, f.name);
                assert_eq!(f.offset % a, 0, "{}.{} misaligned", m.rust, f.name);
                assert!(f.offset - end < a, "{}.{}: a gap", m.rust, f.name);
                end = f.offset + f.size;
            }
            assert!(m.size >= end && m.size - end < m.align, "{}: tail", m.rust);
            assert_eq!(m.size % m.align, 0);
            assert!(m.type_name.starts_with("fimrh::"), "{}", m.type_name);
        }
        let meas = &all[0];
        assert_eq!((meas.size, meas.align), (1072, 8));
        let offsets: Vec<usize> = meas.fields.iter().map(|f| f.offset).collect();
        assert_eq!(offsets, [0, 8, 12, 16, 40, 552, 1064]);
        assert_eq!(meas.fields[4].shape, [MAX_SENSORS]);
        let est = &all[1];
        assert_eq!(est.fields[6].shape, [MAX_SENSORS, 25]);
    }

    #[test]
    fn every_service_payload_is_a_described_message() {
        let d = describe();
        let names: Vec<&str> = d.messages.iter().map(|m| m.type_name.as_str()).collect();
        for s in &d.services {
            if let Some(p) = &s.payload {
                assert!(names.contains(&p.as_str()), "{p}");
            }
        }
        assert_eq!(d.attributes.len(), 6, "iceoryx2 allows 8 attributes");
        assert_eq!(d.events.shutdown, 1);
        assert_eq!(d.events.nudge, 2);
    }
}
