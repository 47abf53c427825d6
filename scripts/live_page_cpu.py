#!/usr/bin/env python3
"""What the live page costs its browser: headless Chromium's CPU (its processes' user + system
time from /proc) per wall second while the page follows a real-time ``canarm play --live``.

Usage: .venv/bin/python scripts/live_page_cpu.py [--blank] [--window 8]

A real-time run plays at wall-clock pace, so the browser's CPU per second does not depend on
how fast the machine runs the loop. ``--blank`` keeps the browser on about:blank instead (the
browser's own idle cost). Prints the share of one core and the updates the page received.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_live  # noqa: E402  (its browser, entry point and live-line pattern)


def _tree_cpu_s(root: int) -> float:
    """User + system CPU seconds of ``root`` and every process under it."""
    children: dict[int, list[int]] = {}
    stats: dict[int, list[str]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            stats[int(entry.name)] = fields
            children.setdefault(int(fields[1]), []).append(int(entry.name))
    total, todo = 0.0, [root]
    while todo:
        pid = todo.pop()
        todo += children.get(pid, [])
        if pid in stats:
            total += (int(stats[pid][11]) + int(stats[pid][12])) / os.sysconf("SC_CLK_TCK")
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--blank", action="store_true", help="the browser on about:blank")
    ap.add_argument("--window", type=float, default=8.0, help="s of wall time measured")
    a = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="live-page-cpu-"))
    args = [sys.executable, "-c", bench_live.ENTRY, "play", "--out", str(out), "--duration",
            str(a.window + 4.0), "--mode", "realtime", "--quiet", "--live", "--live-port", "0"]  # fmt: skip
    driver = bench_live._browser()
    try:
        proc = subprocess.Popen(
            args, cwd=bench_live.ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
        )
        assert proc.stderr is not None
        m = bench_live.LIVE_LINE.match(proc.stderr.readline())
        if not m:
            proc.kill()
            raise SystemExit("live_page_cpu: the run printed no live view line")
        if not a.blank:
            driver.get(m.group(1))
        time.sleep(2.0)  # the page loaded and connected
        root = driver.service.process.pid
        c0, t0 = _tree_cpu_s(root), time.monotonic()
        time.sleep(a.window)
        c1, t1 = _tree_cpu_s(root), time.monotonic()
        updates = 0 if a.blank else len(driver.execute_script("return window.canarmUpdates"))
        proc.wait()
    finally:
        driver.quit()
    what = "about:blank" if a.blank else "the live page"
    print(
        f"{what}: Chromium used {100 * (c1 - c0) / (t1 - t0):.1f} % of a core over "
        f"{t1 - t0:.1f} s; {updates} updates on the page; load {os.getloadavg()[0]:.2f}"
    )


if __name__ == "__main__":
    main()
