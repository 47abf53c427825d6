#!/usr/bin/env python3
"""What ``canarm play --live`` costs a lockstep run: its real-time factor with and without
the live view, A/B, interleaved.

Usage: .venv/bin/python scripts/bench_live.py [--pairs 3] [--duration 20] [--out DIR]
       [--no-browser | --ws-client | --browser-nice N]

Each pair is one ``canarm play`` run without ``--live`` (A) and one with it (B), their order
alternating from pair to pair (so a drift of the machine's load falls on both). For the B
runs a headless Chromium (Debian's, through chromium-driver, started once) has the live page
open: the page is loaded as soon as the run prints its address, before its loop starts
(``--no-browser``: no client at all; ``--ws-client``: a minimal Foxglove client in its own
Python process, subscribed to what the page draws, so canarm encodes and sends all it would
for the page without a browser's CPU beside the run; ``--browser-nice N``: the browser's processes at that nice value, re-applied before each
page load to its new processes). The
figure is each run's metrics.json ``real_time_factor`` (simulated s / wall s of the control
loop); the cost is 1 - median(B) / median(A). Prints a table and one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
ENTRY = "import sys; sys.argv[0] = 'canarm'; from host.program import entry; entry()"
LIVE_LINE = re.compile(r"^canarm: live view at (\S+) \(Foxglove: (\S+)\)")
WS_CLIENT = r"""
import json, sys, websocket
DRAWN = {"/live/page"}  # what the page subscribes to
ws = websocket.create_connection(sys.argv[1], subprotocols=["foxglove.sdk.v1"])
count = 0
while True:
    try:
        op, data = ws.recv_data()
    except Exception:
        break
    if op == websocket.ABNF.OPCODE_TEXT:
        m = json.loads(data)
        if m.get("op") == "advertise":
            subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(m["channels"], 1)
                    if c["topic"] in DRAWN]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
    elif op == websocket.ABNF.OPCODE_BINARY and data[:1] == b"\x01":
        count += 1
    elif op == websocket.ABNF.OPCODE_CLOSE:
        break
print(count)
"""


def _browser() -> Any:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = "/usr/bin/chromium"
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1280,800"):
        opts.add_argument(arg)
    return webdriver.Chrome(options=opts, service=Service("/usr/bin/chromedriver"))


def _renice_browser(driver: Any, nice: int) -> None:
    """Every process under chromedriver (the browser, its zygotes and renderers) to ``nice``."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    todo = [driver.service.process.pid]
    while todo:
        pid = todo.pop()
        todo += children.get(pid, [])
        try:
            os.setpriority(os.PRIO_PROCESS, pid, nice)
        except OSError:
            pass


def _run(
    out: Path,
    duration: float,
    live: bool,
    driver: Any | None,
    nice: int | None,
    ws_client: bool = False,
) -> dict[str, Any]:
    args = [sys.executable, "-c", ENTRY, "play", "--out", str(out), "--duration", str(duration)]
    args += ["--quiet"] + (["--live", "--live-port", "0"] if live else [])
    proc = subprocess.Popen(
        args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    assert proc.stderr is not None
    page_updates = None
    client = None
    if driver is not None or (live and ws_client):
        line = proc.stderr.readline()
        m = LIVE_LINE.match(line)
        if not m:
            proc.kill()
            raise SystemExit(f"bench_live: no live view line: {line!r}")
        if driver is not None:
            if nice is not None:
                _renice_browser(driver, nice)
            driver.get(m.group(1))
        else:
            client = subprocess.Popen(
                [sys.executable, "-c", WS_CLIENT, m.group(2)], stdout=subprocess.PIPE, text=True
            )
    rest = proc.stderr.read()
    if proc.wait() != 0:
        raise SystemExit(f"bench_live: canarm play failed:\n{rest}")
    if client is not None:
        page_updates = int(client.communicate(timeout=60)[0] or 0)
    if driver is not None:
        page_updates = len(driver.execute_script("return window.canarmUpdates"))
        driver.get("about:blank")
    metrics = json.loads((out / "metrics.json").read_text())
    return {
        "live": live,
        "rtf": metrics["real_time_factor"],
        "wall_time_s": metrics["wall_time_s"],
        "live_view": metrics.get("live_view"),
        "page_updates": page_updates,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--no-browser", action="store_true", help="B runs with no page open")
    ap.add_argument("--ws-client", action="store_true", help="B runs with a Python client")
    ap.add_argument("--browser-nice", type=int, default=None, help="the browser's nice value")
    a = ap.parse_args()
    base = a.out or Path(tempfile.mkdtemp(prefix="bench-live-"))
    load_before = os.getloadavg()
    driver = None if a.no_browser or a.ws_client else _browser()
    runs: list[dict[str, Any]] = []
    started = time.time()
    try:
        for i in range(a.pairs):
            order = (False, True) if i % 2 == 0 else (True, False)
            for live in order:
                out = base / f"pair{i}-{'B-live' if live else 'A-plain'}"
                r = _run(
                    out, a.duration, live, driver if live else None, a.browser_nice, a.ws_client
                )
                r["pair"] = i
                runs.append(r)
                print(
                    f"pair {i} {'B --live' if live else 'A plain '}: RTF {r['rtf']:.3f} "
                    f"(loop {r['wall_time_s']:.2f} s)"
                    + (
                        f", {r['live_view']['sent']} sent, {r['live_view']['dropped']} dropped, "
                        f"{r['page_updates']} on the page"
                        if live and driver is not None
                        else f", {r['live_view']['sent']} sent, {r['page_updates']} messages to "
                        "the Python client"
                        if live and a.ws_client
                        else f", {r['live_view']['sent']} sent (no page)"
                        if live
                        else ""
                    ),
                    flush=True,
                )
    finally:
        if driver is not None:
            driver.quit()
    a_rtf = [r["rtf"] for r in runs if not r["live"]]
    b_rtf = [r["rtf"] for r in runs if r["live"]]
    pair_ratios = [
        next(r["rtf"] for r in runs if r["pair"] == i and r["live"])
        / next(r["rtf"] for r in runs if r["pair"] == i and not r["live"])
        for i in range(a.pairs)
    ]
    ratio = statistics.median(b_rtf) / statistics.median(a_rtf)
    summary = {
        "method": (
            f"{a.pairs} interleaved pairs of lockstep `canarm play --duration {a.duration:g}` "
            "(circle, ctpd, default scenario), A without --live, B with --live and "
            + (
                "no client connected"
                if a.no_browser
                else "a minimal Python Foxglove client subscribed to the page's topics"
                if a.ws_client
                else "the page open in headless Chromium"
            )
            + (f" at nice {a.browser_nice}" if a.browser_nice is not None else "")
            + "; RTF = metrics.json real_time_factor"
        ),
        "machine": {
            "cpus": os.cpu_count(),
            "load_average_before": [round(x, 2) for x in load_before],
            "load_average_after": [round(x, 2) for x in os.getloadavg()],
            "platform": platform.platform(),
            "python": platform.python_version(),
        },
        "rtf_plain": a_rtf,
        "rtf_live": b_rtf,
        "median_rtf_plain": statistics.median(a_rtf),
        "median_rtf_live": statistics.median(b_rtf),
        "ratio_live_to_plain": ratio,
        "pair_ratios": pair_ratios,
        "cost_percent": 100.0 * (1.0 - ratio),
        "bench_wall_s": time.time() - started,
        "out": str(base),
    }
    print(
        f"median RTF: plain {summary['median_rtf_plain']:.3f}, live {summary['median_rtf_live']:.3f}"
        f"; ratio {ratio:.3f} (cost {summary['cost_percent']:.1f} %); pair ratios "
        + ", ".join(f"{x:.3f}" for x in pair_ratios)
        + f"; {os.cpu_count()} CPUs, load {load_before[0]:.2f} before"
    )
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
