"""Our interval type-2 fuzzy system against pyit2fls, on the same sets, rules and inputs."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from host.studies.bench.common import (
    K_MU,
    num,
    stats_us,
)
from host.studies.bench.machine import versions

__all__ = ["bench_it2fls"]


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
    base["pyit2fls_version"] = getattr(p, "__version__", None) or versions().get("pyit2fls")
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
        speedup=num(med_theirs / float(np.median(ours_ns)), 2),
        speedup_numpy_path=num(med_theirs / float(np.median(numpy_ns)), 2),
        speedup_batch_throughput=num(med_theirs / (float(np.median(batch_ns))), 1),
        ours_us_per_joint=stats_us(ours_ns),
        ours_numpy_path_us_per_joint=stats_us(numpy_ns),
        theirs_us_per_joint=stats_us(theirs_ns),
        ours_batched_2_us_per_joint=stats_us(batched_ns),
        batch_throughput_us_per_row=stats_us(batch_ns),
        batch_rows=batch_rows,
        max_abs_output_difference=float(np.abs(ours_y - theirs_y).max()),
        compiled_vs_numpy_max_abs_difference=diff,
        points=points,
    )
    return base
