#!/usr/bin/env python3
"""Where a lockstep cycle's wall time goes with host and emulator as two processes (udp).

Usage: .venv/bin/python scripts/profile_udp.py [--short S] [--long S]

Runs the demo's playback (default scenario, circle, ctpd, 1 kHz lockstep, bus.log written)
twice through ``run_session``, once for ``--short`` and once for ``--long`` seconds, and takes
the differences, so start-up (imports, bring-up) cancels out. Per cycle it reports the wall
time, the host's CPU time (this process, getrusage SELF) and the emulator's (the reaped child,
getrusage CHILDREN), user and system apart. Wall time not covered by either process's CPU is
time when neither ran: the hand-offs (one process wakes when the other's frame arrives); CPU
time beyond the wall time is time both ran at once, on two cores.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import tempfile
import time
from pathlib import Path

from host.run.session import BusChoice, run_session
from host.studies.bench.common import playback


def _usage() -> tuple[float, float, float, float, float]:
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.monotonic(), me.ru_utime, me.ru_stime, kids.ru_utime, kids.ru_stime


def _run(duration_s: float, out: Path) -> tuple[int, tuple[float, ...]]:
    ctrl, ref, settings, cfg = playback(duration_s, "lockstep")
    out.mkdir(parents=True)
    before = _usage()
    result = run_session(ctrl, ref, settings, cfg, BusChoice(), out)
    after = _usage()
    return result.record.cycles, tuple(b - a for a, b in zip(before, after, strict=True))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--short", type=float, default=2.0)
    ap.add_argument("--long", type=float, default=10.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        n1, u1 = _run(a.short, Path(tmp) / "short")
        n2, u2 = _run(a.long, Path(tmp) / "long")
    n = n2 - n1
    wall, hu, hs, eu, es = (1e6 * (y - x) / n for x, y in zip(u1, u2, strict=True))
    print(
        f"machine: {platform.machine()}, Python {platform.python_version()}, "
        f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; "
        f"difference of a {a.long:g} s and a {a.short:g} s run ({n} cycles)"
    )
    rows = [
        ("wall time per cycle", wall),
        ("host CPU (user + system)", hu + hs),
        ("  of which system (socket calls)", hs),
        ("emulator CPU (user + system)", eu + es),
        ("  of which system (socket calls)", es),
    ]
    idle = wall - (hu + hs + eu + es)
    if idle >= 0:
        rows.append(("neither process on a CPU (hand-offs)", idle))
    else:  # on two cores the two processes also run at the same time (echoes, logging)
        rows.append(("both processes on a CPU at once (overlap)", -idle))
    for name, us in rows:
        print(f"{name:<44} {us:8.1f} us")
    print(f"real-time factor: {1000.0 / wall:.2f}")


if __name__ == "__main__":
    main()
