"""dbc.transport.gcpause.CollectorPause (both programs' loops use it): the cyclic
collector frozen out of the control loops, and why that is safe (no cycle made per step)."""

from __future__ import annotations

import collections
import gc
import weakref
from collections.abc import Iterator

import pytest

from dbc.transport.gcpause import FULL_EVERY, CollectorPause
from drive_emulator import load_scenario
from tests.bench_helpers import bench, play


@pytest.fixture
def collector_on() -> Iterator[None]:
    was = gc.isenabled()
    gc.enable()
    try:
        yield
    finally:
        if not was:
            gc.disable()


class _Node:
    def __init__(self) -> None:
        self.other: _Node | None = None


def _cycle() -> weakref.ref[_Node]:
    a, b = _Node(), _Node()
    a.other, b.other = b, a
    return weakref.ref(a)


def test_the_pause_freezes_and_restores_the_collector(collector_on: None) -> None:
    frozen_before = gc.get_freeze_count()
    with CollectorPause() as pause:
        assert not gc.isenabled()
        assert gc.get_freeze_count() > frozen_before  # what existed is out of view
        garbage = _cycle()
        assert garbage() is not None
        pause.collect()
        assert garbage() is None  # a cycle made during the pause is still collected
        assert pause.collections == 1
    assert gc.isenabled()
    assert gc.get_freeze_count() == frozen_before


def test_what_outlived_a_young_collection_is_collected_by_the_full_one(
    collector_on: None,
) -> None:
    with CollectorPause() as pause:
        a, b = _Node(), _Node()
        a.other, b.other = b, a
        pause.collect()  # young: a and b are alive, and move to the oldest generation
        garbage = weakref.ref(a)
        del a, b
        while pause.collections < FULL_EVERY - 1:
            pause.collect()
        assert garbage() is not None  # the young collections do not look there
        pause.collect()
        assert pause.collections == FULL_EVERY and garbage() is None


def test_automatic_collection_is_off_during_the_pause(collector_on: None) -> None:
    with CollectorPause():
        garbage = _cycle()
        for _ in range(20_000):  # far past the 700-object threshold of generation 0
            _ = [[]]
        assert garbage() is not None
    gc.collect()
    assert garbage() is None


def test_a_pause_inside_another_leaves_the_collector_to_the_outer(collector_on: None) -> None:
    with CollectorPause() as outer:
        with CollectorPause() as inner:  # host and emulator in one process
            assert not inner.due(float("inf"))
        assert not gc.isenabled()  # the inner one's exit did not turn it back on
        assert outer.due(float("inf"))
    assert gc.isenabled()


def test_collections_come_once_per_period(collector_on: None) -> None:
    with CollectorPause(every_s=10.0) as pause:
        assert not pause.due(0.0)
        pause.collect()
        assert not pause.due(0.0)
        assert pause.due(float("inf"))


def test_the_environment_can_leave_the_collector_alone(
    collector_on: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("CANARM_GC_PAUSE", "0")
    with CollectorPause() as pause:
        assert gc.isenabled()
        assert not pause.due(float("inf"))


def _garbage_of_a_run(channel: str, duration_s: float) -> tuple[int, collections.Counter[str]]:
    """Cyclic garbage left by a whole in-process lockstep run (bench set-up to tear-down),
    with the collector off throughout: what a run under the pause leaves to ``collect``."""
    gc.collect()
    gc.disable()
    gc.set_debug(gc.DEBUG_SAVEALL)
    try:
        with bench(load_scenario("default"), channel) as b:
            rec = play(b, duration_s=duration_s)
        assert not rec.partial and rec.cycles == round(duration_s * 1000)
        gc.collect()
        # (gc.garbage, not collect's count: it also holds what any collection during the run
        # found, should some library call one)
        kinds = collections.Counter(type(o).__name__ for o in gc.garbage)
        return len(gc.garbage), kinds
    finally:
        gc.set_debug(0)
        gc.garbage.clear()
        gc.enable()


def test_a_control_cycle_makes_no_reference_cycles(
    collector_on: None, virtual_channel: str
) -> None:
    # The same run at 200 and at 1000 cycles: set-up and tear-down leave the same garbage,
    # so any difference is garbage made per cycle (host loop, client, emulator, physics).
    # A first run makes what only a first one does (lazy imports, caches).
    _garbage_of_a_run(virtual_channel + "-first", 0.2)
    short, short_kinds = _garbage_of_a_run(virtual_channel + "-short", 0.2)
    long, long_kinds = _garbage_of_a_run(virtual_channel + "-long", 1.0)
    # Measured: equal. The slack is for a rare path (a step retried), not a per-cycle one.
    assert long - short <= 8, f"per-cycle garbage over 800 more cycles: {long_kinds - short_kinds}"
