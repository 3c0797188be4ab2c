//! Channel tests: in-place and loaned sends, the two backlogs, and polling when nudged.

use super::*;
use crate::{Estimate, Measurement, Move};
use iceoryx2::service::attribute::AttributeKey;
use std::time::Instant;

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
fn looks_in_silent_wait(node: &Node<ipc::Service>, rx: &Receiver<Move>, wait: Duration) -> usize {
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

/// A send never waits for an observer (a subscriber on a node whose name does not start with
/// `fimrh-`) that stops reading: far more sends than its buffer holds go through at once, and a
/// participant beside it gets every one, in order. The observer is not counted among the
/// sender's subscribers, and opens the service with iceoryx2's defaults.
#[test]
fn a_send_never_waits_for_an_observer_and_every_participant_gets_every_message() {
    let node = open_node("fimrh-test-observed").expect("node");
    let observer = NodeBuilder::new()
        .name(&NodeName::new("observer-test").expect("name"))
        .create::<ipc::Service>()
        .expect("observer node");
    let name = service("observed");
    let tx = Sender::<Move>::open(&node, &name).expect("sender");
    let participant = Receiver::<Move>::open(&node, &name).expect("participant");
    let svc = observer
        .service_builder(&ServiceName::new(&name).expect("name"))
        .publish_subscribe::<Move>()
        .open()
        .expect("an observer opens with the defaults");
    let idle = svc.subscriber_builder().create().expect("observer");
    assert_eq!(tx.subscribers(), 1, "the observer is not counted");
    // A send that waited for the observer would give up after SEND_PATIENCE and fail.
    for step in 0..3 * BUFFER as u64 {
        tx.send(&Move {
            step,
            ..Move::default()
        })
        .expect("a send beside an observer that does not read");
        let m = participant.recv(&node, WaitMode::Spin, Duration::from_secs(5));
        assert_eq!(m.expect("the participant").step, step);
    }
    let first = idle
        .receive()
        .expect("receive")
        .expect("the observer holds its buffer");
    assert_eq!(
        first.payload().step,
        0,
        "the observer keeps what it had room for"
    );
    drop(first);
    let mut held = 1;
    while let Some(s) = idle.receive().expect("receive") {
        assert_eq!(s.payload().step, held, "in order, from the first");
        held += 1;
    }
    assert_eq!(held, BUFFER as u64, "a full buffer, and nothing after it");
}

/// Every service carries the protocol version and the limits as attributes, and the payload
/// types iceoryx2 records are the layout's.
#[test]
fn services_carry_the_protocol_attributes_and_the_layouts_types() {
    let node = open_node("fimrh-test-attributes").expect("node");
    let name = service("attributed");
    let _tx = Sender::<Estimate>::open(&node, &name).expect("sender");
    let details = ipc::Service::details(
        &ServiceName::new(&name).expect("name"),
        Config::global_config(),
        MessagingPattern::PublishSubscribe,
    )
    .expect("details")
    .expect("the service exists");
    let attrs = details.static_details.attributes();
    for (key, value) in crate::protocol::attributes() {
        let key = AttributeKey::try_from(key).expect("key");
        let got = attrs.key_value(&key, 0).map(|v| v.to_string());
        assert_eq!(got, Some(value), "{key}");
    }
    let payload = &details
        .static_details
        .publish_subscribe()
        .message_type_details()
        .payload;
    let layout = crate::protocol::messages()
        .into_iter()
        .find(|m| m.rust == "Estimate")
        .expect("layout");
    assert_eq!(payload.type_name().to_string(), layout.type_name);
    assert_eq!(
        (payload.size(), payload.alignment()),
        (layout.size, layout.align)
    );
    assert_eq!(layout.type_name, "fimrh::Estimate");
    let event = ipc::Service::details(
        &ServiceName::new(&name).expect("name"),
        Config::global_config(),
        MessagingPattern::Event,
    )
    .expect("details")
    .expect("the event service exists");
    let key = AttributeKey::try_from(crate::protocol::ATTR_PROTOCOL).expect("key");
    assert_eq!(
        event
            .static_details
            .attributes()
            .key_value(&key, 0)
            .map(|v| v.to_string()),
        Some(crate::PROTOCOL_VERSION.to_string())
    );
}
