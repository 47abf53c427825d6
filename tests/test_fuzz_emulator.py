"""Property-based fuzzing of the emulator's frame handler, with hypothesis.

Every example builds a fresh :class:`EmulatorCore` (scenarios ``default``, ``ideal``,
``case1`` and ``default`` with ``torque_limit_nm = inf``, ODrive's default, where only
``Kt * current_limit`` caps the torque; lockstep and real-time) and feeds it frames:

* arbitration ids: ours (nodes 0/1 x every CANSimple cmd 0..31), other nodes' (2..63),
  random 11-bit, our simulation range ``SIM_BASE | node << 5 | kind`` (every kind 0..31,
  unknown ones included), random 29-bit; the extended flag sometimes contradicting the id;
  RTR or not; data of 0..8 bytes (sometimes 9..64) with a ``dlc`` that may disagree;
* structured payloads packed with ``struct`` that decode to valid commands carrying
  adversarial float32 values (NaN with any payload, +-inf, denormals, 5e-324, 3e38,
  FLT_MAX, -0.0, huge negatives, the absurd threshold and its float32 neighbours, values
  around the torque limit) and valid enums mixed with invalid ones for Set_Axis_State and
  Set_Controller_Mode;
* valid bring-up sequences (so that the armed torque path runs), Sim_Axis_Init/Sim_Reset,
  and Sim_Step frames that are the next index, a repeat or out of sequence, with dt_us up to
  65535 and any n_commands; in real-time mode ``advance()`` calls interleaved.

After every frame, every step and every firmware tick it checks, against an independent
model of the documented behaviour (drive_emulator/core.py and firmware_model/axis.py
docstrings):

* ``handle()`` / ``advance()`` never raise; every frame they return decodes with the codec
  (no CodecError, an emulator->host message for one of our nodes, finite floats);
* every firmware tick (``Axis.tick`` wrapped per instance, no source touched) gives a motor
  torque that is not NaN, within ``min(torque_limit_nm, Kt * current_limit_a)`` of the
  drive's firmware config, and exactly 0.0 while the axis is not armed; the status agrees
  (``torque_estimate_nm``, ``torque_target_nm``, ``iq_measured_a``);
* ``status.rejected_commands`` equals the model's count of refused commands exactly (a
  refused command adds one, an accepted one none, a Sim_Reset clears it), and a refused
  command changes no mode or limit; BAD_CONFIG / INVALID_STATE / ESTOP flags as documented;
* frames the core must ignore (foreign, malformed, other nodes', inbound telemetry) change
  nothing and return nothing; RTR requests for our nodes get exactly one answer;
* the lockstep machinery answers each Sim_Step with the status the model predicts (OK,
  repeat = cached frames, MISSING_COMMANDS, OUT_OF_SEQUENCE, NOT_LOCKSTEP), time advances
  only on OK; Sim_Reset is acknowledged as predicted (REFUSED for a non-finite state or one
  beyond the core's ``_MAX_INITIAL``, else OK with the requested state, axes back to their
  config); the core never swallows a reply it cannot encode (``stats.encode_failures``);
* the arm state stays finite.

Volume: ``CANARM_FUZZ_FRAMES`` (default 5000, < 30 s) is the number of frames to feed in
total; each test gets a share and runs ``max_examples = ceil(share * CANARM_FUZZ_FRAMES /
MIN_OPS)`` examples of at least ``MIN_OPS`` frames each, so at least that many frames are
fed (about 1.7 times as many in practice). The last test prints the counts (frames per
test, steps by status, armed ticks, the largest torque per drive against its limit) and
asserts the total. The documented full run::

    CANARM_FUZZ_FRAMES=100000 .venv/bin/python -m pytest tests/test_fuzz_emulator.py -q -s

Reproducibility: ``derandomize=True`` and ``database=None``: every run (CI or local) tests
the same examples for a given hypothesis version and test source, and a failure reproduces
by rerunning. To explore beyond that fixed set, set ``CANARM_FUZZ_SEED=<int>``: the tests
then run from that seed instead (still no database), and a failure reproduces with the same
seed.

The ``test_regression_*`` tests at the end pin the bugs this fuzzing found (see each one).
"""

from __future__ import annotations

import dataclasses
import math
import os
import struct
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from dbc import (
    Address,
    AxisError,
    AxisState,
    ClearErrors,
    Codec,
    CodecError,
    EncoderEstimates,
    EnterDfuMode,
    Estop,
    Frame,
    GetBusVoltageCurrent,
    GetError,
    GetIq,
    GetPowers,
    GetTemperature,
    GetTorques,
    GetVersion,
    Heartbeat,
    ProcedureResult,
    Reboot,
    RemoteRequest,
    RxSdo,
    SetAbsolutePosition,
    SetAxisState,
    SetControllerMode,
    SetInputPos,
    SetInputTorque,
    SetInputVel,
    SetLimits,
    SetPosGain,
    SetTrajAccelLimits,
    SetTrajInertia,
    SetTrajVelLimit,
    SetVelGains,
    SimAxisInit,
    SimAxisTruth,
    SimReset,
    SimResetAck,
    SimResetStatus,
    SimStatus,
    SimStep,
    SimStepDone,
    TxSdo,
    ids,
)
from drive_emulator import EmulatorCore, TimeMode, load_scenario
from drive_emulator import core as core_module
from drive_emulator.scenario import Scenario
from firmware_model.axis import AxisStatus

CODEC = Codec()

# --- volume and reproducibility ---------------------------------------------------------

FUZZ_FRAMES = int(os.environ.get("CANARM_FUZZ_FRAMES", "5000"))
_SEED = os.environ.get("CANARM_FUZZ_SEED") or None
MIN_OPS = 30  # every example feeds at least this many frames
MAX_OPS = 60

FED: Counter[str] = Counter()
"""Frames actually fed to ``handle()``, per fuzz test id."""
EXTRA: Counter[str] = Counter()
"""Steps by status, firmware ticks (armed and not), advances: proof the fuzz reaches depth."""
MAX_TORQUE: dict[str, float] = {}
"""Largest |motor torque| seen per (scenario, node), against its limit."""


def _settings(share: float) -> settings:
    examples = max(1, math.ceil(share * FUZZ_FRAMES / MIN_OPS))
    return settings(
        max_examples=examples,
        deadline=None,
        derandomize=_SEED is None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
        print_blob=False,
    )


def _seeded(test: Any) -> Any:
    return seed(int(_SEED))(test) if _SEED is not None else test


# --- the world -----------------------------------------------------------------------------

SCENARIOS: dict[str, Scenario] = {
    name: load_scenario(name) for name in ("default", "ideal", "case1")
}


def _without_torque_limit(world: Scenario) -> Scenario:
    """The default drives with ``torque_limit_nm = inf`` (ODrive's default): the torque is then
    capped by ``Kt * current_limit`` alone, which Set_Limits can change at run time."""
    drives = tuple(
        dataclasses.replace(d, firmware=dataclasses.replace(d.firmware, torque_limit_nm=math.inf))
        for d in world.drives
    )
    return dataclasses.replace(world, name="default-inf-torque-limit", drives=drives)


SCENARIOS["default-inf-torque-limit"] = _without_torque_limit(SCENARIOS["default"])
OUR_NODES = (0, 1)
for _world in SCENARIOS.values():
    assert tuple(d.node_id for d in _world.drives) == OUR_NODES

F32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
F32_MIN_DENORMAL = struct.unpack("<f", b"\x01\x00\x00\x00")[0]
F32_MAX_DENORMAL = struct.unpack("<f", b"\xff\xff\x7f\x00")[0]
F32_MIN_NORMAL = struct.unpack("<f", b"\x00\x00\x80\x00")[0]

MAX_INITIAL = getattr(core_module, "_MAX_INITIAL", math.inf)
"""Sim_Reset refuses an initial state beyond this (rad, rad/s), and any non-finite one.
Read from the core (its documented bound); without one, only non-finite states are refused."""

COMMAND_TYPES = (
    SetInputTorque,
    SetAxisState,
    SetControllerMode,
    SetInputVel,
    SetInputPos,
    SetLimits,
    Estop,
    ClearErrors,
    SetPosGain,
    SetVelGains,
)
"""What the emulator's drives apply (and count towards Sim_Step.n_commands)."""
IGNORED_COMMANDS = (EnterDfuMode,)
"""Host commands the drives ignore (each recorded once), counted towards n_commands too."""

LOOSE_COMMANDS = (
    SetTrajVelLimit,
    SetTrajAccelLimits,
    SetTrajInertia,
    SetAbsolutePosition,
    RxSdo,
    Address,
    Reboot,
)
"""Host commands the drives act on whose effects other tests state exactly
(tests/test_cansimple_sdo.py, tests/conformance/): here they are counted, their answers are
drive->host messages, and the invariants hold after them."""

REPLY_TYPE = {
    ids.CMD_GET_VERSION: GetVersion,
    ids.CMD_HEARTBEAT: Heartbeat,
    ids.CMD_GET_ERROR: GetError,
    ids.CMD_GET_ENCODER_ESTIMATES: EncoderEstimates,
    ids.CMD_GET_IQ: GetIq,
    ids.CMD_GET_BUS_VOLTAGE_CURRENT: GetBusVoltageCurrent,
    ids.CMD_GET_TORQUES: GetTorques,
    ids.CMD_GET_TEMPERATURE: GetTemperature,
    ids.CMD_GET_POWERS: GetPowers,
    ids.CMD_ADDRESS: Address,
}
OUTBOUND_TYPES = (*REPLY_TYPE.values(), TxSdo, SimStepDone, SimResetAck, SimAxisTruth)

# UNDEFINED (stay), IDLE, STARTUP_SEQUENCE, the calibrations (full, motor, encoder offset),
# CLOSED_LOOP_CONTROL
ACCEPTED_STATES = {0, 1, 2, 3, 4, 7, 8}
CALIBRATIONS = {3, 4, 7}
ACCEPTED_CONTROL = {1, 2, 3}  # TORQUE, VELOCITY, POSITION
# INACTIVE, PASSTHROUGH, VEL_RAMP, POS_FILTER, TRAP_TRAJ, TORQUE_RAMP
ACCEPTED_INPUT = {0, 1, 2, 3, 5, 6}

TORQUE_REL_TOL = 1e-9  # kt * (limit / kt) may exceed limit by an ulp
FRAME_REL_TOL = 1e-6  # float32 rounding of a reported value


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _f32_neighbours(x: float) -> list[float]:
    v = np.float32(x)
    return [
        float(np.nextafter(v, np.float32(-np.inf))),
        float(v),
        float(np.nextafter(v, np.float32(np.inf))),
    ]


def _torque_edges() -> list[float]:
    """Refusal thresholds and torque limits of every shipped drive, with float32 neighbours."""
    edges: set[float] = set()
    for world in SCENARIOS.values():
        for drive in world.drives:
            cfg = drive.firmware
            for x in (cfg.absurd_torque_threshold_nm, cfg.effective_torque_limit_nm):
                for y in _f32_neighbours(x):
                    edges.update((y, -y))
    return sorted(edges)


SPECIAL_FLOATS = [
    math.nan,
    -math.nan,
    math.inf,
    -math.inf,
    0.0,
    -0.0,
    5e-324,  # a float64 denormal: packs to +0.0
    F32_MIN_DENORMAL,
    -F32_MIN_DENORMAL,
    F32_MAX_DENORMAL,
    F32_MIN_NORMAL,
    3e38,
    -3e38,
    F32_MAX,
    -F32_MAX,
    1e30,
    -1e30,
    1.0,
    -1.0,
]
NAN_PATTERNS = [0x7FC00000, 0xFFC00000, 0x7F800001, 0xFF800001, 0x7FFFFFFF, 0x7FA5A5A5]


def _pack_f(x: float) -> bytes:
    return struct.pack("<f", x)


def _pack_u32(x: int) -> bytes:
    return struct.pack("<I", x)


def weighted(*pairs: tuple[int, st.SearchStrategy[Any]]) -> st.SearchStrategy[Any]:
    return st.one_of([s for w, s in pairs for _ in range(w)])


def f32_field(typical: float, extra: list[float] | tuple[float, ...] = ()) -> st.SearchStrategy:
    """Four bytes of a float32 signal: adversarial, any bit pattern, or a plausible value."""
    return weighted(
        (3, st.sampled_from(SPECIAL_FLOATS + list(extra)).map(_pack_f)),
        (1, st.sampled_from(NAN_PATTERNS).map(_pack_u32)),
        (2, st.floats(width=32).map(_pack_f)),
        (1, st.integers(0, 2**32 - 1).map(_pack_u32)),
        (3, st.floats(-typical, typical, width=32).map(_pack_f)),
    )


TORQUE_F32 = f32_field(300.0, _torque_edges())
REV_F32 = f32_field(5.0)  # positions (rev) and velocities (rev/s)
VEL_LIMIT_F32 = weighted(
    (3, f32_field(5.0)),
    (2, st.floats(0.0, 5.0, width=32).map(_pack_f)),
    (1, st.just(_pack_f(math.inf))),
)
CURRENT_F32 = weighted(
    (3, f32_field(100.0, [60.0, 50.0, 1e5, 1e6])),
    (2, st.floats(0.0, 100.0, width=32).map(_pack_f)),
)
U32 = st.integers(0, 2**32 - 1)
STATES = weighted((3, st.sampled_from([1, 8])), (3, st.integers(0, 15)), (1, U32))
CONTROL_MODES = weighted((3, st.integers(0, 4)), (1, U32))
INPUT_MODES = weighted((3, st.integers(0, 9)), (1, U32))
NODES = weighted((6, st.sampled_from(OUR_NODES)), (1, st.integers(2, ids.MAX_NODE_ID)))


def _std(node: int, cmd: int) -> int:
    return node << ids.NODE_SHIFT | cmd


def _sim(node: int, kind: int) -> int:
    return ids.SIM_BASE | node << ids.NODE_SHIFT | kind


@st.composite
def adjusted(draw: st.DrawFn, arbitration_id: int, payload: bytes, extended: bool) -> Frame:
    """A structured payload, usually as it is, sometimes with a wrong length / dlc / RTR."""
    variant = draw(st.integers(0, 11))
    dlc = None
    remote = False
    if variant == 0:  # truncated or padded
        n = draw(st.integers(0, 8))
        payload = payload[:n].ljust(n, b"\0")
    elif variant == 1:
        payload = payload + draw(st.binary(min_size=1, max_size=8))
    elif variant == 2:
        dlc = draw(st.integers(0, 15))
    elif variant == 3:
        remote = True
        dlc = draw(st.integers(0, 8))
        payload = draw(st.sampled_from([b"", payload]))
    return Frame(arbitration_id, payload, extended, remote, dlc)


@st.composite
def command_frames(draw: st.DrawFn) -> Frame:
    """A CANSimple command with a valid layout and adversarial contents."""
    node = draw(NODES)
    cmd = draw(
        st.sampled_from(
            [
                ids.CMD_SET_INPUT_TORQUE,
                ids.CMD_SET_INPUT_VEL,
                ids.CMD_SET_INPUT_POS,
                ids.CMD_SET_LIMITS,
                ids.CMD_SET_AXIS_STATE,
                ids.CMD_SET_CONTROLLER_MODE,
                ids.CMD_ESTOP,
                ids.CMD_CLEAR_ERRORS,
            ]
        )
    )
    pad4 = draw(st.binary(min_size=4, max_size=4))
    if cmd == ids.CMD_SET_INPUT_TORQUE:
        payload = draw(TORQUE_F32) + pad4
    elif cmd == ids.CMD_SET_INPUT_VEL:
        payload = draw(REV_F32) + draw(TORQUE_F32)
    elif cmd == ids.CMD_SET_INPUT_POS:
        i16 = st.integers(-32768, 32767)
        payload = draw(REV_F32) + struct.pack("<hh", draw(i16), draw(i16))
    elif cmd == ids.CMD_SET_LIMITS:
        payload = draw(VEL_LIMIT_F32) + draw(CURRENT_F32)
    elif cmd == ids.CMD_SET_AXIS_STATE:
        payload = _pack_u32(draw(STATES)) + pad4
    elif cmd == ids.CMD_SET_CONTROLLER_MODE:
        payload = _pack_u32(draw(CONTROL_MODES)) + _pack_u32(draw(INPUT_MODES))
    elif cmd == ids.CMD_ESTOP:
        payload = draw(st.binary(max_size=8))
    else:
        payload = draw(st.sampled_from([b"", b"\0", bytes(8)])) + draw(st.binary(max_size=1))
        payload = payload[:8]
    return draw(adjusted(_std(node, cmd), payload, False))


@st.composite
def request_frames(draw: st.DrawFn) -> Frame:
    """An RTR (or empty data frame) on a node's id, any cmd."""
    node = draw(NODES)
    cmd = draw(weighted((3, st.sampled_from(sorted(REPLY_TYPE))), (1, st.integers(0, 31))))
    if draw(st.integers(0, 3)) == 0:
        return Frame(_std(node, cmd), b"")  # an empty Get_* data frame is a request too
    data = draw(st.sampled_from([b"", b"", bytes(8)]))
    return Frame(_std(node, cmd), data, False, True, draw(st.integers(0, 8)))


SIM_NODES = weighted((3, st.sampled_from(OUR_NODES)), (1, st.integers(2, ids.MAX_NODE_ID)))
INIT_F32 = weighted(
    (
        2,
        st.sampled_from(
            [
                math.nan,
                -math.nan,
                math.inf,
                -math.inf,
                0.0,
                -0.0,
                5e-324,
                F32_MIN_DENORMAL,
                1e30,
                -1e30,
                F32_MAX,
                -F32_MAX,
                *(
                    _f32_neighbours(MAX_INITIAL) + [-x for x in _f32_neighbours(MAX_INITIAL)]
                    if math.isfinite(MAX_INITIAL)
                    else []
                ),
            ]
        ).map(_pack_f),
    ),
    (1, st.sampled_from(NAN_PATTERNS).map(_pack_u32)),
    (1, st.floats(width=32).map(_pack_f)),
    (4, st.floats(-4.0, 4.0, width=32).map(_pack_f)),
)


@st.composite
def sim_frames(draw: st.DrawFn) -> Frame:
    """Sim_Axis_Init (adversarial state) and Sim_Reset frames."""
    if draw(st.integers(0, 4)) == 0:
        return draw(
            adjusted(
                _sim(ids.SIM_GLOBAL_NODE, ids.SIM_KIND_RESET),
                struct.pack("<II", draw(U32), draw(U32)),
                True,
            )
        )
    node = draw(SIM_NODES)
    payload = draw(INIT_F32) + draw(INIT_F32)
    return draw(adjusted(_sim(node, ids.SIM_KIND_AXIS_INIT), payload, True))


ARB_IDS = weighted(
    (
        3,
        st.sampled_from([_std(n, c) for n in OUR_NODES for c in range(32)]).map(
            lambda i: (i, False)
        ),
    ),
    (
        1,
        st.builds(_std, st.integers(2, ids.MAX_NODE_ID), st.integers(0, 31)).map(
            lambda i: (i, False)
        ),
    ),
    (1, st.integers(0, 0x7FF).map(lambda i: (i, False))),
    (
        3,
        st.builds(
            _sim,
            weighted(
                (2, st.sampled_from([0, 1, ids.SIM_GLOBAL_NODE])),
                (1, st.integers(0, ids.MAX_NODE_ID)),
            ),
            st.integers(0, 31),
        ).map(lambda i: (i, True)),
    ),
    (1, st.integers(0, 2**29 - 1).map(lambda i: (i, True))),
)


@st.composite
def raw_frames(draw: st.DrawFn) -> Frame:
    """Any id, any flags, random bytes."""
    arbitration_id, extended = draw(ARB_IDS)
    if draw(st.integers(0, 7)) == 0:
        extended = not extended  # an 11-bit id flagged extended, a 29-bit one standard
    remote = draw(st.integers(0, 5)) == 0
    data = draw(weighted((8, st.binary(max_size=8)), (1, st.binary(min_size=9, max_size=64))))
    if remote and draw(st.booleans()):
        data = b""
    dlc = draw(st.one_of(st.none(), st.integers(0, 15), st.just(len(data))))
    return Frame(arbitration_id, data, extended, remote, dlc)


FRAMES = weighted(
    (4, command_frames()),
    (1, request_frames()),
    (1, sim_frames()),
    (2, raw_frames()),
)
STEP_DT = weighted(
    (4, st.sampled_from([1000, 1000, 125, 500, 2000, 0, 1])),
    (1, st.integers(0, 65535)),
    (1, st.just(65535)),
)
STEPS = st.tuples(
    st.just("step"),
    st.sampled_from(["next", "next", "next", "repeat", "oos"]),
    st.sampled_from([1, 2, -1, 100]) | U32,  # out-of-sequence offset / index
    STEP_DT,
    st.sampled_from(["have", "exact", "more", "any"]),
    weighted((3, st.integers(0, 4)), (1, st.integers(0, 255))),
    st.integers(0, 255),
)
ARMS = st.tuples(
    st.just("arm"),
    st.sampled_from(OUR_NODES),
    st.sampled_from([1, 1, 2, 3]),
    st.sampled_from([1, 1, 0, 2, 3, 6]),
)
CYCLE_TORQUE = weighted(
    (3, st.floats(-300.0, 300.0, width=32).map(_pack_f)),
    (1, st.sampled_from(_torque_edges()).map(_pack_f)),
    (1, TORQUE_F32),
)
CYCLES = st.tuples(
    st.just("cycle"),
    CYCLE_TORQUE,
    CYCLE_TORQUE,
    weighted((4, st.just(1000)), (1, st.integers(0, 5000))),
)
"""A host's control cycle: a torque setpoint for each axis, then the next step (or, in
real-time mode, that much time): keeps the watchdog fed so the armed torque path runs."""
LIMITS = st.tuples(
    st.just("limits"),
    st.sampled_from(OUR_NODES),
    weighted((3, st.floats(0.0, 10.0, width=32)), (1, st.just(math.inf))),
    weighted((3, st.sampled_from([0.5, 0.55, 0.6, 0.75, 1.0])), (1, st.floats(0.0, 1.0))),
)
"""A plausible Set_Limits: velocity limit in rev/s (or inf), current as a fraction of twice
the config's, so the current limit can also be raised above the config's."""
LOCKSTEP_OPS = weighted(
    (6, FRAMES.map(lambda f: ("frame", f))),
    (2, STEPS),
    (1, ARMS),
    (1, LIMITS),
    (3, CYCLES),
)
ADVANCE_DT = st.one_of(
    st.none(),
    st.none(),
    st.sampled_from([0, 1, 999, 1000, 1001, 2500]),
    st.integers(0, 20000),
)
REALTIME_OPS = st.tuples(
    weighted(
        (7, FRAMES.map(lambda f: ("frame", f))), (1, STEPS), (1, ARMS), (1, LIMITS), (3, CYCLES)
    ),
    ADVANCE_DT,
)
RAW_OPS = st.tuples(weighted((6, raw_frames().map(lambda f: ("frame", f))), (1, STEPS)), ADVANCE_DT)
PROTOCOL_STEPS = st.tuples(
    st.just("step"),
    st.sampled_from(["next", "next", "next", "next", "repeat", "oos"]),
    st.sampled_from([1, 2, -1, 100]) | U32,
    st.sampled_from([1000, 0, 65535]),
    st.sampled_from(["more", "more", "exact", "have", "any"]),
    st.integers(0, 4),
    st.integers(0, 255),
)
PROTOCOL_OPS = weighted(
    (3, PROTOCOL_STEPS),
    (2, command_frames().map(lambda f: ("frame", f))),
    (1, request_frames().map(lambda f: ("frame", f))),
    (1, CYCLES),
    (1, st.just(("frame", Frame(_sim(ids.SIM_GLOBAL_NODE, ids.SIM_KIND_RESET), bytes(8), True)))),
)
"""Dense lockstep traffic: steps of every kind between few commands, to probe the
n_commands bookkeeping (which restarts at each reply) and the step cache."""


# --- the harness: the core, an independent model of it, and the checks -----------------


_STATUS_FIELDS = [f.name for f in dataclasses.fields(AxisStatus)]
_FLOAT_FIELDS = [
    "pos_estimate_rad",
    "vel_estimate_rad_s",
    "iq_setpoint_a",
    "iq_measured_a",
    "torque_target_nm",
    "torque_estimate_nm",
    "bus_voltage_v",
    "bus_current_a",
]


def _same(a: object, b: object) -> bool:
    """Equal, NaN equal to NaN."""
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    return a == b


def _status_tuple(status: object) -> tuple[Any, ...]:
    return tuple(getattr(status, name) for name in _STATUS_FIELDS)


def _same_status(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    return all(_same(x, y) for x, y in zip(a, b, strict=True))


def _finite_state(state: object) -> bool:
    return all(
        math.isfinite(getattr(state, n)) for n in ("q1_rad", "q2_rad", "dq1_rad_s", "dq2_rad_s")
    )


Statuses = dict[int, tuple[Any, ...]]


@dataclass
class Model:
    """What the documented behaviour says the core's observable state is."""

    last_step: int = 0
    cached: list[Frame] | None = None
    commands: int = 0
    time_us: int = 0
    pending: dict[int, tuple[float, float]] = field(default_factory=dict)
    rejected: dict[int, int] = field(default_factory=lambda: dict.fromkeys(OUR_NODES, 0))
    steps: int = 0
    retries: int = 0
    missing: int = 0
    oos: int = 0
    malformed: int = 0
    foreign: int = 0


class Harness:
    def __init__(self, test_id: str, scenario: str, mode: str) -> None:
        self.test_id = test_id
        self.scenario_name = scenario
        self.world = SCENARIOS[scenario]
        self.mode = mode
        self.core = EmulatorCore(self.world, CODEC, mode)
        self.model = Model()
        self.fed = 0
        self.cfg = {d.node_id: d.firmware for d in self.world.drives}
        self.limit = {n: c.effective_torque_limit_nm for n, c in self.cfg.items()}
        for node in OUR_NODES:
            self._instrument(node)
        self.check_invariants()

    # --- per-tick torque property, through a per-instance wrapper of Axis.tick -------------

    def _instrument(self, node: int) -> None:
        axis = self.core.axis(node)
        original = axis.tick
        limit = self.limit[node]
        bound = limit * (1.0 + TORQUE_REL_TOL)
        key = f"{self.scenario_name}/node{node}"

        def tick(shaft_angle_rad: float, noise_counts: float, dt: float) -> float:
            tau = original(shaft_angle_rad, noise_counts, dt)
            assert tau == tau, f"node {node}: NaN motor torque"
            assert abs(tau) <= bound, f"node {node}: |{tau}| Nm exceeds the {limit} Nm limit"
            if not axis.armed:
                assert tau == 0.0, f"node {node}: {tau} Nm while not armed"
                EXTRA["ticks idle"] += 1
            else:
                EXTRA["ticks armed"] += 1
                if abs(tau) >= 0.99 * limit:
                    EXTRA["ticks at the torque limit"] += 1
            if abs(tau) > MAX_TORQUE.get(key, 0.0):
                MAX_TORQUE[key] = abs(tau)
            return tau

        axis.tick = tick  # type: ignore[method-assign]

    # --- helpers -----------------------------------------------------------------------------

    def statuses(self) -> Statuses:
        return {n: _status_tuple(self.core.axis(n).status) for n in OUR_NODES}

    def decode_out(self, frames: list[Frame]) -> list[Any]:
        msgs = []
        for frame in frames:
            assert isinstance(frame, Frame)
            assert not frame.is_remote
            try:
                msg = CODEC.decode(frame)
            except CodecError as exc:  # pragma: no cover - a failure
                raise AssertionError(f"core sent an undecodable frame {frame}: {exc}") from exc
            assert msg is not None, f"core sent a frame not in the DBC: {frame}"
            assert isinstance(msg, OUTBOUND_TYPES), f"core sent a host->drive message {msg}"
            node = getattr(msg, "node_id", None)
            assert node is None or node in OUR_NODES, f"core spoke for node {node}: {msg}"
            for f in dataclasses.fields(msg):
                value = getattr(msg, f.name)
                if isinstance(value, float) and f.name != "motor_temperature_c":
                    # (a disabled motor thermistor reads NaN, as on ODrive)
                    assert math.isfinite(value), f"non-finite {f.name} in {msg}"
            if isinstance(msg, GetTorques | GetIq):
                kt = self.cfg[msg.node_id].torque_constant_nm_per_a
                bound = self.limit[msg.node_id] * (1 + FRAME_REL_TOL)
                values = (
                    (msg.torque_target_nm, msg.torque_estimate_nm)
                    if isinstance(msg, GetTorques)
                    else (kt * msg.iq_setpoint_a, kt * msg.iq_measured_a)
                )
                assert all(abs(v) <= bound for v in values), f"{msg} beyond the torque limit"
            msgs.append(msg)
        return msgs

    def check_invariants(self) -> None:
        core, model = self.core, self.model
        for node in OUR_NODES:
            s = core.axis(node).status
            for name in _FLOAT_FIELDS:
                assert math.isfinite(getattr(s, name)), f"node {node}: {name} = {getattr(s, name)}"
            bound = self.limit[node] * (1 + TORQUE_REL_TOL)
            assert abs(s.torque_estimate_nm) <= bound, f"node {node}: {s.torque_estimate_nm}"
            assert abs(s.torque_target_nm) <= bound, f"node {node}: {s.torque_target_nm}"
            assert s.axis_state in (AxisState.IDLE, AxisState.CLOSED_LOOP_CONTROL, *CALIBRATIONS)
            if s.axis_state != AxisState.CLOSED_LOOP_CONTROL:  # idle or calibrating: no torque
                assert s.torque_estimate_nm == 0.0 and s.iq_measured_a == 0.0
                assert s.torque_target_nm == 0.0 and s.iq_setpoint_a == 0.0
            assert s.rejected_commands == model.rejected[node], (
                f"node {node}: rejected_commands {s.rejected_commands}, "
                f"expected {model.rejected[node]}"
            )
        assert _finite_state(core.arm_state), f"arm state {core.arm_state}"
        assert core.time_us == model.time_us
        stats = core.stats
        assert stats.frames_in == self.fed
        assert (stats.malformed_frames, stats.foreign_frames) == (model.malformed, model.foreign)
        assert (stats.steps, stats.step_retries) == (model.steps, model.retries)
        assert (stats.missing_command_replies, stats.out_of_sequence) == (model.missing, model.oos)
        # A reply the codec could not carry is swallowed (and counted) by the core: the host
        # would wait for an answer that never comes. None may happen.
        assert getattr(stats, "encode_failures", 0) == 0

    # --- feeding -----------------------------------------------------------------------------

    def feed(self, frame: Frame) -> list[Frame]:
        self.fed += 1
        FED[self.test_id] += 1
        before = self.statuses()
        arm_before = self.core.arm_state
        try:
            msg: Any = CODEC.decode(frame)
            kind = "msg" if msg is not None else "foreign"
        except CodecError:
            msg, kind = None, "malformed"
        out = self.core.handle(frame)  # the property: never raises
        decoded = self.decode_out(out)
        after = self.statuses()
        unchanged = all(_same_status(before[n], after[n]) for n in OUR_NODES)
        if kind != "msg":
            if kind == "malformed":
                self.model.malformed += 1
            else:
                self.model.foreign += 1
            assert out == [] and unchanged, f"{kind} frame {frame} had an effect"
        elif isinstance(msg, SimStep):
            self._check_step(msg, out, decoded, before, after)
        elif isinstance(msg, SimReset):
            self._check_reset(msg, out, decoded, before, after, arm_before)
        elif isinstance(msg, SimAxisInit):
            if msg.node_id in OUR_NODES:
                self.model.pending[msg.node_id] = (msg.joint_position_rad, msg.joint_velocity_rad_s)
            assert out == [] and unchanged
        elif isinstance(msg, RemoteRequest) and msg.node_id == ids.BROADCAST_NODE_ID:
            assert unchanged, f"request {frame} changed an axis"  # discovery answers each drive
        elif isinstance(msg, RemoteRequest):
            assert unchanged, f"request {frame} changed an axis"
            if msg.node_id in OUR_NODES and msg.cmd_id in REPLY_TYPE:
                (reply,) = decoded
                assert isinstance(reply, REPLY_TYPE[msg.cmd_id]) and reply.node_id == msg.node_id
                assert out[0].arbitration_id == frame.arbitration_id
            else:
                assert out == []
        elif isinstance(msg, COMMAND_TYPES) and msg.node_id in OUR_NODES:
            assert out == []
            self._check_command(msg, before, after)
        elif isinstance(msg, LOOSE_COMMANDS) and msg.node_id in OUR_NODES:
            self.model.commands += 1
            for node in OUR_NODES:  # a reboot starts the axis afresh, its counts too
                self.model.rejected[node] = self.core.axis(node).status.rejected_commands
        elif (
            isinstance(msg, COMMAND_TYPES + LOOSE_COMMANDS + IGNORED_COMMANDS)
            and msg.node_id == ids.BROADCAST_NODE_ID
        ):  # every drive takes a host command to 0x3F (0.6.9 on); not one of n_commands
            for node in OUR_NODES:
                self.model.rejected[node] = self.core.axis(node).status.rejected_commands
        elif isinstance(msg, IGNORED_COMMANDS) and msg.node_id in OUR_NODES:
            self.model.commands += 1
            assert out == [] and unchanged, f"{msg} should have been ignored"
        else:  # other nodes' commands, inbound telemetry on any id
            assert out == [] and unchanged, f"{msg} should have been ignored"
        if kind == "msg" and not isinstance(msg, SimStep | SimReset):
            assert self.core.arm_state == arm_before, "physics moved outside a step"
        self.check_invariants()
        return out

    def advance(self, dt_us: int) -> None:
        EXTRA["advance calls"] += 1
        out = self.core.advance(dt_us)  # never raises
        self.model.time_us += dt_us
        for msg in self.decode_out(out):
            assert isinstance(msg, EncoderEstimates | SimAxisTruth | Heartbeat), msg
        self.check_invariants()

    def arm(self, node: int, control: int, input_mode: int) -> None:
        """A valid bring-up: clear errors, pick modes, request closed loop."""
        self.feed(Frame(_std(node, ids.CMD_CLEAR_ERRORS), bytes(8)))
        self.feed(
            Frame(_std(node, ids.CMD_SET_CONTROLLER_MODE), struct.pack("<II", control, input_mode))
        )
        self.feed(Frame(_std(node, ids.CMD_SET_AXIS_STATE), struct.pack("<II", 8, 0)))
        EXTRA["bring-ups armed"] += self.core.axis(node).armed

    def step(self, how: str, k_arg: int, dt: int, n_how: str, n: int, flags: int) -> None:
        m = self.model
        if how == "next":
            k = m.last_step + 1
        elif how == "repeat":
            k = m.last_step
        elif k_arg in (1, 2, -1, 100):
            k = m.last_step + 1 + k_arg if k_arg != -1 else max(0, m.last_step - 1)
        else:
            k = k_arg
        k &= 0xFFFFFFFF
        if n_how == "have":
            n = min(n, m.commands)
        elif n_how == "exact":  # the boundaries: just enough, one too many
            n = min(m.commands, 255)
        elif n_how == "more":
            n = min(m.commands + 1, 255)
        self.feed(
            Frame(
                _sim(ids.SIM_GLOBAL_NODE, ids.SIM_KIND_STEP),
                struct.pack("<IHBB", k, dt, n, flags),
                True,
            )
        )

    def run(self, op: tuple[Any, ...]) -> None:
        if op[0] == "frame":
            self.feed(op[1])
        elif op[0] == "arm":
            self.arm(*op[1:])
        elif op[0] == "limits":
            _, node, vel_rev_s, fraction = op
            current = _f32(2.0 * fraction * self.cfg[node].current_limit_a)
            data = struct.pack("<ff", vel_rev_s, current)
            self.feed(Frame(_std(node, ids.CMD_SET_LIMITS), data))
        elif op[0] == "cycle":
            _, torque0, torque1, dt_us = op
            self.feed(Frame(_std(0, ids.CMD_SET_INPUT_TORQUE), torque0 + bytes(4)))
            self.feed(Frame(_std(1, ids.CMD_SET_INPUT_TORQUE), torque1 + bytes(4)))
            if self.mode == TimeMode.LOCKSTEP:
                self.step("next", 0, dt_us, "have", 2, 0)
            else:
                self.advance(dt_us)
        else:
            self.step(*op[1:])

    # --- per-message oracles ---------------------------------------------------------------

    def _check_step(
        self, msg: SimStep, out: list[Frame], decoded: list[Any], before: Statuses, after: Statuses
    ) -> None:
        m = self.model
        k = msg.step_index

        def only_done(status: int) -> None:
            assert decoded == [SimStepDone(k, status, 0)], decoded
            assert all(_same_status(before[n], after[n]) for n in OUR_NODES)

        if self.mode != TimeMode.LOCKSTEP:
            only_done(SimStatus.NOT_LOCKSTEP)
            EXTRA["steps NOT_LOCKSTEP"] += 1
        elif k == m.last_step and m.cached:
            m.retries += 1
            assert out == m.cached, "a repeated step must republish the cached frames"
            EXTRA["steps repeated"] += 1
        elif k != m.last_step + 1:
            m.oos += 1
            only_done(SimStatus.OUT_OF_SEQUENCE)
            EXTRA["steps OUT_OF_SEQUENCE"] += 1
        else:
            received, m.commands = m.commands, 0
            if received < msg.n_commands:
                m.missing += 1
                only_done(SimStatus.MISSING_COMMANDS)
                EXTRA["steps MISSING_COMMANDS"] += 1
                return
            m.steps += 1
            m.time_us += msg.dt_us
            m.last_step = k
            m.cached = list(out)
            assert decoded, f"{msg} was answered with nothing"
            assert decoded[-1] == SimStepDone(k, SimStatus.OK, len(out) - 1), decoded[-1]
            kinds = Counter(type(x) for x in decoded[:-1])
            assert kinds[EncoderEstimates] == 2 and kinds[SimAxisTruth] == 2
            assert kinds[Heartbeat] in (0, 2) and sum(kinds.values()) == len(decoded) - 1
            EXTRA["steps OK"] += 1
            EXTRA["simulated us"] += msg.dt_us

    def _check_reset(
        self,
        msg: SimReset,
        out: list[Frame],
        decoded: list[Any],
        before: Statuses,
        after: Statuses,
        arm_before: object,
    ) -> None:
        m = self.model
        q = [self.world.initial.q1_rad, self.world.initial.q2_rad]
        dq = [self.world.initial.dq1_rad_s, self.world.initial.dq2_rad_s]
        for node, (pos, vel) in m.pending.items():
            q[node], dq[node] = pos, vel  # node n drives joint n + 1 in every shipped world
        m.pending.clear()
        if not all(math.isfinite(v) and abs(v) <= MAX_INITIAL for v in (*q, *dq)):
            assert decoded == [SimResetAck(msg.token, SimResetStatus.REFUSED, 2)], decoded
            assert all(_same_status(before[n], after[n]) for n in OUR_NODES)
            assert self.core.arm_state == arm_before
            EXTRA["resets REFUSED"] += 1
            return
        EXTRA["resets OK"] += 1
        m.last_step, m.cached, m.commands, m.time_us = 0, None, 0, 0
        m.rejected = dict.fromkeys(OUR_NODES, 0)
        assert decoded, f"{msg} was answered with nothing"
        assert decoded[-1] == SimResetAck(msg.token, SimResetStatus.OK, 2), decoded[-1]
        kinds = Counter(type(x) for x in decoded[:-1])
        assert kinds == Counter({EncoderEstimates: 2, SimAxisTruth: 2}), kinds
        state = self.core.arm_state
        scale = 1e-9 * (1.0 + sum(abs(v) for v in q))
        assert math.isclose(state.q1_rad, q[0], abs_tol=scale)
        assert math.isclose(state.q2_rad, q[1], abs_tol=scale)
        scale = 1e-9 * (1.0 + sum(abs(v) for v in dq))
        assert math.isclose(state.dq1_rad_s, dq[0], abs_tol=scale)
        assert math.isclose(state.dq2_rad_s, dq[1], abs_tol=scale)
        for node in OUR_NODES:
            s = self.core.axis(node).status
            cfg = self.cfg[node]
            assert s.axis_state == AxisState.IDLE and s.active_errors == 0
            assert (s.control_mode, s.input_mode) == (cfg.control_mode, cfg.input_mode)
            assert (s.vel_limit_rad_s, s.current_limit_a) == (
                cfg.vel_limit_rad_s,
                cfg.current_limit_a,
            )

    def _refused(self, msg: Any) -> bool:
        """The documented command policy (firmware_model/axis.py), written independently:
        any finite torque is accepted (beyond the absurd threshold it is clamped)."""

        def torque_ok(t: float) -> bool:
            return math.isfinite(t)

        if isinstance(msg, SetInputTorque):
            return not torque_ok(msg.torque_nm)
        if isinstance(msg, SetInputVel):
            return not (math.isfinite(msg.velocity_rad_s) and torque_ok(msg.torque_ff_nm))
        if isinstance(msg, SetInputPos):
            return not (
                math.isfinite(msg.position_rad)
                and math.isfinite(msg.velocity_ff_rad_s)
                and torque_ok(msg.torque_ff_nm)
            )
        if isinstance(msg, SetLimits):
            vel, cur = msg.velocity_limit_rad_s, msg.current_limit_a
            return math.isnan(vel) or vel < 0.0 or not math.isfinite(cur) or cur < 0.0
        if isinstance(msg, SetControllerMode):
            return msg.control_mode not in ACCEPTED_CONTROL or msg.input_mode not in ACCEPTED_INPUT
        if isinstance(msg, SetAxisState):
            return msg.requested_state not in ACCEPTED_STATES
        return False  # Estop, ClearErrors

    def _check_command(self, msg: Any, before: Statuses, after: Statuses) -> None:
        node = msg.node_id
        other = 1 - node
        self.model.commands += 1
        assert _same_status(before[other], after[other]), f"{msg} changed the other axis"
        b = dict(zip(_STATUS_FIELDS, before[node], strict=True))
        a = self.core.axis(node).status
        refused = self._refused(msg)
        EXTRA["commands refused" if refused else "commands accepted"] += 1
        if refused:
            self.model.rejected[node] += 1
        assert a.rejected_commands == b["rejected_commands"] + refused, (
            f"{msg}: rejected_commands {b['rejected_commands']} -> {a.rejected_commands}, "
            f"refused={refused}"
        )
        modes_limits = ("control_mode", "input_mode", "vel_limit_rad_s", "current_limit_a")
        if refused or not isinstance(msg, SetLimits | SetControllerMode):
            for name in modes_limits:
                assert _same(getattr(a, name), b[name]), f"{msg} changed {name}"
        if isinstance(msg, SetInputTorque | SetInputVel | SetInputPos | SetLimits):
            for name in ("axis_state", "active_errors", "procedure_result"):
                assert getattr(a, name) == b[name], f"{msg} changed {name}"
        if isinstance(msg, SetLimits) and not refused:
            assert a.vel_limit_rad_s == msg.velocity_limit_rad_s
            # The requested current limit, or the config's (the hardware's) if that is lower:
            # a firmware may cap a host's Set_Limits there, never go above the request.
            assert a.current_limit_a in (
                msg.current_limit_a,
                min(msg.current_limit_a, self.cfg[node].current_limit_a),
            ), (msg, a.current_limit_a)
        elif isinstance(msg, SetControllerMode):
            if refused:
                assert a.active_errors & AxisError.BAD_CONFIG and a.axis_state == AxisState.IDLE
            else:
                assert (a.control_mode, a.input_mode) == (msg.control_mode, msg.input_mode)
        elif isinstance(msg, SetAxisState):
            req = msg.requested_state
            if refused:
                assert a.axis_state == AxisState.IDLE
                assert a.procedure_result == ProcedureResult.INVALID_STATE
            elif req == 0:
                assert a.axis_state == b["axis_state"]
            elif req in (1, 2):  # STARTUP idles: no startup_closed_loop in the shipped drives
                assert a.axis_state == AxisState.IDLE
            elif req in CALIBRATIONS:  # it starts (a full one with the motor's step) or idles
                steps = {req, 4, 7} if req == 3 else {req}
                assert a.axis_state in steps | {AxisState.IDLE, b["axis_state"]}, (msg, a)
                if a.axis_state in steps and a.axis_state != b["axis_state"]:
                    assert a.procedure_result == ProcedureResult.BUSY, (msg, a)
            elif b["axis_state"] == AxisState.IDLE:
                armed = a.axis_state == AxisState.CLOSED_LOOP_CONTROL
                assert armed == (b["active_errors"] == 0), (msg, b["active_errors"], a)
        elif isinstance(msg, Estop):
            assert a.active_errors & AxisError.ESTOP_REQUESTED and a.axis_state == AxisState.IDLE
        elif isinstance(msg, ClearErrors):
            assert a.active_errors == 0 and a.disarm_reason == 0
            assert a.axis_state == b["axis_state"]
        elif isinstance(msg, SetPosGain | SetVelGains):  # all or nothing, as Axis.configure
            gains = {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)[1:]}
            cfg = self.core.axis(node).config
            if all(math.isfinite(v) and v >= 0.0 for v in gains.values()):
                assert all(getattr(cfg, k) == v for k, v in gains.items()), (msg, cfg)
            else:  # refused, and recorded as ignored
                assert any(
                    e.node_id == node and e.reason.startswith("refused")
                    for e in self.core.cansimple.counts
                ), msg


# --- the fuzz tests ---------------------------------------------------------------------

LOCKSTEP_CASES = [
    ("default", 0.15),
    ("default-inf-torque-limit", 0.10),
    ("ideal", 0.15),
    ("case1", 0.05),
]
PROTOCOL_SHARE = 0.10
REALTIME_CASES = [("default", 0.15), ("ideal", 0.10)]
RAW_CASES = [("default", TimeMode.LOCKSTEP, 0.10), ("ideal", TimeMode.REALTIME, 0.10)]
ALL_IDS = (
    [f"lockstep[{n}]" for n, _ in LOCKSTEP_CASES]
    + [f"realtime[{n}]" for n, _ in REALTIME_CASES]
    + [f"raw[{n}-{m}]" for n, m, _ in RAW_CASES]
    + ["lockstep-protocol[default]"]
)
_SHARES = [s for *_, s in LOCKSTEP_CASES + REALTIME_CASES + RAW_CASES] + [PROTOCOL_SHARE]
assert math.isclose(sum(_SHARES), 1.0), "the shares must cover CANARM_FUZZ_FRAMES"


@pytest.mark.parametrize(("scenario", "share"), LOCKSTEP_CASES, ids=[c[0] for c in LOCKSTEP_CASES])
def test_lockstep_frame_handler_fuzz(scenario: str, share: float) -> None:
    @_seeded
    @_settings(share)
    @given(armed=st.booleans(), ops=st.lists(LOCKSTEP_OPS, min_size=MIN_OPS, max_size=MAX_OPS))
    def fuzz(armed: bool, ops: list[tuple[Any, ...]]) -> None:
        h = Harness(f"lockstep[{scenario}]", scenario, TimeMode.LOCKSTEP)
        if armed:  # start armed in torque control so the adversarial setpoints reach the motor
            for node in OUR_NODES:
                h.arm(node, 1, 1)
        for op in ops:
            h.run(op)

    fuzz()


@pytest.mark.parametrize(("scenario", "share"), REALTIME_CASES, ids=[c[0] for c in REALTIME_CASES])
def test_realtime_frame_handler_fuzz(scenario: str, share: float) -> None:
    @_seeded
    @_settings(share)
    @given(armed=st.booleans(), ops=st.lists(REALTIME_OPS, min_size=MIN_OPS, max_size=MAX_OPS))
    def fuzz(armed: bool, ops: list[tuple[Any, Any]]) -> None:
        h = Harness(f"realtime[{scenario}]", scenario, TimeMode.REALTIME)
        if armed:
            for node in OUR_NODES:
                h.arm(node, 1, 1)
        for op, dt_us in ops:
            h.run(op)
            if dt_us is not None:
                h.advance(dt_us)

    fuzz()


def test_lockstep_protocol_fuzz() -> None:
    @_seeded
    @_settings(PROTOCOL_SHARE)
    @given(ops=st.lists(PROTOCOL_OPS, min_size=MIN_OPS, max_size=MAX_OPS))
    def fuzz(ops: list[tuple[Any, ...]]) -> None:
        h = Harness("lockstep-protocol[default]", "default", TimeMode.LOCKSTEP)
        for op in ops:
            h.run(op)

    fuzz()


@pytest.mark.parametrize(
    ("scenario", "mode", "share"), RAW_CASES, ids=[f"{c[0]}-{c[1]}" for c in RAW_CASES]
)
def test_random_frames_fuzz(scenario: str, mode: str, share: float) -> None:
    """Random ids, flags, lengths and bytes only (plus steps), on an armed emulator."""

    @_seeded
    @_settings(share)
    @given(ops=st.lists(RAW_OPS, min_size=MIN_OPS, max_size=MAX_OPS))
    def fuzz(ops: list[tuple[Any, Any]]) -> None:
        h = Harness(f"raw[{scenario}-{mode}]", scenario, mode)
        for node in OUR_NODES:
            h.arm(node, 1, 1)
        for op, dt_us in ops:
            h.run(op)
            if dt_us is not None and mode == TimeMode.REALTIME:
                h.advance(dt_us)

    fuzz()


# --- the harness's own oracle, on known cases (so a silent harness cannot pass) ---------


def test_harness_flags_refusals_and_runs_armed_ticks() -> None:
    h = Harness("harness-self-check", "default", TimeMode.LOCKSTEP)
    for node in OUR_NODES:
        h.arm(node, 1, 1)
    assert all(h.core.axis(n).armed for n in OUR_NODES)
    torque = _std(0, ids.CMD_SET_INPUT_TORQUE)
    for value in (math.nan, math.inf, -math.inf, 2400.0, _f32_neighbours(2400.0)[2], 1e6, 500.0):
        h.feed(Frame(torque, _pack_f(value) + bytes(4)))
    # refused: NaN, +-inf; the float32 just above the 2400 N.m threshold and 1e6 are
    # accepted as absurd and clamped to the 240 N.m limit on receipt
    status = h.core.axis(0).status
    assert status.rejected_commands == 3 and status.absurd_commands == 2
    ticks = EXTRA["ticks armed"]
    h.step("next", 0, 1000, "have", 0, 0)
    assert EXTRA["ticks armed"] > ticks
    assert h.core.axis(0).status.torque_estimate_nm > 200.0  # 500 Nm asked, 240 Nm limit
    FED.pop("harness-self-check")


# --- regressions: bugs this fuzzing found ----------------------------------------------


def test_regression_huge_sim_axis_init_never_makes_handle_raise() -> None:
    """Found while fuzzing the Sim_Axis_Init range: Sim_Axis0_Init(Joint_Pos=FLT_MAX rad,
    Joint_Vel=1e35 rad/s) was accepted by Sim_Reset (only non-finite states were refused);
    the next Sim_Step moved the joint past FLT_MAX and the truth frame's encode raised
    CodecError out of handle() (the runner does not catch it: the emulator died). Either
    refusing the state or stepping with encodable feedback is fine; raising is not."""
    core = EmulatorCore(SCENARIOS["default"], CODEC, TimeMode.LOCKSTEP)
    init = Frame(_sim(0, ids.SIM_KIND_AXIS_INIT), struct.pack("<ff", F32_MAX, 1e35), True)
    assert core.handle(init) == []
    (*_, ack) = [CODEC.decode(f) for f in core.handle(CODEC.encode(SimReset(1, 0)))]
    if ack.status == SimResetStatus.REFUSED:
        assert core.time_us == 0 and core.arm_state == SCENARIOS["default"].initial
        return
    out = core.handle(CODEC.encode(SimStep(1, 1000, 0, 0)))
    assert [CODEC.decode(f) for f in out][-1] == SimStepDone(1, SimStatus.OK, len(out) - 1)
    assert _finite_state(core.arm_state)


def test_regression_set_limits_never_lifts_the_torque_cap() -> None:
    """Found while writing the torque property: with ``torque_limit_nm = inf`` (AxisConfig's
    ODrive default) Set_Limits accepted any finite current limit and nothing else capped the
    torque: Set_Limits(20 rad/s, 1e6 A) then Set_Input_Torque(2000 N.m, below the 2400 N.m
    refusal threshold) gave ~2000 N.m from a drive whose config allows
    min(inf, 4 N.m/A * 60 A) = 240 N.m. (The shipped scenarios set torque_limit_nm =
    Kt * current_limit_a, so they hid it.)"""
    core = EmulatorCore(SCENARIOS["default-inf-torque-limit"], CODEC, TimeMode.LOCKSTEP)
    seen: list[float] = []
    axis = core.axis(0)
    original = axis.tick

    def tick(shaft_angle_rad: float, noise_counts: float, dt: float) -> float:
        tau = original(shaft_angle_rad, noise_counts, dt)
        seen.append(abs(tau))
        return tau

    axis.tick = tick  # type: ignore[method-assign]
    msgs = [
        SetControllerMode(0, 1, 1),
        SetAxisState(0, AxisState.CLOSED_LOOP_CONTROL),
        SetLimits(0, 20.0, 1e6),
        SetInputTorque(0, 2000.0),
        SimStep(1, 1000, 0, 0),
    ]
    for msg in msgs:
        core.handle(CODEC.encode(msg))
    assert axis.armed and seen
    assert axis.status.rejected_commands == 0  # nothing was refused: the torque is clamped
    assert max(seen) <= axis.config.effective_torque_limit_nm * (1 + TORQUE_REL_TOL), max(seen)
    assert max(seen) > 0.9 * axis.config.effective_torque_limit_nm  # and the drive still pulls


def test_regression_frames_for_other_nodes_are_not_host_liveness() -> None:
    """Frames for another node are not the host's liveness: an RTR or Sim_Axis_Init for
    node 5 must not count in host_frames, or it would keep our emulator's host-loss disarm
    from firing, as a command for node 5 does not."""
    core = EmulatorCore(SCENARIOS["default"], CODEC, TimeMode.LOCKSTEP)
    assert core.handle(Frame(_std(5, ids.CMD_HEARTBEAT), b"", False, True, 8)) == []
    init = Frame(_sim(5, ids.SIM_KIND_AXIS_INIT), struct.pack("<ff", 0.5, 0.0), True)
    assert core.handle(init) == []
    assert core.host_frames == 0
    assert len(core.handle(Frame(_std(1, ids.CMD_HEARTBEAT), b"", False, True, 8))) == 1
    assert core.host_frames == 1


# --- the volume report (keep last) ------------------------------------------------------


def test_fuzz_volume_report(capsys: pytest.CaptureFixture[str]) -> None:
    total = sum(FED[i] for i in ALL_IDS)
    lines = [f"fuzzed frames (CANARM_FUZZ_FRAMES={FUZZ_FRAMES}, min {MIN_OPS}/example):"]
    lines += [f"  {i:34s} {FED[i]:>9,d}" for i in ALL_IDS]
    lines.append(f"  {'total':34s} {total:>9,d}")
    lines += [f"  {k:34s} {v:>9,d}" for k, v in sorted(EXTRA.items())]
    for key, value in sorted(MAX_TORQUE.items()):
        scenario, node = key.split("/")
        limit = SCENARIOS[scenario].drives[int(node[-1])].firmware.effective_torque_limit_nm
        lines.append(f"  max |torque| {key:28s} {value:>12.4g} N.m (limit {limit:g})")
    with capsys.disabled():
        print("\n" + "\n".join(lines))
    missing = [i for i in ALL_IDS if FED[i] == 0]
    if missing:
        pytest.skip(f"not every fuzz test ran in this session: {missing}")
    assert total >= FUZZ_FRAMES
