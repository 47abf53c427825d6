#!/usr/bin/env python3
"""The `tuned` presets: one grid search, the same for every controller, through the bench.

Usage: .venv/bin/python scripts/tune.py [--out runs/tune] [--workers N]

Procedure (the same effort for every controller):
* condition: disturbance case 1 at a2 = 2.285, host model error 0.1, the default drives,
  1 kHz lockstep, the circle, the paper's initial error: deliberately NOT the headline cell of
  `canarm compare` (case 2), so the tuned gains are not fitted to the cell they are judged on;
* a 4 x 4 grid over each controller's two main gains (below), 16 full 10 s runs each;
* selection rule: among the runs that stayed stable, the lowest RMS Cartesian error on the
  8-10 s window whose torque total variation rate is at most TV_BUDGET_NM_S; if no run meets
  the budget, the run with the lowest TV rate.

The grids: the sliding-mode laws (at2fsmc, smc, smc-sat, nns-smc) over the surface slope
Lambda and the linear gain k_v in {5, 10, 20, 40}^2 (at2fsmc with the spec's B_psi = 25, so
psi0 = 0.05); ctpd over omega_n in {10, 20, 40, 80} rad/s (kp = w^2, kd = 2w) x the integral
gain as {0, 0.5, 1, 2} x w^3/8; fpid over factors {0.5, 1, 2, 4}^2 on Table 4's kp and kd.
Writes tune.csv and tune.md to --out and prints the chosen gains.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from host.studies.compare import AMPLITUDES, RunSpec, execute, scenario_toml

TV_BUDGET_NM_S = 5000.0
"""Torque total variation per second allowed on 8-10 s (both joints): an average change of
5 N·m per 1 ms cycle, a few percent of the drives' peak torque per cycle."""

CONDITION = {"case": 1, "amplitude": "a2", "model_error": 0.1}
GAINS = (5.0, 10.0, 20.0, 40.0)
FACTORS = (0.5, 1.0, 2.0, 4.0)
FPID_KP = (195.387, 190.113)
FPID_KD = (897.191, 549.105)


def _pair(a: float, b: float | None = None) -> str:
    return f"{a:g},{a if b is None else b:g}"


def grids() -> dict[str, list[tuple[tuple[str, str], ...]]]:
    sliding = [
        (("lambda_per_s", _pair(lam)), ("kv_per_s", _pair(kv)))
        for lam, kv in itertools.product(GAINS, GAINS)
    ]
    ctpd = [
        (
            ("kp_per_s2", f"{w * w:g}"),
            ("kd_per_s", f"{2 * w:g}"),
            ("ki_per_s3", f"{m * w**3 / 8:g}"),
        )
        for w, m in itertools.product((10.0, 20.0, 40.0, 80.0), (0.0, 0.5, 1.0, 2.0))
    ]
    fpid = [
        (
            ("kp_nm_per_rad", _pair(FPID_KP[0] * a, FPID_KP[1] * a)),
            ("kd_nm_s_per_rad", _pair(FPID_KD[0] * b, FPID_KD[1] * b)),
        )
        for a, b in itertools.product(FACTORS, FACTORS)
    ]
    return {
        "at2fsmc": [(*g, ("b_psi_per_s", "25")) for g in sliding],
        "smc": sliding,
        "smc-sat": sliding,
        "nns-smc": [
            (("lambda_per_s", _pair(lam)), ("kv_per_s", _pair(kv)))
            for lam, kv in itertools.product(GAINS, GAINS)
        ],
        "ctpd": ctpd,
        "fpid": fpid,
    }


def _base_preset(name: str) -> str:
    return "default" if name == "ctpd" else "paper"


def choose(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    ok = [r for r in rows if r.get("status") == "ok" and _num(r.get("rms_cartesian_error_m"))]
    within = [r for r in ok if float(r["torque_tv_rate_nm_s"]) <= TV_BUDGET_NM_S]
    if within:
        return min(within, key=lambda r: float(r["rms_cartesian_error_m"]))
    if ok:
        return min(ok, key=lambda r: float(r["torque_tv_rate_nm_s"]))
    return None


def _num(v: Any) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/tune"))
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--controller", action="append", help="only these (repeatable)")
    args = ap.parse_args()
    out: Path = args.out
    (out / "scenarios").mkdir(parents=True, exist_ok=True)
    case, amp = CONDITION["case"], str(CONDITION["amplitude"])
    (out / "scenarios" / f"case{case}-{amp}.toml").write_text(
        scenario_toml(int(case), AMPLITUDES[amp])
    )
    specs = [
        RunSpec(
            name,
            _base_preset(name),
            int(case),
            amp,
            float(CONDITION["model_error"]),
            kind="tune",
            overrides=g,
        )
        for name, grid in grids().items()
        if not args.controller or name in args.controller
        for g in grid
    ]
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {pool.submit(execute, s, out): s for s in specs}
        for i, fut in enumerate(as_completed(futures), 1):
            spec = futures[fut]
            row = fut.result()
            rows.append(row)
            print(
                f"[{i}/{len(specs)}] {spec.controller} {row['overrides']}: {row['status']} "
                f"rms {row.get('rms_cartesian_error_m')} tv {row.get('torque_tv_rate_nm_s')}",
                flush=True,
            )
    cols = [
        "controller",
        "overrides",
        "status",
        "rms_cartesian_error_m",
        "max_cartesian_error_m",
        "torque_tv_rate_nm_s",
        "hf_torque_power_fraction",
        "stop_reason",
    ]
    with open(out / "tune.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(sorted(rows, key=lambda r: (r["controller"], r["overrides"])))
    lines = [
        f"# Tuning: case {case}, {amp}, model error {CONDITION['model_error']}, "
        f"TV budget {TV_BUDGET_NM_S:g} N·m/s",
        "",
        "| controller | chosen gains | RMS e_x (mm) | max e_x (mm) | TV rate (N·m/s) | met budget |",
        "|---|---|---|---|---|---|",
    ]
    for name in grids():
        mine = [r for r in rows if r["controller"] == name]
        if not mine:
            continue
        best = choose(mine)
        if best is None:
            lines.append(f"| {name} | none stable | – | – | – | – |")
            continue
        met = float(best["torque_tv_rate_nm_s"]) <= TV_BUDGET_NM_S
        lines.append(
            f"| {name} | {best['overrides']} | {float(best['rms_cartesian_error_m']) * 1e3:.3f} | "
            f"{float(best['max_cartesian_error_m']) * 1e3:.3f} | {float(best['torque_tv_rate_nm_s']):.0f} | {met} |"
        )
    (out / "tune.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
