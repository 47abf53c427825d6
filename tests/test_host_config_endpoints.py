"""host.toml's per-joint ``endpoints_json``: a drive's endpoint table, relative to the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from host.config import load_host_config
from host.errors import ConfigError

JOINTS = """
[[joint]]
node_id = 0
endpoints_json = {table}
[[joint]]
node_id = 1
"""


def _write(tmp_path: Path, table: str) -> Path:
    path = tmp_path / "cfg" / "host.toml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(JOINTS.format(table=table), encoding="utf-8")
    return path


def test_a_joints_table_is_found_beside_the_host_config(tmp_path: Path) -> None:
    path = _write(tmp_path, '"drive0.json"')
    (path.parent / "drive0.json").write_text("{}", encoding="utf-8")
    config = load_host_config(path)
    assert config.endpoint_tables == {0: path.parent / "drive0.json"}
    assert config.joints[0].node_id == 0  # the key is the drive's, not the joint's mapping


def test_no_table_key_means_no_tables(tmp_path: Path) -> None:
    path = tmp_path / "host.toml"
    path.write_text("[[joint]]\nnode_id = 0\n[[joint]]\nnode_id = 1\n", encoding="utf-8")
    assert load_host_config(path).endpoint_tables == {}
    assert load_host_config(None).endpoint_tables == {}


@pytest.mark.parametrize(
    ("table", "says"),
    [('"missing.json"', "no file"), ("3", "expected a file name"), ('""', "expected a file")],
)
def test_a_bad_table_is_one_config_error(tmp_path: Path, table: str, says: str) -> None:
    path = _write(tmp_path, table)
    with pytest.raises(ConfigError, match=r"joint\[0\]\.endpoints_json: " + says):
        load_host_config(path)


def test_an_unknown_joint_key_lists_endpoints_json_as_allowed(tmp_path: Path) -> None:
    path = tmp_path / "host.toml"
    path.write_text("[[joint]]\nnode_id = 0\nendpoint = 1\n[[joint]]\nnode_id = 1\n")
    with pytest.raises(ConfigError, match="endpoints_json"):
        load_host_config(path)
