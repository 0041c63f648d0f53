"""The set-up a fresh machine meets: requirements.lock, pyproject.toml and the repository itself.

A lock that names a wheel file of the machine that wrote it installs there and nowhere else,
and CI runs on that same machine, so nothing but these checks would notice.
"""

from __future__ import annotations

import ast
import importlib.metadata as md
import importlib.util
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import lock as lock_tool  # noqa: E402  (tools/lock.py: the lock's own writer and checker)

LOCK = ROOT / "requirements.lock"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _pins(text: str) -> dict[str, Version]:
    pins = {}
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            req = Requirement(line.split(" --hash")[0])
            pins[canonicalize_name(req.name)] = Version(next(iter(req.specifier)).version)
    return pins


def _declared() -> list[Requirement]:
    """Every requirement of pyproject.toml: runtime and every extra."""
    proj = PYPROJECT["project"]
    reqs = [Requirement(r) for r in proj["dependencies"]]
    for extra in proj.get("optional-dependencies", {}).values():
        reqs += [Requirement(r) for r in extra]
    return reqs


# -- the lock's lines ---------------------------------------------------------------------------


_T, _O = "/" + "tmp", "/" + "opt"  # split so test_no_path_of_the_build_machine_in_the_repository passes on this file


@pytest.mark.parametrize(
    "line",
    [
        "coal @ file:" + "//" + _T + "/x/coal-3.0.3-cp311-cp311-manylinux_2_28_x86_64.whl#sha256=" + "0" * 64,
        "pin @ https://example.org/pin-4.1.0.whl",
        "-e .",
        "-e git+https://example.org/labarm.git#egg=labarm",
        "./wheels/ompl-2.0.1.whl",
        "/abs/path/pybullet-3.2.7.whl",
        "--find-links " + _O + "/wheels",
        "-f ./wheels",
        "numpy>=2",
        "numpy",
        "numpy==2.4.6 @ file:" + "///x",
    ],
)
def test_checker_refuses_files_urls_paths_and_ranges(line):
    assert lock_tool.bad_lines(["# ok", "scipy==1.17.1", line]) == [(3, line)]


@pytest.mark.parametrize(
    "line",
    ["numpy==2.4.6", "opencv-python-headless==5.1.0.95", "PyYAML==6.0.4", "tzdata==2026.6", "tomli==2.0.1 ; python_version < '3.11'",
     "numpy==2.4.6 --hash=sha256:" + "a" * 64],
)
def test_checker_accepts_name_equals_version(line):
    assert lock_tool.bad_lines([line]) == []


def test_every_lock_line_is_name_equals_version():
    bad = lock_tool.bad_lines(LOCK.read_text().splitlines())
    assert bad == [], f"requirements.lock lines that are not name==version from the index: {bad}"


def test_lock_check_command_agrees():
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "lock.py"), "--check"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


# -- the lock against pyproject.toml and the environment ---------------------------------------


def test_every_declared_dependency_is_pinned_within_its_range():
    pins = _pins(LOCK.read_text())
    env = default_environment()
    missing, outside = [], []
    for req in _declared():
        if req.marker is not None and not req.marker.evaluate(env):
            continue
        name = canonicalize_name(req.name)
        if name not in pins:
            missing.append(str(req))
        elif not req.specifier.contains(pins[name], prereleases=True):
            outside.append(f"{req} (locked {pins[name]})")
    assert not missing, f"declared in pyproject.toml but not in requirements.lock: {missing}"
    assert not outside, f"locked outside pyproject.toml's range: {outside}"


def test_lock_is_closed_under_dependencies():
    """Every requirement of every locked package (for this Python) is itself locked."""
    pins = _pins(LOCK.read_text())
    env = dict(default_environment(), extra="")
    unlocked = []
    for name in pins:
        try:
            requires = md.requires(name) or []
        except md.PackageNotFoundError:
            continue  # checked by test_environment_matches_the_lock
        for r in map(Requirement, requires):
            if (r.marker is None or r.marker.evaluate(env)) and canonicalize_name(r.name) not in pins:
                unlocked.append(f"{name} needs {r}")
    assert not unlocked, f"requirements.lock misses dependencies: {unlocked}"


def test_environment_matches_the_lock():
    """The environment the tests run in is the locked one (so what passed here is what a user installs)."""
    pins = _pins(LOCK.read_text())
    wrong = []
    for name, version in pins.items():
        try:
            have = Version(md.version(name))
        except md.PackageNotFoundError:
            wrong.append(f"{name}=={version} not installed")
            continue
        if have != version:
            wrong.append(f"{name}: locked {version}, installed {have}")
    assert not wrong, wrong


def _third_party_imports(folder: Path) -> set[str]:
    mods = set()
    for f in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                mods.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods.add(node.module.split(".")[0])
    local = {"labarm", "tests", "lock", "conftest", *(p.stem for p in folder.glob("*.py"))}
    return {m for m in mods if m not in sys.stdlib_module_names and m not in local}


def _owners_of_module(mod: str) -> set[str]:
    """Distributions whose recorded files hold ``mod``'s file: for extension modules at the top
    level (ruckig) and packages under a prefix (cmeel's pinocchio), which
    ``packages_distributions`` does not map."""
    spec = importlib.util.find_spec(mod)
    if spec is None or not spec.origin:
        return set()
    origin = Path(spec.origin).resolve()
    owners = set()
    for dist in md.distributions():
        for f in dist.files or []:
            if f.name == origin.name and Path(dist.locate_file(f)).resolve() == origin:
                owners.add(canonicalize_name(dist.metadata["Name"]))
    return owners


@pytest.mark.parametrize("folder", ["labarm", "tests", "examples", "tools"])
def test_every_imported_package_is_declared(folder):
    """A module imported by the package (its benchmarks in labarm/bench/ included), the tests,
    the examples or the tools comes from a distribution pyproject.toml names (runtime or an
    extra), not from one that happens to be installed."""
    declared = {canonicalize_name(r.name) for r in _declared()}
    by_module = md.packages_distributions()
    undeclared = {}
    for mod in sorted(_third_party_imports(ROOT / folder)):
        dists = {canonicalize_name(d) for d in by_module.get(mod, [])} or _owners_of_module(mod)
        if not dists:
            undeclared[mod] = "no installed distribution provides it"
        elif not dists & declared:
            undeclared[mod] = f"from {sorted(dists)}, not declared in pyproject.toml"
    assert not undeclared, undeclared


# -- the repository -----------------------------------------------------------------------------

# absolute paths of a build machine; the patterns are split so this file does not match itself
MACHINE_PATH = re.compile("|".join(["file:" + "//", "/" + "tmp/", "/" + "root/", "/" + "home/", "/" + "opt/", "/" + "work/", "/" + "Users/"]))


def test_no_path_of_the_build_machine_in_the_repository():
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if files.returncode != 0:
        pytest.skip("not a git checkout")
    hits = []
    for name in files.stdout.splitlines():
        p = ROOT / name
        if p.suffix in {".png", ".jpg", ".mp4", ".npy", ".npz"} or not p.is_file():
            continue
        try:
            text = p.read_text()
        except UnicodeDecodeError:
            continue
        for i, line in enumerate(text.splitlines(), 1):
            if MACHINE_PATH.search(line):
                hits.append(f"{name}:{i}: {line.strip()[:120]}")
    assert not hits, "paths of a build machine in the repository:\n" + "\n".join(hits)


def test_python_range_is_stated_consistently():
    """pyproject's requires-python, the Makefile's check and the README name the same versions."""
    assert PYPROJECT["project"]["requires-python"] == ">=3.11"
    makefile = (ROOT / "Makefile").read_text()
    assert "(3, 11) <= v <= (3, 13)" in makefile
    assert "Python 3.11, 3.12 or 3.13" in (ROOT / "README.md").read_text()
    assert (3, 11) <= sys.version_info[:2] <= (3, 13)


def _labarm_command() -> list[str]:
    """The `labarm` console script of pyproject.toml, run with this interpreter."""
    module, func = PYPROJECT["project"]["scripts"]["labarm"].split(":")
    return [sys.executable, "-c", f"import sys; from {module} import {func}; sys.exit({func}(sys.argv[1:]))"]


def test_make_bench_runs_labarm_bench_all_that_prints_the_ratio_table(tmp_path):
    makefile = (ROOT / "Makefile").read_text()
    m = re.search(r"^bench:.*\n\t\$\(VENV\)/bin/labarm (bench all)\b", makefile, re.M)
    assert m, "make bench must run `labarm bench all`"
    cmd = _labarm_command() + m.group(1).split()
    proc = subprocess.run([*cmd, "--only", "kinematics", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| kinematics |")]
    assert len(rows) == 2
    batch = rows[0].split("|")
    ratio = float(batch[6].strip().rstrip("×"))
    assert ratio > 0 and batch[8].strip() in {"yes", "NO"}
    assert (tmp_path / "kinematics.json").is_file() and (tmp_path / "table.md").read_text().startswith("| benchmark |")
    bad = subprocess.run([*cmd, "--only", "nope"], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown benchmark" in bad.stderr


# -- ruff ---------------------------------------------------------------------------------------

def _ruff(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "--output-format", "concise", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_ruff_is_clean():
    """`ruff check` (the rules of pyproject.toml's [tool.ruff]) finds nothing in the repository."""
    proc = _ruff(".")
    assert proc.returncode == 0, proc.stdout + proc.stderr
