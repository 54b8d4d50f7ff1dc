"""The polyarm wire protocol, version 1 (docs/protocol.md), as ctypes structs.

Each `type_name()` is the name the Rust side registers; iceoryx2 compares it,
the size and the alignment, and refuses a mismatch as incompatible types.
`bus/tests/python_example.rs` reads this file as text and checks each class's
fields (name, order, type), type name and checked size against the Rust struct.
"""

import ctypes

c_u32, c_u64, c_i64, c_f64 = ctypes.c_uint32, ctypes.c_uint64, ctypes.c_int64, ctypes.c_double

PROTOCOL_VERSION = 1

FLAG_DONE = 1
FLAG_REPEAT = 64
PHASE_DONE = 2
STATE_FLAG_FLOOR = 2

BUFFER = 128
MAX_NODES = 8
# Subscriber places each topic keeps for observers (recorder, top, spare).
OBSERVERS = 3


def _named(name):
    def type_name(_cls=None):
        return f"polyarm::v{PROTOCOL_VERSION}::{name}"

    return staticmethod(type_name)


class Stamps(ctypes.Structure):
    _fields_ = [
        ("state_ns", c_u64),
        ("planner_ns", c_u64),
        ("ik_ns", c_u64),
        ("safety_ns", c_u64),
        ("lead_state_ns", c_u64),
    ]
    type_name = _named("Stamps")


class StateHeader(ctypes.Structure):
    _fields_ = [
        ("cycle", c_u64),
        ("run_cycle", c_i64),
        ("phase", c_u32),
        ("links", c_u32),
        ("cycles_since_disturbance", c_u32),
        ("flags", c_u32),
        ("config_hash", c_u64),
        ("task_hash", c_u64),
        ("next_tick_ns", c_u64),
        ("stamps", Stamps),
    ]
    type_name = _named("StateHeader")


class SetpointMsg(ctypes.Structure):
    _fields_ = [
        ("cycle", c_u64),
        ("since_cycle", c_u64),
        ("run_cycle", c_i64),
        ("config_hash", c_u64),
        ("stamps", Stamps),
        ("flags", c_u32),
        ("stage", c_u32),
        ("position", c_f64 * 2),
        ("velocity", c_f64 * 2),
        ("acceleration", c_f64 * 2),
        ("arc_links", c_u32),
        ("line_links", c_u32),
        ("order", c_u32),
        ("mirrored", c_u32),
        ("line", c_f64 * 3),
        ("bend", c_f64 * 3),
        ("compute_ns", c_u64),
    ]
    type_name = _named("SetpointMsg")


class ReferenceHeader(ctypes.Structure):
    _fields_ = [
        ("cycle", c_u64),
        ("since_cycle", c_u64),
        ("run_cycle", c_i64),
        ("config_hash", c_u64),
        ("stamps", Stamps),
        ("links", c_u32),
        ("flags", c_u32),
        ("solver", c_u32),
        ("_reserved", c_u32),
        ("compute_ns", c_u64),
    ]
    type_name = _named("ReferenceHeader")


# Sizes from docs/protocol.md: a struct that drifted fails at import.
for _t, _size in ((Stamps, 40), (StateHeader, 96), (SetpointMsg, 200), (ReferenceHeader, 96)):
    assert ctypes.sizeof(_t) == _size and ctypes.alignment(_t) == 8, _t.__name__
