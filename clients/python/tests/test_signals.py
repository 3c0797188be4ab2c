"""SIGINT (Ctrl-C) and SIGTERM to a Python process blocked in `Run.watch` or `Inbox.recv` end
its wait with `Stopped` (docs/protocol.md, Python), never with a raw iceoryx2 traceback
(`ListenerWaitError: InterruptSignal`) or a KeyboardInterrupt; other signals do not end it.

This test's process takes a role and creates the services, so no `fimrh` binary is needed; the
blocked observer is a separate Python process, signalled once it waits."""

import signal
import subprocess
import sys
import time

import pytest
from conftest import EXAMPLES, run_id

from fimrh.client import Estimate, Role

# The blocked observer. `python-handler`: a program that puts Python's own SIGINT handler back
# after opening the run, so that Ctrl-C is a KeyboardInterrupt inside the client's wait.
CHILD = r"""
import signal, sys
from fimrh.client import Run, Stopped
rid, how, handler = sys.argv[1:4]
try:
    with Run(rid, timeout=300) as run:
        if handler == "python-handler":
            signal.signal(signal.SIGINT, signal.default_int_handler)
        if how == "watch":
            for _ in run.watch("estimates"):
                print("child: a message", file=sys.stderr)
        else:
            run.subscribe("estimates").recv(300)
except Stopped as e:
    print(f"child: Stopped: {e}", file=sys.stderr)
    sys.exit(3)
print("child: the wait returned", file=sys.stderr)
"""


def sleeping(pid):
    """True if the process is asleep (in a wait), by its state in /proc."""
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0] == "S"


def wait_until(condition, proc, what, timeout=60):
    deadline = time.monotonic() + timeout
    while not condition():
        assert proc.poll() is None, (what, proc.communicate())
        assert time.monotonic() < deadline, f"{what}: not within {timeout} s"
        time.sleep(0.01)


def blocked(argv, rid, watching):
    """Start `argv` as an observer of run `rid`'s estimates and return once it waits in its
    loop, with the role that holds the services (close it after) and its estimates outbox."""
    role = Role(rid, "estimator", timeout=60)
    estimates = role.publisher("estimates")
    role.control()  # creates the run's control event, which `watch` listens on
    events, ctl = role._event("estimates"), role._event("control")
    listeners = ctl.dynamic_config.number_of_listeners  # this process's own
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # Its subscriber and its listener exist, and (watch) its listener on `control`: the
        # last port `watch` makes before it loops.
        wait_until(lambda: estimates.subscribers() >= 1, proc, "subscribed")
        wait_until(lambda: events.dynamic_config.number_of_listeners >= 1, proc, "listening")
        if watching:
            wait_until(
                lambda: ctl.dynamic_config.number_of_listeners > listeners, proc, "on control"
            )
        wait_until(lambda: sleeping(proc.pid), proc, "asleep")
    except BaseException:
        proc.kill()
        proc.communicate()
        role.close()
        raise
    return proc, role, estimates


@pytest.mark.parametrize("how", ["watch", "recv"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_a_blocked_wait(how, sig):
    rid = run_id(f"sig-{how}-{sig.name}")
    argv = [sys.executable, "-c", CHILD, rid, how, "iceoryx2"]
    proc, role, _ = blocked(argv, rid, how == "watch")
    with role:
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 3, err
    assert "child: Stopped: stopped by a termination signal" in err, err
    assert "Traceback" not in err, err


@pytest.mark.parametrize("how", ["watch", "recv"])
def test_ctrl_c_with_pythons_own_handler_is_stopped_too(how):
    rid = run_id(f"kbd-{how}")
    argv = [sys.executable, "-c", CHILD, rid, how, "python-handler"]
    proc, role, _ = blocked(argv, rid, how == "watch")
    with role:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 3, err
    assert "child: Stopped: stopped by SIGINT (KeyboardInterrupt)" in err, err
    assert "Traceback" not in err, err


def test_other_signals_do_not_end_a_wait():
    # SIGCONT (after Ctrl-Z and `fg`) interrupts the wait (iceoryx2's handler catches it);
    # the wait goes on, and a SIGTERM after it still stops it.
    rid = run_id("cont")
    argv = [sys.executable, "-c", CHILD, rid, "watch", "iceoryx2"]
    proc, role, estimates = blocked(argv, rid, True)
    with role:
        proc.send_signal(signal.SIGCONT)
        # Still waiting: it takes a message (and says so) after that signal.
        estimates.send(Estimate(step=0, sensors=1, agents=1))
        line = proc.stderr.readline()
        assert line == "child: a message\n", line
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 3, err
    assert "child: Stopped" in err, err


def test_the_watch_example_stops_on_ctrl_c():
    rid = run_id("watch-int")
    proc, role, _ = blocked([sys.executable, str(EXAMPLES / "watch.py"), rid], rid, True)
    with role:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    lines = err.splitlines()
    assert lines[0].startswith("watch: watching run"), err
    assert lines[1].startswith("watch: stopped by a termination signal"), err
    assert "Traceback" not in err, err
    assert out == ""
