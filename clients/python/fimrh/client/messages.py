"""ctypes mirrors of fimrh's wire messages, built at import from the protocol's one description
(protocol.json, which is `fimrh protocol layout`'s output; a Rust test keeps the two equal).

Each class has the Rust type's fields in order, with the same C types, and a `type_name()`
staticmethod that iceoryx2 uses to match the Rust `#[type_name]`. Building a class checks every
field's offset, the size and the alignment against the description, so a mirror that does not
match the Rust type cannot be imported.

What the classes add to ctypes:
- every scalar field is checked when it is set (`Move(index=24)`, `Move(agent=-1)` are a
  `ValueError`, where ctypes would wrap them silently): integers in their C type's range and in
  the protocol's (a move index below 24, a count of sensors up to max_sensors, an agent below
  max_agents), floats real numbers;
- `repr()` and `==` (field by field; arrays by their bytes, so NaN equals itself);
- `view(name)`: a numpy view of an array field, no copy, cut to the message's `sensors` and
  `agents` (`e.view("params")` is (sensors, 5); `e.view("information")` is (sensors, 5, 5)).

Their types, for editors and mypy, are in messages.pyi, written from the same description by
clients/python/tools/message_stubs.py (a test keeps the two equal).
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


N_MOVES = 24
"""The moves of the move set: 8 directions × 3 vertical steps; a move index is below it."""

_INTS = {"u8": 8, "u32": 32, "u64": 64}


def _limits():
    lim = DESCRIPTION["limits"]
    # (message or "*", field) -> (lowest, highest) allowed.
    return {
        ("Move", "index"): (0, N_MOVES - 1),
        ("*", "sensors"): (0, lim["max_sensors"]),
        ("*", "agents"): (0, lim["max_agents"]),
        ("*", "agent"): (0, lim["max_agents"] - 1),
        ("WirePlan", "len"): (0, lim["max_depth"]),
        ("Job", "prefix_len"): (0, lim["max_depth"]),
    }


_RANGES = _limits()


def _checker(layout):
    """A function (name, value) -> value that refuses a value its scalar field cannot hold."""
    rust = layout["rust"]
    kinds = {f["name"]: f["element"] for f in layout["fields"] if not f["shape"]}

    def check(name, value):
        kind = kinds.get(name)
        if kind is None:
            return value
        where = f"{rust}.{name}"
        if kind in _INTS:
            if isinstance(value, bool) or not isinstance(value, int):
                try:
                    value = int(value.__index__())
                except (AttributeError, TypeError):
                    raise TypeError(f"{where} must be an integer, got {value!r}") from None
            low, high = _RANGES.get((rust, name)) or _RANGES.get(("*", name)) or (0, 2 ** _INTS[kind] - 1)
            if not low <= value <= high:
                raise ValueError(f"{where} must be in {low}..={high}, got {value}")
        elif kind == "f64":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                try:
                    value = float(value)
                except (TypeError, ValueError):
                    raise TypeError(f"{where} must be a number, got {value!r}") from None
        return value

    return check


def _field_value(v):
    return bytes(v) if isinstance(v, ctypes.Array) else v


def _methods(layout):
    """__init__, __setattr__, __repr__, __eq__ and view of a mirror."""
    names = [f["name"] for f in layout["fields"]]
    shapes = {f["name"]: f["shape"] for f in layout["fields"]}
    check = _checker(layout)
    lim = DESCRIPTION["limits"]

    def __init__(self, *args, **kwargs):
        if len(args) > len(names):
            raise TypeError(f"{layout['rust']} takes at most {len(names)} values, got {len(args)}")
        ctypes.Structure.__init__(self)
        for name, value in zip(names, args):
            setattr(self, name, value)
        for name, value in kwargs.items():
            if name not in shapes:
                raise TypeError(f"{layout['rust']} has no field {name!r}")
            setattr(self, name, value)

    def __setattr__(self, name, value):
        ctypes.Structure.__setattr__(self, name, check(name, value))

    def __repr__(self):
        parts = []
        for name in names:
            v = getattr(self, name)
            if isinstance(v, ctypes.Array):
                shape = shapes[name]
                size = 1
                for n in shape:
                    size *= n
                v = list(v) if size <= 8 else "<" + "×".join(map(str, shape)) + ">"
            parts.append(f"{name}={v!r}" if not isinstance(v, str) else f"{name}={v}")
        return f"{layout['rust']}({', '.join(parts)})"

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return all(_field_value(getattr(self, n)) == _field_value(getattr(other, n)) for n in names)

    def view(self, name):
        """A numpy view (no copy) of the array field `name`, cut to the message's `sensors` or
        `agents` where its first dimension is theirs; `information` as (sensors, 5, 5)."""
        import numpy as np  # here, so that importing the client does not load numpy

        shape = shapes.get(name)
        if not shape:
            raise ValueError(f"{layout['rust']}.{name} is not an array field")
        a = np.ctypeslib.as_array(getattr(self, name))
        if shape[0] == lim["max_sensors"] and "sensors" in shapes:
            a = a[: self.sensors]
        elif shape[0] == lim["max_agents"] and "agents" in shapes:
            a = a[: self.agents]
        if name == "information":
            a = a.reshape(len(a), 5, 5)
        return a

    return {
        "__init__": __init__,
        "__setattr__": __setattr__,
        "__repr__": __repr__,
        "__eq__": __eq__,
        "__hash__": None,
        "view": view,
    }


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
            **_methods(layout),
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
