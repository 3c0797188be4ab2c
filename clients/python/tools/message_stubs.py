"""Write fimrh/client/messages.pyi, the types of the message mirrors, from the protocol's one
description (fimrh/client/protocol.json): python tools/message_stubs.py. tests/test_layout.py
checks that the committed stub is what this writes."""

import json
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "fimrh" / "client"
_SCALARS = {"u8": ("int", "ctypes.c_uint8"), "u32": ("int", "ctypes.c_uint32"),
            "u64": ("int", "ctypes.c_uint64"), "f64": ("float", "ctypes.c_double")}

HEAD = '''"""Types of the message mirrors (messages.py). Written by tools/message_stubs.py from
protocol.json: do not edit."""

import ctypes
from typing import Any, TypeVar

import numpy.typing as npt

_M = TypeVar("_M", bound=ctypes.Structure)

DESCRIPTION: dict[str, Any]
PROTOCOL_VERSION: int
LIMITS: dict[str, int]
N_MOVES: int
'''

TAIL = '''
MESSAGES: dict[str, type[ctypes.Structure]]

def by_type_name(type_name: str) -> type[ctypes.Structure]: ...
def copy(message: _M) -> _M: ...
'''


def stub(description):
    out = [HEAD]
    names = {m["type_name"]: m["rust"] for m in description["messages"]}
    for m in description["messages"]:
        fields = []
        for f in m["fields"]:
            if f["element"] in _SCALARS and not f["shape"]:
                fields.append((f["name"], _SCALARS[f["element"]][0], _SCALARS[f["element"]][0]))
            elif f["element"] in _SCALARS:
                fields.append((f["name"], "ctypes.Array[Any]", "Any"))
            else:
                t = names[f["element"]]
                fields.append((f["name"], t, t))
        out.append(f"\nclass {m['rust']}(ctypes.Structure):")
        out.append(f'    """Mirror of the Rust `{m["rust"]}` (iceoryx2 type `{m["type_name"]}`)."""\n')
        for name, t, _ in fields:
            out.append(f"    {name}: {t}")
        args = ", ".join(f"{name}: {a} = ..." for name, _, a in fields)
        out.append(f"    def __init__(self, *, {args}) -> None: ...")
        out.append("    @staticmethod")
        out.append("    def type_name() -> str: ...")
        out.append("    def view(self, name: str) -> npt.NDArray[Any]: ...")
        out.append("    def __eq__(self, other: object) -> bool: ...")
    out.append(TAIL)
    return "\n".join(out)


def main():
    description = json.loads((PACKAGE / "protocol.json").read_text(encoding="utf-8"))
    (PACKAGE / "messages.pyi").write_text(stub(description), encoding="utf-8")


if __name__ == "__main__":
    sys.exit(main())
