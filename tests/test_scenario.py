"""Scenario loading: built-ins, and strict errors that name the offending key."""

from __future__ import annotations

import dataclasses
import math
import re
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drive_emulator import Scenario, ScenarioError, load_scenario, parse_scenario
from drive_emulator.scenario import BUILTIN_SCENARIOS
from drive_emulator.scenario_values import RANGES, number_text
from firmware_model import AxisConfig

BASE = """
[[drive]]
node_id = 0
joint = 1
[[drive]]
node_id = 1
joint = 2
"""


def test_builtins_load_with_the_papers_arm() -> None:
    for name in ("ideal", "default"):
        s = load_scenario(name)
        assert s.arm.link1.mass_kg == 15.0 and s.arm.link2.mass_kg == 6.0
        assert s.arm.link1.inertia_com_kgm2 == pytest.approx(15.0 / 12.0)
        # Table 2's I = m l^2 / 3 about the joint: the parallel-axis theorem on the rod.
        i1 = s.arm.link1.inertia_com_kgm2 + s.arm.link1.mass_kg * s.arm.link1.com_m**2
        assert i1 == pytest.approx(5.0)
        assert [d.node_id for d in s.drives] == [0, 1]
        assert s.substep_hz >= 5000


def test_ideal_and_default_differ_where_the_issue_says() -> None:
    ideal, default = load_scenario("ideal"), load_scenario("default")
    assert all(math.isinf(d.firmware.current_bandwidth_rad_s) for d in ideal.drives)
    assert all(d.firmware.encoder_cpr == 65536 for d in default.drives)
    assert ideal.arm.link1.coulomb_friction_nm == 0.0 < default.arm.link1.coulomb_friction_nm
    assert all(d.firmware.torque_limit_nm <= 240.0 for d in default.drives)


def test_a_path_loads(tmp_path: Path) -> None:
    p = tmp_path / "mine.toml"
    p.write_text('name = "mine"\n' + BASE)
    assert load_scenario(str(p)).name == "mine"


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("bogus = 1\n" + BASE, "unknown key 'bogus'"),
        (
            "[physics]\nsubstep_hz = 1000\n" + BASE,
            "physics.substep_hz: 1000 is outside the accepted range 5000..1e+06 Hz",
        ),
        ("[arm.link1]\nmass_kg = 1\n" + BASE, "missing required key 'length_m'"),
        (BASE + "[drive.firmware]\ncurrent_limt_a = 3\n", "unknown key 'current_limt_a'"),
        (BASE + "[drive.firmware]\nencoder_cpr = 'many'\n", "encoder_cpr: expected an integer"),
        (BASE.replace("joint = 2", "joint = 1"), "two drives move the same joint"),
        (BASE + '[[disturbance]]\nkind = "wind"\n', "disturbance[0].kind"),
        ("", "at least one [[drive]]"),
        ("x = [", "not valid TOML"),
    ],
)
def test_bad_scenarios_name_the_problem(tmp_path: Path, text: str, fragment: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError, match=None) as info:
        load_scenario(str(p))
    assert fragment in str(info.value)
    assert "\n" not in str(info.value)


def test_unknown_name_lists_the_builtins() -> None:
    with pytest.raises(ScenarioError, match="ideal, default"):
        load_scenario("nonesuch")


def test_disturbance_values() -> None:
    import tomllib

    data = tomllib.loads(
        BASE
        + '[[disturbance]]\nkind = "tip_force"\naxis = "y"\namplitude = 2.0\nfrequency_hz = 0.5\n'
    )
    (d,) = parse_scenario(data).disturbances
    assert d.value(0.5) == pytest.approx(2.0)  # sin(pi/2)
    assert d.value(1.0) == pytest.approx(0.0, abs=1e-12)


def test_base_merges_tables_and_replaces_arrays(tmp_path: Path) -> None:
    p = tmp_path / "heavy.toml"
    p.write_text(
        'base = "default"\nname = "heavy"\n[arm]\npayload_kg = 2.0\n'
        "[arm.link2]\nmass_kg = 7.0\nlength_m = 1.0\ncom_m = 0.5\ninertia_com_kgm2 = 0.6\n"
        '[[disturbance]]\nkind = "joint_torque"\njoint = 2\namplitude = 1.0\n'
    )
    s = load_scenario(str(p))
    base = load_scenario("default")
    assert s.name == "heavy" and s.arm.payload_kg == 2.0 and s.arm.link2.mass_kg == 7.0
    assert s.arm.link1 == base.arm.link1 and s.drives == base.drives
    assert len(s.disturbances) == 1


def test_a_file_on_a_base_is_named_by_the_file_unless_it_names_itself(tmp_path: Path) -> None:
    p = tmp_path / "light-payload.toml"
    p.write_text('base = "default"\n[arm]\npayload_kg = 0.5\n')
    s = load_scenario(str(p))
    assert s.name == "light-payload" and s.description == "default with light-payload.toml"
    assert load_scenario("case1").name == "case1"  # the built-ins keep their own


def test_base_relative_path_and_loops(tmp_path: Path) -> None:
    (tmp_path / "a.toml").write_text('base = "b.toml"\n')
    (tmp_path / "b.toml").write_text('base = "a.toml"\n')
    with pytest.raises(ScenarioError, match="loops back"):
        load_scenario(str(tmp_path / "a.toml"))
    (tmp_path / "c.toml").write_text('base = "d.toml"\nname = "c"\n')
    (tmp_path / "d.toml").write_text(BASE)
    assert load_scenario(str(tmp_path / "c.toml")).name == "c"


def test_paper_disturbance_cases() -> None:
    c1, c2 = load_scenario("case1"), load_scenario("case2")
    assert {(d.kind, d.joint, d.amplitude, d.frequency_hz) for d in c1.disturbances} == {
        ("joint_torque", 1, 2.285, 0.5),
        ("joint_torque", 2, 2.285, 0.5),
    }
    assert {(d.kind, d.axis, d.frequency_hz) for d in c2.disturbances} == {
        ("tip_force", "x", 0.5),
        ("tip_force", "y", 1.0),
    }
    assert c1.drives == load_scenario("default").drives


# --- accepted ranges -------------------------------------------------------------------------

DOCS = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"


def _toml(value: float) -> str:
    return str(value) if isinstance(value, int) else repr(value)  # repr: exact, inf as "inf"


def _setting(path: str, value: float) -> tuple[str, str]:
    """A file on ``base = "default"`` that sets the key ``path`` (RANGES' naming) to ``value``,
    and the key as the loader names it. Companion keys keep the rest valid: a centre of mass up
    to 100 m needs a 100 m link, a 1 cm link a centre of mass at 0, a 500 kHz disturbance the
    1 MHz substep rate."""
    head, _, key = path.rpartition(".")
    v = _toml(value)
    text = 'base = "default"\n'
    if head == "":
        return text + f"{key} = {v}\n", f"s.toml: {key}"
    if head in ("physics", "timing", "arm"):
        return text + f"[{head}]\n{key} = {v}\n", f"{head}.{key}"
    if head == "initial":
        return text + f"[initial]\n{key} = [0.0, {v}]\n", f"initial.{key}[1]"
    if head == "arm.link":
        link = {"mass_kg": "6.0", "length_m": "1.0", "com_m": "0.0", "inertia_com_kgm2": "0.5"}
        if key == "com_m":
            link["length_m"] = "100.0"
        link[key] = v
        body = "".join(f"{k} = {x}\n" for k, x in link.items())
        return text + "[arm.link2]\n" + body, f"arm.link2.{key}"
    if head in ("drive", "drive.firmware"):
        drive = {"node_id": "0", "joint": "1"}
        firmware = ""
        if head == "drive":
            drive[key] = v
        else:
            # The base's drive 0 is merged under it: free its watchdog and envelope, which
            # would otherwise bound watchdog_timeout_s and pos_*_rad by their cross checks.
            free = {"enable_watchdog": "false", "pos_min_rad": "-inf", "pos_max_rad": "inf"}
            free[key] = v
            firmware = "[drive.firmware]\n" + "".join(f"{k} = {x}\n" for k, x in free.items())
        body = "".join(f"{k} = {x}\n" for k, x in drive.items())
        return text + "[[drive]]\n" + body + firmware, f"drive[0].{path[len('drive.') :]}"
    assert head == "disturbance", path
    return (
        text + "[physics]\nsubstep_hz = 1000000\n"
        f'[[disturbance]]\nkind = "joint_torque"\njoint = 1\n{key} = {v}\n',
        f"disturbance[0].{key}",
    )


def _load(tmp: Path, text: str) -> Scenario:
    p = tmp / "s.toml"
    p.write_text(text)
    return load_scenario(str(p))


def _edges(path: str) -> list[tuple[str, float, float]]:
    """(which edge, a value just inside, the value just outside it) for each bound of a key."""
    r = RANGES[path]
    if r.integer:
        return [("low", int(r.low), int(r.low) - 1), ("high", int(r.high), int(r.high) + 1)]
    low, high = float(r.low), float(r.high)
    return [
        ("low", low, math.nextafter(low, -math.inf)),
        ("high", high, math.nextafter(high, math.inf)),
    ]


EDGES = [(path, *edge) for path in RANGES for edge in _edges(path)]


@pytest.mark.parametrize(
    ("path", "edge", "inside", "outside"), EDGES, ids=[f"{p}-{e}" for p, e, *_ in EDGES]
)
def test_a_value_just_inside_its_range_loads_and_just_outside_is_refused(
    tmp_path: Path, path: str, edge: str, inside: float, outside: float
) -> None:
    text, key = _setting(path, inside)
    _load(tmp_path, text)
    text, key = _setting(path, outside)
    with pytest.raises(ScenarioError) as info:
        _load(tmp_path, text)
    message = str(info.value)
    assert "\n" not in message
    expected = f"{key}: {number_text(outside)} is outside the accepted range"
    assert expected in message, message
    assert message.endswith(RANGES[path].describe()), message


@pytest.mark.parametrize(
    ("path", "value", "shown"),
    [
        (
            "arm.link.length_m",
            1e9,
            "arm.link2.length_m: 1e+09 is outside the accepted range 0.01..100 m",
        ),
        (
            "arm.payload_kg",
            1e300,
            "arm.payload_kg: 1e+300 is outside the accepted range 0..10000 kg",
        ),
        ("arm.link.mass_kg", 1e-300, "arm.link2.mass_kg: 1e-300 is outside the accepted range"),
        ("arm.link.coulomb_friction_nm", 1e200, "arm.link2.coulomb_friction_nm: 1e+200 is outside"),
        (
            "drive.firmware.torque_limit_nm",
            1e30,
            "drive[0].firmware.torque_limit_nm: 1e+30 is outside the accepted range "
            "0..1e+06 N*m, or inf",
        ),
        ("disturbance.phase_rad", -1e18, "disturbance[0].phase_rad: -1e+18 is outside"),
    ],
)
def test_the_absurd_values_of_the_issue_are_refused(
    tmp_path: Path, path: str, value: float, shown: str
) -> None:
    with pytest.raises(ScenarioError, match=re.escape(shown)):
        _load(tmp_path, _setting(path, value)[0])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_any_value_is_loaded_or_refused_by_its_range(data: st.DataObject) -> None:
    path = data.draw(st.sampled_from(sorted(RANGES)))
    r = RANGES[path]
    if r.integer:
        value: float = data.draw(st.integers(min_value=-(2**40), max_value=2**40))
    else:
        value = data.draw(st.floats(allow_nan=False, allow_infinity=False))
    text, key = _setting(path, value)
    with tempfile.TemporaryDirectory() as tmp:
        if r.accepts(value):
            _load(Path(tmp), text)
        else:
            with pytest.raises(ScenarioError, match=re.escape(f"{key}: {number_text(value)} is")):
                _load(Path(tmp), text)


@pytest.mark.parametrize("path", sorted(RANGES))
def test_inf_loads_exactly_where_it_loaded_before(tmp_path: Path, path: str) -> None:
    """inf keeps its AxisConfig meaning (no limit, an ideal loop, no envelope); elsewhere it is
    refused, naming the key."""
    r = RANGES[path]
    if r.integer:
        return  # TOML has no infinite integer
    for infinity in (math.inf, -math.inf):
        text, key = _setting(path, infinity)
        if infinity == r.infinite:
            _load(tmp_path, text)
        else:
            with pytest.raises(ScenarioError, match=re.escape(key.partition("[")[0])):
                _load(tmp_path, text)
    assert (path, r.infinite) in _INFINITE or r.infinite is None


_INFINITE = {
    ("drive.firmware.current_limit_margin_a", math.inf),
    ("drive.firmware.torque_limit_nm", math.inf),
    ("drive.firmware.current_bandwidth_rad_s", math.inf),
    ("drive.firmware.vel_limit_rad_s", math.inf),
    ("drive.firmware.vel_limit_tolerance", math.inf),
    ("drive.firmware.vel_ramp_rate_rad_s2", math.inf),
    ("drive.firmware.torque_ramp_rate_nm_s", math.inf),
    ("drive.firmware.vel_integrator_limit_nm", math.inf),
    ("drive.firmware.watchdog_timeout_s", math.inf),
    ("drive.firmware.absurd_torque_nm", math.inf),
    ("drive.firmware.pos_min_rad", -math.inf),
    ("drive.firmware.pos_max_rad", math.inf),
}
"""The firmware fields AxisConfig accepts inf for (no limit, an ideal loop), with that
infinity."""


def test_every_firmware_number_has_a_range_and_its_default_lies_in_it() -> None:
    defaults = AxisConfig()
    for f in dataclasses.fields(AxisConfig):
        value = getattr(defaults, f.name)
        if isinstance(value, bool) or f.name in ("control_mode", "input_mode"):
            continue
        r = RANGES[f"drive.firmware.{f.name}"]
        assert value is None or r.accepts(value), f.name
    assert {p for p in RANGES if p.startswith("drive.firmware.")} == {
        f"drive.firmware.{f.name}"
        for f in dataclasses.fields(AxisConfig)
        if not isinstance(getattr(defaults, f.name), bool)
        and f.name not in ("control_mode", "input_mode")
    }


@pytest.mark.parametrize(
    ("firmware", "shown"),
    [
        (
            "pos_min_rad = 1.0\npos_max_rad = 0.0\n",
            "drive[0].firmware.pos_min_rad: must be below pos_max_rad, got [1.0, 0.0]",
        ),
        (
            "enable_watchdog = true\nwatchdog_timeout_s = 0.0\n",
            "drive[0].firmware.watchdog_timeout_s: must be positive and finite, got 0.0",
        ),
        (
            "enable_watchdog = true\nwatchdog_timeout_s = inf\n",
            "drive[0].firmware.watchdog_timeout_s: must be positive and finite, got inf",
        ),
        ("control_mode = 9\n", "drive[0].firmware.control_mode: 9 is not emulated"),
        ("input_mode = 4\n", "drive[0].firmware.input_mode: 4 is not emulated"),
    ],
)
def test_the_firmwares_own_checks_name_the_key(tmp_path: Path, firmware: str, shown: str) -> None:
    text = 'base = "default"\n[[drive]]\nnode_id = 0\njoint = 1\n[drive.firmware]\n' + firmware
    with pytest.raises(ScenarioError) as info:
        _load(tmp_path, text)
    assert str(info.value).endswith(f"s.toml: {shown}"), str(info.value)


def test_a_disturbance_above_half_the_substep_rate_is_refused(tmp_path: Path) -> None:
    text = 'base = "default"\n[[disturbance]]\nkind = "tip_force"\naxis = "x"\n'
    assert _load(tmp_path, text + "frequency_hz = 4000.0\n").disturbances[0].frequency_hz == 4000
    with pytest.raises(ScenarioError) as info:
        _load(tmp_path, text + "frequency_hz = 4000.5\n")
    assert str(info.value).endswith(
        "disturbance[0].frequency_hz: 4000.5 Hz is above half the substep rate (4000 Hz): "
        "the physics cannot represent it"
    )


def test_the_builtins_and_the_docs_example_load_unchanged(tmp_path: Path) -> None:
    for name in BUILTIN_SCENARIOS:
        assert load_scenario(name).name == name
    (example,) = re.findall(r"```toml\n(.*?)```", DOCS.read_text(encoding="utf-8"), re.S)
    heavy = _load(tmp_path, example)
    assert heavy.arm.payload_kg == 2.0 and heavy.seed == 7
    assert [d.encoder_noise_counts_rms for d in heavy.drives] == [2.0, 2.0]


@pytest.mark.parametrize("path", sorted(RANGES))
def test_the_docs_give_each_range(path: str) -> None:
    key = path.rpartition(".")[2]
    rows = [line for line in DOCS.read_text(encoding="utf-8").splitlines() if line.startswith("|")]
    wanted = f"`{RANGES[path].describe()}`"
    named = (f"`{key}`", f"`{path}`")
    assert any(wanted in row and any(n in row for n in named) for row in rows), (path, wanted)
