#!/usr/bin/env python3
"""What run.mcap costs (docs/run-logs.md): the control loop's cost of recording the
controller's diagnostics, as lockstep real-time factors of ``canarm play`` with and without
them, in interleaved runs; and the wall time of writing each run's run.mcap.

Usage: .venv/bin/python scripts/run_mcap_costs.py [PAIRS] [DURATION_S] [OUT_DIR]
(defaults 3, 20, runs/mcap-costs; prints one line a run, then the medians). Each run is
``canarm play --controller at2fsmc --duration DURATION_S``; "off" runs are the same with
``record_diagnostics`` forced off (``canarm play`` records them always). First it times
the AT2FSMC's ``step`` and ``diagnostics()`` alone, in this process, on a circle (the
machine's load moves the real-time factors far more than the diagnostics do).

``scripts/run_mcap_costs.py --topics RUN.mcap``: where a file's bytes go, each topic's
messages and its payloads compressed alone (zstd's default level, as the chunks are),
beside the file's size.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = """
import sys
import host.cli.play as play
record = sys.argv.pop(1) == "on"
real = play.run_session
def run_session(*args, **kwargs):
    kwargs["record_diagnostics"] = record
    return real(*args, **kwargs)
play.run_session = run_session
sys.argv[0] = "canarm"
from host.cli.main import main
main()
"""


def time_diagnostics(cycles: int = 20000) -> None:
    """Median µs of the AT2FSMC's step, and of its diagnostics() after it, per cycle."""
    import time

    import numpy as np

    from host.config import HostConfig
    from host.controllers import make_controller
    from host.controllers.base import JointState, Reference

    ctrl = make_controller("at2fsmc", "paper", HostConfig().arm)
    ctrl.reset()
    step_us, diag_us = [], []
    for k in range(cycles):
        t = k * 1e-3
        ref = Reference(np.array([np.sin(t), np.cos(t)]), np.array([np.cos(t), -np.sin(t)]),
                        np.array([-np.sin(t), -np.cos(t)]))  # fmt: skip
        meas = JointState(ref.q + 0.01, ref.dq.copy())
        t0 = time.perf_counter()
        ctrl.step(ref, meas, 1e-3)
        t1 = time.perf_counter()
        ctrl.diagnostics()  # type: ignore[attr-defined]
        t2 = time.perf_counter()
        step_us.append((t1 - t0) * 1e6)
        diag_us.append((t2 - t1) * 1e6)
    every = ctrl.FUZZY_EVERY  # type: ignore[attr-defined]
    wide = statistics.median(diag_us[::every])
    rest = statistics.median([d for i, d in enumerate(diag_us) if i % every])
    print(
        f"at2fsmc step median {statistics.median(step_us):.1f} us; diagnostics() median "
        f"{rest:.1f} us, {wide:.1f} us on the fuzzy cycles (1 in {every})",
        flush=True,
    )


def topic_sizes(path: Path) -> None:
    """Each topic's messages and its payloads' size, zstd-compressed alone (MB)."""
    import zstandard
    from mcap.reader import make_reader

    payloads: dict[str, list[bytes]] = {}
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            payloads.setdefault(channel.topic, []).append(message.data)
    sizes = {tp: len(zstandard.compress(b"".join(d))) / 1e6 for tp, d in payloads.items()}
    for topic, mb in sorted(sizes.items(), key=lambda x: -x[1]):
        print(f"{mb:6.2f} MB {len(payloads[topic]):8d} messages  {topic}")
    total = sum(len(d) for d in payloads.values())
    print(
        f"{sum(sizes.values()):6.2f} MB {total:8d} messages  payloads, each topic alone; the "
        f"file: {path.stat().st_size / 1e6:.2f} MB"
    )


def main() -> None:
    if sys.argv[1:2] == ["--topics"] and len(sys.argv) == 3:
        topic_sizes(Path(sys.argv[2]))
        return
    time_diagnostics()
    pairs = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    duration = sys.argv[2] if len(sys.argv) > 2 else "20"
    out = Path(sys.argv[3] if len(sys.argv) > 3 else "runs/mcap-costs")
    rtf: dict[str, list[float]] = {"on": [], "off": []}
    write_s: list[float] = []
    for i in range(pairs):
        for how in ("off", "on") if i % 2 else ("on", "off"):
            where = out / f"{how}-{i}"
            args = ["play", "--controller", "at2fsmc", "--duration", duration, "--quiet"]
            subprocess.run(
                [sys.executable, "-c", CHILD, how, *args, "--out", str(where)], check=True
            )
            metrics = json.loads((where / "metrics.json").read_text(encoding="utf-8"))
            rtf[how].append(metrics["real_time_factor"])
            write_s.append(metrics.get("run_mcap_write_s") or float("nan"))
            size = (where / "run.mcap").stat().st_size / 1e6
            print(
                f"diagnostics {how:3s}: RTF {metrics['real_time_factor']:.2f}, run.mcap "
                f"{size:.1f} MB written in {write_s[-1]:.1f} s",
                flush=True,
            )
    on, off = statistics.median(rtf["on"]), statistics.median(rtf["off"])
    print(
        f"median RTF: diagnostics on {on:.2f}, off {off:.2f} ({(off / on - 1) * 100:+.1f} % "
        f"loop time with them); median run.mcap write {statistics.median(write_s):.1f} s"
    )


if __name__ == "__main__":
    main()
