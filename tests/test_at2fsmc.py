"""The AT2FSMC controller on its own: boundary layer, adaptation, filter, closed loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from host.arm.model import ROD
from host.controllers import JointState, Reference, make_controller
from host.controllers.at2fsmc import AT2FSMC, PRESETS, AT2FSMCConfig
from host.errors import ConfigError

DT = 1e-3
Q0 = np.array([0.3, 1.2])


def _still(q: np.ndarray, dq: np.ndarray | None = None) -> tuple[Reference, JointState]:
    return Reference(Q0.copy(), np.zeros(2), np.zeros(2)), JointState(
        q, np.zeros(2) if dq is None else dq
    )


def test_initial_boundary_layer_is_a_k_over_b() -> None:
    assert np.allclose(AT2FSMC(PRESETS["paper"], ROD).psi, 0.25 * 5.0 / 1.0)  # 1.25 rad/s
    assert np.allclose(AT2FSMC(PRESETS["tuned"], ROD).psi, 0.25 * 5.0 / 25.0)  # 0.05 rad/s


def test_no_adaptation_inside_the_layer_and_the_right_sign_outside() -> None:
    c = AT2FSMC(PRESETS["tuned"], ROD)
    q_hat0 = c.q_hat.copy()
    ref, meas = _still(Q0 + np.array([1e-4, -1e-4]))  # |s| = Lambda * 1e-4 = 4e-3 < psi = 0.05
    for _ in range(50):
        c.step(ref, meas, DT)
    assert np.array_equal(c.q_hat, q_hat0)
    assert c.in_boundary_layer.all()
    c = AT2FSMC(dataclasses.replace(PRESETS["tuned"], eta=(4.0, 4.0)), ROD)
    gamma_before = c.fls.evaluate(np.array([[1.0, 0.0], [1.0, 0.0]]), c.q_hat).y
    ref, meas = _still(Q0 + np.array([0.01, 0.01]))  # s = 0.4 > psi: outside, positive
    for _ in range(50):
        c.step(ref, meas, DT)
    gamma_after = c.fls.evaluate(np.array([[1.0, 0.0], [1.0, 0.0]]), c.q_hat).y
    assert (gamma_after > gamma_before).all()  # +eta*s*xi: the switching term grows with s > psi
    assert not c.in_boundary_layer.any()


def test_projection_bounds_the_consequents() -> None:
    c = AT2FSMC(dataclasses.replace(PRESETS["tuned"], eta=(1e4, 1e4), adaptive_psi=False), ROD)
    ref, meas = _still(Q0 + np.array([0.5, -0.5]))
    for _ in range(200):
        c.step(ref, meas, DT)
    assert np.max(np.abs(c.q_hat)) == pytest.approx(4.0 * 5.0)


def test_psi_relaxes_to_a_k_over_b_with_time_constant_one_over_b() -> None:
    cfg = dataclasses.replace(PRESETS["tuned"], adapt=False)
    c = AT2FSMC(cfg, ROD)
    c.q_hat = c.q_hat * 2.0  # the gain jumps from 5 to 10: psi heads for 0.25 * 10 / 25 = 0.1
    ref, meas = _still(Q0.copy())
    n = 40  # 40 ms = one time constant 1/b
    for _ in range(n):
        c.step(ref, meas, DT)
    # Forward Euler of psi' = a K - b psi from 0.05 towards 0.1: 0.1 - 0.05 (1 - b dt)^n.
    want = 0.1 - 0.05 * (1.0 - 25.0 * DT) ** n
    assert np.allclose(c.psi, want, rtol=1e-12)


def test_reset_is_complete() -> None:
    c = AT2FSMC(dataclasses.replace(PRESETS["tuned"], eta=(1.0, 1.0)), ROD.scaled(0.9))
    rng = np.random.default_rng(3)
    states = [_still(Q0 + rng.normal(0, 0.05, 2), rng.normal(0, 0.3, 2)) for _ in range(100)]
    first = np.array([c.step(r, m, DT) for r, m in states])
    c.reset()
    again = np.array([c.step(r, m, DT) for r, m in states])
    np.testing.assert_array_equal(first, again)


def test_with_zero_error_the_torque_is_the_models_gravity() -> None:
    c = AT2FSMC(PRESETS["tuned"], ROD)
    ref, meas = _still(Q0.copy())
    np.testing.assert_allclose(c.step(ref, meas, DT), ROD.gravity(Q0), atol=1e-9)


def _closed_loop(
    cfg: AT2FSMCConfig, seconds: float = 2.0, *, compiled: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """RK4 of the exact ROD arm at 0.1 ms, the controller at 1 ms with ZOH, from e0."""
    c = AT2FSMC(cfg, ROD, compiled=compiled)
    q = Q0 + np.array([0.05, -0.05])
    dq = np.zeros(2)
    h = DT / 10
    errs, taus = [], []
    for _ in range(int(seconds / DT)):
        tau = c.step(
            Reference(Q0.copy(), np.zeros(2), np.zeros(2)), JointState(q.copy(), dq.copy()), DT
        )
        taus.append(tau)
        for _ in range(10):

            def f(x: np.ndarray, tau: np.ndarray = tau) -> np.ndarray:
                return np.concatenate([x[2:], ROD.forward_dynamics(x[:2], x[2:], tau)])

            x = np.concatenate([q, dq])
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            k4 = f(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            q, dq = x[:2], x[2:]
        errs.append(q - Q0)
    return np.array(errs), np.array(taus)


def test_closed_loop_regulates_into_the_layer_bound() -> None:
    """Exact model, no disturbance: |e| ends below psi/Lambda (spec §7.1's ultimate bound)."""
    e, _ = _closed_loop(PRESETS["tuned"])
    assert np.max(np.abs(e[-200:])) < 0.05 / 40.0


def test_the_low_pass_filter_smooths_the_torque() -> None:
    cfg = PRESETS["tuned"]
    _, tau_q = _closed_loop(cfg, 1.0)
    _, tau_raw = _closed_loop(dataclasses.replace(cfg, filter="none"), 1.0)
    tv = lambda t: np.abs(np.diff(t, axis=0)).sum()  # noqa: E731
    assert tv(tau_q) < tv(tau_raw)


@pytest.mark.parametrize(
    "overrides",
    [
        {"reducer": "km"},
        {"reducer": "nie-tan"},
        {"blur": "0"},
        {"filter": "torque"},
        {"law": "torque"},
    ],
)
def test_every_option_runs(overrides: dict[str, str]) -> None:
    c = make_controller("at2fsmc", "tuned", ROD, overrides)
    ref, meas = _still(Q0 + np.array([0.01, -0.02]), np.array([0.1, 0.0]))
    for _ in range(20):
        tau = c.step(ref, meas, DT)
    assert tau.shape == (2,) and np.isfinite(tau).all()


def test_bad_options_are_config_errors() -> None:
    for bad in ({"filter": "sometimes"}, {"law": "x"}, {"reducer": "magic"}, {"blur": "1.5"}):
        with pytest.raises(ConfigError):
            make_controller("at2fsmc", "tuned", ROD, bad)


# --------------------------------------------------------------------------------------------
# The compiled step (one fused fuzzy + adaptation call) against the numpy step
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"eta": (4.0, 4.0)},
        {"eta": (1e3, 1e3)},  # the projection bound is hit
        {"reducer": "exhaustive"},
        {"blur": 0.0},
        {"filter": "torque", "law": "torque"},
        {"adapt": False, "adaptive_psi": False},
    ],
)
def test_compiled_step_equals_the_numpy_step(changes: dict[str, object]) -> None:
    cfg = dataclasses.replace(PRESETS["tuned"], **changes)
    assert AT2FSMC(cfg, ROD).fls.compiled and not AT2FSMC(cfg, ROD, compiled=False).fls.compiled
    e_fast, tau_fast = _closed_loop(cfg, 0.5)
    e_ref, tau_ref = _closed_loop(cfg, 0.5, compiled=False)
    np.testing.assert_allclose(tau_fast, tau_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(e_fast, e_ref, rtol=0, atol=1e-14)
    # and the state, on a noisy open-loop stream that leaves the layer often
    fast, ref = AT2FSMC(cfg, ROD), AT2FSMC(cfg, ROD, compiled=False)
    rng = np.random.default_rng(4)
    for k in range(300):
        r, m = _still(Q0 + rng.normal(0, 0.2 if k % 5 == 0 else 0.01, 2), rng.normal(0, 0.5, 2))
        np.testing.assert_allclose(fast.step(r, m, DT), ref.step(r, m, DT), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fast.q_hat, ref.q_hat, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.psi, ref.psi, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(fast.in_boundary_layer, ref.in_boundary_layer)


def test_numbers_of_the_previous_implementation() -> None:
    """Pinned from the numpy-array controller before the compiled step (commit bd7ba84):
    the same closed loop gives the same torques to 1e-12."""
    _, tau = _closed_loop(dataclasses.replace(PRESETS["tuned"], eta=(4.0, 4.0)), 1.0)
    want = {
        (0, 0): -120.7792484856715,
        (0, 1): -22.703870683087988,
        (37, 0): 111.96787819415367,
        (37, 1): 0.8588813660021106,
        (999, 0): 128.61964497841132,
        (999, 1): 2.0836991647410783,
    }
    for (k, j), v in want.items():
        assert tau[k, j] == pytest.approx(v, rel=1e-12, abs=1e-12)
    assert np.abs(tau).sum() == pytest.approx(132470.70528848507, rel=1e-12)


def test_state_views() -> None:
    c = AT2FSMC(PRESETS["tuned"], ROD)
    live = c.q_hat
    c.step(*_still(Q0 + np.array([0.01, 0.01])), DT)  # outside the layer: q_hat adapts
    assert live is c.q_hat  # updated in place
    c.q_hat = np.zeros((2, 25), dtype=np.float32)  # assignment copies into float64
    assert c.q_hat.dtype == np.float64 and c.q_hat.flags.c_contiguous
    with pytest.raises(ValueError):
        c.q_hat = np.zeros(25)
    psi = c.psi
    psi[:] = 99.0  # a fresh array: the controller's psi is not changed through it
    assert (c.psi != 99.0).all()
    d = c.diagnostics()  # the first call of a run: the fuzzy system's wide signals too
    joint = {"psi", "k_bar", "u_r", "s", "sdot_f"}
    assert {k for k in d if not k.startswith("fuzzy/")} == joint
    assert all(d[k].shape == (2,) for k in joint)
    assert {k: d[k].shape for k in d if k.startswith("fuzzy/")} == {
        "fuzzy/x": (2, 2), "fuzzy/f_lo": (2, 25), "fuzzy/f_hi": (2, 25),
        "fuzzy/q_hat": (2, 25), "fuzzy/y_l": (2,), "fuzzy/y_r": (2,),
    }  # fmt: skip
    assert (d["fuzzy/f_lo"] <= d["fuzzy/f_hi"]).all() and (d["fuzzy/y_l"] <= d["fuzzy/y_r"]).all()
    assert set(c.diagnostics()) == joint  # then only every FUZZY_EVERY-th call


def test_a_copied_controller_steps_like_the_original() -> None:
    import copy
    import pickle

    c = AT2FSMC(dataclasses.replace(PRESETS["tuned"], eta=(4.0, 4.0)), ROD)
    rng = np.random.default_rng(5)
    states = [_still(Q0 + rng.normal(0, 0.05, 2), rng.normal(0, 0.3, 2)) for _ in range(60)]
    for r, m in states[:20]:
        c.step(r, m, DT)
    copies = [copy.deepcopy(c), pickle.loads(pickle.dumps(c))]
    want = np.array([c.step(r, m, DT) for r, m in states[20:]])
    for d in copies:
        np.testing.assert_array_equal(np.array([d.step(r, m, DT) for r, m in states[20:]]), want)
