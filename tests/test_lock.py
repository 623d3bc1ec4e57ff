"""requirements.lock: exact versions that `make` and CI install, within pyproject's ranges.

reports/versions.json (validate/report.py `versions`) must change only when the lock does: every
package it records is pinned, and the environment the tests run in is the locked one.
"""

from __future__ import annotations

import importlib.metadata as md
import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from validate.report import versions

ROOT = Path(__file__).resolve().parent.parent
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([0-9][^\s;#]*)$")


def _pins():
    pins = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        m = PIN.match(line.strip())
        assert m, f"not an exact pin: {line!r}"
        name = canonicalize_name(m[1])
        assert name not in pins, f"{name} pinned twice"
        pins[name] = m[2]
    return pins


def _requirements():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return [Requirement(r) for r in project["dependencies"]
            + project["optional-dependencies"]["dev"]]


def test_every_direct_dependency_is_pinned_inside_its_range():
    pins = _pins()
    for req in _requirements():
        name = canonicalize_name(req.name)
        assert name in pins, f"{name} is not in requirements.lock"
        assert req.specifier.contains(pins[name], prereleases=True), (name, pins[name])


def test_lock_leaves_out_the_package_itself():
    assert "tripteron-rps" not in _pins()


def test_reported_versions_are_the_locked_ones(monkeypatch):
    # the package itself may run from the checkout (PYTHONPATH), not installed
    real = md.version
    monkeypatch.setattr(md, "version", lambda n: "0" if n == "tripteron-rps" else real(n))
    pins = _pins()
    reported = {k: v for k, v in versions().items() if k not in ("tripteron-rps", "python")}
    assert {"numpy", "mujoco", "pin"} <= set(reported)
    for name, version in reported.items():
        assert pins[canonicalize_name(name)] == version, f"{name}: installed {version}, " \
            f"locked {pins[canonicalize_name(name)]}: reinstall (make venv) or make lock"


def test_locked_runtime_helpers_are_installed_at_their_pins():
    pins = _pins()
    for name in ("threadpoolctl", "tqdm", "hypothesis"):
        assert md.version(name) == pins[name], name


def test_make_and_ci_install_from_the_lock():
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^\$\(STAMP\):.*\$\(LOCK\)", makefile, re.M), "stamp must depend on lock"
    assert '-m pip install -q -c $(LOCK) -e ".[dev]"' in makefile
    assert re.search(r"^make test$", (ROOT / ".ci" / "run").read_text(), re.M)
