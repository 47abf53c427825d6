"""Faults injected at the emulator, seeded, so a lockstep run with faults repeats exactly.

What a real bench sees from a flaky bus or a misbehaving drive. Every fault is counted (see
:data:`COUNT_NAMES`); the emulator writes the counts to its summary at exit.

**Frame faults**, per-frame probabilities applied to the frames the emulator sends (``out``)
and receives (``in``):

* ``drop``: a sent frame is lost; ``drop_in``: a received frame is lost;
* ``duplicate``: a sent frame arrives twice;
* ``reorder``: a sent frame is held back and goes out after the next one;
* ``corrupt``: one payload bit of a sent drive frame is flipped (a fault at the source: on
  a real bus the CRC would discard a frame corrupted on the wire, which is ``drop``); the
  simulation's own frames (extended identifiers: truth, stepping) are the bench's
  instruments and are never corrupted, so the recorded true state stays true;
* ``short_dlc``: a sent frame goes out with its payload cut short (a wrong DLC).

**Timing**: ``delay_s`` and ``jitter_s``: in real time every sent frame is held for
``delay_s`` ± a uniform ``jitter_s`` of wall time (first in, first out: a CAN controller's
queue does not reorder). In lockstep, where the host waits for each step's answer, the
same figures are simulated time on the feedback path: each step's encoder estimates carry
the state of ``delay_s`` ± ``jitter_s`` earlier (rounded down to a published sample), a
transport delay in the loop that repeats exactly.

**Bus-off** (``bus_off``): windows in which the drives' node neither sends nor receives its
CANSimple frames (standard identifiers): commands do not reach the firmware (its watchdog
runs on), encoder estimates, heartbeats and replies are not sent. The simulation's own
frames (extended identifiers: stepping, truth) pass: they are the bench's instruments, not
the drive's traffic, and lockstep time must go on. ``"START:DURATION"`` in simulated
seconds (several joined with ``+``), or ``"RATE/s:DURATION"``: windows starting at random
(a seeded Poisson process of RATE per simulated second).

**Babbling node** (``babble_hz`` > 0): a separate node in the emulator process floods the
bus with junk frames (seeded random payloads, DLC 8) on ``babble_id`` (default 0x000, the
highest priority a standard frame can have) at ``babble_hz`` frames per wall second, from
simulated time ``babble_start_s``, for at most ``babble_duration_s`` of wall time and
``babble_count`` frames (both capped: the flood is always bounded).

**Drive faults**, at simulated time T (the first step that starts at or after it), on every
drive or on one with ``@NODE``:

* ``encoder_noise_counts``: Gaussian noise of this RMS (encoder counts) on every encoder
  sample of every drive (the scenario's ``encoder_noise_counts_rms``, as a fault);
* ``stuck_encoder = "T[@NODE]"``: from T the encoder count freezes at its value then;
* ``encoder_dropout = "T[:DURATION][@NODE]"``: the encoder reports failure (a non-finite
  reading): the firmware raises MISSING_ESTIMATE and disarms;
* ``feedback_dropout = "T[:DURATION][@NODE]"``: the drive keeps running but its encoder
  estimate frames stop;
* ``torque_limit = "T:NM[@NODE]"``: from T the power stage delivers at most NM (motor
  side), e.g. thermal derating; commands beyond it saturate silently;
* ``payload = "T:KG"``: from T the payload at link 2's tip is KG (the bodies are rebuilt
  with the arm's state kept).

Written ``drop=0.05,stuck_encoder=2.0@1`` on the command line (``--fault``), or as a
``[faults]`` table of the same names (numbers or strings; ``bus_off`` may be a list).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from dbc import Frame

__all__ = [
    "COUNT_NAMES",
    "RATE_FAULTS",
    "BusOffSchedule",
    "DelayLine",
    "DriveEvent",
    "FaultInjector",
    "FaultSpec",
    "AxisFaults",
    "DriveFaultPlan",
    "FeedbackDelay",
    "Window",
    "new_counts",
    "parse_faults",
]

RATE_FAULTS = ("drop", "drop_in", "duplicate", "reorder", "corrupt", "short_dlc")
COUNT_NAMES = (
    *RATE_FAULTS,
    "delay",
    "bus_off_windows",
    "bus_off_frames",
    "babble",
    "encoder_noise",
    "stuck_encoder",
    "encoder_dropout",
    "feedback_dropout",
    "torque_limit",
    "payload",
)
"""What is counted: frames for the frame faults, ``delay`` (frames sent late, or stale
feedback samples in lockstep), ``bus_off_frames`` (frames not sent or not received) and
``feedback_dropout`` (encoder frames not sent); windows entered for ``bus_off_windows``;
junk frames sent for ``babble``; firmware ticks affected for ``encoder_noise``,
``stuck_encoder``, ``encoder_dropout`` and ``torque_limit`` (ticks whose torque was cut);
payload changes applied for ``payload``."""


def new_counts() -> dict[str, int]:
    """A zero count for every fault."""
    return dict.fromkeys(COUNT_NAMES, 0)


MAX_BABBLE_HZ = 20_000.0
MAX_BABBLE_COUNT = 1_000_000
MAX_BABBLE_DURATION_S = 600.0
MAX_DELAY_S = 1.0


@dataclass(frozen=True, slots=True)
class Window:
    """A time window in simulated seconds."""

    start_s: float
    duration_s: float

    def text(self) -> str:
        return f"{self.start_s:g}:{self.duration_s:g}"


@dataclass(frozen=True, slots=True)
class DriveEvent:
    """A drive fault from simulated time ``t_s``: for ``duration_s`` (inf: to the end) on
    ``node`` (None: every drive), with a fault-specific ``value``."""

    t_s: float
    value: float = 0.0
    duration_s: float = math.inf
    node: int | None = None

    def applies_to(self, node_id: int) -> bool:
        return self.node is None or self.node == node_id

    def active(self, time_us: int) -> bool:
        start = round(self.t_s * 1e6)
        return start <= time_us < start + self.duration_s * 1e6


@dataclass(frozen=True, slots=True)
class FaultSpec:
    drop: float = 0.0
    drop_in: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    short_dlc: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    bus_off: tuple[Window, ...] = ()
    bus_off_rate_hz: float = 0.0
    bus_off_rate_duration_s: float = 0.0
    babble_hz: float = 0.0
    babble_id: int = 0x000
    babble_start_s: float = 0.0
    babble_duration_s: float = 1.0
    babble_count: int = 1000
    encoder_noise_counts: float = 0.0
    stuck_encoder: DriveEvent | None = None
    encoder_dropout: DriveEvent | None = None
    feedback_dropout: DriveEvent | None = None
    torque_limit: DriveEvent | None = None
    payload: DriveEvent | None = None
    given: frozenset[str] = field(default=frozenset(), compare=False)
    """The option names that were set (so a command line overrides only what it names)."""

    def __post_init__(self) -> None:
        for name in RATE_FAULTS:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                raise ValueError(f"fault rate {name} must be in [0, 1], got {value!r}")
        if not self.given:  # built directly: what differs from the defaults was given
            default = _DEFAULT_VALUES
            given = {
                name
                for name, option in _OPTIONS.items()
                if any(getattr(self, f) != default[f] for f in option.fields)
            }
            object.__setattr__(self, "given", frozenset(given))

    @property
    def any(self) -> bool:
        return self != FaultSpec()

    @property
    def frame_faults(self) -> bool:
        return any(getattr(self, n) > 0.0 for n in RATE_FAULTS)

    @property
    def delayed(self) -> bool:
        return self.delay_s > 0.0 or self.jitter_s > 0.0

    @property
    def bus_off_any(self) -> bool:
        return bool(self.bus_off) or self.bus_off_rate_hz > 0.0

    @property
    def drive_faults(self) -> bool:
        return self.encoder_noise_counts > 0.0 or any(
            getattr(self, n) is not None for n in _EVENT_NAMES
        )

    def node_problem(self, nodes: Sequence[int]) -> str | None:
        """What is wrong with the nodes the drive faults name, given the drives' nodes."""
        for name in _EVENT_NAMES:
            event = getattr(self, name)
            if event is not None and event.node is not None and event.node not in nodes:
                return f"{name} names node {event.node}, but the drives are {list(nodes)}"
        return None

    def merged(self, over: FaultSpec) -> FaultSpec:
        """This spec with every option ``over`` was given replaced by ``over``'s."""
        if not over.given:
            return self
        values = {f: getattr(over, f) for n in over.given for f in _OPTIONS[n].fields}
        return replace(self, **values, given=self.given | over.given)

    def as_text(self) -> str:
        """The ``--fault`` text for this spec (parses back to an equal spec)."""
        return ",".join(f"{n}={_OPTIONS[n].render(self)}" for n in _OPTION_ORDER if n in self.given)

    def as_dict(self) -> dict[str, str]:
        return {n: _OPTIONS[n].render(self) for n in _OPTION_ORDER if n in self.given}


# --- parsing ------------------------------------------------------------------------------


def _number(raw: object, name: str, where: str) -> float:
    if isinstance(raw, bool):
        raise ValueError(f"{where}: {name} must be a number, got {raw!r}")
    try:
        value = float(raw)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {name} must be a number, got {raw!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{where}: {name} must be finite, got {raw!r}")
    return value


def _in_range(value: float, lo: float, hi: float, name: str, where: str, what: str) -> float:
    if not lo <= value <= hi:
        raise ValueError(f"{where}: {name} must be {what}, got {value:g}")
    return value


def _rate(raw: object, name: str, where: str) -> dict[str, Any]:
    value = _number(raw, name, where)
    return {name: _in_range(value, 0.0, 1.0, name, where, "a probability in [0, 1]")}


def _seconds(hi: float) -> Any:
    def parse(raw: object, name: str, where: str) -> dict[str, Any]:
        value = _number(raw, name, where)
        return {name: _in_range(value, 0.0, hi, name, where, f"in [0, {hi:g}] s")}

    return parse


def _split_window(text: str, name: str, where: str) -> tuple[str, str]:
    start, sep, duration = text.partition(":")
    if not sep:
        raise ValueError(f"{where}: {name} expects START:DURATION, got {text!r}")
    return start.strip(), duration.strip()


def _bus_off(raw: object, name: str, where: str) -> dict[str, Any]:
    parts: list[str]
    if isinstance(raw, list):
        parts = [str(p) for p in raw]
    elif isinstance(raw, str):
        parts = [p for p in raw.split("+") if p.strip()]
    else:
        raise ValueError(f'{where}: {name} expects "START:DURATION" or "RATE/s:DURATION"')
    windows: list[Window] = []
    rate = rate_duration = 0.0
    for part in parts:
        first, second = _split_window(part, name, where)
        duration = _number(second, f"{name} duration", where)
        _in_range(duration, 1e-6, 3600.0, f"{name} duration", where, "in (0, 3600] s")
        if first.endswith("/s"):
            if rate:
                raise ValueError(f"{where}: {name} takes one RATE/s:DURATION")
            rate = _number(first[:-2], f"{name} rate", where)
            _in_range(rate, 1e-6, 100.0, f"{name} rate", where, "in (0, 100] per second")
            rate_duration = duration
        else:
            start = _number(first, f"{name} start", where)
            _in_range(start, 0.0, 1e6, f"{name} start", where, "in 0..1e6 s")
            windows.append(Window(start, duration))
    return {
        "bus_off": tuple(sorted(windows, key=lambda w: w.start_s)),
        "bus_off_rate_hz": rate,
        "bus_off_rate_duration_s": rate_duration,
    }


def _event(value_name: str | None, with_duration: bool, per_node: bool = True) -> Any:
    """A parser for ``T[:X][@NODE]``, X being a value (``value_name``) or a duration."""

    def parse(raw: object, name: str, where: str) -> dict[str, Any]:
        text = str(raw).strip() if not isinstance(raw, bool) else ""
        body, at, node_text = text.partition("@")
        node: int | None = None
        if at and not per_node:
            raise ValueError(f"{where}: {name} concerns the whole arm: no '@NODE'")
        if at:
            try:
                node = int(node_text.strip(), 0)
            except ValueError:
                raise ValueError(f"{where}: {name}: node after '@' must be an integer") from None
            if not 0 <= node <= 0x3F:
                raise ValueError(f"{where}: {name}: node {node} is outside 0..63")
        first, sep, second = body.partition(":")
        t_s = _number(first, f"{name} time", where)
        _in_range(t_s, 0.0, 1e6, f"{name} time", where, "in 0..1e6 s")
        event = DriveEvent(t_s, node=node)
        if value_name is not None:
            if not sep:
                raise ValueError(f"{where}: {name} expects T:{value_name.upper()}, got {text!r}")
            value = _number(second, f"{name} {value_name}", where)
            _in_range(value, 0.0, 1e6, f"{name} {value_name}", where, ">= 0")
            event = replace(event, value=value)
        elif sep:
            if not with_duration:
                raise ValueError(f"{where}: {name} expects T[@NODE], got {text!r}")
            duration = _number(second, f"{name} duration", where)
            _in_range(duration, 1e-6, 1e6, f"{name} duration", where, "> 0 s")
            event = replace(event, duration_s=duration)
        return {name: event}

    return parse


def _babble_id(raw: object, name: str, where: str) -> dict[str, Any]:
    try:
        value = int(raw, 0) if isinstance(raw, str) else int(_number(raw, name, where))
    except ValueError:
        raise ValueError(f"{where}: {name} must be an 11-bit identifier, got {raw!r}") from None
    if not 0 <= value <= 0x7FF:
        raise ValueError(f"{where}: {name} must be an 11-bit identifier (0..0x7FF), got {raw!r}")
    return {name: value}


def _bounded(hi: float, integer: bool = False) -> Any:
    def parse(raw: object, name: str, where: str) -> dict[str, Any]:
        value = _number(raw, name, where)
        if integer and value != int(value):
            raise ValueError(f"{where}: {name} must be an integer, got {raw!r}")
        _in_range(value, 0.0, hi, name, where, f"in [0, {hi:g}]")
        return {name: int(value) if integer else value}

    return parse


def _fmt_event(e: DriveEvent | None, value: bool, duration: bool) -> str:
    assert e is not None
    text = f"{e.t_s:g}"
    if value:
        text += f":{e.value:g}"
    elif duration and math.isfinite(e.duration_s):
        text += f":{e.duration_s:g}"
    return text + (f"@{e.node}" if e.node is not None else "")


@dataclass(frozen=True, slots=True)
class _Option:
    parse: Any
    fields: tuple[str, ...]
    render: Any


def _plain(name: str) -> _Option:
    return _Option(_OPTION_PARSERS[name], (name,), lambda s: f"{getattr(s, name):g}")


_OPTION_PARSERS: dict[str, Any] = {
    **{n: _rate for n in RATE_FAULTS},
    "delay_s": _seconds(MAX_DELAY_S),
    "jitter_s": _seconds(MAX_DELAY_S),
    "babble_hz": _bounded(MAX_BABBLE_HZ),
    "babble_start_s": _bounded(1e6),
    "babble_duration_s": _bounded(MAX_BABBLE_DURATION_S),
    "babble_count": _bounded(MAX_BABBLE_COUNT, integer=True),
    "encoder_noise_counts": _bounded(1e6),
}
_EVENT_NAMES = ("stuck_encoder", "encoder_dropout", "feedback_dropout", "torque_limit", "payload")
_OPTIONS: dict[str, _Option] = {
    **{n: _plain(n) for n in _OPTION_PARSERS},
    "babble_id": _Option(_babble_id, ("babble_id",), lambda s: hex(s.babble_id)),
    "bus_off": _Option(
        _bus_off,
        ("bus_off", "bus_off_rate_hz", "bus_off_rate_duration_s"),
        lambda s: "+".join(
            [w.text() for w in s.bus_off]
            + (
                [f"{s.bus_off_rate_hz:g}/s:{s.bus_off_rate_duration_s:g}"]
                if s.bus_off_rate_hz
                else []
            )
        ),
    ),
    "stuck_encoder": _Option(
        _event(None, False), ("stuck_encoder",), lambda s: _fmt_event(s.stuck_encoder, False, False)
    ),
    "encoder_dropout": _Option(
        _event(None, True),
        ("encoder_dropout",),
        lambda s: _fmt_event(s.encoder_dropout, False, True),
    ),
    "feedback_dropout": _Option(
        _event(None, True),
        ("feedback_dropout",),
        lambda s: _fmt_event(s.feedback_dropout, False, True),
    ),
    "torque_limit": _Option(
        _event("nm", False), ("torque_limit",), lambda s: _fmt_event(s.torque_limit, True, False)
    ),
    "payload": _Option(
        _event("kg", False, per_node=False),
        ("payload",),
        lambda s: _fmt_event(s.payload, True, False),
    ),
}
_OPTION_ORDER = tuple(f.name for f in fields(FaultSpec) if f.name in _OPTIONS)
_DEFAULT_VALUES: dict[str, Any] = {
    f.name: f.default for f in fields(FaultSpec) if f.name != "given"
}


def parse_faults(text: str | Mapping[str, object], where: str = "--fault") -> FaultSpec:
    """``"drop=0.05,stuck_encoder=2@1"`` (or a mapping of the same) -> FaultSpec; ValueError
    names the bad item. See the module docstring for every option's syntax."""
    items: dict[str, object]
    if isinstance(text, str):
        items = {}
        parts = [p.strip() for p in text.split(",")]
        if text.strip() and not all(parts):
            raise ValueError(f"{where}: an empty item in {text!r} (a stray comma?)")
        for part in filter(None, parts):
            key, sep, value = part.partition("=")
            if not sep:
                raise ValueError(f"{where}: expected NAME=VALUE, got {part!r}")
            if key.strip() in items:
                raise ValueError(f"{where}: {key.strip()!r} given twice")
            items[key.strip()] = value.strip()
    else:
        items = dict(text)
    values: dict[str, Any] = {}
    for key, raw in items.items():
        option = _OPTIONS.get(key)
        if option is None:
            known = ", ".join(_OPTION_ORDER)
            raise ValueError(f"{where}: unknown fault {key!r} (known: {known})")
        values.update(option.parse(raw, key, where))
    if values.get("babble_hz") and not values.get("babble_duration_s", 1.0):
        raise ValueError(f"{where}: babble_duration_s must be > 0 for a babbling node")
    return FaultSpec(**values, given=frozenset(items))


# --- frame faults -----------------------------------------------------------------------------


class FaultInjector:
    """Applies a :class:`FaultSpec`'s frame faults to the frames one emulator sends and
    receives; also holds the counts of every fault (the other injectors add to them)."""

    def __init__(self, spec: FaultSpec, seed: int, counts: dict[str, int] | None = None) -> None:
        self.spec = spec
        # A generator of its own: faults never shift the scenario's other random streams.
        self._rng = np.random.default_rng([seed, 0xFA17])
        self._held: Frame | None = None
        self.counts: dict[str, int] = counts if counts is not None else new_counts()

    def accept(self, frame: Frame) -> bool:
        """Whether a received frame gets through."""
        s = self.spec
        if s.drop_in and self._rng.random() < s.drop_in:
            self.counts["drop_in"] += 1
            return False
        return True

    def outgoing(self, frames: list[Frame]) -> list[Frame]:
        """The frames that actually go out, in the order they go out."""
        s = self.spec
        if not (s.drop or s.duplicate or s.reorder or s.corrupt or s.short_dlc or self._held):
            return frames
        rng = self._rng
        out: list[Frame] = []
        for frame in frames:
            if s.drop and rng.random() < s.drop:
                self.counts["drop"] += 1
                continue
            if s.corrupt and frame.data and not frame.is_extended and rng.random() < s.corrupt:
                bit = int(rng.integers(0, 8 * len(frame.data)))
                data = bytearray(frame.data)
                data[bit // 8] ^= 1 << (bit % 8)
                frame = Frame(frame.arbitration_id, bytes(data), frame.is_extended, frame.is_remote)
                self.counts["corrupt"] += 1
            if s.short_dlc and frame.data and rng.random() < s.short_dlc:
                cut = int(rng.integers(0, len(frame.data)))
                frame = Frame(
                    frame.arbitration_id, frame.data[:cut], frame.is_extended, frame.is_remote
                )
                self.counts["short_dlc"] += 1
            if self._held is None and s.reorder and rng.random() < s.reorder:
                self._held = frame
                self.counts["reorder"] += 1
                continue
            out.append(frame)
            if self._held is not None:
                out.append(self._held)
                self._held = None
            if s.duplicate and rng.random() < s.duplicate:
                out.append(frame)
                self.counts["duplicate"] += 1
        return out

    def flush(self) -> list[Frame]:
        """A frame still held back (sent at the end of a batch so nothing waits forever)."""
        held, self._held = self._held, None
        return [] if held is None else [held]


# --- timing -----------------------------------------------------------------------------------


class DelayLine:
    """Real time: every frame is released ``delay ± jitter`` seconds after it was queued
    (wall time, seeded uniform jitter), first in, first out."""

    def __init__(self, delay_s: float, jitter_s: float, seed: int, counts: dict[str, int]) -> None:
        self.delay_s = delay_s
        self.jitter_s = jitter_s
        self._rng = np.random.default_rng([seed, 0xDE1A])
        self._queue: deque[tuple[float, Frame]] = deque()
        self._last = -math.inf
        self._counts = counts

    def push(self, frames: list[Frame], now: float) -> None:
        for frame in frames:
            lag = self.delay_s
            if self.jitter_s:
                lag += self.jitter_s * (2.0 * float(self._rng.random()) - 1.0)
            release = max(self._last, now + max(0.0, lag))
            self._last = release
            self._queue.append((release, frame))
            self._counts["delay"] += 1

    def due(self, now: float) -> list[Frame]:
        q = self._queue
        out: list[Frame] = []
        while q and q[0][0] <= now:
            out.append(q.popleft()[1])
        return out

    @property
    def next_release(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def __len__(self) -> int:
        return len(self._queue)


class FeedbackDelay:
    """Lockstep: the encoder frames published at a step are those of the step ``delay ±
    jitter`` (simulated seconds) earlier, rounded back to a published sample; never older
    than the previous step's (first in, first out), and the oldest one held before the delay
    has elapsed once (at the start of a run: the reset's)."""

    def __init__(self, delay_s: float, jitter_s: float, seed: int, counts: dict[str, int]) -> None:
        self.delay_us = delay_s * 1e6
        self.jitter_us = jitter_s * 1e6
        self._seed = seed
        self._counts = counts
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng([self._seed, 0xDE1B])
        self._history: deque[tuple[int, list[Frame]]] = deque()

    def select(self, time_us: int, frames: list[Frame]) -> list[Frame]:
        h = self._history
        h.append((time_us, frames))
        lag = self.delay_us
        if self.jitter_us:
            lag += self.jitter_us * (2.0 * float(self._rng.random()) - 1.0)
        target = time_us - max(0.0, lag)
        while len(h) > 1 and h[1][0] <= target:
            h.popleft()
        sample_time, chosen = h[0]
        if sample_time < time_us:
            self._counts["delay"] += 1
        return chosen


# --- bus-off ---------------------------------------------------------------------------------


class BusOffSchedule:
    """Whether the drives' node is bus-off at a simulated time (monotone between resets)."""

    def __init__(self, spec: FaultSpec, seed: int, counts: dict[str, int]) -> None:
        self._fixed = [
            (round(w.start_s * 1e6), round((w.start_s + w.duration_s) * 1e6)) for w in spec.bus_off
        ]
        self._rate_hz = spec.bus_off_rate_hz
        self._rate_len_us = round(spec.bus_off_rate_duration_s * 1e6)
        self._seed = seed
        self._counts = counts
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng([self._seed, 0xB0FF])
        self._windows = list(self._fixed)
        self._random_end_us = 0
        self._next_random_us = self._draw_gap(0)
        self._entered: set[tuple[int, int]] = set()

    def _draw_gap(self, after_us: int) -> int:
        if not self._rate_hz:
            return -1
        return after_us + round(float(self._rng.exponential(1.0 / self._rate_hz)) * 1e6)

    def active(self, time_us: int) -> bool:
        while 0 <= self._next_random_us <= time_us:  # random windows, generated in order
            start = self._next_random_us
            self._windows.append((start, start + self._rate_len_us))
            self._next_random_us = self._draw_gap(start + self._rate_len_us)
        for window in self._windows:
            if window[0] <= time_us < window[1]:
                if window not in self._entered:
                    self._entered.add(window)
                    self._counts["bus_off_windows"] += 1
                return True
        if len(self._windows) > 64:  # forget the random windows that are over
            self._windows = [w for w in self._windows if w[1] > time_us or w in self._fixed]
        return False


# --- drive faults ------------------------------------------------------------------------------


class AxisFaults:
    """One axis's drive faults during the current step (set by :class:`DriveFaultPlan`)."""

    __slots__ = (
        "node",
        "stuck",
        "_stuck_angle",
        "failed",
        "noise_rms",
        "torque_limit_nm",
        "silent",
        "_rng",
        "_counts",
    )

    def __init__(self, node: int, rng: np.random.Generator, counts: dict[str, int]) -> None:
        self.node = node
        self._rng = rng
        self._counts = counts
        self.reset()

    def reset(self) -> None:
        self.stuck = False
        self._stuck_angle: float | None = None
        self.failed = False
        self.noise_rms = 0.0
        self.torque_limit_nm = math.inf
        self.silent = False

    def sensor(self, angle_rad: float, noise_counts: float) -> tuple[float, float]:
        """What the encoder reads this tick: (shaft angle, noise in counts)."""
        c = self._counts
        if self.failed:
            c["encoder_dropout"] += 1
            return math.nan, noise_counts
        if self.stuck:
            c["stuck_encoder"] += 1
            if self._stuck_angle is None:
                self._stuck_angle = angle_rad
            return self._stuck_angle, 0.0
        if self.noise_rms:
            c["encoder_noise"] += 1
            noise_counts += float(self._rng.normal(0.0, self.noise_rms))
        return angle_rad, noise_counts

    def torque(self, torque_nm: float) -> float:
        """What the power stage delivers of the torque the firmware asks for."""
        limit = self.torque_limit_nm
        if torque_nm > limit:
            self._counts["torque_limit"] += 1
            return limit
        if torque_nm < -limit:
            self._counts["torque_limit"] += 1
            return -limit
        return torque_nm


class DriveFaultPlan:
    """The drive faults of a :class:`FaultSpec` on a set of axes, in simulated time.

    :meth:`at` is called at the start of every step (lockstep) or stretch of time (real
    time) with the current simulated time; faults switch on and off there, at step
    granularity, so the same step sees the same faults in every run.
    """

    def __init__(
        self, spec: FaultSpec, node_ids: Sequence[int], seed: int, counts: dict[str, int]
    ) -> None:
        self.spec = spec
        self._seed = seed
        self._counts = counts
        self._nodes = list(node_ids)
        self.axes: dict[int, AxisFaults] = {}
        self.reset()

    def reset(self) -> None:
        rng = np.random.default_rng([self._seed, 0x401E])
        self.axes = {n: AxisFaults(n, rng, self._counts) for n in self._nodes}
        self._payload_applied = False

    def at(self, time_us: int) -> float | None:
        """Update every axis's faults for the step starting at ``time_us``; return a new
        payload mass (kg) if the payload changes now."""
        s = self.spec
        for node, ax in self.axes.items():
            ax.noise_rms = s.encoder_noise_counts
            ax.stuck = _on(s.stuck_encoder, node, time_us)
            ax.failed = _on(s.encoder_dropout, node, time_us)
            ax.silent = _on(s.feedback_dropout, node, time_us)
            limit = s.torque_limit
            ax.torque_limit_nm = limit.value if _on(limit, node, time_us) and limit else math.inf
        if s.payload is not None and not self._payload_applied and s.payload.active(time_us):
            self._payload_applied = True
            self._counts["payload"] += 1
            return s.payload.value
        return None


def _on(event: DriveEvent | None, node: int, time_us: int) -> bool:
    return event is not None and event.applies_to(node) and event.active(time_us)
