"""The installed packages stand alone: every module of cacto_envs and cacto_algo imports with ``baselines`` and
``benchmarks`` (checkout-only, not in the wheel) unimportable, and no module names them in an import statement;
cacto_envs never imports cacto_algo.

The import check runs in a subprocess from an empty temporary directory, without PYTHONPATH, so only the
installed packages (the wheel's, or the editable install's mapping of the same two packages) are importable; a
``sys.meta_path`` finder in front of all others raises ImportError for ``baselines`` and ``benchmarks``. A module
whose optional extra is absent (torch and its companions, ray) is reported as skipped, not failed.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cacto_envs", "cacto_algo")
CHECKOUT_ONLY = ("baselines", "benchmarks")
#: top-level modules of the optional extras (pyproject's ``torch`` and ``ray``)
OPTIONAL = ("torch", "torchrl", "tensordict", "stable_baselines3", "ray")

SCRIPT = r"""
import importlib, importlib.util, json, sys
from pathlib import Path

BLOCKED = {blocked!r}
OPTIONAL = {optional!r}


class CheckoutOnly:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{{name}} is not installed (checkout only)")
        return None


sys.meta_path.insert(0, CheckoutOnly())
sys.path = [p for p in sys.path if p not in ("", ".") and Path(p).resolve() != Path.cwd().resolve()]
report = {{"imported": [], "skipped": {{}}, "failed": {{}}, "locations": {{}}, "blocked": []}}
for name in BLOCKED:
    try:
        importlib.import_module(name)
    except ImportError:
        report["blocked"].append(name)
for package in {packages!r}:
    spec = importlib.util.find_spec(package)
    report["locations"][package] = list(spec.submodule_search_locations)
    names = []
    for location in spec.submodule_search_locations:
        for path in sorted(Path(location).rglob("*.py")):
            parts = path.relative_to(location).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            names.append(".".join((package, *parts)))
    for name in names:
        try:
            importlib.import_module(name)
            report["imported"].append(name)
        except ModuleNotFoundError as e:
            root = (e.name or "").split(".")[0]
            if root in OPTIONAL:
                report["skipped"][name] = root
            else:
                report["failed"][name] = repr(e)
        except Exception as e:
            report["failed"][name] = repr(e)
print(json.dumps(report))
"""


@pytest.mark.slow  # ~25 s: imports every module (jax, brax, mujoco, casadi, torch) in a fresh interpreter; the default
# run keeps the static checks below (no installed module names baselines or benchmarks)
def test_every_installed_module_imports_without_the_checkout_only_packages(tmp_path):
    script = SCRIPT.format(blocked=CHECKOUT_ONLY, optional=OPTIONAL, packages=PACKAGES)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["JAX_PLATFORMS"] = env.get("JAX_PLATFORMS", "cpu")
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["blocked"] == list(CHECKOUT_ONLY)
    assert report["failed"] == {}, report["failed"]
    assert "cacto_algo.aliengo.tracker_runs" in report["imported"]
    assert "cacto_algo.cat.brax_ppo" in report["imported"]
    assert set(report["skipped"].values()) <= set(OPTIONAL)
    # nothing was picked up from the temporary directory, and every module was seen
    for locations in report["locations"].values():
        assert all(Path(p).resolve() != tmp_path.resolve() for p in locations)
    total = sum(1 for package in PACKAGES for _ in (ROOT / package).rglob("*.py"))
    assert len(report["imported"]) + len(report["skipped"]) == total


def _imported_roots(path: Path) -> set[str]:
    """The top-level names of every import statement of a source file (at any depth: lazy imports too)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


@pytest.mark.parametrize("package", PACKAGES)
def test_no_installed_module_imports_a_checkout_only_package(package):
    offenders = {
        str(path.relative_to(ROOT)): sorted(_imported_roots(path) & set(CHECKOUT_ONLY))
        for path in sorted((ROOT / package).rglob("*.py"))
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_cacto_envs_imports_nothing_of_cacto_algo():
    offenders = [
        str(path.relative_to(ROOT))
        for path in sorted((ROOT / "cacto_envs").rglob("*.py"))
        if "cacto_algo" in _imported_roots(path)
    ]
    assert offenders == []
