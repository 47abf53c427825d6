#!/usr/bin/env python3
"""Fuzz the drive emulator's whole frame handler, in process: seeded random CAN frames
straight into ``EmulatorCore.handle`` with simulated time advancing between them, and
invariants checked after every frame.

Why: the emulator must survive anything a bus can carry (a wrong DLC, a NaN setpoint, an
unknown id, a lost or repeated Sim_Step) without raising, without applying a torque beyond
its drive's limit, without arming on a frame that is no closed-loop request and without
ever running armed with an error latched. Feeding frames to the sans-IO core needs no bus
and no process, so a million frames take minutes.

    python scripts/fuzz_frames.py                        # the full run: 10^6 frames, seed 0
    python scripts/fuzz_frames.py --frames 20000 --seed 7

Frames (kinds), invariants and the summary line: docs/conformance.md#fuzzing. The run
stops at the first violation, prints it with the seed and frame index that reproduce it
(``--frames INDEX+1`` stops right after it) and exits 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import random
import struct
import sys
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dbc import Codec, Frame, SimStatus, ids  # noqa: E402
from drive_emulator.core import EmulatorCore, TimeMode  # noqa: E402
from drive_emulator.endpoints import available_endpoints  # noqa: E402
from drive_emulator.scenario import Scenario, load_scenario  # noqa: E402
from firmware_model import AxisConfig  # noqa: E402

__all__ = ["FUZZ_SCENARIOS", "FuzzResult", "Violation", "effective_limit_nm", "fuzz", "main"]

FULL_RUN_FRAMES = 1_000_000
CLOSED_LOOP = 8
STARTUP = 2
FLT_MAX = 3.4028234663852886e38
KINDS = ("command", "bringup", "request", "dlc", "random", "broadcast", "sim", "time")
KINDS += ("sdo", "address")
FUZZ_SCENARIOS = ("default", "ideal", "case1", "case2", "default-unlimited", "odrive-factory")
"""Built-ins, and ``default`` with every drive's ``torque_limit_nm`` at ODrive's default
(inf): only ``Kt * current_limit_a`` caps the torque there."""
_SIZES = {"bool": 1, "uint8": 1, "uint16": 2, "uint32": 4, "int32": 4, "float": 4}
_SIZES |= {"uint64": 8, "int64": 8, "function": 0}
REQUESTED_STATE = next(e.id for e in available_endpoints() if e.name == "axis0.requested_state")
SDO_READ = tuple((e.id, e.type) for e in available_endpoints())
"""Every endpoint the emulator serves (its ``flat_endpoints.json``), by ID and type."""
SDO_WRITE = tuple(
    (e.id, e.type)
    for e in available_endpoints()
    if not e.name.startswith("axis0.config.startup_") and not e.name.endswith("torque_constant")
)
"""The endpoints written to: all but the ``startup_*`` steps, whose closed loop at the next
reboot the arming invariant would not tell from an unasked one, and the motor's
``torque_constant``, which rescales the torque of the current flowing (Kt * Iq) beyond the
limit until the current loop settles: a physical transient the model keeps, not a fault
(docs/firmware-model.md, "Known transient: a torque constant written while armed")."""
_SCALARS: tuple[float, ...] = (math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 1e-45)
_SCALARS += (FLT_MAX, -FLT_MAX, 1e30)
_SCALARS += (-1e30, 1e6, -1e6, 1e5, -1e5, 240.0, -240.0, 75.0, -75.0, 60.0, 50.0, 20.0, -20.0)
_SCALARS += (3.1, -3.1, 1.0, -1.0, 0.5)
_I16 = (-32768, 32767, 0, -1, 1)
_U32 = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 15, 16, 255, 256, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF)


def effective_limit_nm(config: AxisConfig) -> float:
    """The torque an axis may apply: ``min(torque_limit_nm, Kt * current_limit_a)`` of its
    configuration (a host may lower the limits at run time, never raise them)."""
    return min(config.torque_limit_nm, config.torque_constant_nm_per_a * config.current_limit_a)


@dataclass(frozen=True, slots=True)
class Advance:
    """Real time passing: ``core.advance(dt_us)``."""

    dt_us: int


Event = Frame | Advance


@dataclass(frozen=True, slots=True)
class Violation:
    index: int
    """The frame's index in the run (0-based)."""
    invariant: str
    detail: str
    frame: str
    episode: str


@dataclass(slots=True)
class FuzzResult:
    seed: int
    frames: int = 0
    kinds: Counter[str] = dataclasses.field(default_factory=Counter)
    steps: Counter[str] = dataclasses.field(default_factory=Counter)
    advanced_us: int = 0
    armed_frames: int = 0
    max_torque_ratio: float = 0.0
    episodes: int = 0
    violation: Violation | None = None
    recent: list[str] = dataclasses.field(default_factory=list)

    def summary(self) -> str:
        kinds = ",".join(f"{k}:{self.kinds[k]}" for k in KINDS)
        steps = ",".join(f"{k}:{v}" for k, v in sorted(self.steps.items()))
        return (
            f"fuzz_frames: seed={self.seed} frames={self.frames} episodes={self.episodes} "
            f"kinds={kinds} steps={steps or '-'} simulated_s={self.advanced_us / 1e6:.3f} "
            f"armed_frames={self.armed_frames} max_torque_ratio={self.max_torque_ratio:.4f} "
            f"violations={0 if self.violation is None else 1}"
        )


def describe(frame: Event) -> str:
    if isinstance(frame, Advance):
        return f"advance({frame.dt_us} us)"
    kind = "ext" if frame.is_extended else "std"
    if frame.is_remote:
        return f"{kind} id={frame.arbitration_id:#x} RTR dlc={frame.dlc}"
    return f"{kind} id={frame.arbitration_id:#x} dlc={len(frame.data)} data={frame.data.hex()}"


def _scenario(name: str) -> Scenario:
    if name != "default-unlimited":
        return load_scenario(name)
    base = load_scenario("default")
    unlimited = (dataclasses.replace(d.firmware, torque_limit_nm=math.inf) for d in base.drives)
    drives = tuple(
        dataclasses.replace(d, firmware=f) for d, f in zip(base.drives, unlimited, strict=True)
    )
    return dataclasses.replace(base, name=name, drives=drives)


# --- frames ---------------------------------------------------------------------------------


class FrameSource:
    """The seeded random frames of one episode (``next`` returns a Frame, or an
    :class:`Advance` for real-time time passing), with their kind."""

    def __init__(self, rng: random.Random, core: EmulatorCore) -> None:
        self.rng = rng
        self.core = core
        self.lockstep = core.mode == TimeMode.LOCKSTEP
        self.pending: deque[Frame] = deque()
        self.weights = (30, 4, 10, 10, 10, 5, 8 if self.lockstep else 4, 18, 8, 3)
        self.serials = [s.record.identity.serial_number for s in core.cansimple.slots]

    # values
    def f32(self) -> bytes:
        r = self.rng.random()
        if r < 0.45:
            return struct.pack("<f", self.rng.choice(_SCALARS))
        if r < 0.6:
            return self.rng.randbytes(4)
        if r < 0.8:
            return struct.pack("<f", self.rng.uniform(-30.0, 30.0))
        return struct.pack("<f", self.rng.gauss(0.0, 300.0))

    def u32(self) -> int:
        if self.rng.random() < 0.7:
            return self.rng.choice(_U32)
        return self.rng.getrandbits(32)

    def i16(self) -> bytes:
        rng = self.rng
        edge = rng.random() < 0.4
        return struct.pack("<h", rng.choice(_I16) if edge else rng.randint(-32768, 32767))

    def node(self) -> int:
        return self.rng.choice(self.core.node_ids)  # now: Address and SDO move drives

    def state(self) -> int:
        r = self.rng.random()
        if r < 0.45:
            return CLOSED_LOOP
        if r < 0.65:
            return 1
        return self.u32()

    # CANSimple payloads, by the ODrive DBC's layouts (DBC DLCs)
    def payload(self, cmd: int) -> bytes:
        rng = self.rng
        if cmd == ids.CMD_SET_AXIS_STATE:
            return struct.pack("<I", self.state()) + bytes(4)
        if cmd == ids.CMD_SET_CONTROLLER_MODE:
            control = rng.randint(0, 3) if rng.random() < 0.8 else self.u32()
            mode = rng.choice((1, 1, 2, 3, 6)) if rng.random() < 0.8 else self.u32()
            return struct.pack("<II", control, mode)
        if cmd == ids.CMD_SET_INPUT_POS:
            return self.f32() + self.i16() + self.i16()
        if cmd == ids.CMD_SET_INPUT_VEL or cmd == ids.CMD_SET_LIMITS:
            return self.f32() + self.f32()
        if cmd == ids.CMD_SET_INPUT_TORQUE:
            return self.f32() + bytes(4)
        if cmd == ids.CMD_ESTOP:
            return b""
        if cmd == ids.CMD_CLEAR_ERRORS:
            return bytes([rng.choice((0, 1, rng.getrandbits(8)))])
        return rng.randbytes(8)

    COMMANDS: tuple[int, ...] = (ids.CMD_SET_AXIS_STATE, ids.CMD_SET_CONTROLLER_MODE)
    COMMANDS += (ids.CMD_SET_INPUT_POS,)
    COMMANDS += (ids.CMD_SET_INPUT_VEL, ids.CMD_SET_INPUT_TORQUE, ids.CMD_SET_INPUT_TORQUE)
    COMMANDS += (ids.CMD_SET_LIMITS, ids.CMD_ESTOP, ids.CMD_CLEAR_ERRORS, ids.CMD_CLEAR_ERRORS)
    REQUESTS = (0x00, 0x01, 0x03, 0x09, 0x14, 0x15, 0x17, 0x1C, 0x1D)

    def std(self, node: int, cmd: int, data: bytes) -> Frame:
        return Frame(node << 5 | cmd, data)

    def next(self) -> tuple[str, Event]:
        if self.pending:
            return "bringup", self.pending.popleft()
        rng = self.rng
        kind = rng.choices(KINDS, self.weights)[0]
        if kind == "command":
            cmd = rng.choice(self.COMMANDS)
            return kind, self.std(self.node(), cmd, self.payload(cmd))
        if kind == "bringup":
            node = self.node()
            control = rng.randint(1, 3)
            self.pending.extend(
                (
                    self.std(node, ids.CMD_SET_CONTROLLER_MODE, struct.pack("<II", control, 1)),
                    self.std(node, ids.CMD_SET_AXIS_STATE, struct.pack("<II", CLOSED_LOOP, 0)),
                )
            )
            return kind, self.std(node, ids.CMD_CLEAR_ERRORS, b"\0")
        if kind == "request":
            node = self.node() if rng.random() < 0.9 else rng.randint(0, 0x3F)
            cmd = rng.choice(self.REQUESTS) if rng.random() < 0.8 else rng.randint(0, 31)
            if rng.random() < 0.6:
                return kind, Frame(node << 5 | cmd, b"", False, True, rng.randint(0, 8))
            return kind, self.std(node, cmd, b"")
        if kind == "dlc":
            cmd = rng.choice(self.COMMANDS)
            full = self.payload(cmd).ljust(8, b"\0") + rng.randbytes(8)
            length = len(self.payload(cmd))
            dlc = rng.choice([n for n in range(9) if n != length])
            return kind, self.std(self.node(), cmd, full[:dlc])
        if kind == "random":
            r = rng.random()
            node = self.node() if r < 0.5 else (0x3F if r < 0.6 else rng.randint(0, 0x3F))
            cmd = rng.randint(0, 31)
            if rng.random() < 0.2:
                return kind, Frame(node << 5 | cmd, b"", False, True, rng.randint(0, 8))
            return kind, self.std(node, cmd, rng.randbytes(rng.randint(0, 8)))
        if kind == "broadcast":
            if rng.random() < 0.1:  # Reboot (can_enumerate.py --reboot-all): 0..3, or junk
                action = rng.choice((0, 0, 1, 2, 3, rng.getrandbits(8)))
                return kind, self.std(ids.MAX_NODE_ID, ids.CMD_REBOOT, bytes([action]))
            cmd = rng.choice(self.COMMANDS)
            return kind, self.std(ids.MAX_NODE_ID, cmd, self.payload(cmd))
        if kind == "sdo":
            return kind, self.sdo()
        if kind == "address":
            return kind, self.address()
        if kind == "sim":
            return kind, self.sim()
        # time
        if not self.lockstep:
            r = rng.random()
            dt = 1000 if r < 0.6 else (rng.randint(0, 20_000) if r < 0.95 else 100_000)
            return kind, Advance(dt)
        return kind, self.sim_step(self.core.last_step + 1, n_commands=0)

    def sdo(self) -> Frame:
        """An RxSdo to a drive (or 0x3F) as can_param_access.py sends it: a READ (DLC 4) of
        any endpoint the drive serves, or a WRITE (DLC 4 + the type's size, sometimes cut
        or padded) of any but the startup steps, now and then an ID no endpoint has."""
        rng = self.rng
        node = self.node() if rng.random() < 0.9 else ids.MAX_NODE_ID
        write = rng.random() < 0.6
        endpoint, kind = rng.choice(SDO_WRITE if write else SDO_READ)
        if rng.random() < 0.05:
            endpoint, kind = rng.getrandbits(16), "uint32"
        head = struct.pack("<BHB", int(write), endpoint, 0)
        if not write:
            return self.std(node, ids.CMD_RX_SDO, head)
        if endpoint == REQUESTED_STATE and rng.random() < 0.5:
            value = bytes([self.state() & 0xFF])
        elif kind == "float":
            value = self.f32()
        elif kind == "bool":
            value = bytes([rng.choice((0, 1, 1, rng.getrandbits(8)))])
        else:
            value = self.u32().to_bytes(4, "little")[: min(4, _SIZES.get(kind, 4))]
        data = head + value
        if rng.random() < 0.1:
            data = (data + rng.randbytes(4))[: rng.randint(4, 8)]
        return self.std(node, ids.CMD_RX_SDO, data)

    def address(self) -> Frame:
        """Address to 0x3F as can_enumerate.py sends it: discovery (RTR or empty), or an
        assignment (DLC 7, or 8 with Connection_ID) of a node ID to a drive's serial number,
        0 (every drive) or another; the node ID 0..63 or beyond."""
        rng = self.rng
        arb = ids.MAX_NODE_ID << 5 | ids.CMD_ADDRESS
        if rng.random() < 0.3:
            if rng.random() < 0.5:
                return Frame(arb, b"", False, True, rng.randint(0, 8))
            return Frame(arb, b"")
        r = rng.random()
        new = rng.randint(0, 5) if r < 0.6 else (0x3F if r < 0.8 else rng.getrandbits(8))
        r = rng.random()
        serial = rng.choice(self.serials) if r < 0.7 else (0 if r < 0.8 else rng.getrandbits(48))
        data = bytes([new]) + serial.to_bytes(6, "little")
        return Frame(arb, data + bytes([rng.getrandbits(8)]) if rng.random() < 0.3 else data)

    def sim_step(self, index: int, n_commands: int) -> Frame:
        rng = self.rng
        r = rng.random()
        dt = 1000 if r < 0.7 else (rng.randint(0, 8000) if r < 0.95 else rng.randint(0, 65535))
        flags = 0 if rng.random() < 0.9 else rng.getrandbits(8)
        data = struct.pack("<IHBB", index & 0xFFFFFFFF, dt, n_commands, flags)
        return Frame(ids.sim_arbitration_id(ids.SIM_GLOBAL_NODE, ids.SIM_KIND_STEP), data, True)

    def sim(self) -> Frame:
        rng = self.rng
        r = rng.random()
        last = self.core.last_step
        if r < 0.4:
            index = rng.choice((last + 1, last + 1, last, last + 2, self.u32()))
            n = 0 if rng.random() < 0.7 else rng.randint(0, 255)
            return self.sim_step(index, n)
        if r < 0.45:
            seed = rng.choice((0, rng.getrandbits(32)))
            data = struct.pack("<II", rng.getrandbits(32), seed)
            return Frame(
                ids.sim_arbitration_id(ids.SIM_GLOBAL_NODE, ids.SIM_KIND_RESET), data, True
            )
        if r < 0.6:
            node = self.node() if rng.random() < 0.9 else rng.randint(0, 0x3F)
            data = self.f32() + self.f32()
            return Frame(ids.sim_arbitration_id(node, ids.SIM_KIND_AXIS_INIT), data, True)
        if r < 0.7:
            data = struct.pack("<II", rng.getrandbits(32), self.u32())
            kind_id = ids.sim_arbitration_id(ids.SIM_GLOBAL_NODE, ids.SIM_KIND_HOST_ALIVE)
            return Frame(kind_id, data, True)
        if r < 0.9:  # any kind, any node, any bytes, in the simulation range
            arb = ids.SIM_BASE | rng.randint(0, 0x7FF)
            return Frame(arb, rng.randbytes(rng.randint(0, 8)), True, rng.random() < 0.1, 8)
        # beyond it, or a standard-looking id sent extended
        arb = rng.getrandbits(29) if rng.random() < 0.5 else rng.randint(0, 0x7FF)
        return Frame(arb, rng.randbytes(rng.randint(0, 8)), True)


# --- invariants -----------------------------------------------------------------------------


def _asks_closed_loop(frame: Event, node: int, startup: bool) -> bool:
    """Whether ``frame`` is a Set_Axis_State (or an RxSdo write of ``axis0.requested_state``)
    for ``node`` (or the broadcast node) asking for CLOSED_LOOP_CONTROL (or STARTUP_SEQUENCE
    on a drive that starts into closed loop): the only frames that may arm an axis."""
    if isinstance(frame, Advance) or frame.is_extended or frame.is_remote:
        return False
    if frame.arbitration_id >> 5 not in (node, ids.MAX_NODE_ID):
        return False
    data = bytes(frame.data).ljust(8, b"\0")  # a drive reads missing bytes as 0
    cmd = frame.arbitration_id & 0x1F
    if cmd == ids.CMD_RX_SDO:  # a WRITE of axis0.requested_state (uint8)
        opcode, endpoint, _, state = struct.unpack_from("<BHBB", data)
        if opcode != 1 or endpoint != REQUESTED_STATE:
            return False
    elif cmd == ids.CMD_SET_AXIS_STATE:
        (state,) = struct.unpack_from("<I", data)
    else:
        return False
    return state == CLOSED_LOOP or (startup and state == STARTUP)


class Checker:
    """The invariants of one core, checked after each frame."""

    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self.axes = [slot.axis for slot in core.cansimple.slots]
        self.armed = [axis.armed for axis in self.axes]
        self.limits = [effective_limit_nm(axis.config) for axis in self.axes]
        """Each axis's highest limit so far in the episode: an SDO write may raise the limit, or
        lower it under a torque the current loop is still settling from."""

    def check(
        self,
        frame: Event,
        replies: Sequence[Frame],
        timed: bool,
        result: FuzzResult,
    ) -> tuple[str, str] | None:
        """The first invariant broken (name, detail), or None. ``timed``: firmware ticks
        ran while handling ``frame`` (a step or an advance)."""
        for reply in replies:
            if len(reply.data) > 8 or (not reply.is_extended and reply.arbitration_id > 0x7FF):
                return "reply", f"sent {describe(reply)}"
        state = self.core.arm_state
        values = (state.q1_rad, state.q2_rad, state.dq1_rad_s, state.dq2_rad_s)
        if not all(math.isfinite(v) for v in values):
            return "nan", f"arm state {values}"
        any_armed = False
        for k, (node, axis) in enumerate(zip(self.core.node_ids, self.axes, strict=True)):
            config = axis.config  # as the host (Set_Limits, SDO) left it
            limit = self.limits[k] = max(self.limits[k], effective_limit_nm(config))
            pos, vel = axis.estimates()
            if pos != pos or vel != vel:
                return "nan", f"node {node}: estimates ({pos}, {vel})"
            status = axis.status
            torque = status.torque_estimate_nm
            if not abs(torque) <= limit * (1.0 + 1e-9):  # NaN fails too
                return "torque", (
                    f"node {node}: applied torque {torque!r} N*m beyond its limit {limit!r}"
                )
            if limit > 0.0 and math.isfinite(limit):
                result.max_torque_ratio = max(result.max_torque_ratio, abs(torque) / limit)
            armed = axis.armed
            if armed:
                any_armed = True
                if int(status.active_errors):
                    return "armed_with_error", (
                        f"node {node}: armed with active errors {int(status.active_errors):#x}"
                    )
                if timed and not abs(status.iq_measured_a) <= (
                    status.current_limit_a + config.current_limit_margin_a
                ):
                    return "current", (
                        f"node {node}: armed with Iq {status.iq_measured_a!r} A beyond "
                        f"{status.current_limit_a!r} + {config.current_limit_margin_a!r} A"
                    )
                if not self.armed[k] and (
                    timed or not _asks_closed_loop(frame, node, config.startup_closed_loop)
                ):
                    return "armed_unasked", f"node {node} armed by {describe(frame)}"
            self.armed[k] = armed
        if any_armed:
            result.armed_frames += 1
        return None


# --- the run --------------------------------------------------------------------------------


def _episodes() -> list[tuple[str, str, bool]]:
    """Every (scenario, mode), alternately compiled, then each with the other setting."""
    pairs = [(s, m) for s in FUZZ_SCENARIOS for m in (TimeMode.LOCKSTEP, TimeMode.REALTIME)]
    first = [(s, m, i % 2 == 0) for i, (s, m) in enumerate(pairs)]
    return first + [(s, m, not c) for s, m, c in first]


_STEP_STATUS = {int(s): s.name.lower() for s in SimStatus}


def fuzz(
    seed: int,
    frames: int,
    episode_frames: int = 2000,
    progress: Callable[[FuzzResult], None] | None = None,
) -> FuzzResult:
    """Feed ``frames`` frames (seeded by ``seed``); stop at the first violation."""
    rng = random.Random(seed)
    codec = Codec()
    result = FuzzResult(seed)
    rotation = _episodes()
    scenarios = {name: _scenario(name) for name in FUZZ_SCENARIOS}
    done_id = ids.sim_arbitration_id(ids.SIM_GLOBAL_NODE, ids.SIM_KIND_STEP_DONE)
    index = 0
    while index < frames:
        name, mode, compiled = rotation[result.episodes % len(rotation)]
        episode = f"episode {result.episodes} ({name}, {mode}, compiled={compiled})"
        episode += f" from frame {index}"
        core = EmulatorCore(scenarios[name], codec, mode, compiled=compiled)
        checker = Checker(core)
        source = FrameSource(random.Random(rng.getrandbits(64)), core)
        recent: deque[str] = deque(maxlen=8)
        result.episodes += 1
        for _ in range(min(episode_frames, frames - index)):
            kind, frame = source.next()
            result.kinds[kind] += 1
            recent.append(f"{index}: {kind} {describe(frame)}")
            found: tuple[str, str] | None = None
            before = (core.time_us, core.last_step)
            replies: list[Frame] = []
            try:
                if isinstance(frame, Advance):
                    replies = core.advance(frame.dt_us)
                else:
                    replies = core.handle(frame)
            except Exception as exc:  # the invariant: nothing escapes
                found = ("exception", f"{type(exc).__name__}: {exc}")
            result.advanced_us += core.time_us - before[0]
            for reply in replies:
                if reply.is_extended and reply.arbitration_id == done_id:
                    status = reply.data[4] if len(reply.data) > 4 else -1
                    result.steps[_STEP_STATUS.get(status, str(status))] += 1
            if found is None:
                timed = (core.time_us, core.last_step) != before
                found = checker.check(frame, replies, timed, result)
            result.frames += 1
            if found is not None:
                result.violation = Violation(index, found[0], found[1], describe(frame), episode)
                result.recent = list(recent)
                return result
            index += 1
        if progress is not None:
            progress(result)
    return result


def _integer(minimum: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text, 0)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value

    return parse


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(2, f"fuzz_frames: error: {message}\n")


def main(argv: Sequence[str] | None = None) -> int:
    parser = _Parser(
        prog="fuzz_frames.py",
        description="Fuzz the drive emulator's frame handler in process (docs/conformance.md).",
    )
    add = parser.add_argument
    add("--seed", type=_integer(0), default=0, help="random seed (default 0)")
    add("--frames", type=_integer(1), default=FULL_RUN_FRAMES, help="default 10^6: the full run")
    add("--episode", type=_integer(1), default=2000, help="frames per fresh core (default 2000)")
    add("--progress", action="store_true", help="a line per 100 episodes")
    args = parser.parse_args(argv)
    started = time.perf_counter()

    def progress(result: FuzzResult) -> None:
        if args.progress and result.episodes % 100 == 0:
            rate = result.frames / (time.perf_counter() - started)
            print(f"fuzz_frames: {result.frames} frames, {rate:.0f}/s", file=sys.stderr)

    result = fuzz(args.seed, args.frames, args.episode, progress)
    print(result.summary())
    v = result.violation
    if v is None:
        return 0
    print(
        f"fuzz_frames: VIOLATION {v.invariant} at frame {v.index} (seed {result.seed}; "
        f"reproduce: python scripts/fuzz_frames.py --seed {result.seed} --frames {v.index + 1}"
        f"{'' if args.episode == 2000 else f' --episode {args.episode}'}): {v.detail}; "
        f"frame {v.frame}; {v.episode}"
    )
    for line in result.recent:
        print(f"  {line}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
