"""Every ctypes mirror has the size, alignment and field offsets of its Rust type, as the
running binary's `fimrh protocol layout` reports them, and the packaged description is that
output."""

import ctypes
import json
import subprocess
from pathlib import Path

import pytest

import fimrh.client as fimrh_client
from fimrh.client import messages


def layout(fimrh):
    out = subprocess.run([fimrh, "protocol", "layout"], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def test_packaged_description_is_the_binarys(fimrh):
    assert layout(fimrh) == messages.DESCRIPTION


def test_every_mirror_matches_the_rust_type(fimrh):
    rust = layout(fimrh)
    assert len(rust["messages"]) == len(fimrh_client.MESSAGES) == 7
    for m in rust["messages"]:
        cls = fimrh_client.MESSAGES[m["rust"]]
        assert cls.type_name() == m["type_name"]
        assert ctypes.sizeof(cls) == m["size"], m["rust"]
        assert ctypes.alignment(cls) == m["align"], m["rust"]
        assert [f[0] for f in cls._fields_] == [f["name"] for f in m["fields"]]
        for f in m["fields"]:
            field = getattr(cls, f["name"])
            assert (field.offset, field.size) == (f["offset"], f["size"]), (m["rust"], f["name"])


def test_known_layouts():
    # Independent of the description: the sizes docs/protocol.md gives.
    assert ctypes.sizeof(fimrh_client.Measurement) == 1072
    assert fimrh_client.Measurement.rss.offset == 40
    assert fimrh_client.LIMITS == {
        "max_sensors": 64,
        "max_agents": 8,
        "max_horizon": 8,
        "max_depth": 16,
        "max_workers": 32,
    }
    assert fimrh_client.PROTOCOL_VERSION == 1


def test_the_message_stubs_are_written_from_the_description():
    """messages.pyi (the mirrors' types) is what tools/message_stubs.py writes from
    protocol.json: regenerate it with `python tools/message_stubs.py` when the protocol
    changes."""
    import importlib.util
    import json

    tool = Path(__file__).resolve().parents[1] / "tools" / "message_stubs.py"
    spec = importlib.util.spec_from_file_location("message_stubs", tool)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = json.loads((module.PACKAGE / "protocol.json").read_text(encoding="utf-8"))
    committed = (module.PACKAGE / "messages.pyi").read_text(encoding="utf-8")
    assert committed == module.stub(description)


def test_fields_are_checked_and_messages_compare_and_print():
    with pytest.raises(ValueError, match=r"Move.index must be in 0..=23, got 24"):
        messages.Move(index=24)
    with pytest.raises(ValueError, match=r"Move.index must be in 0..=23, got -1"):
        messages.Move(index=-1)
    with pytest.raises(ValueError, match=r"Measurement.sensors must be in 0..=64"):
        messages.Measurement(sensors=65)
    with pytest.raises(TypeError, match="must be a number"):
        messages.Move(cost="high")
    with pytest.raises(TypeError, match="has no field 'nope'"):
        messages.Move(nope=1)
    m = messages.Move(step=2, index=5)
    with pytest.raises(ValueError):
        m.agent = 2**32
    assert m == messages.Move(step=2, index=5) and m != messages.Move(step=2, index=6)
    assert repr(m) == "Move(step=2, agent=0, index=5, u=[0.0, 0.0, 0.0], cost=0.0, sent_ns=0)"
    assert messages.copy(m) == m


def test_views_are_numpy_views_cut_to_the_message():
    e = messages.Estimate(sensors=3, agents=2)
    params = e.view("params")
    assert params.shape == (3, 5) and e.view("information").shape == (3, 5, 5)
    assert e.view("positions").shape == (2, 3)
    params[1, 0] = 4.5  # a view: writing it writes the message
    assert e.params[1][0] == 4.5
    with pytest.raises(ValueError, match="not an array field"):
        e.view("trace")
