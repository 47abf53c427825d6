"""Scenario loading: built-ins, and strict errors that name the offending key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from drive_emulator import ScenarioError, load_scenario, parse_scenario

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
        ("[physics]\nsubstep_hz = 1000\n" + BASE, "substep_hz must be at least 5000"),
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
