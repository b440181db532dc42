"""pyproject.toml installs every package of the source tree (a `pip install .` without the
editable install would otherwise miss one: beltgrip.security was missing), and
constraints.txt is the tested dependency set that setup.sh installs: every dependency
pinned with ==, so a fresh machine cannot pick up an untested release (OpenCV 5.1 did)."""

from __future__ import annotations

import re
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parent.parent
CONSTRAINTS = ROOT / "constraints.txt"


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _pins() -> dict[str, str]:
    """constraints.txt as {normalised name: version}; a line that is not `name==version`
    fails here, naming the line (a range would let a fresh machine drift again)."""
    pins: dict[str, str] = {}
    for n, line in enumerate(CONSTRAINTS.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([A-Za-z0-9.+!_-]+)", line)
        assert m, f"constraints.txt:{n}: {line!r} is not pinned as name==version"
        assert _norm(m[1]) not in pins, f"constraints.txt:{n}: {m[1]} pinned twice"
        pins[_norm(m[1])] = m[2]
    return pins


def _declared() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in project.get("optional-dependencies", {}).values():
        reqs += extra
    return [Requirement(r) for r in reqs]


def test_constraints_pin_every_dependency_of_pyproject_within_its_bounds() -> None:
    """A dependency added to pyproject.toml without a pin would install its newest release
    on a fresh machine; a pin outside the lower bounds would not install at all."""
    pins = _pins()
    for req in _declared():
        pin = pins.get(_norm(req.name))
        assert pin is not None, (
            f"{req.name} (pyproject.toml) is not pinned in constraints.txt: install it into "
            ".venv, run the tests, add `name==version` (docs/dependencies.md)"
        )
        assert req.specifier.contains(pin, prereleases=True), (
            f"constraints.txt pins {req.name}=={pin}, outside pyproject.toml's {req}"
        )


def test_setup_sh_installs_the_constraints() -> None:
    """The pins only help when the installs use them: setup.sh's pip installs into .venv
    (pip itself, then beltgrip with its dependencies) each carry -c constraints.txt."""
    lines = [
        ln
        for ln in (ROOT / "setup.sh").read_text().splitlines()
        if ln.strip().startswith(".venv/bin/python -m pip install")
    ]
    assert len(lines) >= 2, lines
    for ln in lines:
        assert "-c constraints.txt" in ln, f"setup.sh installs without the constraints: {ln}"


@pytest.mark.skipif(
    Path(sys.prefix).resolve() != (ROOT / ".venv").resolve(),
    reason="only in the .venv that setup.sh made (CI's): another environment has its own set",
)
def test_the_venv_holds_exactly_the_tested_set() -> None:
    """CI runs `./setup.sh test`: this shows that what passed is constraints.txt, version
    for version (a package upgraded by hand into .venv is named here)."""
    wrong = []
    for name, version in _pins().items():
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            have = "not installed"
        if have != version:
            wrong.append(f"{name}: constraints.txt {version}, .venv {have}")
    assert not wrong, "; ".join(wrong) + " (./setup.sh reinstalls the set, docs/dependencies.md)"


def test_every_package_folder_is_listed_in_pyproject() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = set()
    for name, folder in cfg["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            found.add(".".join((name, *rel.parts)))
    missing = found - listed
    assert not missing, f"packages not in pyproject.toml: {sorted(missing)}"
