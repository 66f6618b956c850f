"""What a wheel of cacto holds (from pyproject.toml's package discovery): the library packages and their data, no
top-level ``baselines`` or ``benchmarks``; and the dependencies are compatible ranges (the lock holds the pins)."""

import tomllib
from pathlib import Path

import setuptools
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_the_wheel_holds_the_library_only():
    find = PYPROJECT["tool"]["setuptools"]["packages"]["find"]
    packages = setuptools.find_packages(where=str(ROOT), include=find["include"])
    assert {p.split(".")[0] for p in packages} == {"cacto_envs", "cacto_algo"}
    assert "cacto_algo.trajopt" in packages and "cacto_envs.adapters" in packages
    # the data the installed CLI and envs read
    data = PYPROJECT["tool"]["setuptools"]["package-data"]
    for package, patterns in data.items():
        for pattern in patterns:
            assert list((ROOT / package).glob(pattern)), (package, pattern)
    assert "data/*.json" in data["cacto_algo"] and (ROOT / "cacto_algo" / "data" / "reference_optimum.json").is_file()
    assert PYPROJECT["project"]["scripts"]["cacto"] == "cacto_algo.cli:main"


def test_dependencies_are_ranges():
    project = PYPROJECT["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for items in project["optional-dependencies"].values():
        reqs += [Requirement(r) for r in items if not r.startswith("cacto[")]
    pinned = sorted(r.name for r in reqs if any(s.operator == "==" for s in r.specifier))
    assert pinned == ["ruff"], pinned  # the formatter's output is pinned on purpose
    lock = {line.split("==")[0] for line in (ROOT / "requirements.lock").read_text().splitlines() if "==" in line}
    for r in reqs:
        if r.name != "ray":  # an optional extra outside the tested set
            assert r.name in lock, r.name
