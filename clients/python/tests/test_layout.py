"""Every ctypes mirror has the size, alignment and field offsets of its Rust type, as the
running binary's `fimrh protocol layout` reports them, and the packaged description is that
output."""

import ctypes
import json
import subprocess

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
