"""host.toml's ``[commissioned]`` table: what ``canarm commission --write`` stamps its file with,
and the warning a run on real drives gives for a config without one."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from host.commission.result import JointMapping, render_host_config
from host.config import load_host_config, uncommissioned_warning
from host.errors import ConfigError

JOINTS = "[[joint]]\nnode_id = 0\ntorque_limit_nm = 200.0\n[[joint]]\nnode_id = 1\n"


def test_a_hand_written_config_gets_the_offset_warning(tmp_path: Path) -> None:
    path = tmp_path / "host.toml"
    path.write_text(JOINTS, encoding="utf-8")
    config = load_host_config(path)
    assert config.commissioned is None
    line = uncommissioned_warning(config)
    assert line is not None and "zero_offset_rad is not" in line and "\n" not in line


def test_the_written_config_carries_its_stamp_and_reads_back(tmp_path: Path) -> None:
    nominal = tmp_path / "nominal.toml"
    nominal.write_text(JOINTS, encoding="utf-8")
    found = [
        JointMapping(0, -1, 9.0, 0.001, 0.3, 0.01, 0.0),
        JointMapping(1, 1, 1.0, 0.001, 0.0, 0.01, 0.0),
    ]
    stamp = {"by": "canarm commission", "at": "2026-12-21T20:00:00Z", "mode": "lockstep",
             "residual_nm": 0.114}  # fmt: skip
    text = render_host_config(found, nominal, load_host_config(nominal), "a note", stamp)
    written = tmp_path / "found.toml"
    written.write_text(text, encoding="utf-8")
    config = load_host_config(written)
    assert config.commissioned == stamp
    assert uncommissioned_warning(config) is None
    j1 = config.joints[0]
    assert (j1.direction, j1.gear_ratio, j1.zero_offset_rad) == (-1, 9.0, 0.3)
    assert j1.torque_limit_nm == 200.0 and math.isinf(config.joints[1].torque_limit_nm)


@pytest.mark.parametrize(
    ("table", "says"),
    [
        ('[commissioned]\nwho = "me"\n', "unknown key 'who'"),
        ("[commissioned]\nresidual_nm = true\n", "residual_nm: expected a float"),
        ("[commissioned]\nat = 3\n", "at: expected a str"),
        ("commissioned = 1\n", "must be a table"),
    ],
)
def test_a_bad_stamp_is_one_config_error(tmp_path: Path, table: str, says: str) -> None:
    path = tmp_path / "host.toml"
    path.write_text(table + JOINTS, encoding="utf-8")
    with pytest.raises(ConfigError, match=says):
        load_host_config(path)
