#!/usr/bin/env python3
"""Sweep throughput on a local Dask cluster: the same N identical runs with 1 worker and with
2, and the ratio of their throughputs (runs per second of the run phase: from the cluster
being ready to the last result, so the cluster's own start-up is not counted; the whole
invocation's wall time is printed too).

    .venv/bin/python scripts/bench_sweep.py                      # 12 runs of 5 s, once
    .venv/bin/python scripts/bench_sweep.py --runs 16 --duration 10 --repeat 3

Each run is a full lockstep bench session (emulator process + host, udp_multicast on a
private ff11:: group and port); the runs differ only in their seed, so each does the same
work. Repeats alternate the order (1 then 2 workers, then 2 then 1) so a machine whose load
drifts does not favour one side. Printed with each sweep: its CPU time per run and the cores
it kept busy (its whole process tree, workers and emulators included, over the invocation),
the cores everything else on the machine kept busy meanwhile, and the load average: on a
shared machine, a ratio measured under others' load says less. Reports only.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from host.studies.sweep import run_sweep  # noqa: E402
from host.studies.sweep_spec import parse_spec  # noqa: E402


def _own_cpu_s() -> float:
    """CPU time of this process and every descendant it has reaped (workers, emulators)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _busy_cpu_s() -> float:
    """CPU time the whole machine spent busy (all cores, everyone)."""
    t = psutil.cpu_times()
    return sum(t) - t.idle - getattr(t, "iowait", 0.0)


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"{one:.2f}/{five:.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=12, help="runs per sweep (default 12)")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated s per run (5)")
    ap.add_argument("--controller", default="ctpd")
    ap.add_argument("--repeat", type=int, default=1, help="measure the pair this many times")
    ap.add_argument("--out", type=Path, default=None, help="keep the sweeps here (default: temp)")
    args = ap.parse_args()

    spec = parse_spec(
        {
            "sweep": {"name": "bench", "samples": args.runs},
            "fixed": {"controller": args.controller, "duration_s": args.duration, "case": 2},
        },
        "bench",
        ROOT,
    )
    cores = os.cpu_count()
    print(
        f"sweep throughput: {args.runs} runs x {args.duration:g} s lockstep "
        f"({args.controller}, case 2), {cores} cores, load avg 1/5 min before: {_load()}"
    )
    print(
        f"{'rep':>3} {'workers':>7} {'run phase s':>11} {'wall s':>7} {'runs/s':>7} {'load before':>11} {'load after':>10}"
    )
    ratios: list[float] = []
    with tempfile.TemporaryDirectory(prefix="canarm-bench-sweep-") as tmp:
        base = args.out or Path(tmp)
        for rep in range(args.repeat):
            throughput: dict[int, float] = {}
            for workers in (1, 2) if rep % 2 == 0 else (2, 1):
                out = base / f"rep{rep}-w{workers}"
                before = _load()
                own0, busy0, t0 = _own_cpu_s(), _busy_cpu_s(), time.monotonic()
                result = run_sweep(spec, out, workers=workers)
                own, busy = _own_cpu_s() - own0, _busy_cpu_s() - busy0
                wall = time.monotonic() - t0
                if result.ran != args.runs:
                    print(f"error: {result.ran} of {args.runs} ran", file=sys.stderr)
                    return 1
                for r in result.rows:  # counted all the same, but said: a stall cut it short
                    if r.get("status") != "ok":
                        print(f"    note: {r['key']} {r['status']}: {r.get('stop_reason')}")
                throughput[workers] = args.runs / result.run_phase_s
                print(
                    f"{rep:>3} {workers:>7} {result.run_phase_s:>11.1f} {result.wall_s:>7.1f} "
                    f"{throughput[workers]:>7.3f} {own / args.runs:>9.2f} {own / wall:>9.2f} "
                    f"{max(0.0, busy - own) / wall:>11.2f} {before:>11} {_load():>10}"
                )
            ratios.append(throughput[2] / throughput[1])
            print(f"    ratio 2 workers / 1 worker: {ratios[-1]:.2f}")
    if len(ratios) > 1:
        print(
            f"ratio: median {statistics.median(ratios):.2f}, min {min(ratios):.2f}, "
            f"max {max(ratios):.2f} over {len(ratios)} repeats"
        )
    else:
        print(f"ratio: {ratios[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
