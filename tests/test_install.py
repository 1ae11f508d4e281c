"""The package as a user installs it: the wheel built, installed into a fresh venv, used from elsewhere.

The other tests use the checkout (an editable install), where every file of the repository is at
hand; these build the real wheel (``pip wheel`` with this venv's setuptools: nothing is downloaded)
from a copy of the checkout, so that the build leaves nothing in it. They check that the wheel
holds every file a bundled scenario may name, and, installed with ``--no-deps`` into a fresh venv,
that from a folder outside the checkout ``jsbnav list`` shows every bundled scenario valid,
``jsbnav validate`` finds each by its name, and ``jsbnav run`` flies the default one.

The fresh venv borrows this venv's dependencies, offline and in a second: its site-packages gets a
link to each installed distribution of this one but jsbnav's own (the editable install's finder
and ``.pth`` files stay out). Links rather than one ``.pth`` line to this site-packages: JSBSim
finds its root folder (its aircraft) only in the interpreter's own site-packages.
"""

from __future__ import annotations

import json
import re
import shutil
import site
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from jsbnav.scenario import load_scenario
from jsbnav.sim.aircraft import find_aircraft
from jsbnav.sim.fdm import jsbsim_root
from jsbnav.sim.script import read_script

from .helpers import REPO

pytestmark = pytest.mark.slow

# The checkout's folders that travel in the wheel -> where they are in it
DATA_TREES = {"scenarios": "jsbnav/scenarios", "aircraft_configs": "jsbnav/aircraft_configs"}
# What is not the project's source (.gitignore's patterns, and virtual environments of any name)
NOT_SOURCES = shutil.ignore_patterns(".git", ".venv*", "venv", ".tox", "build", "runs", "*.egg-info", "__pycache__",
                                     ".pytest_cache", "*.so", "*.pyc", "*.whl", "JSBout*.csv")


def _run(argv: list, cwd: Path, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    done = subprocess.run([str(a) for a in argv], capture_output=True, text=True, cwd=cwd, timeout=timeout_s)
    assert done.returncode == 0, f"{argv}: exit {done.returncode}\n{done.stdout}\n{done.stderr}"
    return done


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel built from a copy of the checkout."""
    source = tmp_path_factory.mktemp("source") / "jsbnav"
    shutil.copytree(REPO, source, ignore=NOT_SOURCES)
    out = tmp_path_factory.mktemp("wheel")
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation", "--no-index",
          "--wheel-dir", out, source], cwd=out, timeout_s=300.0)
    (built,) = out.glob("jsbnav-*.whl")
    return built


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed; its bin/ folder."""
    venv = tmp_path_factory.mktemp("venv")
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=venv)
    python = venv / "bin" / "python"
    # the wheel first, into a venv that has nothing else: pip sees no jsbnav installed already
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--quiet", "--no-deps", "--no-index", wheel], cwd=venv)
    purelib = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], cwd=venv).stdout.strip())
    for site_packages in map(Path, site.getsitepackages()):
        for entry in site_packages.iterdir():
            if not (entry.name.startswith(("jsbnav", "__editable__", "__pycache__")) or entry.suffix == ".pth"
                    or (purelib / entry.name).exists()):
                (purelib / entry.name).symlink_to(entry)
    return venv / "bin"


@pytest.fixture
def elsewhere(tmp_path) -> Path:
    """A working folder outside the checkout."""
    assert not tmp_path.resolve().is_relative_to(REPO)
    return tmp_path


def _wheel_names(wheel: Path) -> set[str]:
    with zipfile.ZipFile(wheel) as z:
        return set(z.namelist())


def test_the_wheel_holds_every_data_file_and_module_of_the_checkout(wheel):
    names = _wheel_names(wheel)
    expected = {f"{inside}/{p.relative_to(REPO / tree).as_posix()}"
                for tree, inside in DATA_TREES.items() for p in (REPO / tree).rglob("*") if p.is_file()}
    expected |= {p.relative_to(REPO).as_posix() for p in (REPO / "jsbnav").rglob("*.py")}
    assert expected - names == set()
    shipped_data = {n for n in names if n.startswith(tuple(f"{inside}/" for inside in DATA_TREES.values()))}
    assert shipped_data - expected == set()  # nothing but the checkout's files (no build leftovers)


def _named_files(path: Path) -> set[Path]:
    """Every file a scenario names: what its run reads (script, mission, parameter and controls
    files, any other absolute path its resolved form holds) and the files of its aircraft."""
    s = load_scenario(path)
    named = {Path(s.flight.script)}
    named |= {Path(p) for p in (s.ardupilot.mission, s.px4 and s.px4.params_file, s.hil and s.hil.controls) if p}

    def walk(value):
        if isinstance(value, dict):
            for v in value.values():
                yield from walk(v)
        elif isinstance(value, (list, tuple)):
            for v in value:
                yield from walk(v)
        elif isinstance(value, str) and value.startswith("/") and Path(value).is_file():
            yield Path(value)

    named |= set(walk(s.resolved()))
    aircraft = read_script(s.flight.script).aircraft
    named |= {p for p in (find_aircraft(aircraft, s.flight.script) / aircraft).rglob("*") if p.is_file()}
    return {p.resolve() for p in named}


def test_every_file_a_bundled_scenario_names_is_in_the_wheel(wheel):
    names = _wheel_names(wheel)
    bundled = sorted((REPO / "scenarios").glob("*.toml"))
    assert len(bundled) >= 13
    jsbsim = jsbsim_root().resolve()
    for scenario in bundled:
        for path in _named_files(scenario):
            if path.is_relative_to(jsbsim):  # JSBSim's own aircraft and scripts come with the jsbsim package
                continue
            tree = next((t for t in DATA_TREES if path.is_relative_to(REPO / t)), None)
            assert tree is not None, f"{scenario.name} names {path}, outside the folders that ship ({', '.join(DATA_TREES)})"
            assert f"{DATA_TREES[tree]}/{path.relative_to(REPO / tree).as_posix()}" in names, f"{scenario.name}: {path}"


def _requirement(text: str) -> tuple[str, frozenset[str]]:
    """``jsbsim>=1.3,<1.4`` -> ("jsbsim", {">=1.3", "<1.4"}), whatever the order and spacing."""
    name, specs = re.fullmatch(r"([A-Za-z0-9._-]+)(.*)", text.replace(" ", "")).groups()
    return name.lower(), frozenset(s for s in specs.split(",") if s)


def test_the_installed_jsbnav_is_the_wheel_with_its_dependencies(installed, elsewhere):
    probe = (
        "import importlib, importlib.metadata as m, json, re, jsbnav\n"
        "requires = [r for r in m.requires('jsbnav') if 'extra ==' not in r]\n"
        "imported = {}\n"
        "for r in requires:\n"  # a distribution's packages: the top folders of its files that are Python names
        "    d = m.distribution(re.match(r'[A-Za-z0-9._-]+', r).group(0))\n"
        "    tops = sorted({f.parts[0] for f in d.files if len(f.parts) > 1 and f.parts[0].isidentifier()\n"
        "                   and not f.parts[0].startswith('_')})\n"
        "    imported[d.name] = [importlib.import_module(t).__name__ for t in tops]\n"
        "print(json.dumps({'file': jsbnav.__file__, 'version': jsbnav.__version__, 'metadata_version': m.version('jsbnav'),\n"
        "                  'requires': requires, 'imported': imported}))\n"
    )
    found = json.loads(_run([installed / "python", "-c", probe], cwd=elsewhere).stdout)
    assert Path(found["file"]).is_relative_to(installed.parent), found["file"]
    assert found["version"] == found["metadata_version"]
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    assert {_requirement(r) for r in found["requires"]} == {_requirement(r) for r in declared}
    assert all(found["imported"][d] for d in found["imported"]), found["imported"]  # each one imports


def test_from_elsewhere_every_bundled_scenario_is_valid_by_its_name(installed, elsewhere):
    listed = _run([installed / "jsbnav", "list"], cwd=elsewhere).stdout
    assert "INVALID" not in listed, listed
    names = [line.split()[0] for line in listed.splitlines() if line.startswith("  ") and line.split()[0].endswith(".toml")]
    assert sorted(names) == sorted(p.name for p in (REPO / "scenarios").glob("*.toml"))
    done = _run([installed / "jsbnav", "validate", *names], cwd=elsewhere, timeout_s=300.0)
    ok = [line for line in done.stdout.splitlines() if line.startswith("ok: ")]
    assert len(ok) == len(names)
    assert all(Path(line.split()[1].rstrip(":")).is_relative_to(installed.parent) for line in ok), ok


def test_from_elsewhere_the_default_scenario_flies(installed, elsewhere):
    _run([installed / "jsbnav", "run", "--out", elsewhere / "run", "--quiet"], cwd=elsewhere, timeout_s=300.0)
    summary = json.loads((elsewhere / "run" / "summary.json").read_text())
    assert summary["status"] == "completed"
    assert summary["scenario"]["file"].startswith(str(installed.parent))
