"""Tests of the IT2 fuzzy system: sets, rule base, type reducers, the batched system, pyit2fls."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

from host.controllers.fuzzy import (
    IT2FLS,
    PAPER_LABEL_VALUES,
    PAPER_LABELS,
    PAPER_RULE_TABLE,
    REDUCERS,
    InputPartition,
    IT2Set,
    TrapezoidMF,
    blurred_triangle_sets,
    eiasc,
    ekm,
    exhaustive,
    km,
    nie_tan,
    paper_fls,
    paper_rule_base,
)

INF = math.inf
K_MU = 5.0
Reducer = Callable[[Any, Any, Any], tuple[float, float, int, int]]
ITERATIVE: dict[str, Reducer] = {"km": km, "ekm": ekm, "eiasc": eiasc}
SCALAR: dict[str, Reducer] = {**ITERATIVE, "exhaustive": exhaustive}


def paper_q() -> np.ndarray:
    """The AT2FSMC's initial consequents q(0) = k_mu * v(label)."""
    return K_MU * paper_rule_base()[1]


def grid(n: int, lim: float = 1.0) -> np.ndarray:
    """(n*n, 2) points of [-lim, lim]^2, symmetric about 0 (n odd includes 0)."""
    g = np.linspace(-lim, lim, n)
    return np.array(list(itertools.product(g, g)))


# --------------------------------------------------------------------------------------------
# Membership functions and sets
# --------------------------------------------------------------------------------------------


def test_trapezoid_values() -> None:
    mf = TrapezoidMF(0.0, 1.0, 2.0, 4.0)
    x = np.array([-1.0, 0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_allclose(mf(x), [0, 0, 0.5, 1, 1, 1, 0.5, 0, 0], atol=1e-15)
    half = TrapezoidMF(0.0, 1.0, 2.0, 4.0, height=0.5)
    np.testing.assert_allclose(half(x), 0.5 * mf(x), atol=1e-15)
    assert mf(np.zeros((3, 4))).shape == (3, 4)
    assert float(mf(1.5)) == 1.0


def test_vertical_edges_are_closed_on_the_inside() -> None:
    box = TrapezoidMF(0.0, 0.0, 1.0, 1.0)
    x = np.array([-1e-12, 0.0, 0.5, 1.0, 1.0 + 1e-12])
    np.testing.assert_array_equal(box(x), [0, 1, 1, 1, 0])
    spike = TrapezoidMF.triangle(0.3, 0.0, height=0.7)
    np.testing.assert_array_equal(spike(np.array([0.2, 0.3, 0.4])), [0, 0.7, 0])


def test_shoulders_continue_to_infinity() -> None:
    nb = TrapezoidMF(-INF, -INF, -1.0, -0.4)
    x = np.array([-1e6, -2.5, -1.0, -0.7, -0.4, 0.0])
    np.testing.assert_allclose(nb(x), [1, 1, 1, 0.5, 0, 0], atol=1e-15)
    pb = TrapezoidMF(0.4, 1.0, INF, INF)
    np.testing.assert_allclose(pb(-x), nb(x), atol=1e-15)
    everywhere = TrapezoidMF(-INF, -INF, INF, INF, 0.25)
    np.testing.assert_array_equal(everywhere(x), 0.25)


@pytest.mark.parametrize(
    "params",
    [
        (1.0, 0.0, 2.0, 3.0),  # a > b
        (0.0, 1.0, 0.5, 3.0),  # b > c
        (0.0, 1.0, 2.0, math.nan),
        (-INF, 0.0, 1.0, 2.0),  # an infinite edge must be a shoulder
        (0.0, 1.0, 2.0, INF),
        (-INF, -INF, -INF, 0.0),  # no finite core
        (0.0, 0.0, 1.0, 1.0, 1.5),  # height > 1
        (0.0, 0.0, 1.0, 1.0, -0.1),
    ],
)
def test_trapezoid_rejects_bad_parameters(params: tuple[float, ...]) -> None:
    with pytest.raises(ValueError):
        TrapezoidMF(*params)


def test_triangle_rejects_negative_width() -> None:
    with pytest.raises(ValueError):
        TrapezoidMF.triangle(0.0, -0.1)


def test_it2set_checks_lower_below_upper_exactly() -> None:
    upper = TrapezoidMF.triangle(0.0, 0.5)  # 0.8 at x = -0.1
    IT2Set("ok", upper, TrapezoidMF.triangle(0.0, 0.3))
    IT2Set("touching step", upper, TrapezoidMF(-0.1, -0.1, 0.1, 0.1, 0.8))
    with pytest.raises(ValueError):  # only the top of the vertical edge pokes out
        IT2Set("step", upper, TrapezoidMF(-0.1, -0.1, 0.1, 0.1, 0.81))
    with pytest.raises(ValueError):  # wider lower MF: fails on the open pieces only
        IT2Set("wide", upper, TrapezoidMF.triangle(0.0, 0.6))
    with pytest.raises(ValueError):
        IT2Set("shifted", upper, TrapezoidMF.triangle(0.01, 0.3))
    with pytest.raises(ValueError):  # a shoulder that outlives its upper MF
        IT2Set("tail", TrapezoidMF(-2.0, -1.0, 0.0, 0.5), TrapezoidMF(-INF, -INF, 0.0, 0.5))


def test_blurred_triangle_sets_default_parameters() -> None:
    sets = blurred_triangle_sets()
    assert [s.name for s in sets] == list(PAPER_LABELS)
    nb, ns, ze, ps, pb = sets
    assert nb.upper == TrapezoidMF(-INF, -INF, -1.0, -1.0 + 0.6)
    assert nb.lower == TrapezoidMF(-INF, -INF, -1.0, -1.0 + 0.4)
    assert pb.upper == TrapezoidMF(1.0 - 0.6, 1.0, INF, INF)
    assert pb.lower == TrapezoidMF(1.0 - 0.4, 1.0, INF, INF)
    assert ze.upper == TrapezoidMF.triangle(0.0, 0.6)
    assert ze.lower == TrapezoidMF.triangle(0.0, 0.4)
    assert ns.upper == TrapezoidMF.triangle(-0.5, 0.6) and ps.lower == TrapezoidMF.triangle(
        0.5, 0.4
    )
    low = blurred_triangle_sets(lower_height=0.7)
    assert all(s.lower.height == 0.7 and s.upper.height == 1.0 for s in low)
    t1 = blurred_triangle_sets(blur=0.0)
    assert all(s.upper == s.lower for s in t1)
    assert t1[2].upper == TrapezoidMF.triangle(0.0, 0.5)
    no_shoulders = blurred_triangle_sets(shoulders=False)
    assert no_shoulders[0].upper == TrapezoidMF.triangle(-1.0, 0.6)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"blur": 1.0},
        {"blur": -0.1},
        {"half_width": 0.0},
        {"lower_height": 1.2},
        {"centres": (0.0, 0.0, 1.0), "names": ("a", "b", "c")},
        {"centres": (0.0, 1.0), "names": ("a",)},
        {"centres": (0.0, 1.0), "names": ("a", "a")},
    ],
)
def test_blurred_triangle_sets_rejects_bad_arguments(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        blurred_triangle_sets(**kwargs)


def test_partition_memberships_match_the_sets() -> None:
    sets = blurred_triangle_sets(lower_height=0.8)
    part = InputPartition(sets)
    x = np.linspace(-1.5, 1.5, 61)
    lo, hi = part.memberships(x)
    assert lo.shape == hi.shape == (61, 5)
    for i, s in enumerate(sets):
        np.testing.assert_array_equal(lo[:, i], s.lower(x))
        np.testing.assert_array_equal(hi[:, i], s.upper(x))
    assert np.all(lo <= hi)
    assert part.index("ZE") == 2 and len(part) == 5
    with pytest.raises(ValueError):
        part.memberships(np.zeros((2, 2)))


def test_default_lower_firing_sum_is_positive_on_the_square() -> None:
    # Per input the lower memberships sum to >= 0.75 on [-1, 1] (minimum 2 * (1 - 0.25/0.4)
    # half-way between centres); the rule base is the full 5 x 5 grid with the product
    # t-norm, so sum_j f_lo = (sum mu_s)(sum mu_sdot) >= 0.5625, attained at (±0.25, ±0.75).
    fls = paper_fls()
    x = grid(201)
    f_lo, f_hi = fls.firing(x)
    total = f_lo.sum(axis=1)
    assert total.min() >= 0.5625 - 1e-12
    mids = np.array([[0.25, 0.75], [-0.75, 0.25], [0.25, -0.25]])
    np.testing.assert_allclose(fls.firing(mids)[0].sum(axis=1), 0.5625, atol=1e-12)
    assert np.all(f_lo <= f_hi)


# --------------------------------------------------------------------------------------------
# Rule base
# --------------------------------------------------------------------------------------------


def test_paper_rule_table_is_table_1() -> None:
    assert PAPER_RULE_TABLE == (
        ("ZE", "PB", "PB", "PB", "PB"),
        ("NS", "ZE", "PS", "PS", "PB"),
        ("NB", "NS", "ZE", "PS", "PB"),
        ("NB", "NS", "NS", "ZE", "PS"),
        ("NB", "NB", "NB", "NB", "ZE"),
    )


def test_paper_rule_base_order() -> None:
    ante, vals = paper_rule_base()
    assert ante.shape == (25, 2) and vals.shape == (25,)
    assert np.issubdtype(ante.dtype, np.integer)
    value = dict(zip(PAPER_LABELS, PAPER_LABEL_VALUES, strict=True))
    for j in range(25):
        i_s, i_sdot = ante[j]
        assert (i_s, i_sdot) == (j % 5, j // 5)  # j = 5 * i_sdot + i_s
        assert vals[j] == value[PAPER_RULE_TABLE[4 - i_sdot][i_s]]
    # Two spot checks against the printed table: (sdot PB, s NB) = ZE, (sdot NS, s PB) = PS.
    assert vals[5 * 4 + 0] == 0.0 and vals[5 * 1 + 4] == 0.5


def test_table_1_is_odd_symmetric() -> None:
    value = dict(zip(PAPER_LABELS, PAPER_LABEL_VALUES, strict=True))
    for r, c in itertools.product(range(5), range(5)):
        assert value[PAPER_RULE_TABLE[4 - r][4 - c]] == -value[PAPER_RULE_TABLE[r][c]]
    ante, vals = paper_rule_base()
    np.testing.assert_array_equal(ante[::-1], 4 - ante)  # rule 24 - j has the negated labels
    np.testing.assert_array_equal(vals[::-1], -vals)


# --------------------------------------------------------------------------------------------
# Scalar type reducers
# --------------------------------------------------------------------------------------------


def random_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random sorted consequents (often tied) and firing intervals (often zero)."""
    n = int(rng.integers(2, 31))
    kind = rng.integers(5)
    if kind == 0:
        y = 3.0 * rng.normal(size=n)
    elif kind == 1:
        y = rng.integers(-3, 4, size=n).astype(float)  # many ties
    elif kind == 2:
        y = np.full(n, rng.normal())  # all equal
    else:
        y = np.round(rng.normal(size=n), 1)
    y.sort()
    f_hi = rng.random(n)
    f_hi[rng.random(n) < 0.25] = 0.0
    f_lo = f_hi * rng.random(n)
    f_lo[rng.random(n) < 0.3] = 0.0
    u = rng.random()
    if u < 0.05:
        f_lo[:] = 0.0  # no lower firing at all
    elif u < 0.1:
        f_lo = f_hi.copy()  # type-1
    if f_hi.sum() == 0.0:
        f_hi[rng.integers(n)] = 0.5
    return y, f_lo, f_hi


def value_at(y: np.ndarray, f_lo: np.ndarray, f_hi: np.ndarray, k: int, left: bool) -> float:
    """The spec's weighted mean for switch point k (1-based count of leading rules)."""
    head = np.arange(y.size) < k
    w = np.where(head, f_hi, f_lo) if left else np.where(head, f_lo, f_hi)
    return float(np.dot(y, w) / w.sum())


def test_reducers_agree_with_the_exhaustive_search() -> None:
    rng = np.random.default_rng(20230611)
    for _ in range(3000):
        y, f_lo, f_hi = random_case(rng)
        ref_l, ref_r, _, _ = exhaustive(y, f_lo, f_hi)
        for name, reducer in ITERATIVE.items():
            y_l, y_r, L, R = reducer(y, f_lo, f_hi)
            assert abs(y_l - ref_l) <= 1e-12, (name, y, f_lo, f_hi)
            assert abs(y_r - ref_r) <= 1e-12, (name, y, f_lo, f_hi)
            # the reported switch points reproduce the values (the convention holds)
            assert abs(value_at(y, f_lo, f_hi, L, left=True) - y_l) <= 1e-12, name
            assert abs(value_at(y, f_lo, f_hi, R, left=False) - y_r) <= 1e-12, name
        assert abs(nie_tan(y, f_lo, f_hi) - value_at(y, f_lo + f_hi, f_lo + f_hi, 0, True)) < 1e-12


def test_switch_points_agree_when_the_optimum_is_unique() -> None:
    # Distinct consequents and f_lo < f_hi: the minimiser is unique, so KM's fixed point,
    # EKM's, EIASC's first stop and the exhaustive argmin must all name the same L and R.
    rng = np.random.default_rng(7)
    for _ in range(1000):
        n = int(rng.integers(2, 31))
        y = np.sort(rng.normal(size=n))
        f_hi = 0.05 + rng.random(n)
        f_lo = f_hi * (0.05 + 0.9 * rng.random(n))
        ref = exhaustive(y, f_lo, f_hi)
        for reducer in ITERATIVE.values():
            assert reducer(y, f_lo, f_hi)[2:] == ref[2:]
        assert 1 <= ref[2] <= n - 1 and 1 <= ref[3] <= n - 1


def test_exhaustive_is_the_true_extremum_over_the_box() -> None:
    # y_l = min and y_r = max of sum(y f) / sum(f) over f in [f_lo, f_hi]: attained at a
    # vertex of the box, so try all 2^N of them.
    rng = np.random.default_rng(11)
    for _ in range(300):
        y, f_lo, f_hi = random_case(rng)
        n = y.size
        if n > 10:
            continue
        pick = np.array(list(itertools.product((False, True), repeat=n)))
        w = np.where(pick, f_hi, f_lo)
        den = w.sum(axis=1)
        vals = (w @ y)[den > 0] / den[den > 0]
        y_l, y_r, _, _ = exhaustive(y, f_lo, f_hi)
        assert abs(y_l - vals.min()) <= 1e-12
        assert abs(y_r - vals.max()) <= 1e-12


@pytest.mark.parametrize("name", sorted(SCALAR))
def test_reducer_edge_cases(name: str) -> None:
    reducer = SCALAR[name]
    assert reducer([0.7], [0.2], [0.5]) == (0.7, 0.7, 1, 0)  # N = 1
    assert reducer([0.7], [0.0], [0.0]) == (0.0, 0.0, 0, 0)  # nothing fires
    assert reducer([-1.0, 2.0], [0.0, 0.0], [0.0, 0.0]) == (0.0, 0.0, 0, 0)
    # all consequents equal
    y_l, y_r, _, _ = reducer(np.full(6, 1.5), np.full(6, 0.1), np.full(6, 0.9))
    assert abs(y_l - 1.5) < 1e-15 and abs(y_r - 1.5) < 1e-15
    # no lower firing and a single firing rule (rule 3 of 5): its consequent, and the
    # switch points still put that rule on f_hi in both sums
    y = np.array([-2.0, -1.0, 0.5, 1.0, 3.0])
    zero = np.zeros(5)
    one = np.array([0.0, 0.0, 0.4, 0.0, 0.0])
    assert reducer(y, zero, one) == (0.5, 0.5, 3, 2)
    # no lower firing, two firing rules: y_l and y_r are their consequents
    two = np.array([0.3, 0.0, 0.0, 0.2, 0.0])
    y_l, y_r, L, R = reducer(y, zero, two)
    assert (y_l, y_r) == (-2.0, 1.0)
    assert value_at(y, zero, two, L, True) == -2.0 and value_at(y, zero, two, R, False) == 1.0
    # type-1 (f_lo == f_hi): both ends are the weighted mean
    f = np.array([0.1, 0.5, 0.2, 0.7, 0.3])
    y_l, y_r, _, _ = reducer(y, f, f)
    assert abs(y_l - np.dot(y, f) / f.sum()) < 1e-15 and abs(y_r - y_l) < 1e-15
    # ties in consequents with zero-firing rules in between
    yt = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 2.0])
    fl = np.array([0.2, 0.0, 0.0, 0.3, 0.0, 0.1])
    fh = np.array([0.6, 0.0, 0.5, 0.3, 0.0, 0.4])
    ref = exhaustive(yt, fl, fh)
    got = reducer(yt, fl, fh)
    assert abs(got[0] - ref[0]) < 1e-15 and abs(got[1] - ref[1]) < 1e-15


def test_spec_ekm_counterexample() -> None:
    # Spec section 12: exact y_r = 2.0833 (= 25/12, rules 1..3 on f_lo); pyit2fls 0.9.0's
    # EKM_algorithm returns 2.0526 (= 39/19, rule 3 left on f_hi).
    y = np.array([0.0, 1.0, 2.0, 3.0])
    f_lo = np.array([0.2, 0.1, 0.3, 0.1])
    f_hi = np.array([0.9, 0.5, 1.0, 0.6])
    for reducer in SCALAR.values():
        y_l, y_r, L, R = reducer(y, f_lo, f_hi)
        assert abs(y_r - 25.0 / 12.0) < 1e-15 and R == 3
        assert abs(y_l - 5.0 / 7.0) < 1e-15 and L == 1
    assert abs(value_at(y, f_lo, f_hi, 2, left=False) - 39.0 / 19.0) < 1e-15


def test_ekm_starts_where_matlab_rounds() -> None:
    # N = 6: round(6 / 2.4) = round(2.5) is 3 in MATLAB (EKM's source) but 2 in Python.
    from host.controllers.fuzzy.reducers import _round_half_up

    assert _round_half_up(6 / 2.4) == 3 and round(6 / 2.4) == 2
    assert _round_half_up(25 / 2.4) == 10 and _round_half_up(25 / 1.7) == 15


def test_scalar_reducers_validate_their_input() -> None:
    for reducer in SCALAR.values():
        with pytest.raises(ValueError, match="sorted"):
            reducer([1.0, 0.0], [0.1, 0.1], [0.2, 0.2])
        with pytest.raises(ValueError):
            reducer([0.0, 1.0], [0.3, 0.1], [0.2, 0.2])  # f_lo > f_hi
        with pytest.raises(ValueError):
            reducer([0.0, 1.0], [-0.1, 0.1], [0.2, 0.2])
        with pytest.raises(ValueError):
            reducer([0.0, 1.0], [0.1], [0.2, 0.2])
        with pytest.raises(ValueError):
            reducer([], [], [])
        with pytest.raises(ValueError):
            reducer([0.0, math.nan], [0.1, 0.1], [0.2, 0.2])


def test_nie_tan_scalar() -> None:
    y = [2.0, -1.0, 0.5]  # need not be sorted
    f_lo, f_hi = [0.1, 0.2, 0.0], [0.3, 0.4, 0.5]
    assert abs(nie_tan(y, f_lo, f_hi) - (2 * 0.4 - 0.6 + 0.25) / 1.5) < 1e-15
    assert nie_tan(y, [0, 0, 0], [0, 0, 0]) == 0.0


# --------------------------------------------------------------------------------------------
# The batched system
# --------------------------------------------------------------------------------------------


def sorted_row(q: np.ndarray, f_lo: np.ndarray, f_hi: np.ndarray) -> tuple[np.ndarray, ...]:
    order = np.argsort(q, kind="stable")
    return q[order], f_lo[order], f_hi[order]


@pytest.mark.parametrize("reducer", ["eiasc", "km", "ekm", "exhaustive"])
def test_batched_reducers_equal_the_scalar_ones(reducer: str) -> None:
    rng = np.random.default_rng(3)
    fls = paper_fls(reducer)
    scalar = SCALAR[reducer]
    for trial in range(40):
        b = int(rng.integers(1, 9))
        x = rng.uniform(-1.3, 1.3, size=(b, 2))
        q = rng.normal(scale=4.0, size=(b, 25))
        if trial % 2:
            q = np.round(q)  # ties
        out = fls.evaluate(x, q, side_bases=True)
        f_lo, f_hi = fls.firing(x)
        for r in range(b):
            y_l, y_r, _, _ = scalar(*sorted_row(q[r], f_lo[r], f_hi[r]))
            assert abs(out.y_l[r] - y_l) <= 1e-12
            assert abs(out.y_r[r] - y_r) <= 1e-12
        np.testing.assert_allclose(out.y, 0.5 * (out.y_l + out.y_r), rtol=0, atol=1e-15)


def test_batched_nie_tan_equals_the_closed_form() -> None:
    rng = np.random.default_rng(4)
    fls = paper_fls("nie-tan")
    x = rng.uniform(-1, 1, size=(6, 2))
    q = rng.normal(size=(6, 25))
    out = fls.evaluate(x, q)
    f_lo, f_hi = fls.firing(x)
    for r in range(6):
        assert abs(out.y[r] - nie_tan(q[r], f_lo[r], f_hi[r])) <= 1e-12
    np.testing.assert_array_equal(out.y_l, out.y)
    np.testing.assert_array_equal(out.y_r, out.y)
    # its basis is linear in q: it does not depend on q at all
    np.testing.assert_array_equal(fls.evaluate(x, -3.0 * q).basis, out.basis)


@pytest.mark.parametrize("reducer", REDUCERS)
def test_output_is_basis_times_consequents(reducer: str) -> None:
    rng = np.random.default_rng(5)
    fls = paper_fls(reducer)
    for _ in range(30):
        x = rng.uniform(-1.2, 1.2, size=(4, 2))
        q = rng.normal(scale=3.0, size=(4, 25))
        out = fls.evaluate(x, q, side_bases=True)
        assert out.basis_l is not None and out.basis_r is not None
        np.testing.assert_allclose((out.basis * q).sum(axis=1), out.y, rtol=0, atol=1e-12)
        np.testing.assert_allclose((out.basis_l * q).sum(axis=1), out.y_l, rtol=0, atol=1e-12)
        np.testing.assert_allclose((out.basis_r * q).sum(axis=1), out.y_r, rtol=0, atol=1e-12)
        np.testing.assert_allclose(out.basis.sum(axis=1), 1.0, rtol=0, atol=1e-12)
        assert out.basis.min() >= 0.0
        np.testing.assert_allclose(out.basis, 0.5 * (out.basis_l + out.basis_r), atol=1e-15)
        plain = fls.evaluate(x, q)
        assert plain.basis_l is None and plain.basis_r is None
        np.testing.assert_array_equal(plain.basis, out.basis)
        np.testing.assert_array_equal(plain.y, out.y)


def test_basis_is_the_spec_switch_point_form() -> None:
    # [CORR-7]: xi_l,n = f_hi,n / D_l for sorted n <= L, else f_lo,n / D_l; xi_r,n = f_lo,n /
    # D_r for n <= R, else f_hi,n / D_r; xi = (xi_l + xi_r) / 2, back in the rule order.
    rng = np.random.default_rng(6)
    fls = paper_fls()
    x = rng.uniform(-1, 1, size=(50, 2))
    q = rng.normal(size=(50, 25))  # distinct values: unique switch points
    out = fls.evaluate(x, q)
    f_lo, f_hi = fls.firing(x)
    for r in range(50):
        order = np.argsort(q[r])
        ys, fl, fh = q[r][order], f_lo[r][order], f_hi[r][order]
        _, _, L, R = eiasc(ys, fl, fh)
        head_l, head_r = np.arange(25) < L, np.arange(25) < R
        wl = np.where(head_l, fh, fl)
        wr = np.where(head_r, fl, fh)
        xi_sorted = 0.5 * (wl / wl.sum() + wr / wr.sum())
        xi = np.empty(25)
        xi[order] = xi_sorted
        np.testing.assert_allclose(out.basis[r], xi, rtol=0, atol=1e-15)


def test_interval_consequents() -> None:
    rng = np.random.default_rng(8)
    fls = paper_fls()
    x = rng.uniform(-1, 1, size=(5, 2))
    c_mid = rng.normal(size=(5, 25))
    spread = rng.random((5, 25))
    c_l, c_r = c_mid - spread, c_mid + spread
    out = fls.evaluate_interval(x, c_l, c_r)
    f_lo, f_hi = fls.firing(x)
    assert out.basis_l is not None and out.basis_r is not None
    for r in range(5):
        y_l = eiasc(*sorted_row(c_l[r], f_lo[r], f_hi[r]))[0]
        y_r = eiasc(*sorted_row(c_r[r], f_lo[r], f_hi[r]))[1]
        assert abs(out.y_l[r] - y_l) <= 1e-12 and abs(out.y_r[r] - y_r) <= 1e-12
    np.testing.assert_allclose((out.basis_l * c_l).sum(axis=1), out.y_l, atol=1e-12)
    np.testing.assert_allclose((out.basis_r * c_r).sum(axis=1), out.y_r, atol=1e-12)
    assert np.all(out.y_l <= out.y_r)
    crisp = fls.evaluate(x, c_mid)
    same = fls.evaluate_interval(x, c_mid, c_mid)
    np.testing.assert_allclose(same.y, crisp.y, rtol=0, atol=1e-15)
    np.testing.assert_allclose(same.basis, crisp.basis, rtol=0, atol=1e-15)
    with pytest.raises(ValueError):
        fls.evaluate_interval(x, c_r, c_l)
    nt = paper_fls("nie-tan").evaluate_interval(x, c_l, c_r)
    np.testing.assert_allclose(nt.y, paper_fls("nie-tan").evaluate(x, c_mid).y, atol=1e-15)


def test_shared_consequents_equal_per_row_ones() -> None:
    fls = paper_fls()
    x = grid(7)
    q = paper_q()
    a = fls.evaluate(x, q)
    b = fls.evaluate(x, np.tile(q, (x.shape[0], 1)))
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.basis, b.basis)


def test_firing_is_the_product_of_memberships() -> None:
    sets = blurred_triangle_sets(lower_height=0.9)
    part = InputPartition(sets)
    ante, _ = paper_rule_base()
    fls = IT2FLS((part, part), ante)
    x = np.random.default_rng(9).uniform(-1.2, 1.2, size=(20, 2))
    f_lo, f_hi = fls.firing(x)
    lo1, hi1 = part.memberships(x[:, 0])
    lo2, hi2 = part.memberships(x[:, 1])
    np.testing.assert_array_equal(f_lo, lo1[:, ante[:, 0]] * lo2[:, ante[:, 1]])
    np.testing.assert_array_equal(f_hi, hi1[:, ante[:, 0]] * hi2[:, ante[:, 1]])


def test_three_inputs_and_sparse_rules() -> None:
    parts = [InputPartition(blurred_triangle_sets((-1.0, 0.0, 1.0), ("N", "Z", "P")))] * 3
    ante = np.array([[0, 1, 2], [2, 2, 0], [1, 0, 1], [1, 1, 1]])
    fls = IT2FLS(parts, ante, reducer="eiasc")
    x = np.array([[0.1, -0.3, 0.7], [-0.5, 0.5, 0.0]])
    q = np.array([1.0, -2.0, 0.5, 3.0])
    out = fls.evaluate(x, q)
    f_lo, f_hi = fls.firing(x)
    for r in range(2):
        ref = exhaustive(*sorted_row(q, f_lo[r], f_hi[r]))
        assert abs(out.y_l[r] - ref[0]) < 1e-12 and abs(out.y_r[r] - ref[1]) < 1e-12


@pytest.mark.parametrize("reducer", REDUCERS)
def test_rows_without_lower_firing_and_without_any_firing(reducer: str) -> None:
    # lower_height = 0: no lower firing anywhere, so every candidate denominator of the
    # fast path can vanish; no shoulders and x far out: nothing fires.
    part = InputPartition(blurred_triangle_sets(lower_height=0.0, shoulders=False))
    ante, vals = paper_rule_base()
    fls = IT2FLS((part, part), ante, reducer=reducer)
    x = np.array([[0.3, -0.2], [5.0, 0.0], [-0.9, 0.45], [1.0, 1.0]])
    q = np.random.default_rng(10).normal(size=25)
    out = fls.evaluate(x, q, side_bases=True)
    f_lo, f_hi = fls.firing(x)
    assert f_lo.sum() == 0.0 and f_hi[1].sum() == 0.0
    for r in (0, 2, 3):
        ref = exhaustive(*sorted_row(q, f_lo[r], f_hi[r]))
        if reducer == "nie-tan":
            assert abs(out.y[r] - nie_tan(q, f_lo[r], f_hi[r])) < 1e-12
        else:
            assert abs(out.y_l[r] - ref[0]) < 1e-12 and abs(out.y_r[r] - ref[1]) < 1e-12
        assert abs(out.basis[r].sum() - 1.0) < 1e-12
        assert abs((out.basis[r] * q).sum() - out.y[r]) < 1e-12
    assert out.y[1] == out.y_l[1] == out.y_r[1] == 0.0
    np.testing.assert_array_equal(out.basis[1], 0.0)


def test_single_rule_system() -> None:
    part = InputPartition(blurred_triangle_sets((-1.0, 1.0), ("N", "P")))
    fls = IT2FLS((part,), np.array([[1]]))
    out = fls.evaluate(np.array([[0.5], [-3.0]]), np.array([2.0]))
    np.testing.assert_array_equal(out.y, [2.0, 0.0])
    np.testing.assert_array_equal(out.basis, [[1.0], [0.0]])


def test_non_finite_input_raises() -> None:
    fls = paper_fls()
    with pytest.raises(ValueError, match="non-finite"):
        fls.evaluate(np.array([[0.1, math.nan]]), paper_q())
    with pytest.raises(ValueError, match="non-finite"):
        paper_fls("nie-tan").evaluate(np.array([[math.nan, 0.0]]), paper_q())


def test_bad_arguments() -> None:
    part = InputPartition(blurred_triangle_sets())
    ante, _ = paper_rule_base()
    with pytest.raises(ValueError, match="reducer"):
        IT2FLS((part, part), ante, reducer="wm")
    with pytest.raises(ValueError):
        IT2FLS((part, part), ante + 1)
    with pytest.raises(ValueError):
        IT2FLS((part, part), ante.astype(float))
    with pytest.raises(ValueError):
        IT2FLS((part,), ante)
    fls = IT2FLS((part, part), ante)
    with pytest.raises(ValueError):
        fls.evaluate(np.zeros(2), paper_q())
    with pytest.raises(ValueError):
        fls.evaluate(np.zeros((2, 3)), paper_q())
    with pytest.raises(ValueError):
        fls.evaluate(np.zeros((2, 2)), np.zeros(24))
    with pytest.raises(ValueError):
        fls.evaluate(np.zeros((2, 2)), np.zeros((3, 25)))


# --------------------------------------------------------------------------------------------
# The compiled fast path (host.controllers.fuzzy.kernel) against the numpy path, the reference
# --------------------------------------------------------------------------------------------


def fast_and_reference(
    reducer: str = "eiasc", parts: tuple[InputPartition, ...] | None = None, **kw: Any
) -> tuple[IT2FLS, IT2FLS]:
    if parts is None:
        fast, ref = paper_fls(reducer, **kw), paper_fls(reducer, compiled=False, **kw)
    else:
        ante, _ = paper_rule_base()
        fast = IT2FLS(parts, ante, reducer=reducer)
        ref = IT2FLS(parts, ante, reducer=reducer, compiled=False)
    assert fast.compiled and not ref.compiled
    return fast, ref


def assert_same_output(fast: IT2FLS, ref: IT2FLS, x: Any, q: Any, atol: float = 1e-12) -> None:
    a, b = fast.evaluate(x, q), ref.evaluate(x, q)
    for name in ("y", "y_l", "y_r", "basis"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=atol)
    assert a.basis_l is None and a.basis_r is None


def vertices(fls: IT2FLS) -> np.ndarray:
    """Every finite breakpoint of the system's MFs, their float neighbours, and points
    outside the sets' universe [-1, 1]."""
    mfs = [mf for p in fls.partitions for s in p.sets for mf in (s.lower, s.upper)]
    pts = {v for mf in mfs for v in mf.breakpoints()}
    pts |= {0.0, 1.5, -1.5, 2.0, -2.0, 3.0, -3.0, 1e6, -1e6}
    near = [np.nextafter(v, d) for v in pts for d in (-math.inf, math.inf)]
    return np.array(sorted(pts | set(near)))


def consequent_cases(rng: np.random.Generator, b: int) -> list[np.ndarray]:
    """Shared and per-row consequents with many ties (the paper's five values, the
    projection bound, one constant, zeros) and without."""
    q = paper_q()
    bumped = np.tile(q, (b, 1)) + rng.choice([0.0, 0.0, 0.5, -0.25], size=(b, 25))
    at_bound = np.clip(np.tile(q, (b, 1)) * rng.choice([1.0, 5.0], size=(b, 25)), -20, 20)
    return [
        q,
        -q,
        np.full(25, 2.5),
        np.zeros(25),
        bumped,
        at_bound,
        np.round(rng.normal(scale=3.0, size=(b, 25))),
        rng.normal(scale=4.0, size=(b, 25)),
    ]


def test_compiled_where_it_applies() -> None:
    for reducer in REDUCERS:
        assert paper_fls(reducer).compiled == (reducer in ("eiasc", "exhaustive"))
        assert not paper_fls(reducer, compiled=False).compiled
    part = InputPartition(blurred_triangle_sets((-1.0, 1.0), ("N", "P")))
    assert not IT2FLS((part,), np.array([[1]])).compiled  # one rule: numpy's special case
    assert "compiled=True" in repr(paper_fls())


@pytest.mark.parametrize("reducer", ["eiasc", "exhaustive"])
@pytest.mark.parametrize("kw", [{}, {"blur": 0.0}, {"blur": 0.45}, {"lower_height": 0.6}])
def test_compiled_equals_reference_on_vertices_and_outside(
    reducer: str, kw: dict[str, Any]
) -> None:
    fast, ref = fast_and_reference(reducer, **kw)
    v = vertices(fast)
    x = np.array(list(itertools.product(v, v)))  # every pair of vertices, also far outside
    rng = np.random.default_rng(21)
    for lo in range(0, len(x), 97):
        rows = x[lo : lo + 97]
        for q in consequent_cases(rng, len(rows)):
            assert_same_output(fast, ref, rows, q)


@pytest.mark.parametrize("reducer", ["eiasc", "exhaustive"])
def test_compiled_equals_reference_on_random_batches(reducer: str) -> None:
    fast, ref = fast_and_reference(reducer)
    rng = np.random.default_rng(22)
    for trial in range(300):
        b = int(rng.integers(1, 9))
        lim = (1.0, 1.2, 3.0)[trial % 3]
        x = rng.uniform(-lim, lim, size=(b, 2))
        if trial % 4 == 0:  # saturated inputs, as outside the boundary layer
            x[:, 0] = np.sign(x[:, 0])
        for q in consequent_cases(rng, b):
            assert_same_output(fast, ref, x, q)


@pytest.mark.parametrize("reducer", ["eiasc", "exhaustive"])
def test_compiled_type_reduction_equals_the_scalar_reducers(reducer: str) -> None:
    # independent of how the numpy path sums: the scalar reducers on the sorted rules
    fls = paper_fls(reducer)
    scalar = SCALAR[reducer]
    rng = np.random.default_rng(23)
    x = np.vstack([grid(9), rng.uniform(-1.5, 1.5, size=(60, 2))])
    for q in (paper_q(), np.round(rng.normal(scale=3.0, size=25)), rng.normal(size=25)):
        out = fls.evaluate(x, q)
        f_lo, f_hi = fls.firing(x)
        for r in range(len(x)):
            y_l, y_r, _, _ = scalar(*sorted_row(q, f_lo[r], f_hi[r]))
            assert abs(out.y_l[r] - y_l) <= 1e-12 and abs(out.y_r[r] - y_r) <= 1e-12
        np.testing.assert_allclose((out.basis * q).sum(axis=1), out.y, rtol=0, atol=1e-12)
        np.testing.assert_allclose(out.basis.sum(axis=1), 1.0, rtol=0, atol=1e-12)


def test_compiled_zero_firing_and_zero_lower_sums_take_the_numpy_path() -> None:
    from host.controllers.fuzzy import kernel as it2fls_fast

    no_shoulders = InputPartition(blurred_triangle_sets(shoulders=False))
    fast, ref = fast_and_reference(parts=(no_shoulders, no_shoulders))
    q = paper_q()
    far = np.array([[0.3, 0.2], [5.0, 0.0]])  # row 1: nothing fires
    assert_same_output(fast, ref, far, q)
    out = fast.evaluate(far, q)
    assert out.y[1] == out.y_l[1] == out.y_r[1] == 0.0 and not out.basis[1].any()

    def status(fls: IT2FLS, x: np.ndarray) -> int:
        ys, basis = np.empty((3, len(x))), np.empty((len(x), 25))
        return int(it2fls_fast.evaluate_rows(x, q, fls._tab, fls._itab, ys, basis))

    assert status(fast, far[:1]) == 0 and status(fast, far) == 1
    for parts in (
        (InputPartition(blurred_triangle_sets(lower_height=0.0)),) * 2,  # no lower firing
        (InputPartition(blurred_triangle_sets(blur=0.6)),) * 2,  # gaps between lower sets
    ):
        fast, ref = fast_and_reference(parts=parts)
        x = np.vstack([grid(15), vertices(fast)[:, None].repeat(2, axis=1)])
        for qq in (q, np.round(np.random.default_rng(24).normal(scale=3, size=25))):
            assert_same_output(fast, ref, x, qq)
    assert status(fast, np.array([[0.25, 0.25]])) == 1  # blur 0.6: no lower set fires there


def test_compiled_non_finite_values_and_bad_shapes_behave_as_numpy() -> None:
    fast, ref = fast_and_reference()
    q = paper_q()
    for fls in (fast, ref):
        with pytest.raises(ValueError, match="non-finite"):
            fls.evaluate(np.array([[0.1, math.nan]]), q)
        for bad_x, bad_q in (
            (np.zeros(2), q),
            (np.zeros((2, 3)), q),
            (np.zeros((0, 2)), q),
            (np.zeros((2, 2)), np.zeros(24)),
            (np.zeros((2, 2)), np.zeros((3, 25))),
            (np.zeros((2, 2)), np.zeros((2, 2, 25))),
        ):
            with pytest.raises(ValueError):
                fls.evaluate(bad_x, bad_q)
        with pytest.raises(ValueError, match="non-finite"), np.errstate(invalid="ignore"):
            fls.evaluate(np.array([[0.2, 0.0], [-math.inf, 0.3]]), q)
    nan_q = q.copy()
    nan_q[12] = math.nan
    x = np.array([[0.0, 0.0], [0.9, -0.9]])
    np.testing.assert_array_equal(fast.evaluate(x, nan_q).y, ref.evaluate(x, nan_q).y)


def test_compiled_accepts_any_array_like() -> None:
    fast, ref = fast_and_reference()
    rng = np.random.default_rng(25)
    x = rng.uniform(-1, 1, size=(5, 2))
    q = rng.normal(size=(5, 25))
    frozen = q.copy()
    frozen.setflags(write=False)
    for xx, qq in (
        (np.asfortranarray(x), q),
        (x[::-1], q[:, ::-1]),  # negative strides
        (x.tolist(), q.tolist()),
        ((x * 10).astype(int), frozen),
        (x, q[0]),
    ):
        assert_same_output(fast, ref, xx, qq)


def test_evaluate_adapt_is_evaluate_then_a_projected_step() -> None:
    fast, ref = fast_and_reference()
    rng = np.random.default_rng(26)
    for _ in range(50):
        x = rng.uniform(-1.2, 1.2, size=(2, 2))
        q = np.clip(rng.normal(scale=8.0, size=(2, 25)), -25, 25)
        gain = rng.normal(scale=30.0, size=2) * rng.choice([0.0, 1.0], size=2)
        q_max = np.array([20.0, math.inf])
        want = ref.evaluate(x, q)
        q_want = np.clip(q + gain[:, None] * want.basis, -q_max[:, None], q_max[:, None])
        y, basis, k_bar = np.empty(2), np.empty((2, 25)), np.empty(2)
        q_live = q.copy()
        assert fast.evaluate_adapt(x, q_live, gain, q_max, y, basis, k_bar)
        np.testing.assert_allclose(y, want.y, rtol=0, atol=1e-12)
        np.testing.assert_allclose(basis, want.basis, rtol=0, atol=1e-12)
        np.testing.assert_allclose(q_live, q_want, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(k_bar, np.abs(q_live).max(axis=1))
    q = paper_q()[None].repeat(2, axis=0)
    before = q.copy()
    bufs = (np.ones(2), np.array([20.0, 20.0]), np.empty(2), np.empty((2, 25)), np.empty(2))
    assert not ref.evaluate_adapt(np.zeros((2, 2)), q, *bufs)  # not compiled: nothing done
    assert not fast.evaluate_adapt(np.array([[0.0, math.nan], [0.0, 0.0]]), q, *bufs)
    np.testing.assert_array_equal(q, before)
    with pytest.raises(ValueError, match="evaluate_adapt"):
        fast.evaluate_adapt(np.zeros((3, 2)), q, *bufs)


HYPOTHESIS_SYSTEMS = {r: fast_and_reference(r) for r in ("eiasc", "exhaustive")}
VERTEX_SAMPLE = tuple(float(v) for v in vertices(HYPOTHESIS_SYSTEMS["eiasc"][1]) if abs(v) < 4)


@settings(max_examples=300, deadline=None)
@given(
    rows=hs.lists(
        hs.tuples(
            hs.one_of(hs.sampled_from(VERTEX_SAMPLE), hs.floats(-3.0, 3.0)),
            hs.one_of(hs.sampled_from(VERTEX_SAMPLE), hs.floats(-3.0, 3.0)),
        ),
        min_size=1,
        max_size=4,
    ),
    q=hs.lists(
        hs.one_of(hs.sampled_from((-20.0, -5.0, -2.5, 0.0, 2.5, 5.0, 20.0)), hs.floats(-25, 25)),
        min_size=25,
        max_size=25,
    ),
    exhaustive=hs.booleans(),
)
def test_compiled_equals_reference_hypothesis(
    rows: list[tuple[float, float]], q: list[float], exhaustive: bool
) -> None:
    fast, ref = HYPOTHESIS_SYSTEMS["exhaustive" if exhaustive else "eiasc"]
    x = np.array(rows)
    assert_same_output(fast, ref, x, np.array(q))
    out = fast.evaluate(x, q)
    np.testing.assert_allclose((out.basis * np.array(q)).sum(axis=1), out.y, atol=1e-9)


# --------------------------------------------------------------------------------------------
# The paper's fuzzy surface
# --------------------------------------------------------------------------------------------


def test_spec_snippet_value() -> None:
    # spec section 12 prints 2.3463 at (s, sdot) = (0.5, 0) with k_mu = 5
    out = paper_fls().evaluate(np.array([[0.5, 0.0]]), paper_q())
    assert round(float(out.y[0]), 4) == 2.3463


@pytest.mark.parametrize("reducer", REDUCERS)
@pytest.mark.parametrize("blur", [0.2, 0.0])
def test_surface_is_odd(reducer: str, blur: float) -> None:
    fls = paper_fls(reducer, blur=blur)
    q = paper_q()
    x = grid(41, 1.2)
    y = fls.evaluate(x, q).y
    np.testing.assert_allclose(y, -fls.evaluate(-x, q).y, rtol=0, atol=1e-12)
    assert abs(fls.evaluate(np.zeros((1, 2)), q).y[0]) <= 1e-12


@pytest.mark.parametrize("reducer", REDUCERS)
def test_blur_zero_is_type_1(reducer: str) -> None:
    fls = paper_fls(reducer, blur=0.0)
    x = grid(31, 1.1)
    q = np.random.default_rng(12).normal(size=25)
    out = fls.evaluate(x, q)
    np.testing.assert_allclose(out.y_l, out.y_r, rtol=0, atol=1e-12)
    f_lo, f_hi = fls.firing(x)
    np.testing.assert_array_equal(f_lo, f_hi)
    xi_t1 = f_hi / f_hi.sum(axis=1, keepdims=True)  # xi_j = prod mu / sum prod mu
    np.testing.assert_allclose(out.basis, xi_t1, rtol=0, atol=1e-12)


def test_type_1_surface_saturates_at_k() -> None:
    fls = paper_fls(blur=0.0)
    q = paper_q()
    x1 = np.array([1.0, 1.3, 2.0, 10.0])
    x = np.stack([x1, np.zeros_like(x1)], axis=1)
    np.testing.assert_allclose(fls.evaluate(x, q).y, K_MU, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fls.evaluate(-x, q).y, -K_MU, rtol=0, atol=1e-12)


def test_type_2_surface_at_the_layer_edge() -> None:
    # With blur 0.2 the upper MFs of the neighbours still fire at x1 = 1, x2 = 0:
    # PS(1) = NS(0) = PS(0) = 1/6 (upper). Rules that fire: (ZE, PB) -> PB with [1, 1];
    # (PS, PB) -> PB [0, 1/6]; (ZE, PS), (NS, PB) -> PS [0, 1/6]; (PS, PS) -> PS [0, 1/36];
    # (NS, PS) -> ZE [0, 1/36]. y_r = 5 (the PB rules alone); y_l takes every lower rule on
    # its upper firing: (5 + 2.5 * 13/36 + 0 * 1/36) / (1 + 14/36) = 4.25. gamma = 4.625.
    # So the IT2 surface does not reach k_mu at |x1| = 1; it reaches it only for
    # x1 >= 1.1 (PS upper = 0) and x2 = 0 in the T1 limit; here y_l stays below 5 there
    # because (NS, PB) -> PS keeps firing: (5 + 2.5/6) / (1 + 1/6) = 4.6429 at x1 >= 1.1.
    fls = paper_fls()
    q = paper_q()
    out = fls.evaluate(np.array([[1.0, 0.0], [-1.0, 0.0], [1.5, 0.0]]), q)
    np.testing.assert_allclose(out.y_r[0], 5.0, atol=1e-12)
    np.testing.assert_allclose(out.y_l[0], 4.25, atol=1e-12)
    np.testing.assert_allclose(out.y[:2], [4.625, -4.625], atol=1e-12)
    np.testing.assert_allclose(out.y_l[2], (5 + 2.5 / 6) / (1 + 1 / 6), atol=1e-12)


@pytest.mark.parametrize("blur", [0.2, 0.0])
def test_surface_is_a_fuzzy_saturation_in_x1(blur: float) -> None:
    fls = paper_fls(blur=blur)
    q = paper_q()
    x1 = np.linspace(-1.5, 1.5, 3001)
    y = fls.evaluate(np.stack([x1, np.zeros_like(x1)], axis=1), q).y
    assert np.all(np.diff(y) >= -1e-12)  # monotone in x1 along sdot = 0
    assert np.all(np.abs(y) <= K_MU + 1e-12)
    np.testing.assert_allclose(y[np.abs(x1) >= 1.1], np.sign(x1[np.abs(x1) >= 1.1]) * y[-1])
    assert np.abs(fls.evaluate(grid(41, 1.5), q).y).max() <= K_MU + 1e-12


# --------------------------------------------------------------------------------------------
# pyit2fls 0.9.0 cross-check (spec section 12)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pyit2fls() -> ModuleType:
    return pytest.importorskip("pyit2fls", reason="pyit2fls is a test-only reference")


def pyit2fls_set(p: ModuleType, label: str, wu: float = 0.6, wl: float = 0.4) -> Any:
    """The spec's snippet's sets: NB/PB trapezoids from -2 / to 2, the rest triangles."""
    c = dict(zip(PAPER_LABELS, PAPER_LABEL_VALUES, strict=True))[label]
    d = np.linspace(-1, 1, 201)
    if label == "NB":
        return p.IT2FS(
            d, p.trapezoid_mf, [-2, -2, c, c + wu, 1], p.trapezoid_mf, [-2, -2, c, c + wl, 1]
        )
    if label == "PB":
        return p.IT2FS(
            d, p.trapezoid_mf, [c - wu, c, 2, 2, 1], p.trapezoid_mf, [c - wl, c, 2, 2, 1]
        )
    return p.IT2FS(d, p.tri_mf, [c - wu, c, c + wu, 1], p.tri_mf, [c - wl, c, c + wl, 1])


def pyit2fls_tsk(p: ModuleType, consts: np.ndarray | None = None) -> Any:
    """IT2TSK(product, max): consts in our rule order, or None for the snippet's own table."""
    f = p.IT2TSK(p.product_t_norm, p.max_s_norm)
    f.add_input_variable("s")
    f.add_input_variable("sd")
    f.add_output_variable("g")
    if consts is None:  # the snippet, verbatim: rows sdot PB..NB, columns s NB..PB
        table = {
            "PB": "ZE PB PB PB PB",
            "PS": "NS ZE PS PS PB",
            "ZE": "NB NS ZE PS PB",
            "NS": "NB NS NS ZE PS",
            "NB": "NB NB NB NB ZE",
        }
        value = dict(zip(PAPER_LABELS, PAPER_LABEL_VALUES, strict=True))
        for sd, row in table.items():
            for s, out in zip(PAPER_LABELS, row.split(), strict=True):
                rule = [("s", pyit2fls_set(p, s)), ("sd", pyit2fls_set(p, sd))]
                f.add_rule(rule, [("g", {"const": K_MU * value[out], "s": 0.0, "sd": 0.0})])
        return f
    ante, _ = paper_rule_base()
    for (i_s, i_sd), const in zip(ante, consts, strict=True):
        rule = [
            ("s", pyit2fls_set(p, PAPER_LABELS[i_s])),
            ("sd", pyit2fls_set(p, PAPER_LABELS[i_sd])),
        ]
        f.add_rule(rule, [("g", {"const": float(const), "s": 0.0, "sd": 0.0})])
    return f


def test_matches_pyit2fls_tsk_eiasc(pyit2fls: ModuleType) -> None:
    x = grid(21)
    ours = paper_fls("eiasc").evaluate(x, paper_q()).y
    snippet = pyit2fls_tsk(pyit2fls)
    theirs = np.array([snippet.evaluate({"s": s, "sd": sd})["g"] for s, sd in x])
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9)
    assert round(float(snippet.evaluate({"s": 0.5, "sd": 0.0})["g"]), 4) == 2.3463
    rng = np.random.default_rng(13)
    for _ in range(3):
        q = rng.normal(scale=3.0, size=25)
        pts = rng.uniform(-1, 1, size=(60, 2))
        f = pyit2fls_tsk(pyit2fls, q)
        theirs = np.array([f.evaluate({"s": s, "sd": sd})["g"] for s, sd in pts])
        np.testing.assert_allclose(paper_fls().evaluate(pts, q).y, theirs, rtol=0, atol=1e-9)


def test_matches_pyit2fls_tsk_km(pyit2fls: ModuleType) -> None:
    x = grid(21)
    f = pyit2fls_tsk(pyit2fls, paper_q())
    f.algorithm = pyit2fls.KM_algorithm  # IT2TSK's reducer is a public attribute
    theirs = np.array([f.evaluate({"s": s, "sd": sd})["g"] for s, sd in x])
    for reducer in ("km", "eiasc", "exhaustive"):
        ours = paper_fls(reducer).evaluate(x, paper_q()).y
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9)


def test_matches_pyit2fls_mamdani_coset_km(pyit2fls: ModuleType) -> None:
    # IT2Mamdani with centre-of-sets reduction and KM, crisp consequents as singleton sets
    # on a domain holding exactly the consequent values.
    p = pyit2fls
    ante, vals = paper_rule_base()
    q = paper_q()
    domain = np.unique(q)
    f = p.IT2Mamdani(p.product_t_norm, p.max_s_norm, method="CoSet", algorithm="KM")
    f.add_input_variable("s")
    f.add_input_variable("sd")
    f.add_output_variable("g")
    for (i_s, i_sd), c in zip(ante, q, strict=True):
        out = p.IT2FS(domain, p.singleton_mf, [c, 1.0], p.singleton_mf, [c, 1.0])
        rule = [
            ("s", pyit2fls_set(p, PAPER_LABELS[i_s])),
            ("sd", pyit2fls_set(p, PAPER_LABELS[i_sd])),
        ]
        f.add_rule(rule, [("g", out)])
    x = grid(11)
    ours = paper_fls("km").evaluate(x, q)
    for r, (s, sd) in enumerate(x):
        y_l, y_r = f.evaluate({"s": s, "sd": sd})["g"]
        assert abs(ours.y_l[r] - y_l) <= 1e-9 and abs(ours.y_r[r] - y_r) <= 1e-9


def test_pyit2fls_memberships_and_firing_agree(pyit2fls: ModuleType) -> None:
    x = np.linspace(-1, 1, 401)
    for st, label in zip(blurred_triangle_sets(), PAPER_LABELS, strict=True):
        ref = pyit2fls_set(pyit2fls, label)
        np.testing.assert_allclose(st.upper(x), ref.umf(x, ref.umf_params), rtol=0, atol=1e-15)
        np.testing.assert_allclose(st.lower(x), ref.lmf(x, ref.lmf_params), rtol=0, atol=1e-15)


def test_pyit2fls_ekm_is_wrong_on_the_spec_case(pyit2fls: ModuleType) -> None:
    y = np.array([0.0, 1.0, 2.0, 3.0])
    f_lo = np.array([0.2, 0.1, 0.3, 0.1])
    f_hi = np.array([0.9, 0.5, 1.0, 0.6])
    intervals = np.c_[y, y, f_lo, f_hi]
    exact = 25.0 / 12.0  # 2.0833...
    assert abs(ekm(y, f_lo, f_hi)[1] - exact) < 1e-15
    assert abs(pyit2fls.KM_algorithm(intervals)[1] - exact) < 1e-12
    assert abs(pyit2fls.EIASC_algorithm(intervals)[1] - exact) < 1e-12
    theirs = pyit2fls.EKM_algorithm(intervals)[1]
    assert abs(theirs - 39.0 / 19.0) < 1e-12  # 2.0526: it stops one rule short
    assert abs(theirs - exact) > 0.03


def test_compiled_and_numpy_paths_match_pyit2fls_on_vertices_and_beyond(
    pyit2fls: ModuleType,
) -> None:
    # Pairs of MF vertices (and their float neighbours), inside the reach of the snippet's
    # shoulders (|x| < 2, beyond our universe [-1, 1]), with the paper's tied consequents
    # (EIASC and KM), rounded (tied) ones and distinct ones (EIASC).
    fast, ref = fast_and_reference()
    v = [p for p in vertices(ref) if abs(p) < 1.9]
    x = np.array(list(itertools.product(v, v)))[::5]
    rng = np.random.default_rng(27)
    cases = [
        (paper_q(), pyit2fls.EIASC_algorithm, "eiasc"),
        (paper_q(), pyit2fls.KM_algorithm, "km"),
        (np.round(rng.normal(scale=3.0, size=25)), pyit2fls.EIASC_algorithm, "exhaustive"),
        (rng.normal(size=25), pyit2fls.EIASC_algorithm, "eiasc"),
    ]
    for q, algorithm, reducer in cases:
        f = pyit2fls_tsk(pyit2fls, q)
        f.algorithm = algorithm
        theirs = np.array([f.evaluate({"s": s, "sd": sd})["g"] for s, sd in x])
        for fls in (fast, ref, paper_fls(reducer)):
            np.testing.assert_allclose(fls.evaluate(x, q).y, theirs, rtol=0, atol=1e-9)


def test_fuzzy_system_module_keeps_the_names_callers_import() -> None:
    import host.controllers.fuzzy as fuzzy
    from host.controllers.fuzzy import system

    for name in fuzzy.__all__:
        assert getattr(system, name) is getattr(fuzzy, name)
