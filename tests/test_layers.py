"""The package layers of DESIGN.md, as the import-linter contract in pyproject.toml states them."""

import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "orchardnav"


def _contract() -> dict:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    (contract,) = [c for c in config["contracts"] if c["type"] == "layers"]
    return contract


def _named(contract: dict) -> set[str]:
    """Every module a layer names, optional ones included, relative to the container."""
    return {tail.strip().strip("()") for layer in contract["layers"] for tail in re.split(r"[|:]", layer)}


def test_imports_follow_the_layers():
    lint = Path(sys.executable).with_name("lint-imports")
    r = subprocess.run([str(lint), "--no-cache", "--no-logo"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_contract_names_every_package_and_root_module():
    contract = _contract()
    assert contract["containers"] == ["orchardnav"]
    packages = {p.parent.name for p in PACKAGE.glob("*/__init__.py")}
    modules = {p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    missing = (packages | modules) - _named(contract)
    assert not missing, f"not in the layers contract in pyproject.toml: {sorted(missing)}"


def test_contract_ignores_no_imports():
    # Function-level and TYPE_CHECKING imports count, and no import is excused.
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    assert not config.get("exclude_type_checking_imports", False)
    assert "ignore_imports" not in _contract()
