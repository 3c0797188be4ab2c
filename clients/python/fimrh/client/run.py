"""A run's services, opened by run id: as an observer (`Run`), or as the process that takes a
role (`Role`: the world or the planner coordinator).

Observers open the services with no settings of their own, so they attach to a running system
whatever its limits; their node name does not start with `fimrh-`, so a run never waits for them
and a message their full buffer has no room for does not reach them (docs/protocol.md). A
`Role` uses the role's node name (`fimrh-world`, `fimrh-coordinator`): it is a participant and
gets every message, and it opens (or creates) each service with the protocol's settings and
attributes, exactly as the Rust processes do.

Signals: from the moment a `Run` (or `Role`) is opened, iceoryx2's handler owns SIGINT and
SIGTERM. Every wait of the client (`Inbox.recv`, `Run.watch`, `Control.wait_shutdown`,
`Run.wait_for`, and the service lookups) checks it and raises `Stopped`; so does
`Run.check_signal`, for loops of your own. Other signals iceoryx2 catches (SIGCONT after
Ctrl-Z and `fg`, SIGUSR1) interrupt a wait but do not end it; iceoryx2 keeps only the last
signal, so a SIGINT followed by such a signal before the client looks is lost. A
KeyboardInterrupt during a wait (a program that put Python's own SIGINT handler back) is a
`Stopped` too.

History: a run's services keep none (history size 0), so an observer gets only what is sent
after it subscribed; `Run.watch` warns (`NoHistory`) when its first message is not the run's
first step.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import time
import warnings
import weakref
from collections.abc import Iterator
from typing import Any, Optional, TypeVar

import iceoryx2 as iox2  # type: ignore[import-untyped]

from .errors import FimrhError, NoHistory, ProtocolMismatch, RunTimeout, ServiceNotFound, Stopped
from .messages import DESCRIPTION, PROTOCOL_VERSION, by_type_name, copy

SETTINGS: dict[str, Any] = DESCRIPTION["settings"]
EVENTS: dict[str, int] = DESCRIPTION["events"]
ATTRIBUTES: dict[str, str] = dict(DESCRIPTION["attributes"])
NODES: dict[str, str] = DESCRIPTION["nodes"]
PARTICIPANT_PREFIX: str = DESCRIPTION["participant_prefix"]
_SERVICES: dict[str, dict[str, Any]] = {s["name"]: s for s in DESCRIPTION["services"]}
_SLICE_MS = 50
# How often a wait for a run's services looks: an observer started before the run subscribes
# this soon after a service appears, before the run's first messages.
_POLL_S = 0.002
_CTRL_C = "stopped by SIGINT (KeyboardInterrupt)"

_open_runs: weakref.WeakSet[Run] = weakref.WeakSet()
_R = TypeVar("_R", bound="Run")


@atexit.register
def _close_all() -> None:
    # A node left to interpreter shutdown may never be dropped and stay behind as a dead node.
    for run in list(_open_runs):
        run.close()


def _service_spec(name: str) -> dict[str, Any]:
    spec = _SERVICES.get(name)
    if spec is None and name.startswith("planner/jobs/"):
        spec = _SERVICES["planner/jobs/{k}"]
    if spec is None:
        known = ", ".join(sorted(_SERVICES))
        raise ServiceNotFound(f"no service `{name}` in the protocol (known: {known})")
    return spec


def _verifier(full: bool) -> Any:
    v = iox2.AttributeVerifier.new()
    pairs = ATTRIBUTES.items() if full else [("fimrh.protocol", str(PROTOCOL_VERSION))]
    for k, val in pairs:
        v = v.require(iox2.AttributeKey.new(k), iox2.AttributeValue.new(val))
    return v


def _explain(error: Exception, service: str) -> Optional[FimrhError]:
    text = str(error)
    if "DoesNotExist" in text:
        return ServiceNotFound(
            f"`{service}` does not exist: is the run started, and is its run id right?"
        )
    if "Incompatible" in text or "DoesNotSupport" in text:
        return ProtocolMismatch(
            f"cannot open `{service}`: {text} (this client speaks protocol "
            f"{PROTOCOL_VERSION}; compare `fimrh protocol layout`)"
        )
    return None


class Inbox:
    """A subscriber on one pub-sub service, with a listener on its event service."""

    def __init__(
        self, run: Run, name: str, cls: type[ctypes.Structure], subscriber: Any, listener: Any
    ) -> None:
        self.name, self.cls, self._run = name, cls, run
        self._subscriber, self._listener = subscriber, listener

    def try_recv(self) -> Optional[Any]:
        """The next message (a copy), or None."""
        sample = self._subscriber.receive()
        if sample is None:
            return None
        message = copy(sample.payload().contents)
        sample.delete()
        return message

    def recv(self, timeout: float = 60.0) -> Any:
        """Wait for the next message for at most `timeout` seconds; `Stopped` on SIGINT or
        SIGTERM, `RunTimeout` when nothing came."""
        deadline = time.monotonic() + timeout
        try:
            while True:
                self._run.check_signal()
                message = self.try_recv()
                if message is not None:
                    return message
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RunTimeout(f"nothing arrived on `{self.name}` within {timeout} s")
                self._run._wait(self._listener, max(1, min(_SLICE_MS, int(left * 1e3))))
        except KeyboardInterrupt:
            raise Stopped(_CTRL_C) from None

    def connect(self) -> bool:
        """Connect to the service's publishers now, taking nothing; True if messages wait.

        iceoryx2 connects a subscriber to the publishers that exist when it is created and
        whenever it receives. An observer that subscribes before the run's publishers exist and
        then never reads would hold nothing: it calls this once they do (see `publishers`)."""
        return bool(self._subscriber.has_samples())

    def publishers(self) -> int:
        """Publishers connected to the service."""
        return int(self._run._service(self.name).dynamic_config.number_of_publishers)

    def close(self) -> None:
        for port in (self._subscriber, self._listener):
            port.delete()


class Outbox:
    """A publisher on one pub-sub service, with a notifier on its event service."""

    def __init__(
        self, run: Run, name: str, cls: type[ctypes.Structure], publisher: Any, notifier: Any
    ) -> None:
        self.name, self.cls, self._run = name, cls, run
        self._publisher, self._notifier = publisher, notifier

    def send(self, message: ctypes.Structure) -> None:
        """Send a copy of `message` and notify the receivers (event id 0)."""
        self._publisher.send_copy(message)
        self._notifier.notify()

    def subscribers(self) -> int:
        """Subscribers connected to the service (participants and observers alike)."""
        return int(self._run._service(self.name).dynamic_config.number_of_subscribers)

    def close(self) -> None:
        for port in (self._publisher, self._notifier):
            port.delete()


class Control:
    """The run's control event: the shutdown announcement (event id 1)."""

    def __init__(self, run: Run, notifier: Any, listener: Any) -> None:
        self._run, self._notifier, self._listener = run, notifier, listener
        self._seen = False

    def _take(self, timeout_ms: int) -> bool:
        for e in self._run._wait(self._listener, timeout_ms):
            if e.id.as_value == EVENTS["shutdown"]:
                self._seen = True
        return self._seen

    def shutdown(self) -> None:
        """Tell every process of the run that it is over."""
        self._notifier.notify_with_custom_event_id(iox2.EventId.new(EVENTS["shutdown"]))

    def shutdown_requested(self) -> bool:
        """True once a shutdown was announced."""
        return self._seen or self._take(0)

    def wait_shutdown(self, timeout: float = 60.0) -> None:
        """Block until the shutdown is announced; `Stopped` on SIGINT or SIGTERM."""
        deadline = time.monotonic() + timeout
        try:
            while not self._take(_SLICE_MS):
                if time.monotonic() > deadline:
                    raise RunTimeout(f"no shutdown announced within {timeout} s")
        except KeyboardInterrupt:
            raise Stopped(_CTRL_C) from None

    def close(self) -> None:
        for port in (self._notifier, self._listener):
            if port is not None:
                port.delete()


class Run:
    """The services of run `run_id` (names `fimrh/<run id>/…`), opened as an observer.

    Use it as a context manager (or call `close()`), so that its iceoryx2 node goes when you are
    done. `node_name` must not start with `fimrh-` (that would make it a participant: see
    `Role`)."""

    participant = False

    def __init__(
        self, run_id: str, node_name: Optional[str] = None, timeout: float = 30.0
    ) -> None:
        if node_name is None:
            node_name = f"observer-{os.getpid()}"
        if node_name.startswith(PARTICIPANT_PREFIX) and not self.participant:
            raise ValueError(
                f"an observer's node name must not start with `{PARTICIPANT_PREFIX}`: "
                "that prefix makes a participant, which a run waits for"
            )
        self.run_id, self.timeout = run_id, timeout
        self.root = f"fimrh/{run_id}"
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self._node = iox2.NodeBuilder.new().name(iox2.NodeName.new(node_name)).create(
            iox2.ServiceType.Ipc
        )
        self._services: dict[str, Any] = {}
        self._events: dict[str, Any] = {}
        self._ports: list[Inbox | Outbox | Control] = []
        _open_runs.add(self)
        # iceoryx2 installs its SIGINT and SIGTERM handler at a node's first wait: install it
        # now, so that a signal that comes before the first wait is a `Stopped` at the next
        # one, not a KeyboardInterrupt somewhere, or (SIGTERM) death without a word.
        self.check_signal()

    def __enter__(self: _R) -> _R:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Give back every port and the node. A closed `Run` refuses every later call with a
        `FimrhError`; closing it again does nothing."""
        for port in reversed(self._ports):
            port.close()
        self._ports.clear()
        self._services.clear()
        self._events.clear()
        self._node = None
        _open_runs.discard(self)

    def _live(self) -> Any:
        """The node, or a `FimrhError` once the run was closed."""
        if self._node is None:
            raise FimrhError(
                f"this Run of `{self.root}` is closed (close() or the end of its `with` "
                "block): open a new one"
            )
        return self._node

    def _release(self, port: Inbox | Outbox | Control) -> None:
        """Give back one port before the run closes."""
        if port in self._ports:
            self._ports.remove(port)
            port.close()

    def full_name(self, service: str) -> str:
        """`fimrh/<run id>/<service>`."""
        return f"{self.root}/{service}"

    def check_signal(self) -> None:
        """Raise `Stopped` if SIGINT or SIGTERM arrived (since the last check)."""
        try:
            for _ in range(2):
                try:
                    self._live().wait(iox2.Duration.from_millis(0))
                    return
                except iox2.NodeWaitFailure as e:
                    if "TerminationRequest" in str(e):
                        raise Stopped(
                            "stopped by a termination signal (SIGINT or SIGTERM)"
                        ) from None
                    # `Interrupt`: a signal cut the sleep short; iceoryx2 still holds it, so
                    # a second look tells a termination from any other signal.
        except KeyboardInterrupt:
            raise Stopped(_CTRL_C) from None

    def _wait(self, listener: Any, timeout_ms: int) -> list[Any]:
        """The events `listener` gets within `timeout_ms` (0: those waiting now), none if a
        signal cut the wait short; `Stopped` if that signal was SIGINT or SIGTERM."""
        try:
            try:
                if timeout_ms:
                    events = listener.timed_wait(iox2.Duration.from_millis(timeout_ms))
                else:
                    events = listener.try_wait()
            except iox2.ListenerWaitError as e:
                if "Interrupt" not in str(e):
                    raise FimrhError(f"cannot wait for events: iceoryx2 says {e}") from None
                events = []  # a signal; check_signal says which kind
            self.check_signal()
            return list(events)
        except KeyboardInterrupt:
            raise Stopped(_CTRL_C) from None

    def _sleep(self, seconds: float) -> None:
        """Sleep, `Stopped` on SIGINT or SIGTERM (before or during)."""
        self.check_signal()
        try:
            time.sleep(seconds)
        except KeyboardInterrupt:
            raise Stopped(_CTRL_C) from None
        self.check_signal()

    def exists(self, service: str) -> bool:
        """True if the run's pub-sub service `service` exists."""
        self._live()
        return bool(iox2.Service.does_exist(
            iox2.ServiceName.new(self.full_name(service)),
            iox2.config.global_config(),
            iox2.MessagingPattern.PublishSubscribe,
            iox2.ServiceType.Ipc,
        ))

    def attributes(self, service: str) -> dict[str, str]:
        """The attributes of `service` (protocol version and limits) as a dict, read from its
        static config without opening it."""
        details = iox2.Service.details(
            iox2.ServiceName.new(self.full_name(service)),
            iox2.config.global_config(),
            iox2.MessagingPattern.PublishSubscribe,
            iox2.ServiceType.Ipc,
        )
        if details is None:
            raise ServiceNotFound(f"`{self.full_name(service)}` does not exist")
        return {a.key.to_string(): a.value.to_string() for a in details.attributes().values}

    def wait_for(self, service: str, timeout: Optional[float] = None) -> None:
        """Wait until the run's service `service` exists."""
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        while not self.exists(service):
            if time.monotonic() > deadline:
                raise ServiceNotFound(
                    f"`{self.full_name(service)}` did not appear within {timeout} s: is the "
                    "run started, and is its run id right?"
                )
            self._sleep(_POLL_S)

    def _service(self, name: str) -> Any:
        if name in self._services:
            return self._services[name]
        spec = _service_spec(name)
        cls = by_type_name(spec["payload"])
        full = self.full_name(name)
        builder = self._live().service_builder(iox2.ServiceName.new(full)).publish_subscribe(cls)
        try:
            if self.participant:
                svc = (
                    builder.max_publishers(SETTINGS["max_publishers"])
                    .max_subscribers(SETTINGS["max_subscribers"])
                    .max_nodes(SETTINGS["max_nodes"])
                    .subscriber_max_buffer_size(spec["buffer"])
                    .history_size(SETTINGS["history_size"])
                    .enable_safe_overflow(spec["safe_overflow"])
                    .open_or_create_with_attributes(_verifier(True))
                )
            else:
                self.wait_for(name)
                svc = builder.open_with_attributes(_verifier(False))
        except (ServiceNotFound, Stopped):
            raise
        except Exception as e:
            raise (_explain(e, full) or e) from None
        self._services[name] = svc
        return svc

    def _event(self, name: str) -> Any:
        if name in self._events:
            return self._events[name]
        full = self.full_name(name)
        deadline = time.monotonic() + self.timeout
        while True:
            builder = self._live().service_builder(iox2.ServiceName.new(full)).event()
            try:
                if self.participant:
                    ev = (
                        builder.max_notifiers(SETTINGS["max_publishers"])
                        .max_listeners(SETTINGS["max_subscribers"])
                        .max_nodes(SETTINGS["max_nodes"])
                        .open_or_create_with_attributes(_verifier(True))
                    )
                else:
                    ev = builder.open_with_attributes(_verifier(False))
                break
            except Exception as e:
                error = _explain(e, full) or e
                # An observer may come before the participant that creates the service.
                if not isinstance(error, ServiceNotFound) or time.monotonic() > deadline:
                    raise error from None
            self._sleep(_POLL_S)
        self._events[name] = ev
        return ev

    def subscribers(self, service: str) -> int:
        """Subscribers connected to the run's service `service` now (participants and
        observers alike, this one's among them)."""
        return int(self._service(service).dynamic_config.number_of_subscribers)

    def subscribe(self, service: str, buffer: Optional[int] = None) -> Inbox:
        """An `Inbox` on `service` (e.g. `measurements`, `estimates`, `moves`)."""
        svc = self._service(service)
        builder = svc.subscriber_builder()
        if buffer is not None:
            builder = builder.buffer_size(buffer)
        inbox = Inbox(
            self,
            service,
            by_type_name(_service_spec(service)["payload"]),
            builder.create(),
            self._event(service).listener_builder().create(),
        )
        self._ports.append(inbox)
        return inbox

    def control(self) -> Control:
        """The run's control event (shutdown). An observer only listens."""
        ev = self._event("control")
        notifier = ev.notifier_builder().create() if self.participant else None
        c = Control(self, notifier, ev.listener_builder().create())
        self._ports.append(c)
        return c

    def watch(self, service: str, timeout: Optional[float] = None) -> Iterator[Any]:
        """Every message of `service` as it comes (copies), until the run is over (its
        shutdown is announced) or nothing has come for `timeout` seconds (default: the run's
        timeout). `Stopped` on SIGINT or SIGTERM.

        There is no history: the run's services keep none (history size 0), so only what is
        sent after this subscribes arrives. Start the observer before the run (it waits for
        the run's services to appear); one started later misses the steps before it came, and
        this warns (`NoHistory`) when the first message's `step` is not 0. A message that came
        while this observer's buffer was full is missing too.

        The subscriber is this iterator's: it goes when the iterator ends, is closed, or is
        dropped (a `break` out of the loop), not only at `close()`."""
        timeout = self.timeout if timeout is None else timeout
        try:
            yield from self._watch(service, timeout)
        except KeyboardInterrupt:  # inside this generator: during one of its waits
            raise Stopped(_CTRL_C) from None

    def _watch(self, service: str, timeout: float) -> Iterator[Any]:
        inbox = self.subscribe(service)
        control = self.control()
        try:
            yield from self._messages(service, inbox, control, timeout)
        finally:
            # The iterator is done (the run ended, it was closed, or an error): its ports go.
            if self._node is not None:
                self._release(inbox)
                self._release(control)

    def _messages(
        self, service: str, inbox: Inbox, control: Control, timeout: float
    ) -> Iterator[Any]:
        quiet_since = time.monotonic()
        first = True
        while True:
            self.check_signal()
            message = inbox.try_recv()
            if message is None and control.shutdown_requested():
                # The run is over: what is still buffered, then the end.
                message = inbox.try_recv()
                if message is None:
                    return
            elif message is None:
                if time.monotonic() - quiet_since > timeout:
                    raise RunTimeout(
                        f"nothing arrived on `{self.full_name(service)}` for {timeout} s"
                    )
                self._wait(inbox._listener, _SLICE_MS)
                continue
            if first:
                first = False
                self._warn_if_late(service, message)
            quiet_since = time.monotonic()
            yield message

    def _warn_if_late(self, service: str, message: Any) -> None:
        step = getattr(message, "step", 0)
        if step > 0:
            warnings.warn(
                NoHistory(
                    f"`{self.full_name(service)}`: the first message this observer got is of "
                    f"step {step}; what the run sent before it subscribed is gone (a run's "
                    "services keep no history), so start an observer before the run"
                ),
                stacklevel=5,  # the loop over watch()
            )


class Role(Run):
    """Take a role of run `run_id` as a participant: `world` or `coordinator` (the planner).

    The node is named after the role (`fimrh-world`, `fimrh-coordinator`): `fimrh run --world
    external` waits for that name, and senders wait for this process's subscribers when their
    buffers are full, so it gets every message. Services are opened, or created if this process
    is first, with the protocol's settings and attributes."""

    participant = True

    def __init__(self, run_id: str, role: str, timeout: float = 60.0) -> None:
        if role not in NODES or role in ("worker", "launcher"):
            raise ValueError(f"role must be `world`, `estimator` or `coordinator`, got `{role}`")
        self.role = role
        super().__init__(run_id, node_name=NODES[role], timeout=timeout)

    def publisher(self, service: str) -> Outbox:
        """An `Outbox` on `service`.

        Its sends never wait: iceoryx2's Python API cannot tell participants from observers
        (the Rust senders do, with a backpressure handler), and waiting for a full buffer would
        let an observer stall the run. No participant loses a message for it: the run goes in
        lockstep (a step's measurements, its estimate, its moves), so a participant holds at
        most one unread message per agent against its buffer of 1,024."""
        svc = self._service(service)
        publisher = (
            svc.publisher_builder()
            .backpressure_strategy(iox2.BackpressureStrategy.DiscardData)
            .create()
        )
        out = Outbox(
            self,
            service,
            by_type_name(_service_spec(service)["payload"]),
            publisher,
            self._event(service).notifier_builder().create(),
        )
        self._ports.append(out)
        return out
