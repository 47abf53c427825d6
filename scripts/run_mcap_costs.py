#!/usr/bin/env python3
"""What run.mcap costs (docs/run-logs.md): the control loop's cost of recording the
controller's diagnostics, as lockstep real-time factors of ``canarm play`` with and without
them, in interleaved runs; and the wall time of writing each run's run.mcap.

Usage: .venv/bin/python scripts/run_mcap_costs.py [PAIRS] [DURATION_S] [OUT_DIR]
(defaults 3, 20, runs/mcap-costs; prints one line a run, then the medians). Each run is
``canarm play --controller at2fsmc --duration DURATION_S``; "off" runs are the same with
``record_diagnostics`` forced off (``canarm play`` records them always).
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


def main() -> None:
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
