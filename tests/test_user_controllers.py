"""Controllers from outside canarm: PATH.py:NAME, MODULE:NAME and the canarm.controllers entry
points (host/controllers/plugins.py); what every command does with them; and a controller
that misbehaves during a run (host/run/loop.py): one line, a safe stop, partial results."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from bench_helpers import bench

from drive_emulator import load_scenario
from host.arm.trajectories import load_trajectory
from host.config import HostConfig
from host.controllers import (
    CONTROLLERS,
    JointState,
    Reference,
    describe,
    make_controller,
    resolve_controller,
)
from host.controllers.plugins import entry_point_controllers
from host.errors import ConfigError
from host.run.loop import RunRecord, RunSettings, run_loop

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "pd_controller.py"
CANARM = [sys.executable, "-c", "from host.cli.main import main; main()"]
ARM = HostConfig().arm


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def _step(ctrl: object) -> np.ndarray:
    ref = Reference.at_rest(np.array([0.1, 0.2]))
    return ctrl.step(ref, JointState(np.zeros(2), np.zeros(2)), 0.001)  # type: ignore[attr-defined,no-any-return]


# --- files and modules ---------------------------------------------------------------------


def test_a_file_controller_is_built_with_the_model_and_its_gains(tmp_path: Path) -> None:
    path = _write(
        tmp_path / "mine.py",
        """
        import numpy as np

        class Gain:
            def __init__(self, model, k=1.0, pair=(0.0, 0.0), flag=False, label="x"):
                self.model, self.k, self.pair, self.flag, self.label = model, k, pair, flag, label
            def reset(self):
                pass
            def step(self, ref, meas, dt):
                return self.k * (ref.q - meas.q)
        """,
    )
    before = list(sys.path)
    spec = f"{path}:Gain"
    ctrl = make_controller(
        spec, "default", ARM, {"k": "3", "pair": "20,10", "flag": "true", "label": "pd"}
    )
    assert sys.path == before  # the file's folder is not left on the path
    assert ctrl.name == spec  # recorded under the string that selected it
    inner = ctrl.wrapped  # type: ignore[attr-defined]
    assert inner.model is ARM and inner.k == 3 and isinstance(inner.k, int)
    assert inner.pair == (20.0, 10.0) and inner.flag is True and inner.label == "pd"
    assert _step(ctrl).tolist() == [0.30000000000000004, 0.6000000000000001]
    assert resolve_controller(spec).presets.keys() == {"default"}


def test_two_files_of_one_name_are_two_modules(tmp_path: Path) -> None:
    body = "class C:\n    def __init__(self, model): self.v = {v}\n"
    body += "    def reset(self): pass\n    def step(self, r, m, dt): return m.q + self.v\n"
    a = _write(tmp_path / "a" / "ctl.py", body.format(v=1.0))
    b = _write(tmp_path / "b" / "ctl.py", body.format(v=2.0))
    assert _step(make_controller(f"{a}:C", "default", ARM)).tolist() == [1.0, 1.0]
    assert _step(make_controller(f"{b}:C", "default", ARM)).tolist() == [2.0, 2.0]


def test_a_module_controller_spec_gets_presets_and_set_like_a_builtin(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _write(
        tmp_path / "mypkg" / "__init__.py",
        """
        from dataclasses import dataclass
        import numpy as np
        from host.controllers import ControllerSpec

        @dataclass(frozen=True)
        class Gains:
            kp: float
            kd: float = 0.0

        class P:
            def __init__(self, gains, model):
                self.gains = gains
            def reset(self):
                pass
            def step(self, ref, meas, dt):
                return self.gains.kp * (ref.q - meas.q)

        SPEC = ControllerSpec("p", "proportional", {"soft": Gains(1.0), "stiff": Gains(10.0)}, P)
        DICT = ControllerSpec(
            "pd", "dict gains", {"one": {"kp": 2.0}}, lambda g, m: P(Gains(**g), m)
        )
        """,
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    entry = resolve_controller("mypkg:SPEC")
    assert list(entry.presets) == ["soft", "stiff"] and entry.description == "proportional"
    assert _step(make_controller("mypkg:SPEC", "stiff", ARM)).tolist() == [1.0, 2.0]
    assert _step(make_controller("mypkg:SPEC", "soft", ARM, {"kp": "5"})).tolist() == [0.5, 1.0]
    with pytest.raises(ConfigError, match=r"unknown gain 'ki'; this controller has: kd, kp"):
        make_controller("mypkg:SPEC", "soft", ARM, {"ki": "1"})
    with pytest.raises(ConfigError, match=r"unknown preset 'hard'.*known: soft, stiff"):
        make_controller("mypkg:SPEC", "hard", ARM)
    assert _step(make_controller("mypkg:DICT", "one", ARM, {"kp": "4"})).tolist() == [0.4, 0.8]
    assert entry.origin is not None and entry.origin["module"] == "mypkg"


@pytest.mark.parametrize(
    ("body", "name", "fragment"),
    [
        ("x = 1\n", "Nope", "has no 'Nope'"),
        ("x = 1\n", "x", "is a int: it must be a ControllerSpec, or a class or function"),
        ("import numpy\nundefined_name\n", "C", "raised NameError: name 'undefined_name' is not"),
        (
            "class C:\n    def __init__(self, model): raise ValueError('bad gains')\n",
            "C",
            "C(model) raised ValueError: bad gains (bad.py line 2)",
        ),
        (
            "class C:\n    def __init__(self, model): pass\n",
            "C",
            "built a C, which has no reset() or step()",
        ),
        ("def C(model, kp):\n    return None\n", "C", "C(model) raised TypeError"),
    ],
)
def test_a_file_that_is_no_controller_is_one_config_error(
    tmp_path: Path, body: str, name: str, fragment: str
) -> None:
    path = _write(tmp_path / "bad.py", body)
    with pytest.raises(ConfigError) as caught:
        make_controller(f"{path}:{name}", "default", ARM)
    assert fragment in str(caught.value) and "\n" not in str(caught.value)


def test_an_unknown_name_and_a_missing_file_are_named() -> None:
    with pytest.raises(ConfigError, match=r"unknown controller 'pid'.*PATH.py:NAME"):
        resolve_controller("pid")
    with pytest.raises(ConfigError, match=r"no such file missing.py"):
        resolve_controller("missing.py:PD")
    with pytest.raises(ConfigError, match=r"importing no_such_module raised ModuleNotFoundError"):
        resolve_controller("no_such_module:PD")


# --- entry points ---------------------------------------------------------------------------


@pytest.fixture
def installed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A distribution 'canarm-test-plugins' on sys.path declaring four controllers: two good,
    one that does not import, one of the wrong type, one taking a built-in's name."""
    site = tmp_path / "site"
    _write(
        site / "pdplugin.py",
        """
        from host.controllers import ControllerSpec

        class PD:
            '''a plugin's PD'''
            def __init__(self, model, kp=1.0):
                self.kp = kp
            def reset(self):
                pass
            def step(self, ref, meas, dt):
                return self.kp * (ref.q - meas.q)

        SPEC = ControllerSpec("pd-spec", "a plugin's spec", {"only": {"kp": 2.0}},
                              lambda g, model: PD(model, **g))
        NOT_ONE = 42
        """,
    )
    info = site / "canarm_test_plugins-1.0.dist-info"
    _write(info / "METADATA", "Metadata-Version: 2.1\nName: canarm-test-plugins\nVersion: 1.0\n")
    _write(
        info / "entry_points.txt",
        """
        [canarm.controllers]
        plugin-pd = pdplugin:PD
        plugin-spec = pdplugin:SPEC
        plugin-broken = no_such_plugin_module:PD
        plugin-int = pdplugin:NOT_ONE
        ctpd = pdplugin:PD
        """,
    )
    monkeypatch.syspath_prepend(str(site))
    yield site
    monkeypatch.undo()
    entry_point_controllers(refresh=True)


def test_entry_points_are_controllers_by_name_and_broken_ones_warn_once(
    installed: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    found = entry_point_controllers(refresh=True)
    warnings = capsys.readouterr().err.splitlines()
    assert list(found) == ["plugin-pd", "plugin-spec"]
    assert len(warnings) == 3 and all(w.startswith("canarm: warning: ") for w in warnings)
    text = "\n".join(warnings)
    assert "'plugin-broken' (no_such_plugin_module:PD, from canarm-test-plugins 1.0)" in text
    assert "ModuleNotFoundError" in text
    assert "'plugin-int'" in text and "is a int" in text
    assert "'ctpd'" in text and "its name is a built-in's" in text
    # the built-ins are untouched, and the plugins work by name
    assert resolve_controller("ctpd") is CONTROLLERS["ctpd"]
    ctrl = make_controller("plugin-pd", "default", ARM, {"kp": "10"})
    assert ctrl.name == "plugin-pd" and _step(ctrl).tolist() == [1.0, 2.0]
    assert _step(make_controller("plugin-spec", "only", ARM)).tolist() == [0.2, 0.4]
    listing = describe()
    assert "plugin-pd" in listing and "a plugin's PD" in listing
    assert "from: canarm-test-plugins 1.0" in listing
    entry_point_controllers()  # loaded once: no second warning
    assert capsys.readouterr().err == ""


def test_canarm_controllers_lists_an_installed_controller(installed: Path) -> None:
    env = {"PYTHONPATH": f"{installed}:{ROOT}", "PATH": "/usr/bin:/bin"}
    res = subprocess.run(
        [*CANARM, "controllers"], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120
    )
    assert res.returncode == 0, res.stderr
    assert "Installed (canarm.controllers entry points):" in res.stdout
    assert "plugin-spec" in res.stdout and "presets: only" in res.stdout
    assert "ctpd" in res.stdout and "at2fsmc" in res.stdout  # the built-ins, as always
    assert res.stderr.count("canarm: warning: controller plugin") == 3


# --- the studies -----------------------------------------------------------------------------


def test_compare_puts_a_file_controller_beside_the_builtins_given() -> None:
    from host.studies.compare import matrix
    from host.studies.identity import controller_config

    spec = f"{EXAMPLE.relative_to(ROOT)}:PD"
    specs = matrix(True, ["ctpd", spec])
    assert [s.controller for s in specs if s.kind == "matrix"] == ["ctpd", spec]
    mine = [s for s in specs if s.controller == spec][0]
    assert mine.run_id == "matrix-docs_examples_pd_controller.py_PD-default-case2-a2-me0p1"
    gains = controller_config(spec, "default", [("kp", "100")])
    assert gains["kp"] == 100 and gains["origin"]["file"] == str(EXAMPLE)
    assert len(gains["origin"]["sha256"]) == 64
    assert "origin" not in controller_config("ctpd", "default", ())  # built-ins as before


def test_a_sweep_reads_a_controller_file_relative_to_its_spec(tmp_path: Path) -> None:
    from host.studies.sweep_check import check_runs
    from host.studies.sweep_runs import controller_spec, expand
    from host.studies.sweep_spec import parse_spec

    _write(tmp_path / "ctl" / "pd.py", EXAMPLE.read_text())
    spec = parse_spec(
        {"fixed": {"controller": "ctl/pd.py:PD", "duration_s": 1}, "grid": {"gain.kp": [1, 2]}},
        "spec.toml",
        tmp_path,
    )
    runs = expand(spec)
    assert [r.params["controller"] for r in runs] == ["ctl/pd.py:PD"] * 2  # keys as written
    assert controller_spec(runs[0].params, tmp_path) == f"{tmp_path}/ctl/pd.py:PD"
    check_runs(spec, runs, world=False)  # every distinct controller built


def test_bench_times_a_user_controller_and_reports_one_that_raises(tmp_path: Path) -> None:
    from host.studies.bench.controllers import bench_controllers

    bad = _write(
        tmp_path / "bad.py",
        "class B:\n    def __init__(self, model): self.k = 0\n    def reset(self): pass\n"
        "    def step(self, r, m, dt):\n        self.k += 1\n"
        "        if self.k > 3: raise RuntimeError('tired')\n        return m.q\n",
    )
    spec = f"{EXAMPLE}:PD"
    result = bench_controllers(20, 5, 2, [spec, f"{bad}:B"])["controllers"]
    assert set(CONTROLLERS) < set(result)
    assert result[spec]["preset"] == "default" and result[spec]["median"] > 0
    assert result[f"{bad}:B"]["error"].startswith(f"controller '{bad}:B' raised RuntimeError")


# --- a controller that misbehaves in a run ---------------------------------------------------


class _Misbehaving:
    """Well for 4 cycles, then ``how`` from the 5th (t = 0.004 s)."""

    def __init__(self, how: str) -> None:
        self.name = f"bad-{how}"
        self.how = how
        self.k = 0

    def reset(self) -> None:
        if self.how == "reset":
            raise OSError("no calibration file")
        self.k = 0

    def step(self, ref: Reference, meas: JointState, dt: float) -> object:
        self.k += 1
        if self.k < 5:
            return np.zeros(2)
        if self.how == "raises":
            raise ValueError("gain table\nexhausted")  # the line reported
        if self.how == "nan":
            return np.array([np.nan, 1.0])
        if self.how == "inf":
            return np.array([0.0, -np.inf])
        if self.how == "shape":
            return np.zeros(3)
        if self.how == "list":
            return [0.0, 0.0]
        if self.how == "complex":
            return np.zeros(2, dtype=complex)
        raise AssertionError(self.how)


def _run(controller: object, channel: str, duration_s: float = 0.02) -> RunRecord:
    cfg = HostConfig()
    settings = RunSettings(duration_s=duration_s)
    ref = load_trajectory("circle", cfg.arm).sample(np.arange(settings.cycles) / 1000.0)
    with bench(load_scenario("default"), channel) as b:
        b.client.wait_present(5.0)
        b.client.sim_reset(ref.q[0], ref.dq[0])
        b.client.bring_up()
        rec = run_loop(b.client, controller, ref, settings)  # type: ignore[arg-type]
        b.client.idle_all()
    return rec


LINE = next(
    n
    for n, text in enumerate(Path(__file__).read_text().splitlines(), 1)
    if text.endswith("# the line reported")
)


@pytest.mark.parametrize(
    ("how", "cycles", "reason"),
    [
        (
            "raises",
            4,
            "controller 'bad-raises' raised ValueError: gain table exhausted "
            f"(test_user_controllers.py line {LINE}) at cycle 5, t = 0.004 s",
        ),
        ("nan", 5, "controller 'bad-nan' returned non-finite torques [nan, 1] N·m at cycle 5"),
        ("inf", 5, "controller 'bad-inf' returned non-finite torques [0, -inf] N·m at cycle 5"),
        (
            "shape",
            4,
            "controller 'bad-shape' returned an array of shape (3,) and dtype float64, not a "
            "(2,) numpy array of joint torques in N·m, at cycle 5, t = 0.004 s",
        ),
        ("list", 4, "controller 'bad-list' returned a list, not a (2,) numpy array"),
        ("complex", 4, "returned an array of shape (2,) and dtype complex128"),
        ("reset", 0, "controller 'bad-reset' reset() raised OSError: no calibration file"),
    ],
)
def test_a_misbehaving_controller_stops_its_run_in_one_line(
    virtual_channel: str, how: str, cycles: int, reason: str
) -> None:
    rec = _run(_Misbehaving(how), virtual_channel)
    assert rec.partial and rec.stop_kind == "controller"
    assert reason in rec.stop_reason and "\n" not in rec.stop_reason
    assert rec.cycles == cycles and len(rec.t) == cycles  # what ran is kept
    assert np.all(rec.tau[:4] == 0.0)


class _Slow:
    """A step that sleeps twice the 1 ms control period."""

    name = "slow"

    def reset(self) -> None:
        pass

    def step(self, ref: Reference, meas: JointState, dt: float) -> np.ndarray:
        import time

        time.sleep(2 * dt)
        return np.zeros(2)


def test_overruns_are_counted_in_lockstep_without_a_stop(virtual_channel: str) -> None:
    rec = _run(_Slow(), virtual_channel, duration_s=0.01)
    assert not rec.partial and rec.cycles == 10
    assert rec.controller_overruns == 10  # every step slept 2 ms > its 1 ms period


# --- through canarm play (the CLI, the session, the result files) ----------------------------


def _play(out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CANARM, "play", "--out", str(out), "--quiet", *args],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=ROOT,
    )


@pytest.mark.crossprocess
def test_the_example_pd_runs_and_its_torques_are_its_law(tmp_path: Path) -> None:
    spec = "docs/examples/pd_controller.py:PD"
    res = _play(tmp_path, "--controller", spec, "--scenario", "ideal", "--duration", "1")
    assert res.returncode == 0, res.stderr
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["controller"] == spec and metrics["preset"] == "default"
    assert metrics["controller_overruns"] >= 0 and not metrics["partial"]
    trace = np.genfromtxt(tmp_path / "trace.csv", delimiter=",", names=True)
    assert len(trace) == 1000
    ref = load_trajectory("circle", ARM).sample(np.arange(1000) / 1000.0)
    q_ref = np.column_stack([trace["q1_ref"], trace["q2_ref"]])
    assert np.array_equal(q_ref, ref.q)  # the trace holds the reference exactly
    q = np.column_stack([trace["q1_meas"], trace["q2_meas"]])
    dq = np.column_stack([trace["dq1_meas"], trace["dq2_meas"]])
    kp, kd = np.array([2000.0, 500.0]), np.array([300.0, 70.0])  # the example's defaults
    gravity = np.array([ARM.gravity(row) for row in q])
    tau = kp * (ref.q - q) + kd * (ref.dq - dq) + gravity  # no torque limit in the default host
    assert np.array_equal(np.column_stack([trace["tau1"], trace["tau2"]]), tau)


@pytest.mark.crossprocess
def test_a_raising_controller_file_ends_play_with_one_line_exit_1_and_safe_drives(
    tmp_path: Path,
) -> None:
    ctl = _write(
        tmp_path / "pd.py",
        """
        import numpy as np

        class PD:
            def __init__(self, model):
                self.k = 0
            def reset(self):
                self.k = 0
            def step(self, ref, meas, dt):
                self.k += 1
                if self.k == 123:
                    raise ValueError("singular gain matrix")
                return 100.0 * (ref.q - meas.q)
        """,
    )
    out = tmp_path / "out"
    res = _play(out, "--controller", f"{ctl}:PD", "--duration", "1")
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr
    why = (
        f"controller '{ctl}:PD' raised ValueError: singular gain matrix (pd.py line 12) "
        "at cycle 123, t = 0.122 s"
    )
    assert res.stderr.strip() == f"canarm: run stopped early ({why}); results kept"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["partial"] is True and metrics["stop_kind"] == "controller"
    assert metrics["stop_reason"] == why and metrics["cycles"] == 122
    assert len((out / "trace.csv").read_text().splitlines()) == 1 + 122
    disarmed = {d["node"]: d["reason"] for d in metrics["emulator"]["disarms"]}
    assert disarmed == {0: "requested", 1: "requested"}  # both axes to IDLE by the host


@pytest.mark.crossprocess
def test_a_controller_persistently_over_its_period_stops_a_realtime_run(tmp_path: Path) -> None:
    ctl = _write(
        tmp_path / "slow.py",
        """
        import time
        import numpy as np

        class Slow:
            def __init__(self, model):
                self.model = model
            def reset(self):
                pass
            def step(self, ref, meas, dt):
                time.sleep(2 * dt)
                return self.model.gravity(meas.q)
        """,
    )
    res = _play(tmp_path, "--controller", f"{ctl}:Slow", "--mode", "realtime", "--duration", "2")
    assert res.returncode == 1, res.stderr
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    # every step sleeps 2 ms > the 1 ms period: stopped after more than the feedback hold's
    # 100 cycles of them in a row
    assert metrics["stop_kind"] == "controller" and metrics["partial"] is True
    assert metrics["controller_overruns"] == 101 and metrics["cycles"] == 100
    assert "overran the 1 ms control period on 101 consecutive cycles" in metrics["stop_reason"]


@pytest.mark.parametrize("command", ["play", "compare", "faults", "bench"])
def test_every_command_refuses_a_bad_controller_in_one_line(command: str, tmp_path: Path) -> None:
    from click.testing import CliRunner

    from host.cli.main import main

    args = [command, "--controller", "missing.py:PD", "--out", str(tmp_path / "out")]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2
    assert (
        result.output.strip()
        == "canarm: error: controller 'missing.py:PD': no such file missing.py"
    )
    assert not (tmp_path / "out").exists()  # refused before anything ran or was written


@pytest.mark.crossprocess
def test_a_fault_campaign_runs_a_user_controller(tmp_path: Path) -> None:
    from host.cli.faults import faults_command
    from host.studies.campaign import CampaignRun

    spec = f"{EXAMPLE}:PD"
    runs = [
        CampaignRun("none", "baseline", "", duration_s=0.3),
        CampaignRun("drop", "0.05", "drop=0.05", duration_s=0.3),
    ]
    assert faults_command(tmp_path, True, 2, runs=runs, controller=(spec, None)) == 0
    report = (tmp_path / "report.md").read_text()
    assert f"({spec} (default) on 'circle'" in report
    stored = json.loads((tmp_path / "runs" / f"{runs[1].run_id}.json").read_text())
    assert stored["spec"]["controller"] == [spec, "default"]
    assert stored["spec"]["gains"]["origin"]["file"] == str(EXAMPLE)
