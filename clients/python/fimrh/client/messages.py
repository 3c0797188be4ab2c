"""ctypes mirrors of fimrh's wire messages, built at import from the protocol's one description
(protocol.json, which is `fimrh protocol layout`'s output; a Rust test keeps the two equal).

Each class has the Rust type's fields in order, with the same C types, and a `type_name()`
staticmethod that iceoryx2 uses to match the Rust `#[type_name]`. Building a class checks every
field's offset, the size and the alignment against the description, so a mirror that does not
match the Rust type cannot be imported.
"""

import ctypes
import json
from importlib import resources

from .errors import ProtocolMismatch

_SCALARS = {
    "u8": ctypes.c_uint8,
    "u32": ctypes.c_uint32,
    "u64": ctypes.c_uint64,
    "f64": ctypes.c_double,
}


def _load_description():
    text = resources.files(__package__).joinpath("protocol.json").read_text(encoding="utf-8")
    return json.loads(text)


DESCRIPTION = _load_description()
"""The protocol's description (`fimrh protocol layout`), as a dict."""

PROTOCOL_VERSION = DESCRIPTION["version"]
"""The protocol version this client speaks."""

LIMITS = dict(DESCRIPTION["limits"])
"""The compile-time limits by name: max_sensors, max_agents, max_horizon, max_depth,
max_workers."""


def _ctype(element, shape, classes):
    t = _SCALARS.get(element) or classes.get(element)
    if t is None:
        raise ProtocolMismatch(f"protocol.json: unknown element type {element!r}")
    for n in reversed(shape):
        t = t * n
    return t


def _build(layout, classes):
    fields = [(f["name"], _ctype(f["element"], f["shape"], classes)) for f in layout["fields"]]
    type_name = layout["type_name"]
    cls = type(
        layout["rust"],
        (ctypes.Structure,),
        {
            "_fields_": fields,
            "type_name": staticmethod(lambda: type_name),
            "__doc__": f"Mirror of the Rust `{layout['rust']}` (iceoryx2 type `{type_name}`).",
        },
    )
    for f in layout["fields"]:
        got = getattr(cls, f["name"]).offset
        if got != f["offset"]:
            raise ProtocolMismatch(
                f"{layout['rust']}.{f['name']}: offset {got} here, {f['offset']} in Rust"
            )
    if ctypes.sizeof(cls) != layout["size"] or ctypes.alignment(cls) != layout["align"]:
        raise ProtocolMismatch(
            f"{layout['rust']}: size/alignment {ctypes.sizeof(cls)}/{ctypes.alignment(cls)} "
            f"here, {layout['size']}/{layout['align']} in Rust"
        )
    return cls


def _build_all():
    classes = {}
    for layout in DESCRIPTION["messages"]:
        cls = _build(layout, classes)
        classes[layout["type_name"]] = cls
        classes[layout["rust"]] = cls
    return classes


_CLASSES = _build_all()

Measurement = _CLASSES["Measurement"]
Estimate = _CLASSES["Estimate"]
Move = _CLASSES["Move"]
Problem = _CLASSES["Problem"]
WirePlan = _CLASSES["WirePlan"]
Job = _CLASSES["Job"]
JobResult = _CLASSES["JobResult"]

MESSAGES = {layout["rust"]: _CLASSES[layout["rust"]] for layout in DESCRIPTION["messages"]}
"""Every mirror by its Rust name."""


def by_type_name(type_name):
    """The mirror of the message whose iceoryx2 type name is `type_name`."""
    try:
        return _CLASSES[type_name]
    except KeyError:
        raise ProtocolMismatch(f"no message has the type name {type_name!r}") from None


def copy(message):
    """A copy of `message` (a mirror read in place from shared memory) that outlives its
    sample."""
    return type(message).from_buffer_copy(message)
