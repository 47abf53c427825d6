"""``canarm bench``: what the bench costs and what it delivers, measured on this machine.

:func:`run_bench` measures, in this order, and writes ``bench.json`` (every figure with the
method it was measured by):

``controller_step_us``
    One ``step`` (two joints) of every registered controller (preset ``tuned`` where it
    exists, else the default) on the circle trajectory at 1 kHz with measurements near the
    reference; ``time.perf_counter_ns`` around each call, controllers interleaved in rounds;
    beside them the AT2FSMC on its numpy path (``compiled=False``), its reference.
``it2fls_speedup_vs_pyit2fls``
    ``fuzzy.system.paper_fls("eiasc")`` against pyit2fls 0.9.0's IT2TSK built from the same
    sets and rules, on the same inputs, in this process. The headline is the time of one
    evaluation (one joint) per call; beside it our numpy path, both joints in one call, and
    the throughput of a 1,000-row call (labelled as such: not a latency).
``lockstep_rtf_udp`` / ``lockstep_rtf_udp_python`` / ``lockstep_rtf_inprocess``
    Real-time factor of a 1 kHz lockstep run (default scenario, circle, ctpd): host and
    emulator as two processes over udp_multicast (``run_session``), once as ``canarm play``
    runs it (the emulator's compiled kernel) and once with the emulator in Python
    (``--python-emulator``), and in one process on python-can's ``virtual`` bus, host and
    emulator in one thread; beside the last, its floor: what such a cycle cannot do without
    (the six frames through the bus, Chipmunk's substeps, the codec, the controller), each
    alone at its cheapest, and the real-time factor that would leave were all else free.
``realtime``
    A real-time 1 kHz run over udp_multicast: period jitter, deadline misses; then, on fresh
    emulators, the request-to-reply round trip of RTR requests.
``bus_load``
    The lockstep run's frames as logged (``bus.log``), counted bit-exactly with stuffing
    (:mod:`dbc.wire`): load at 1 Mbit/s and 500 kbit/s and the highest control rate that fits.

No figure is judged here: the numbers are reported (ratios against a baseline measured in
the same process where one exists), never asserted. The machine is named in the result.

The in-process lockstep figure needs host and emulator in one process, so it is measured by
``scripts/bench_inprocess.py`` (run as a child process): ``host`` itself never imports the
emulator side.
"""

from __future__ import annotations

import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import can
import numpy as np

from dbc import EncoderEstimates, GetTorques, RemoteRequest
from dbc.ids import (
    CMD_GET_ENCODER_ESTIMATES,
    CMD_GET_TORQUES,
    CMD_HEARTBEAT,
    CMD_MASK,
    CMD_SET_INPUT_TORQUE,
    SIM_GLOBAL_NODE,
    SIM_KIND_AXIS_TRUTH,
    SIM_KIND_STEP,
    SIM_KIND_STEP_DONE,
    is_sim_id,
    sim_arbitration_id,
)
from dbc.wire import frame_bits, frame_bits_bounds, max_control_rate_hz
from host.arm.trajectories import ReferenceSamples, load_trajectory
from host.config import HostConfig
from host.controllers import CONTROLLERS, JointState, Reference, make_controller
from host.controllers.at2fsmc import AT2FSMC
from host.controllers.at2fsmc import PRESETS as AT2FSMC_PRESETS
from host.drives.bus import open_bus
from host.drives.client import ArmClient
from host.drives.spawn import EmulatorProcess, fresh_local_bus
from host.errors import CanarmError
from host.run.loop import RunRecord, RunSettings, _sleep_until
from host.run.plan import plan_run
from host.run.rtsched import CpuWakeupLatency
from host.run.session import BusChoice, run_session

__all__ = ["BENCH_FILE", "bench_bus_load", "format_table", "machine_info", "run_bench"]

BENCH_FILE = "bench.json"
SCHEMA = "canarm-bench/1"
BITRATES = (1_000_000, 500_000)
RATE_HZ = 1000.0
REALTIME_S = 60.0
QUICK_REALTIME_S = 3.0
K_MU = 5.0  # the AT2FSMC's initial consequents q(0) = k_mu * v(label) (spec section 12)
PACKAGES = ("numpy", "numba", "python-can", "cantools", "pymunk", "scipy", "pyit2fls")
_AT2_NUMPY = "at2fsmc (numpy path)"

Progress = Callable[[str], None]


@dataclass(frozen=True, slots=True)
class _Sizes:
    """How much of everything to measure (full or quick)."""

    controller_steps: int
    controller_warmup: int
    controller_rounds: int
    fls_points: int
    fls_rounds: int
    lockstep_s: float
    round_trips: int
    round_trip_warmup: int


_FULL = _Sizes(3000, 300, 6, 2000, 4, 10.0, 1000, 50)
_QUICK = _Sizes(500, 100, 5, 200, 2, 2.0, 200, 20)


# --------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------


def _num(x: float | np.floating[Any] | None, digits: int = 3) -> float | None:
    if x is None:
        return None
    v = float(x)
    return round(v, digits) if math.isfinite(v) else None


def _stats_us(samples_ns: Sequence[float] | np.ndarray, digits: int = 3) -> dict[str, Any]:
    us = np.asarray(samples_ns, dtype=np.float64) / 1000.0
    if us.size == 0:
        return {"n": 0, "median": None, "p99": None, "mean": None, "max": None}
    return {
        "n": int(us.size),
        "median": _num(np.median(us), digits),
        "p99": _num(np.percentile(us, 99), digits),
        "mean": _num(us.mean(), digits),
        "max": _num(us.max(), digits),
    }


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _scheduling() -> str:
    """This process's scheduling policy (and so its children's): SCHED_OTHER or SCHED_FIFO n."""
    try:
        policy = os.sched_getscheduler(0)
        priority = os.sched_getparam(0).sched_priority
    except (AttributeError, OSError):
        return "unknown"
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    name = names.get(policy, f"policy {policy}")
    return f"{name} {priority}" if priority else name


def machine_info() -> dict[str, Any]:
    """Where the figures were measured."""
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 0
    try:
        load = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        load = []
    return {
        "scheduling": _scheduling(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_model": _cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": usable,
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "packages": _versions(),
        "load_average_at_start": load,
    }


def _playback(
    duration_s: float, mode: str
) -> tuple[Any, ReferenceSamples, RunSettings, HostConfig]:
    """ctpd (default preset) on the circle at 1 kHz: the demo's run."""
    cfg = HostConfig()
    settings = RunSettings(rate_hz=RATE_HZ, duration_s=duration_s, mode=mode)
    plan = plan_run(cfg, settings, "ctpd", trajectory="circle")
    return plan.controller, plan.ref, settings, cfg


def _rtf(rec: RunRecord, settings: RunSettings) -> dict[str, Any]:
    sim = rec.cycles * settings.period_s
    wall = rec.wall_time_s
    return {
        "rtf": _num(sim / wall) if wall > 0 else None,
        "us_per_cycle": _num(wall / rec.cycles * 1e6, 1) if rec.cycles else None,
        "sim_time_s": _num(sim, 4),
        "wall_time_s": _num(wall, 4),
        "cycles": rec.cycles,
        "partial": rec.partial,
        "stop_reason": rec.stop_reason,
        "repetitions": 1,
    }


# --------------------------------------------------------------------------------------------
# controllers
# --------------------------------------------------------------------------------------------


def bench_controllers(steps: int, warmup: int, rounds: int) -> dict[str, Any]:
    """Median and p99 of one step of every registered controller, interleaved in rounds."""
    cfg = HostConfig()
    total = warmup + steps
    ref = load_trajectory("circle", cfg.arm).sample(np.arange(total) / RATE_HZ)
    k = np.arange(total)[:, None]
    wobble = np.hstack([np.sin(2 * np.pi * k / 250.0), np.cos(2 * np.pi * k / 330.0)])
    q_meas = ref.q + 1e-3 * wobble  # 1 mrad off the reference
    dq_meas = ref.dq + 1e-2 * wobble[:, ::-1]  # 10 mrad/s off
    refs = [Reference(ref.q[i], ref.dq[i], ref.ddq[i]) for i in range(total)]
    meas = [JointState(q_meas[i], dq_meas[i]) for i in range(total)]
    dt = 1.0 / RATE_HZ

    ctrls: dict[str, Any] = {}
    presets: dict[str, str] = {}
    for name, entry in CONTROLLERS.items():
        preset = "tuned" if "tuned" in entry.presets else entry.default_preset
        presets[name] = preset
        ctrls[name] = make_controller(name, preset, cfg.arm)
    # The AT2FSMC on its numpy path too (the reference of its compiled step), same stream.
    numpy_path = AT2FSMC(AT2FSMC_PRESETS["tuned"], cfg.arm, compiled=False)
    ctrls[_AT2_NUMPY] = numpy_path
    presets[_AT2_NUMPY] = "tuned"
    for ctrl in ctrls.values():
        ctrl.reset()
        for i in range(warmup):
            ctrl.step(refs[i], meas[i], dt)
    samples: dict[str, list[int]] = {name: [] for name in ctrls}
    bounds = np.linspace(warmup, total, rounds + 1).astype(int)
    clock = time.perf_counter_ns
    for r in range(rounds):
        for name, ctrl in ctrls.items():
            out = samples[name]
            step = ctrl.step
            for i in range(bounds[r], bounds[r + 1]):
                t0 = clock()
                step(refs[i], meas[i], dt)
                out.append(clock() - t0)
    result: dict[str, Any] = {}
    base = float(np.median(samples["ctpd"])) if "ctpd" in samples else None
    for name, s in samples.items():
        row = {"preset": presets[name], **_stats_us(s)}
        med = float(np.median(s))
        row["median_vs_ctpd"] = _num(med / base, 2) if base else None
        result[name] = row
    extra = result.pop(_AT2_NUMPY)
    if "at2fsmc" in result:
        extra["median_vs_compiled"] = _num(extra["median"] / result["at2fsmc"]["median"], 2)
    return {
        "method": (
            f"time.perf_counter_ns around each controller.step (two joints, dt = 1 ms) on the "
            f"circle trajectory sampled at 1 kHz, measurements 1 mrad / 10 mrad/s off the "
            f"reference; {warmup} warm-up steps per controller, then {steps} timed steps in "
            f"{rounds} rounds with the controllers interleaved (each continues its own stream); "
            f"GC left on, as in the control loop; median_vs_ctpd = median / ctpd's median, "
            f"same process; at2fsmc_numpy_path: the AT2FSMC (tuned) built with "
            f"compiled=False, interleaved with the others on the same stream"
        ),
        "steps": steps,
        "warmup": warmup,
        "rounds": rounds,
        "controllers": result,
        "at2fsmc_numpy_path": extra,
    }


# --------------------------------------------------------------------------------------------
# IT2 fuzzy system vs pyit2fls
# --------------------------------------------------------------------------------------------


def _pyit2fls_system(p: Any, q: np.ndarray) -> Any:
    """pyit2fls IT2TSK(product, max) with our sets (breakpoints taken from
    ``blurred_triangle_sets``; the shoulders' infinities become +-2, outside the inputs'
    [-1, 1]) and our rules and consequents, in our rule order (as tests/test_it2fls.py)."""
    from host.controllers.fuzzy.system import blurred_triangle_sets, paper_rule_base

    def mf(m: Any) -> tuple[Any, list[float]]:
        a, b, c, d = (max(-2.0, min(2.0, v)) for v in (m.a, m.b, m.c, m.d))
        if b == c:
            return p.tri_mf, [a, b, d, m.height]
        return p.trapezoid_mf, [a, b, c, d, m.height]

    domain = np.linspace(-1, 1, 201)
    sets = []
    for st in blurred_triangle_sets():
        (uf, up), (lf, lp) = mf(st.upper), mf(st.lower)
        sets.append(p.IT2FS(domain, uf, up, lf, lp))
    ante, _ = paper_rule_base()
    f = p.IT2TSK(p.product_t_norm, p.max_s_norm)  # EIASC is its default reducer
    f.add_input_variable("s")
    f.add_input_variable("sd")
    f.add_output_variable("g")
    for (i_s, i_sd), const in zip(ante, q, strict=True):
        rule = [("s", sets[int(i_s)]), ("sd", sets[int(i_sd)])]
        f.add_rule(rule, [("g", {"const": float(const), "s": 0.0, "sd": 0.0})])
    return f


def bench_it2fls(points: int, rounds: int, batch_rows: int = 1000) -> dict[str, Any]:
    """Our IT2FLS against pyit2fls on the same inputs: the headline is the latency of one
    evaluation (one joint) per call; beside it, our numpy path (the reference), both joints
    in one call, and the throughput of one call over a batch of rows (not a latency)."""
    from host.controllers.fuzzy.system import paper_fls, paper_rule_base

    base: dict[str, Any] = {
        "speedup": None,
        "reason": None,
        "method": (
            f"{points} points (s, sdot) uniform in [-1, 1]^2 (seed 5), consequents "
            f"k_mu * v(label) with k_mu = {K_MU:g} (the paper's initial surface: 5 distinct "
            f"values, many ties); ours: fuzzy.system.paper_fls('eiasc').evaluate(x (1, 2), q "
            f"(25,)) per point = one joint, the compiled path (numba) returning y, y_l, y_r "
            f"and the 25 basis functions; theirs: pyit2fls IT2TSK(product, max, EIASC) from "
            f"the same sets and rules, .evaluate({{s, sd}}) per point = one joint (crisp "
            f"output only); perf_counter_ns around each call; ours, ours on the numpy path "
            f"(compiled=False), ours with both joints in one call and theirs alternate in "
            f"{rounds} rounds over the same points, after one warm-up pass each; speedup = "
            f"theirs' median / ours' median (per call, one joint), same process. "
            f"ours_batched_2_us_per_joint: one evaluate of two rows (both joints, as the "
            f"AT2FSMC calls it) / 2. batch_throughput_us_per_row: one evaluate of "
            f"{batch_rows} rows / {batch_rows}, median of 5 calls per round: a throughput, "
            f"not a per-call latency. max_abs_output_difference: ours (compiled) vs theirs "
            f"over every point; compiled_vs_numpy_max_abs_difference: y, y_l, y_r and the "
            f"basis of the compiled path vs the numpy path, over every point"
        ),
    }
    try:
        import pyit2fls as p
    except ImportError as exc:
        base["reason"] = f"pyit2fls is not installed ({exc}); it is a test extra"
        return base
    base["pyit2fls_version"] = getattr(p, "__version__", None) or _versions().get("pyit2fls")
    q = K_MU * paper_rule_base()[1]
    fls = paper_fls("eiasc")
    ref = paper_fls("eiasc", compiled=False)
    base["compiled"] = fls.compiled
    theirs_sys = _pyit2fls_system(p, q)
    x = np.random.default_rng(5).uniform(-1.0, 1.0, size=(points, 2))
    rows = [x[i : i + 1].copy() for i in range(points)]
    pairs = [x[i : i + 2].copy() for i in range(0, points - 1, 2)]
    q2 = np.tile(q, (2, 1))
    dicts = [{"s": float(s), "sd": float(sd)} for s, sd in x]
    batch = np.resize(x, (batch_rows, 2))
    fast_out = [fls.evaluate(r, q) for r in rows]  # also the warm-up
    ref_out = [ref.evaluate(r, q) for r in rows]
    theirs_y = np.array([theirs_sys.evaluate(d)["g"] for d in dicts])
    fls.evaluate(batch, q)
    clock = time.perf_counter_ns
    ours_ns: list[int] = []
    numpy_ns: list[int] = []
    theirs_ns: list[int] = []
    batched_ns: list[int] = []
    batch_ns: list[float] = []
    bounds = np.linspace(0, points, rounds + 1).astype(int)
    for r in range(rounds):
        lo, hi = bounds[r], bounds[r + 1]
        for i in range(lo, hi):
            t0 = clock()
            fls.evaluate(rows[i], q)
            ours_ns.append(clock() - t0)
        for i in range(lo, hi):
            t0 = clock()
            ref.evaluate(rows[i], q)
            numpy_ns.append(clock() - t0)
        for pair in pairs[lo // 2 : hi // 2]:
            t0 = clock()
            fls.evaluate(pair, q2)
            batched_ns.append((clock() - t0) // 2)
        for _ in range(5):
            t0 = clock()
            fls.evaluate(batch, q)
            batch_ns.append((clock() - t0) / batch_rows)
        for i in range(lo, hi):
            t0 = clock()
            theirs_sys.evaluate(dicts[i])
            theirs_ns.append(clock() - t0)
    ours_y = np.array([o.y[0] for o in fast_out])
    diff = max(
        float(np.abs(getattr(a, k) - getattr(b, k)).max())
        for a, b in zip(fast_out, ref_out, strict=True)
        for k in ("y", "y_l", "y_r", "basis")
    )
    med_theirs = float(np.median(theirs_ns))
    base.update(
        speedup=_num(med_theirs / float(np.median(ours_ns)), 2),
        speedup_numpy_path=_num(med_theirs / float(np.median(numpy_ns)), 2),
        speedup_batch_throughput=_num(med_theirs / (float(np.median(batch_ns))), 1),
        ours_us_per_joint=_stats_us(ours_ns),
        ours_numpy_path_us_per_joint=_stats_us(numpy_ns),
        theirs_us_per_joint=_stats_us(theirs_ns),
        ours_batched_2_us_per_joint=_stats_us(batched_ns),
        batch_throughput_us_per_row=_stats_us(batch_ns),
        batch_rows=batch_rows,
        max_abs_output_difference=float(np.abs(ours_y - theirs_y).max()),
        compiled_vs_numpy_max_abs_difference=diff,
        points=points,
    )
    return base


# --------------------------------------------------------------------------------------------
# lockstep runs
# --------------------------------------------------------------------------------------------


def bench_lockstep_udp(duration_s: float, out: Path, compiled: bool) -> dict[str, Any]:
    ctrl, ref, settings, cfg = _playback(duration_s, "lockstep")
    out.mkdir(parents=True, exist_ok=True)
    result = run_session(ctrl, ref, settings, cfg, BusChoice(compiled_emulator=compiled), out)
    row = _rtf(result.record, settings)
    row.update(
        step_retries=result.stats.step_retries,
        frames_sent=result.stats.frames_sent,
        frames_received=result.stats.frames_received,
        echoes_dropped=result.stats.echoes_dropped,
        bus_log=str(out / "bus.log"),
        method=(
            f"one {duration_s:g} s run, 1 kHz lockstep, default scenario, circle, ctpd "
            f"(default preset) through host.run.session.run_session: host and a spawned emulator "
            f"(python -m drive_emulator{' --compiled' if compiled else ''}) on a fresh ff11:: "
            f"udp_multicast group and port, bus.log written as in canarm play (the truth "
            f"frames kept off the bus, in the emulator's truth record, as canarm play does); "
            f"rtf = simulated time / wall time of the control loop (RunRecord.wall_time_s: "
            f"emulator start-up, reset and bring-up excluded)"
        ),
    )
    return row


def bench_lockstep_inprocess(duration_s: float, out: Path) -> dict[str, Any]:
    """The in-process figure, measured by ``scripts/bench_inprocess.py`` in a child process.

    Host and emulator in one process means importing both packages, which the host never
    does (it knows the drives only through the bus), so the measurement lives in a script of
    the source tree; without one (an installed package) the figure is reported as null.
    """
    script = Path(__file__).resolve().parents[1] / "scripts" / "bench_inprocess.py"
    if not script.is_file():
        return {"rtf": None, "reason": f"needs the source tree's {script.name}", "method": ""}
    res = subprocess.run(
        [sys.executable, str(script), f"{duration_s:g}", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if res.returncode != 0:
        tail = " | ".join(res.stderr.strip().splitlines()[-2:])
        return {"rtf": None, "reason": f"{script.name} failed: {tail}", "method": ""}
    result: dict[str, Any] = json.loads(res.stdout.strip().splitlines()[-1])
    return result


# --------------------------------------------------------------------------------------------
# real time
# --------------------------------------------------------------------------------------------


def _emulator_overruns(log: Path) -> int | None:
    try:
        text = log.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return None
    found = re.findall(r"overruns (\d+)", text)
    return int(found[-1]) if found else None


_EXPECTED_FAILURES = (CanarmError, OSError, can.CanError)
"""What a measurement that cannot run raises (no emulator, bus failure): reported, not raised."""


def _guarded(fn: Callable[[], dict[str, Any]], method: str | None = None) -> dict[str, Any]:
    try:
        row = fn()
    except _EXPECTED_FAILURES as exc:
        row = {"error": f"{type(exc).__name__}: {exc}"}
    if method is not None:
        row["method"] = method
    return row


def _drain(client: ArmClient, seconds: float) -> None:
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        client.poll(left)


def _round_trips(
    out: Path, mode: str, cmd_id: int, reply: type, n: int, warmup: int
) -> dict[str, Any]:
    """Time RTR request -> reply, one at a time, against a freshly spawned emulator."""
    out.mkdir(parents=True, exist_ok=True)
    local = fresh_local_bus()
    args = [*local.cli_args(), "--scenario", "default", "--mode", mode, "--idle-timeout", "30"]
    cfg = HostConfig()
    nodes = [j.node_id for j in cfg.joints]
    times: list[int] = []
    lost = 0
    clock = time.perf_counter_ns
    with EmulatorProcess(args, out / "emulator.log") as emulator:
        bus = open_bus("udp_multicast", local.group, None, local.port)
        try:
            client = ArmClient(bus, cfg.joints)
            client.wait_present(20.0, process_alive=emulator.alive)
            _drain(client, 0.1)  # start from a quiet queue
            for i in range(warmup + n):
                node = nodes[i % len(nodes)]
                t0 = clock()
                deadline = t0 + 200_000_000  # 0.2 s
                client.send(RemoteRequest(node, cmd_id))
                while True:
                    left = (deadline - clock()) / 1e9
                    if left <= 0:
                        lost += i >= warmup
                        _drain(client, 0.05)  # let a late reply pass before the next request
                        break
                    msg = client.poll(left)
                    if isinstance(msg, reply) and getattr(msg, "node_id", None) == node:
                        if i >= warmup:
                            times.append(clock() - t0)
                        break
        finally:
            bus.shutdown()
    row = _stats_us(times, 1)
    row.update(p50=row["median"], lost=lost, requests=n)
    return row


TIMER_BASELINE_MAX_S = 20.0


def _jitter_stats(jitter_us: Sequence[float] | np.ndarray) -> dict[str, Any]:
    jitter = np.abs(np.asarray(jitter_us, dtype=np.float64))
    return {
        "p50": _num(np.percentile(jitter, 50), 1) if jitter.size else None,
        "p99": _num(np.percentile(jitter, 99), 1) if jitter.size else None,
        "max": _num(jitter.max(), 1) if jitter.size else None,
        "n": int(jitter.size),
    }


def _period_stats(starts: np.ndarray, start: float, period_s: float) -> dict[str, Any]:
    """Jitter and deadline misses of cycle starts, as ``run_loop`` counts them."""
    late = starts - (start + np.arange(starts.size) * period_s)
    misses = int(np.count_nonzero(late > period_s))
    return {
        "period_jitter_us": _jitter_stats((np.diff(starts) - period_s) * 1e6),
        "deadline_misses": misses,
        "deadline_miss_share": _num(misses / starts.size, 6) if starts.size else None,
    }


def bench_timer_baseline(duration_s: float) -> dict[str, Any]:
    """What the machine alone does to a 1 kHz loop: the host's own wait, with no work.

    The real-time run's cycle starts come from ``runner._sleep_until`` (a wait on the bus
    socket, then a short spin). Here the same wait runs on an ``ArmClient`` over a fresh
    udp_multicast group that nobody else uses, so no frame ever comes, and the loop does
    nothing else: the lateness left is the kernel's and the hypervisor's (cyclictest's
    measure, with Python's wake-up path). Same statistics as the run, in the same
    scheduling class, right before it.
    """
    n = max(2, round(duration_s * RATE_HZ))
    period = 1.0 / RATE_HZ
    local = fresh_local_bus()
    bus = open_bus("udp_multicast", local.group, None, local.port)
    try:
        client = ArmClient(bus, HostConfig().joints)
        starts = np.empty(n)
        clock = time.monotonic
        start = clock() + period
        for k in range(n):
            _sleep_until(client, start + k * period)
            starts[k] = clock()
    finally:
        bus.shutdown()
    row = {"duration_s": n / RATE_HZ, **_period_stats(starts, start, period)}
    row["method"] = (
        f"{n} periods of 1 ms: host.run.loop._sleep_until (the real-time loop's wait) on an "
        f"ArmClient over a fresh ff11:: udp_multicast group with no other member, doing "
        f"nothing between waits; cycle starts on time.monotonic, statistics as the run's "
        f"(min(run, {TIMER_BASELINE_MAX_S:g} s) long, measured just before it)"
    )
    return row


def bench_realtime(duration_s: float, sizes: _Sizes, out: Path) -> dict[str, Any]:
    baseline = _guarded(lambda: bench_timer_baseline(min(duration_s, TIMER_BASELINE_MAX_S)))
    ctrl, ref, settings, cfg = _playback(duration_s, "realtime")
    run_dir = out / "realtime"
    run_dir.mkdir(parents=True, exist_ok=True)
    result = run_session(ctrl, ref, settings, cfg, BusChoice(), run_dir)
    rec = result.record
    row: dict[str, Any] = {
        "duration_s": duration_s,
        "repetitions": 1,
        "cycles": rec.cycles,
        "cycles_planned": settings.cycles,
        "partial": rec.partial,
        "stop_reason": rec.stop_reason,
        "period_jitter_us": _jitter_stats(rec.period_jitter_us),
        "deadline_misses": rec.deadline_misses,
        "deadline_miss_share": _num(rec.deadline_misses / rec.cycles, 6) if rec.cycles else None,
        "emulator_overruns": _emulator_overruns(run_dir / "emulator.log"),
        "timer_baseline": baseline,
        "method": (
            f"one {duration_s:g} s real-time run at 1 kHz (RunSettings(mode='realtime')), "
            f"default scenario, circle, ctpd, through run_session with a spawned real-time "
            f"emulator on a fresh ff11:: udp_multicast group, bus.log written as in canarm "
            f"play. Jitter: |start_k - start_(k-1) - 1 ms| of the host's cycle starts "
            f"(RunRecord.period_jitter_us); a deadline miss is a cycle that started more than "
            f"one period after its deadline (RunRecord.deadline_misses), share = misses / "
            f"cycles; emulator_overruns: times the emulator's pacer fell a period behind "
            f"(its exit log line)"
        ),
    }
    lockstep_method = (
        f"after the run: a fresh emulator spawned in lockstep mode (it sends nothing "
        f"unsolicited, so every Get_Encoder_Estimates frame heard is the reply), "
        f"host.drives.client.ArmClient on host.drives.bus.open_bus(udp_multicast, "
        f"fresh ff11:: group and port); "
        f"{sizes.round_trip_warmup} warm-up requests, then {sizes.round_trips} "
        f"Get_Encoder_Estimates RTR frames one at a time, alternating nodes 0 and 1; "
        f"perf_counter_ns from before send() to the reply decoded by ArmClient.poll (the "
        f"host's own echo dropped on the way); a reply later than 0.2 s counts as lost"
    )
    row["round_trip_us"] = _guarded(
        lambda: _round_trips(
            out / "rtt_lockstep",
            "lockstep",
            CMD_GET_ENCODER_ESTIMATES,
            EncoderEstimates,
            sizes.round_trips,
            sizes.round_trip_warmup,
        ),
        lockstep_method,
    )
    row["round_trip_under_load_us"] = _guarded(
        lambda: _round_trips(
            out / "rtt_realtime",
            "realtime",
            CMD_GET_TORQUES,
            GetTorques,
            sizes.round_trips,
            sizes.round_trip_warmup,
        ),
        "as round_trip_us, but against an emulator in real-time mode (pacing its 1 kHz "
        "physics and sending encoder, truth and heartbeat frames meanwhile, which the host "
        "drains while it waits) and with Get_Torques RTR frames: a real-time emulator sends "
        "Get_Encoder_Estimates every 1 ms by itself, so that reply could not be told from "
        "the cyclic frames, and Get_Torques is never sent unasked",
    )
    return row


# --------------------------------------------------------------------------------------------
# bus load
# --------------------------------------------------------------------------------------------

_STEP_ID = sim_arbitration_id(SIM_GLOBAL_NODE, SIM_KIND_STEP)
_DONE_ID = sim_arbitration_id(SIM_GLOBAL_NODE, SIM_KIND_STEP_DONE)


def _logged_frames(path: Path) -> list[tuple[int, bytes, bool, bool, int]]:
    with can.CanutilsLogReader(path) as reader:
        return [
            (m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_remote_frame, m.dlc)
            for m in reader
        ]


def _loop_window(
    frames: list[tuple[int, bytes, bool, bool, int]],
) -> list[tuple[int, bytes, bool, bool, int]]:
    """The control loop's frames: from the first cycle's torque commands (just before the
    first Sim_Step) through the last Sim_Step_Done; start-up and shut-down left out."""
    steps = [i for i, f in enumerate(frames) if f[2] and f[0] == _STEP_ID]
    dones = [i for i, f in enumerate(frames) if f[2] and f[0] == _DONE_ID]
    if not steps or not dones:
        return []
    start = steps[0]
    while start > 0 and _is_torque(frames[start - 1]):
        start -= 1
    return frames[start : dones[-1] + 1]


def _is_torque(f: tuple[int, bytes, bool, bool, int]) -> bool:
    return not f[2] and not f[3] and f[0] & CMD_MASK == CMD_SET_INPUT_TORQUE


def _schedule(
    frames: Iterable[tuple[int, bytes, bool, bool, int]], cycles: int, period_s: float
) -> dict[str, Any]:
    """Bits of a schedule, split into per-cycle frames and the heartbeats (fixed 10 Hz)."""
    cycle_bits = cycle_lo = cycle_hi = 0
    hb_bits = hb_lo = hb_hi = 0
    counts: dict[str, int] = {}
    for ident, data, ext, rtr, dlc in frames:
        bits = frame_bits(ident, data, ext, rtr, dlc)
        lo, hi = frame_bits_bounds(min(dlc, 8), ext, rtr)
        name = _frame_name(ident, ext, rtr)
        counts[name] = counts.get(name, 0) + 1
        if name == "Heartbeat":
            hb_bits, hb_lo, hb_hi = hb_bits + bits, hb_lo + lo, hb_hi + hi
        else:
            cycle_bits, cycle_lo, cycle_hi = cycle_bits + bits, cycle_lo + lo, cycle_hi + hi
    sim_s = cycles * period_s
    per_cycle = {
        "exact": cycle_bits / cycles,
        "nominal": cycle_lo / cycles,
        "worst": cycle_hi / cycles,
    }
    background = {"exact": hb_bits / sim_s, "nominal": hb_lo / sim_s, "worst": hb_hi / sim_s}
    loads: dict[str, Any] = {}
    rates: dict[str, Any] = {}
    for bitrate in BITRATES:
        key = str(bitrate)
        loads[key] = {
            k: _num((per_cycle[k] / period_s + background[k]) / bitrate, 4)
            for k in ("exact", "nominal", "worst")
        }
        rates[key] = {
            k: _num(max_control_rate_hz(per_cycle[k], bitrate, 1.0, background[k]), 1)
            for k in ("exact", "worst")
        }
    return {
        "frames_per_cycle": {k: _num(v / cycles, 3) for k, v in sorted(counts.items())},
        "bits_per_cycle": {k: _num(v, 2) for k, v in per_cycle.items()},
        "heartbeat_bits_per_s": {k: _num(v, 1) for k, v in background.items()},
        "bits_per_s_exact": _num(per_cycle["exact"] / period_s + background["exact"], 0),
        "load": loads,
        "max_control_rate_hz": rates,
    }


def _frame_name(ident: int, ext: bool, rtr: bool) -> str:
    if ext:
        if ident == _STEP_ID:
            return "Sim_Step"
        if ident == _DONE_ID:
            return "Sim_Step_Done"
        if is_sim_id(ident) and ident & CMD_MASK == SIM_KIND_AXIS_TRUTH:
            return "Sim_Axis_Truth"
        return f"extended {ident:#x}"
    cmd = ident & CMD_MASK
    if rtr:
        return f"RTR cmd {cmd:#x}"
    return {
        CMD_SET_INPUT_TORQUE: "Set_Input_Torque",
        CMD_GET_ENCODER_ESTIMATES: "Get_Encoder_Estimates",
        CMD_HEARTBEAT: "Heartbeat",
    }.get(cmd, f"cmd {cmd:#x}")


def bench_bus_load(bus_log: Path, cycles: int, period_s: float) -> dict[str, Any]:
    frames = _loop_window(_logged_frames(bus_log))
    if not frames or cycles <= 0:
        raise CanarmError(f"no control-loop frames in {bus_log}")
    hardware = [f for f in frames if not f[2]]
    return {
        "source": str(bus_log),
        "cycles": cycles,
        "control_rate_hz": _num(1.0 / period_s, 1),
        "frames_counted": len(frames),
        "hardware_schedule": _schedule(hardware, cycles, period_s),
        "simulation_schedule": _schedule(frames, cycles, period_s),
        "method": (
            "every frame of the lockstep udp run's control loop as logged in its bus.log "
            "(from the first cycle's torque commands to the last Sim_Step_Done; start-up and "
            "shut-down left out; retries included, as they were on the bus), each counted "
            "with dbc.wire.frame_bits: exact classic-CAN bits with bit stuffing and the 3-bit "
            "intermission, over the run's actual payloads. 'hardware schedule': standard-id "
            "frames only (2 Set_Input_Torque + 2 Get_Encoder_Estimates a cycle, heartbeats at "
            "10 Hz per axis in simulated time), what real drives would carry; 'simulation "
            "schedule': plus Sim_Step, Sim_Step_Done and 2 Sim_AxisN_Truth a cycle. Load per "
            "simulated second; nominal = the same frames without stuff bits, worst = every "
            "frame at its stuffing bound. max_control_rate_hz: the rate at which the "
            "per-cycle frames plus the (rate-independent) heartbeats fill 100 % of the bus: "
            "the theoretical ceiling (no arbitration gaps, error frames or other traffic)"
        ),
    }


# --------------------------------------------------------------------------------------------
# the whole bench
# --------------------------------------------------------------------------------------------


def _section(
    result: dict[str, Any], key: str, progress: Progress | None, fn: Callable[[], dict[str, Any]]
) -> None:
    if progress is not None:
        progress(key)
    t0 = time.monotonic()
    row = _guarded(fn)
    row["section_wall_s"] = round(time.monotonic() - t0, 2)
    result[key] = row


def run_bench(
    out: Path,
    quick: bool = False,
    realtime_duration_s: float | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Measure everything, write ``out/bench.json`` and return the same dict.

    ``quick``: fewer repetitions, a 2 s lockstep run instead of 10 s, a 3 s real-time run
    instead of 60 s (about 15 s in all instead of about 80 s). ``realtime_duration_s``: the
    real-time run's length, overriding those defaults. ``progress`` is called with each
    section's key as it starts. Run logs (bus.log, emulator.log) go to subdirectories of
    ``out``. A section that cannot run (no emulator, bus failure) holds ``{"error": ...}``.
    """
    if realtime_duration_s is None:
        realtime_duration_s = QUICK_REALTIME_S if quick else REALTIME_S
    if not realtime_duration_s > 0:
        raise ValueError(f"realtime_duration_s must be positive, got {realtime_duration_s}")
    rt_s = realtime_duration_s
    sizes = _QUICK if quick else _FULL
    out.mkdir(parents=True, exist_ok=True)
    # As every run does (run_session): idle CPUs quick to wake, here for the whole bench, so
    # the in-process run and the timer baseline are measured as the runs are.
    with CpuWakeupLatency() as latency:
        result = _run_sections(out, quick, rt_s, sizes, progress)
    result["machine"]["cpu_wakeup_latency"] = latency.status
    (out / BENCH_FILE).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return result


def _run_sections(
    out: Path, quick: bool, rt_s: float, sizes: _Sizes, progress: Progress | None
) -> dict[str, Any]:
    started = time.monotonic()
    result: dict[str, Any] = {
        "schema": SCHEMA,
        "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "quick": quick,
        "machine": machine_info(),
    }
    _section(
        result,
        "controller_step_us",
        progress,
        lambda: bench_controllers(
            sizes.controller_steps, sizes.controller_warmup, sizes.controller_rounds
        ),
    )
    _section(
        result,
        "it2fls_speedup_vs_pyit2fls",
        progress,
        lambda: bench_it2fls(sizes.fls_points, sizes.fls_rounds),
    )
    _section(
        result,
        "lockstep_rtf_udp",
        progress,
        lambda: bench_lockstep_udp(sizes.lockstep_s, out / "lockstep_udp", True),
    )
    _section(
        result,
        "lockstep_rtf_udp_python",
        progress,
        lambda: bench_lockstep_udp(sizes.lockstep_s, out / "lockstep_udp_python", False),
    )
    _section(
        result,
        "lockstep_rtf_inprocess",
        progress,
        lambda: bench_lockstep_inprocess(sizes.lockstep_s, out / "lockstep_inprocess"),
    )
    _section(result, "realtime", progress, lambda: bench_realtime(rt_s, sizes, out))
    udp = result["lockstep_rtf_udp"]

    def bus() -> dict[str, Any]:
        if "error" in udp:
            raise CanarmError(f"the lockstep udp run failed: {udp['error']}")
        return bench_bus_load(Path(udp["bus_log"]), int(udp["cycles"]), 1.0 / RATE_HZ)

    _section(result, "bus_load", progress, bus)
    try:
        result["machine"]["load_average_at_end"] = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        pass
    result["total_wall_s"] = round(time.monotonic() - started, 1)
    return result


# --------------------------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------------------------


def _fmt(v: Any, spec: str = ".1f", unit: str = "") -> str:
    if v is None:
        return "n/a"
    if isinstance(v, int | float):
        return f"{v:{spec}}{unit}"
    return str(v)


def _pct(v: float | None, digits: int = 1) -> str:
    return "n/a" if v is None else f"{v * 100:.{digits}f} %"


def _rates(rate: dict[str, Any], kind: str) -> str:
    return f"{_fmt(rate['1000000'][kind], '.0f')} / {_fmt(rate['500000'][kind], '.0f')} Hz"


def format_table(result: dict[str, Any]) -> str:
    """A plain-text table of a :func:`run_bench` result (for a terminal)."""
    lines: list[str] = []
    m = result.get("machine", {})
    pk = m.get("packages", {})
    lines.append(
        f"canarm bench{' (quick)' if result.get('quick') else ''}: {m.get('cpu_model')}, "
        f"{m.get('cores')} cores, {m.get('python')}, load {m.get('load_average_at_start')}"
    )
    lines.append("  " + ", ".join(f"{k} {v}" for k, v in pk.items() if v))
    lines.append(
        f"  {m.get('platform')}; started {result.get('started_utc')}; "
        f"scheduling {m.get('scheduling', 'unknown')}; CPU wake-up latency "
        f"{m.get('cpu_wakeup_latency') or 'unknown'}"
    )

    def failed(key: str, title: str) -> bool:
        row = result.get(key, {})
        if "error" in row:
            lines.append(f"{title}: FAILED: {row['error']}")
            return True
        return False

    lines.append("")
    title = "Controller step (two joints), us"
    if not failed("controller_step_us", title):
        c = result["controller_step_us"]
        lines.append(f"{title:<40}{'median':>9}{'p99':>9}{'vs ctpd':>9}")
        for name, row in c["controllers"].items():
            label = f"  {name} ({row['preset']})"
            lines.append(
                f"{label:<40}{_fmt(row['median'], '.2f'):>9}{_fmt(row['p99'], '.2f'):>9}"
                f"{_fmt(row['median_vs_ctpd'], '.2f', 'x'):>9}"
            )
        extra = c.get("at2fsmc_numpy_path")
        if extra:
            label = "  at2fsmc, numpy path (compiled=False)"
            lines.append(
                f"{label:<40}{_fmt(extra['median'], '.2f'):>9}{_fmt(extra['p99'], '.2f'):>9}"
                f"{_fmt(extra['median_vs_ctpd'], '.2f', 'x'):>9}"
            )
        lines.append(
            f"  ({c['steps']} steps each after {c['warmup']} warm-up, {c['rounds']} rounds)"
        )

    lines.append("")
    title = "IT2 fuzzy system vs pyit2fls, us/joint"
    if not failed("it2fls_speedup_vs_pyit2fls", title):
        f = result["it2fls_speedup_vs_pyit2fls"]
        if f.get("speedup") is None:
            lines.append(f"{title}: n/a ({f.get('reason')})")
        else:
            ours, theirs = f["ours_us_per_joint"], f["theirs_us_per_joint"]
            lines.append(f"{title:<40}{'median':>9}{'p99':>9}{'speedup':>9}")

            def row(label: str, st: dict[str, Any], ratio: Any = None) -> None:
                lines.append(
                    f"{label:<40}{_fmt(st['median'], '.2f'):>9}{_fmt(st['p99'], '.2f'):>9}"
                    f"{_fmt(ratio, '.1f', 'x') if ratio is not None else '':>9}"
                )

            kind = "compiled" if f.get("compiled", True) else "numpy (numba missing)"
            row(f"  ours, one call per joint ({kind})", ours, f["speedup"])
            if "ours_numpy_path_us_per_joint" in f:
                row(
                    "  ours, numpy path, one call per joint",
                    f["ours_numpy_path_us_per_joint"],
                    f["speedup_numpy_path"],
                )
            row("  ours, both joints in one call, /2", f["ours_batched_2_us_per_joint"])
            if "batch_throughput_us_per_row" in f:
                row(
                    f"  ours, {f['batch_rows']} rows in one call, /row",
                    f["batch_throughput_us_per_row"],
                    f["speedup_batch_throughput"],
                )
            row(f"  pyit2fls {f.get('pyit2fls_version')} IT2TSK (EIASC)", theirs)
            lines.append(
                f"  speedup = median per call vs pyit2fls, {f['points']} points (headline: one "
                f"call per joint; the batch row is throughput); largest output difference "
                f"{f['max_abs_output_difference']:.1e}"
                + (
                    f", compiled vs numpy {f['compiled_vs_numpy_max_abs_difference']:.1e}"
                    if "compiled_vs_numpy_max_abs_difference" in f
                    else ""
                )
            )

    lines.append("")
    lines.append(
        f"{'Lockstep 1 kHz, default/circle/ctpd':<40}{'RTF':>9}{'us/cycle':>10}{'cycles':>8}"
    )
    for key, label in (
        ("lockstep_rtf_udp", "  two processes, udp (as canarm play)"),
        ("lockstep_rtf_udp_python", "  the same, emulator in Python"),
        ("lockstep_rtf_inprocess", "  one process, virtual bus"),
    ):
        row = result.get(key, {})
        if "error" in row:
            lines.append(f"{label}: FAILED: {row['error']}")
        elif row.get("rtf") is None:
            lines.append(f"{label}: n/a ({row.get('reason') or row.get('stop_reason')})")
        else:
            partial = " (PARTIAL)" if row.get("partial") else ""
            lines.append(
                f"{label:<40}{_fmt(row['rtf'], '.2f', 'x'):>9}{_fmt(row['us_per_cycle']):>10}"
                f"{row['cycles']:>8}{partial}"
            )
            floor = row.get("floor")
            if floor and floor.get("complete"):
                parts = (
                    f"bus {floor['virtual_bus_6_frames_us']:.1f} + Chipmunk "
                    f"{floor['chipmunk_8_substeps_us']:.1f} + codec "
                    f"{floor['codec_6_frames_us']:.1f} + controller "
                    f"{floor['controller_step_us']:.1f}"
                )
                lines.append(
                    f"    its floor: {parts} = {floor['sum_us']:.1f} us (RTF "
                    f"{floor['rtf_were_all_else_free']:.1f} were all else free; all else "
                    f"{_fmt(floor.get('all_else_us'))} us)"
                )
            lean = row.get("lean_cycle")
            if lean and lean.get("rtf") is not None:
                same = "the same" if lean.get("same_feedback_as_run") else "NOT the same"
                lines.append(
                    f"    its leanest loop (only the parts above, firmware and physics): RTF "
                    f"{lean['rtf']:.2f}, {lean['us_per_cycle']:.1f} us/cycle; feedback {same} "
                    f"as the run's"
                )

    lines.append("")
    rt = result.get("realtime", {})
    title = f"Real time 1 kHz, {rt.get('duration_s', '?')} s, udp_multicast"
    if not failed("realtime", title):
        j = rt["period_jitter_us"]
        partial = f" (PARTIAL: {rt['stop_reason']})" if rt.get("partial") else ""
        lines.append(f"{title}{partial}")
        lines.append(
            f"  {'period jitter, us':<28}p50 {_fmt(j['p50'])}   p99 {_fmt(j['p99'])}   "
            f"max {_fmt(j['max'])}   ({j['n']} periods)"
        )
        share = rt.get("deadline_miss_share")
        lines.append(
            f"  {'deadline misses':<28}{rt['deadline_misses']} of {rt['cycles']} cycles "
            f"({_fmt(None if share is None else share * 100, '.3f', ' %')}); emulator "
            f"overruns {_fmt(rt.get('emulator_overruns'), 'd')}"
        )
        base = rt.get("timer_baseline", {})
        label = "the wait alone, no work"
        if "error" in base:
            lines.append(f"  {label:<28}FAILED: {base['error']}")
        elif base:
            bj, bshare = base["period_jitter_us"], base["deadline_miss_share"]
            lines.append(
                f"  {label:<28}p50 {_fmt(bj['p50'])}   p99 {_fmt(bj['p99'])}   "
                f"max {_fmt(bj['max'])}   misses "
                f"{_fmt(None if bshare is None else bshare * 100, '.3f', ' %')} "
                f"({bj['n']} periods, {base['duration_s']:g} s)"
            )
        for key, label in (
            ("round_trip_us", "RTR round trip, idle emu"),
            ("round_trip_under_load_us", "RTR round trip, real-time"),
        ):
            r = rt.get(key, {})
            if "error" in r:
                lines.append(f"  {label:<28}FAILED: {r['error']}")
                continue
            lines.append(
                f"  {label:<28}p50 {_fmt(r.get('median'))}   p99 {_fmt(r.get('p99'))}   "
                f"max {_fmt(r.get('max'))}   ({r.get('n')} requests, {r.get('lost')} lost)"
            )

    lines.append("")
    title = "Bus load (exact bits with stuffing, IFS counted)"
    if not failed("bus_load", title):
        bl = result["bus_load"]
        lines.append(f"{title}, from {bl['cycles']} cycles of the lockstep run")
        lines.append(
            f"{'':<24}{'bits/cycle':>12}{'1 Mbit/s':>14}{'500 kbit/s':>14}"
            f"{'fits up to (1M / 500k)':>26}"
        )
        for key, label in (
            ("hardware_schedule", "  hardware schedule"),
            ("simulation_schedule", "  simulation schedule"),
        ):
            s = bl[key]
            bits, ld, rate = s["bits_per_cycle"], s["load"], s["max_control_rate_hz"]
            hi, lo = ld["1000000"], ld["500000"]
            lines.append(
                f"{label:<24}{_fmt(bits['exact']):>12}{_pct(hi['exact']):>14}"
                f"{_pct(lo['exact']):>14}"
                f"{_rates(rate, 'exact'):>26}"
            )
            lines.append(
                f"{'    no stuffing..worst':<24}"
                f"{_fmt(bits['nominal'], '.0f') + '-' + _fmt(bits['worst'], '.0f'):>12}"
                f"{_pct(hi['nominal'], 0) + '-' + _pct(hi['worst'], 0):>14}"
                f"{_pct(lo['nominal'], 0) + '-' + _pct(lo['worst'], 0):>14}"
                f"{'worst ' + _rates(rate, 'worst'):>26}"
            )
        hw = bl["hardware_schedule"]["frames_per_cycle"]
        lines.append("  hardware frames per cycle: " + ", ".join(f"{k} {v}" for k, v in hw.items()))
    lines.append("")
    lines.append(f"total {result.get('total_wall_s')} s; methods in bench.json")
    return "\n".join(lines)
