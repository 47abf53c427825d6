#!/usr/bin/env python3
"""The timeline of a lockstep cycle over udp_multicast: who works when, host and emulator.

Usage: .venv/bin/python scripts/profile_timeline.py [--duration S] [--python-emulator]

Runs the demo's playback (default scenario, circle, ctpd, 1 kHz lockstep, bus.log written)
through ``run_session`` with both sides instrumented from the outside: in this process the
host's client is wrapped (the time each cycle starts reading its feedback and the time it
calls ``sim_step``); the emulator runs under this same script (``--emulator``), which wraps
its runner to stamp, for every frame, when the core starts handling it, when it is done and
when the answer has been sent. Both use ``time.perf_counter``
(CLOCK_MONOTONIC, shared by the processes of a machine), so the stamps line up. Prints the
median of each phase over the cycles after the first second. Nothing of this is in the
product's hot paths; the wrappers add ~1 us per frame.
"""

from __future__ import annotations

import argparse
import bisect
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

STAMPS_ENV = "CANARM_TIMELINE_OUT"


def _emulator_main() -> None:
    """The emulator, its runner wrapped to stamp every frame it handles."""
    from drive_emulator import cli
    from drive_emulator.runner import EmulatorRunner

    stamps: list[tuple[int, float, float, float]] = []
    clock = time.perf_counter
    plain_send = EmulatorRunner._send

    def send(self: EmulatorRunner, frames: Any) -> None:
        handled = clock()
        plain_send(self, frames)
        frame = getattr(self, "_last_in", None)
        if frame is not None:
            stamps.append((frame[0], frame[1], handled, clock()))
            self._last_in = None

    plain_handle = None

    def wrap_core(runner: EmulatorRunner) -> None:
        nonlocal plain_handle
        core = runner.core
        plain_handle = core.handle

        def handle(frame: Any) -> Any:
            runner._last_in = (frame.arbitration_id, clock())
            return plain_handle(frame)

        core.handle = handle  # type: ignore[method-assign]

    plain_init = EmulatorRunner.__init__

    def init(self: EmulatorRunner, *args: Any, **kwargs: Any) -> None:
        plain_init(self, *args, **kwargs)
        self._last_in = None
        wrap_core(self)

    EmulatorRunner.__init__ = init  # type: ignore[method-assign]
    EmulatorRunner._send = send  # type: ignore[method-assign]
    try:
        cli.main(standalone_mode=False)
    finally:
        Path(os.environ[STAMPS_ENV]).write_text(json.dumps(stamps))


def _host(duration: float, compiled: bool) -> None:
    from dbc import SIM_KIND_STEP, sim_arbitration_id
    from dbc.ids import SIM_GLOBAL_NODE
    from host.drives import spawn
    from host.drives.client import ArmClient
    from host.run.session import BusChoice, run_session
    from host.studies.bench.common import playback

    work = Path(tempfile.mkdtemp(prefix="canarm-timeline-"))
    os.environ[STAMPS_ENV] = str(work / "emulator.json")
    plain_proc_init = spawn.EmulatorProcess.__init__

    def proc_init(self: Any, args: list[str], log_path: Path) -> None:
        plain_proc_init(self, args, log_path)
        i = self.args.index("-m")
        self.args[i : i + 2] = [str(Path(__file__).resolve()), "--emulator"]

    spawn.EmulatorProcess.__init__ = proc_init  # type: ignore[method-assign]
    starts: list[float] = []
    steps: list[float] = []
    clock = time.perf_counter
    plain_measured, plain_step = ArmClient.measured, ArmClient.sim_step

    def measured(self: ArmClient, q: Any, dq: Any) -> None:
        starts.append(clock())
        plain_measured(self, q, dq)

    def sim_step(self: ArmClient, *args: Any, **kwargs: Any) -> None:
        steps.append(clock())
        plain_step(self, *args, **kwargs)

    ArmClient.measured = measured  # type: ignore[method-assign]
    ArmClient.sim_step = sim_step  # type: ignore[method-assign]
    ctrl, ref, settings, cfg = playback(duration, "lockstep")
    result = run_session(ctrl, ref, settings, cfg, BusChoice(compiled_emulator=compiled), work)
    rec = result.record
    emu = json.loads((work / "emulator.json").read_text())
    step_id = sim_arbitration_id(SIM_GLOBAL_NODE, SIM_KIND_STEP)
    answers = [e for e in emu if e[0] == step_id]
    t_in = [e[1] for e in answers]
    phases: dict[str, list[float]] = {
        "host: read feedback, controller, record, 2 torque commands sent": [],
        "host sends Sim_Step -> the emulator starts stepping (3 receptions before)": [],
        "emulator: the step (physics+firmware, feedback frames, Done)": [],
        "emulator: sends its answer (2 encoder frames, Done)": [],
        "answer sent -> host's next cycle (3 receptions, dispatch, step bookkeeping)": [],
        "whole cycle": [],
    }
    n = min(len(starts), len(steps))
    for k in range(1000, n - 1):
        j = bisect.bisect_left(t_in, steps[k])
        if j >= len(answers):
            break
        _, took, handled, sent = answers[j]
        values = (
            steps[k] - starts[k],
            took - steps[k],
            handled - took,
            sent - handled,
            starts[k + 1] - sent,
            starts[k + 1] - starts[k],
        )
        for name, v in zip(phases, values, strict=True):
            phases[name].append(v * 1e6)
    load = os.getloadavg()[0]
    print(
        f"lockstep {duration:g} s, emulator{' --compiled' if compiled else ''}: "
        f"RTF {rec.cycles * settings.period_s / rec.wall_time_s:.2f}, load {load:.2f}; "
        f"medians over {len(phases['whole cycle'])} cycles"
    )
    for name, values in phases.items():
        print(f"  {name:<82} {statistics.median(values):7.1f} us")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--emulator":
        del sys.argv[1]
        _emulator_main()
    else:
        ap = argparse.ArgumentParser()
        ap.add_argument("--duration", type=float, default=10.0)
        ap.add_argument("--python-emulator", action="store_true")
        a = ap.parse_args()
        _host(a.duration, not a.python_emulator)
