"""Regenerate ``requirements.lock`` from ``pyproject.toml``: ``make lock``.

    python3 tools/lock.py [--upgrade] [--python PYTHON] [--check]

Builds a throw-away virtual environment, installs labarm with every extra of pyproject.toml
from the package index (by name, as a user's pip would), and writes what that environment
holds as ``name==version`` lines. By default the current lock's pins are constraints, so only
what pyproject.toml changed moves; ``--upgrade`` lets every package move to its newest
release allowed by pyproject.toml. The result is refused, and the old lock kept, if any line
is not ``name==version`` (a local file, a URL, an editable path), so the lock cannot name a
path of the machine that wrote it. ``--check`` only validates the current lock.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"
# name==version, optionally followed by an environment marker and hashes; nothing else
PIN = re.compile(r"^[A-Za-z0-9](?:[A-Za-z0-9._-]*[A-Za-z0-9])?==[A-Za-z0-9.+!_-]+(?:\s*;\s*[^@#]+?)?(?:\s+--hash=sha256:[0-9a-f]{64})*$")
HEADER = (
    "# Pinned environment of labarm: runtime and every extra of pyproject.toml ({extras}),\n"
    "# Python {python}. Every line is name==version from the package index.\n"
    "# Regenerate with `make lock` (tools/lock.py; --upgrade to move every pin).\n"
)


# Run inside the locked venv: the names of distributions whose metadata folder is itself a file
# of another distribution (ROS 2 wheels carry the *.egg-info of each package they bundle). pip
# freeze lists them, but the index serves no such name, so a lock holding them cannot install.
NESTED = """
import importlib.metadata as md, os, re
owned = set()
dists = list(md.distributions())
for d in dists:
    for f in d.files or []:
        parts = f.parts
        if parts and parts[0].endswith((".egg-info", ".dist-info")) and parts[0] != os.path.basename(str(d._path)):
            owned.add(parts[0])
for d in dists:
    if os.path.basename(str(d._path)) in owned:
        print(re.sub(r"[-_.]+", "-", d.metadata["Name"]).lower())
"""


def bad_lines(lines: list[str]) -> list[tuple[int, str]]:
    """(line number, text) of every lock line that is not a comment, blank or ``name==version``."""
    return [(i, s) for i, s in enumerate(lines, 1) if s.strip() and not s.lstrip().startswith("#") and not PIN.match(s.strip())]


def extras() -> list[str]:
    import tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return sorted(data["project"].get("optional-dependencies", {}))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--upgrade", action="store_true", help="let every pin move to the newest release pyproject.toml allows")
    p.add_argument("--python", default=sys.executable, help="interpreter of the locked environment (default: this one)")
    p.add_argument("--check", action="store_true", help="only check that every line of the current lock is name==version")
    args = p.parse_args(argv)

    if args.check:
        bad = bad_lines(LOCK.read_text().splitlines())
        for i, s in bad:
            print(f"{LOCK.name}:{i}: not name==version: {s}", file=sys.stderr)
        return 1 if bad else 0

    names = extras()
    with tempfile.TemporaryDirectory(prefix="labarm-lock-") as tmp:
        venv = Path(tmp) / "venv"
        py = venv / "bin" / "python"
        run = lambda *cmd: subprocess.run(cmd, check=True)  # noqa: E731
        print(f"[lock] fresh environment with {args.python}", file=sys.stderr)
        run(args.python, "-m", "venv", str(venv))
        run(str(py), "-m", "pip", "install", "--quiet", "--upgrade", "pip", "setuptools", "wheel")
        cons = []
        if not args.upgrade and LOCK.exists():
            old = [s for s in LOCK.read_text().splitlines() if PIN.match(s.strip()) and not s.startswith(("pip==",))]
            cfile = Path(tmp) / "constraints.txt"
            cfile.write_text("\n".join(old) + "\n")
            cons = ["-c", str(cfile)]
        print(f"[lock] installing labarm[{','.join(names)}] from the index", file=sys.stderr)
        run(str(py), "-m", "pip", "install", "--quiet", *cons, f"{ROOT}[{','.join(names)}]")
        frozen = subprocess.run([str(py), "-m", "pip", "freeze", "--all", "--exclude", "labarm", "--exclude", "pip"],
                                check=True, capture_output=True, text=True).stdout.splitlines()
        nested = set(subprocess.run([str(py), "-c", NESTED], check=True, capture_output=True, text=True).stdout.split())
        if nested:
            print(f"[lock] left out {len(nested)} metadata folder(s) shipped inside other wheels: {', '.join(sorted(nested))}", file=sys.stderr)
        frozen = [s for s in frozen if re.sub(r"[-_.]+", "-", s.split("==")[0]).lower() not in nested]
        version = subprocess.run([str(py), "-c", "import sys; print('.'.join(map(str, sys.version_info[:3])))"],
                                 check=True, capture_output=True, text=True).stdout.strip()
    lines = sorted((s.strip() for s in frozen if s.strip()), key=lambda s: re.sub(r"[-_.]+", "-", s.split("==")[0]).lower())
    bad = bad_lines(lines)
    if bad:
        for _, s in bad:
            print(f"[lock] refused: not name==version from the index: {s}", file=sys.stderr)
        print(f"[lock] {LOCK.name} left as it was", file=sys.stderr)
        return 1
    LOCK.write_text(HEADER.format(extras=", ".join(names), python=version) + "\n".join(lines) + "\n")
    print(f"[lock] wrote {len(lines)} pins to {LOCK}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
