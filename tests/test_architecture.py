"""The house plan's rules that import-linter does not express: firmware_model on the
standard library alone (import-linter can forbid named packages, not allow only some), the
host's top level kept small, and long modules only where their docstring says why."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dbc", "firmware_model", "drive_emulator", "host")
LONG_LINES = 500
MAX_LONG_MODULES = 4
MAX_HOST_TOP_LEVEL = 10


def _modules(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*.py") if "__pycache__" not in p.parts)


def _imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_firmware_model_imports_only_the_standard_library() -> None:
    allowed = set(sys.stdlib_module_names) | {"firmware_model", "__future__"}
    found = {
        f"{p.relative_to(ROOT)}: {name}"
        for p in _modules("firmware_model")
        for name in _imported_roots(p) - allowed
    }
    assert not found


def test_the_hosts_top_level_holds_at_most_ten_modules() -> None:
    top = [p.name for p in (ROOT / "host").glob("*.py")]
    assert len(top) <= MAX_HOST_TOP_LEVEL, sorted(top)


def test_long_modules_are_few_and_say_why() -> None:
    """Modules over 500 lines are at most four, and each one's docstring says why it is
    longer than the house's module size (a compiled kernel, one state machine)."""
    long = {}
    for package in PACKAGES:
        for p in _modules(package):
            lines = p.read_text(encoding="utf-8").count("\n")
            if lines > LONG_LINES:
                long[str(p.relative_to(ROOT))] = ast.get_docstring(ast.parse(p.read_text()))
    assert len(long) <= MAX_LONG_MODULES, sorted(long)
    for name, doc in long.items():
        assert doc and "longer than the house's module size" in doc.lower(), name
