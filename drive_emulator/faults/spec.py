"""Fault options: what a ``--fault`` text or a scenario's ``[faults]`` table asks for.

:class:`FaultSpec` is the parsed, validated request (every option, its default, and which
options were given, so a command line overrides only what it names); :func:`parse_faults`
builds it and ``as_text`` writes it back. Each option's syntax and effect: docs/faults.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

__all__ = [
    "COUNT_NAMES",
    "RATE_FAULTS",
    "DriveEvent",
    "FaultSpec",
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
    names the bad item. Every option's syntax: docs/faults.md."""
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
