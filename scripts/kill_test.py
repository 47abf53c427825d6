#!/usr/bin/env python3
"""Kill tests, scripted: kill the host or the emulator at a random moment of a real-time run,
N times each, and check what the safety paths promise.

host (``--what host``), in two set-ups per repetition pair:
  * spawned: ``canarm play --mode realtime`` starts its own emulator; SIGKILL the host. The
    emulator must disarm both axes and exit (it watches its parent), leaving no process.
  * attached: one standalone ``canarm-drive --mode realtime`` and ``canarm play --attach``
    against it; SIGKILL the host. Nothing tells the drives but silence: each axis's watchdog
    must disarm it.
  Pass: both axes disarmed (the ``disarmed`` lines of the emulator's own log, stamped on the
  monotonic clock, which every process on the machine shares) within the watchdog timeout
  plus one control period of the kill, and no emulator process left once the run is over.

emulator (``--what emulator``): SIGKILL the emulator that ``canarm play --mode realtime``
  started. Pass: the host stops within 3 heartbeat periods (its first Set_Axis_State IDLE
  in bus.log, stamped on the wall clock, against the kill's wall-clock time), exits with
  code 1 and a one-line "run stopped early" message naming the cause, and leaves a parseable
  partial result (metrics.json with partial true, trace.csv with one row per cycle, every
  frame of bus.log decoding with the DBC). The process's exit time (results and the figure
  written) is reported beside it.

    .venv/bin/python scripts/kill_test.py --reps 20 --out runs/kill
    .venv/bin/python scripts/kill_test.py --reps 2 --what host   # a cheap look

Prints a table and writes ``kill.json``; exits 1 unless every repetition passed.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import can  # noqa: E402
import cantools  # noqa: E402

from host.drives.spawn import emulator_pids  # noqa: E402

CANARM = [sys.executable, "-c", "from host.cli.main import main; main()"]
DRIVE = [sys.executable, "-m", "drive_emulator"]
WATCHDOG_S = 0.1  # the default scenario's watchdog_timeout_s
CONTROL_PERIOD_S = 0.001  # 1 kHz
HEARTBEAT_S = 0.1
DISARM = re.compile(r"node (\d+) disarmed at t = ([\d.]+) s \(monotonic ([\d.]+)\): (\S+)")
IDLE_STATE = 1


@dataclass
class Result:
    kind: str
    rep: int
    passed: bool
    after_s: float
    """When the kill came, s after the host asked both drives to arm."""
    figures: dict[str, float] = field(default_factory=dict)
    note: str = ""
    """What went wrong, or (when it passed) what disarmed the axes / what the host said."""


def _fresh_bus() -> list[str]:
    rnd = random.SystemRandom()
    group = f"ff11::c4a2:{rnd.randrange(0x1000, 0xFFFF):x}:{rnd.randrange(1, 0xFFFF):x}"
    port = rnd.randrange(20000, 61000)
    return ["--interface", "udp_multicast", "--channel", group, "--port", str(port)]


def _group_of(log: Path) -> str:
    first = log.read_text().splitlines()[0]
    return first.split(" on canarm_udp group ")[1].split()[0]


ARM_REQUESTS = (
    re.compile(rb" 007#08[0-9A-F]* T$", re.M),
    re.compile(rb" 027#08[0-9A-F]* T$", re.M),
)
"""Set_Axis_State(CLOSED_LOOP_CONTROL) sent to node 0 and to node 1, in bus.log's lines."""


def _wait_moving(out: Path, proc: subprocess.Popen[bytes], timeout: float = 60.0) -> float:
    """Wait until the host has asked both drives to arm (bus.log; the emulator's frames fill
    it before that, while the host starts up, and a kill then has nothing to disarm); return
    that moment. ``timeout`` is a start timeout."""
    log = out / "bus.log"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace").strip() if proc.stderr else ""
            raise RuntimeError(f"canarm exited early ({proc.returncode}): {err[-200:]}")
        data = log.read_bytes() if log.exists() else b""
        if all(p.search(data) for p in ARM_REQUESTS):
            return time.monotonic()
        time.sleep(0.01)
    raise RuntimeError(f"the run armed no drive within {timeout:g} s")


def _disarms(text: str, after: float) -> dict[int, tuple[float, str]]:
    """Each node's first disarm (monotonic time, reason) at or after ``after``."""
    found: dict[int, tuple[float, str]] = {}
    for m in DISARM.finditer(text):
        node, mono, why = int(m.group(1)), float(m.group(3)), m.group(4)
        if mono >= after - 0.01 and node not in found:
            found[node] = (mono, why)
    return found


KILL_AFTER = [0.1, 3.0]
"""The kill comes this long (uniform, s) after the host asked both drives to arm (--kill-after)."""
TIME_LIMITS = [True]
"""Whether a disarm or stop later than its limit fails the repetition (--no-time-limits)."""
RT_PRIORITY: list[str] = []
"""``--rt-priority N`` for every real-time process (set from the command line)."""


def _play(out: Path, *extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [
            *CANARM,
            "play",
            "--quiet",
            "--mode",
            "realtime",
            "--duration",
            "60",
            "--out",
            str(out),
            *RT_PRIORITY,
            *extra,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        cwd=ROOT,
    )


def kill_host_spawned(rep: int, out: Path) -> Result:
    out.mkdir(parents=True, exist_ok=True)
    proc = _play(out)
    moving = _wait_moving(out, proc)
    after = random.uniform(*KILL_AFTER)
    time.sleep(after)
    killed = time.monotonic()
    proc.kill()
    proc.wait(10)
    group = _group_of(out / "emulator.log")
    deadline = time.monotonic() + 5.0
    while emulator_pids(group) and time.monotonic() < deadline:
        time.sleep(0.02)
    left = emulator_pids(group)
    disarms = _disarms((out / "emulator.log").read_text(), killed)
    return _judge_host("host, spawned emulator", rep, killed - moving, killed, disarms, left)


def _judge_host(
    kind: str,
    rep: int,
    after: float,
    killed: float,
    disarms: dict[int, tuple[float, str]],
    left: list[int],
) -> Result:
    res = Result(kind, rep, False, after)
    if sorted(disarms) != [0, 1]:
        res.note = f"disarm lines for nodes {sorted(disarms)} only"
        return res
    worst = max(t for t, _ in disarms.values()) - killed
    res.figures = {"disarm_ms": worst * 1e3}
    limit = WATCHDOG_S + CONTROL_PERIOD_S
    if TIME_LIMITS[0] and worst > limit:
        res.note = f"disarmed {worst * 1e3:.1f} ms after the kill (limit {limit * 1e3:g} ms)"
    elif left:
        res.note = f"processes left behind: {left}"
    else:
        res.passed = True
        res.note = ", ".join(sorted({why for _, why in disarms.values()}))
    return res


def kill_host_attached(reps: int, out: Path) -> list[Result]:
    out.mkdir(parents=True, exist_ok=True)
    bus = _fresh_bus()
    log = out / "emulator.log"
    with open(log, "wb") as fh:
        drive = subprocess.Popen(
            [
                *DRIVE,
                *bus,
                "--mode",
                "realtime",
                "--idle-timeout",
                "600",
                "--host-timeout",
                "30",
                *RT_PRIORITY,
            ],
            stdout=fh,
            stderr=subprocess.STDOUT,
            cwd=ROOT,
        )
    results = []
    try:
        for rep in range(reps):
            run_out = out / f"run{rep}"
            run_out.mkdir(parents=True, exist_ok=True)
            proc = _play(run_out, "--attach", *bus)
            try:
                moving = _wait_moving(run_out, proc)
            except RuntimeError as exc:
                proc.kill()
                proc.wait(10)
                results.append(Result("host, attached emulator", rep, False, 0.0, note=str(exc)))
                _print(results[-1])
                continue
            after = random.uniform(*KILL_AFTER)
            time.sleep(after)
            killed = time.monotonic()
            proc.kill()
            proc.wait(10)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                disarms = _disarms(log.read_text(), killed)
                if len(disarms) == 2:
                    break
                time.sleep(0.02)
            left = [proc.pid] if Path(f"/proc/{proc.pid}").exists() else []
            results.append(
                _judge_host("host, attached emulator", rep, killed - moving, killed, disarms, left)
            )
            _print(results[-1])
    finally:
        drive.send_signal(signal.SIGTERM)
        drive.wait(10)
    if emulator_pids(bus[3]):
        results[-1].passed = False
        results[-1].note = "the standalone emulator did not exit on SIGTERM"
    return results


def kill_emulator(rep: int, out: Path) -> Result:
    out.mkdir(parents=True, exist_ok=True)
    proc = _play(out)
    moving = _wait_moving(out, proc)
    group = _group_of(out / "emulator.log")
    (pid,) = emulator_pids(group)
    after = random.uniform(*KILL_AFTER)
    time.sleep(after)
    killed_wall, killed = time.time(), time.monotonic()
    os.kill(pid, signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    exited = time.monotonic() - killed
    res = Result("emulator", rep, False, killed - moving)
    lines = err.decode(errors="replace").strip().splitlines()
    # A run that lost its emulator ran on held feedback before it stopped: it warns so.
    message = [line for line in lines if not line.startswith("canarm: warning: degraded run:")]
    problems = []
    if proc.returncode != 1:
        problems.append(f"exit code {proc.returncode}")
    if len(message) != 1 or "run stopped early" not in message[0]:
        problems.append(f"stderr: {message!r}")
    try:
        metrics = json.loads((out / "metrics.json").read_text())
        rows = (out / "trace.csv").read_text().splitlines()
        if metrics["partial"] is not True or len(rows) != metrics["cycles"] + 1:
            problems.append("metrics.json / trace.csv disagree or not partial")
        db = cantools.database.load_file(ROOT / "dbc" / "canarm.dbc")
        idle_sent = None
        for msg in can.LogReader(out / "bus.log"):
            spec = db.get_message_by_frame_id(msg.arbitration_id)
            values = {} if msg.is_remote_frame else db.decode_message(spec.frame_id, msg.data)
            if (
                idle_sent is None
                and not msg.is_rx
                and spec.name.startswith("Axis")
                and spec.name.endswith("Set_Axis_State")
                and values.get("Axis_Requested_State") in (IDLE_STATE, "IDLE")
                and msg.timestamp >= killed_wall
            ):
                idle_sent = msg.timestamp
    except (OSError, ValueError, KeyError) as exc:
        problems.append(f"results unreadable: {exc}")
        idle_sent = None
    stop = (idle_sent - killed_wall) if idle_sent is not None else None
    res.figures = {"exit_s": exited}
    if stop is None:
        problems.append("no Set_Axis_State(IDLE) after the kill in bus.log")
    else:
        res.figures["stop_ms"] = stop * 1e3
        if TIME_LIMITS[0] and stop > 3 * HEARTBEAT_S:
            problems.append(f"stopped {stop * 1e3:.0f} ms after the kill (limit 300 ms)")
    res.passed = not problems
    res.note = "; ".join(problems) or (message[0] if message else "")
    return res


def _guarded(kind: str, rep: int, test: Callable[[int, Path], Result], out: Path) -> Result:
    """A repetition that could not kill at all (the run ended by itself) is a failure too."""
    try:
        return test(rep, out)
    except (RuntimeError, OSError, ValueError, subprocess.TimeoutExpired) as exc:
        return Result(kind, rep, False, 0.0, note=f"no kill: {exc}")


def _print(r: Result) -> None:
    figs = ", ".join(f"{k} {v:.1f}" for k, v in r.figures.items())
    print(
        f"{r.kind:26s} #{r.rep:<2d} {'PASS' if r.passed else 'FAIL'}  killed {r.after_s:4.2f} s "
        f"in: {figs}  {r.note}",
        flush=True,
    )


def _summary(results: list[Result]) -> list[str]:
    lines = []
    for kind in dict.fromkeys(r.kind for r in results):
        rs = [r for r in results if r.kind == kind]
        ok = sum(r.passed for r in rs)
        line = f"{kind}: {ok}/{len(rs)} passed"
        for key in ("disarm_ms", "stop_ms", "exit_s"):
            vals = [r.figures[key] for r in rs if key in r.figures]
            if vals:
                line += (
                    f"; {key} median {statistics.median(vals):.1f}, max {max(vals):.1f}"
                    f" (min {min(vals):.1f})"
                )
        lines.append(line)
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--what", choices=["host", "emulator", "both"], default="both")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "kill")
    ap.add_argument("--seed", type=int, default=None, help="For the random kill moments.")
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="SCHED_FIFO priority for the host and emulator (canarm's --rt-priority; 0: none). "
        "On a busy machine a real-time run without it may stop by itself before the kill.",
    )
    ap.add_argument("--kill-after", default="0.1:3.0", metavar="LO:HI", help="s (uniform).")
    ap.add_argument(
        "--no-time-limits",
        action="store_true",
        help="Judge what happened (disarmed, by which rule; stopped, with a partial result), "
        "not how soon: the times are still measured and reported (the test suite's way: wall "
        "times on a shared machine are no pass criterion).",
    )
    args = ap.parse_args()
    TIME_LIMITS[0] = not args.no_time_limits
    random.seed(args.seed)
    lo, _, hi = args.kill_after.partition(":")
    KILL_AFTER[:] = [float(lo), float(hi)]
    if args.rt_priority:
        RT_PRIORITY[:] = ["--rt-priority", str(args.rt_priority)]
    results: list[Result] = []
    if args.what in ("host", "both"):
        for rep in range(args.reps):
            results.append(
                _guarded(
                    "host, spawned emulator",
                    rep,
                    kill_host_spawned,
                    args.out / "host-spawned" / f"run{rep}",
                )
            )
            _print(results[-1])
        results += kill_host_attached(args.reps, args.out / "host-attached")
    if args.what in ("emulator", "both"):
        for rep in range(args.reps):
            results.append(
                _guarded("emulator", rep, kill_emulator, args.out / "emulator" / f"run{rep}")
            )
            _print(results[-1])
    lines = _summary(results)
    print("\n".join(lines))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "kill.json").write_text(
        json.dumps({"summary": lines, "results": [asdict(r) for r in results]}, indent=2) + "\n"
    )
    return 0 if all(r.passed for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
