"""Build every FMU into fmus/dist/ and validate it (``rifi build`` = ``python build_fmus.py``).

What one FMU holds (its staging folder: the entry script, a private package of the project's
code, the requirements; the loader in front of pythonfmu's binary, the Python record, the
documentation, the bytecode) and how it is bundled is in fmus/_bundle.py; this file is the
command line, the manifest and the validation.

Idempotent and fast: a model is rebuilt only if the hash of its inputs (its sources,
this file and fmus/_bundle.py, the loader's C source, fmus/_docs.py, the target Python, the pythonfmu version,
pyproject's dependency pins) differs from the one stored
in ``fmus/dist/manifest.json`` or its FMU is missing.  The builds run in one subprocess
(pythonfmu's builder imports the scripts and leaves them in ``sys.modules`` / ``sys.path``;
the caller's process stays clean).  Each new FMU must pass ``fmpy.validation.validate_fmu``
and claim linux64 alone (``fmpy.supported_platforms``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

try:
    import fcntl
except ImportError:          # Windows: no lock, builds must not run concurrently
    fcntl = None

from fmus import MODELS
from fmus._bundle import (DATA_SUFFIXES, DISTRIBUTIONS, DOCS, LOADER, MACHINERY,  # noqa: F401 - re-exported
                          PLATFORM, NATIVES, BuildError, build_models, compile_dynamics, compile_loader, guid,
                          private_package, python_info, requirements, source_hash)

ROOT = Path(__file__).resolve().parent
DIST = ROOT / "fmus" / "dist"

__all__ = ["build_all", "BuildError", "DIST", "python_info", "parse_robots", "check_robots"]


def parse_robots(items) -> dict:
    """["NAME=PATH.urdf", ...] (--robot) -> {NAME: PATH}; BuildError on a malformed item."""
    out = {}
    for it in items or ():
        name, eq, path = it.partition("=")
        if not eq or not name.strip() or not path.strip():
            raise BuildError(f"--robot {it}: NAME=PATH.urdf")
        if name.strip() in out:
            raise BuildError(f"--robot {it}: {name.strip()} given twice")
        out[name.strip()] = path.strip()
    return out


def check_robots(robots: dict | None) -> dict:
    """{name: .urdf Path} of ``rifi build --robot NAME=PATH.urdf``: each name new (not a
    bundled robot), each URDF with its TOML beside it, loaded by plant.robot (BuildError with
    plant.robot's message, which names the file and the element)."""
    out = {}
    if not robots:
        return out
    sys.path.insert(0, str(ROOT))
    try:
        from plant.robot import RobotError, bundled_robots, load_robot
    finally:
        sys.path.remove(str(ROOT))
    for name, path in robots.items():
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_\-]*", name or ""):
            raise BuildError(f"--robot {name}={path}: NAME must be letters, digits, _ or - "
                             "(it names plant/robots/NAME.urdf inside the FMUs)")
        if name in bundled_robots():
            raise BuildError(f"--robot {name}={path}: {name!r} is a bundled robot; give yours "
                             "another name")
        urdf = Path(path).expanduser().resolve()
        if urdf.suffix != ".urdf":
            raise BuildError(f"--robot {name}={path}: a .urdf file (with the .toml beside it)")
        try:
            load_robot(urdf)
        except RobotError as e:
            raise BuildError(f"--robot {name}={path}: {e}") from None
        out[name] = urdf
    return out


def _read_manifest(dest: Path) -> dict:
    try:
        return json.loads((dest / "manifest.json").read_text())
    except (OSError, ValueError):
        return {}


def build_all(dest: str | os.PathLike = DIST, force: bool = False, validate: bool = True,
              log=print, models=None, python: str | os.PathLike | None = None,
              robots: dict | None = None) -> dict[str, Path]:
    """Build the stale FMUs into ``dest`` (all of them if ``force``); return model -> path.

    ``models`` limits the build to some model names (default: all of fmus.MODELS);
    ``python`` is the interpreter the FMUs will start in a non-Python host (default: this one);
    ``robots`` {NAME: PATH.urdf} bundles the user's robots (the .toml beside each URDF) into
    the FMUs that model or control an arm, as plant/robots/NAME.urdf + .toml (check_robots):
    their ``robot`` parameter then accepts NAME. The set of robots is part of each FMU's hash:
    a build without them rebuilds those FMUs without them.
    Raises BuildError if a build fails or an FMU does not validate.
    """
    dest = Path(dest).resolve()
    robots = check_robots(robots)
    dest.mkdir(parents=True, exist_ok=True)
    with open(dest / ".build.lock", "w") as lock:
        if fcntl is not None:      # concurrent builders (parallel test sessions) take turns
            fcntl.flock(lock, fcntl.LOCK_EX)
        return _build_locked(dest, force, validate, log, models, python_info(python), robots)


def _build_locked(dest: Path, force, validate, log, models, python, robots=None) -> dict[str, Path]:
    manifest = _read_manifest(dest)
    models = list(MODELS) if models is None else list(models)
    robots = robots or {}
    packages = sorted({pkg for m in models for pkg in MODELS[m][2] if pkg in NATIVES})
    if packages:   # before the hashes: a compiled library is an input of the FMUs that bundle it
        compile_dynamics(log, packages)
    hashes = {m: source_hash(m, python, robots) for m in models}
    stale = [m for m in models
             if force or manifest.get(m, {}).get("hash") != hashes[m] or not (dest / f"{m}.fmu").exists()]
    paths = {m: dest / f"{m}.fmu" for m in models}
    if not stale:
        log(f"FMUs up to date in {dest}")
        return paths
    t0 = time.perf_counter()
    loader = compile_loader(python, dest / ".native")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--dest", str(dest),
           "--python-info", json.dumps(python), "--loader", str(loader),
           "--robots-json", json.dumps({k: str(v) for k, v in robots.items()}), *stale]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if run.returncode != 0:
        raise BuildError(f"building {', '.join(stale)} failed:\n{run.stdout}{run.stderr}")
    built = time.perf_counter() - t0
    if validate:
        from fmpy import supported_platforms
        from fmpy.validation import validate_fmu
        for m in stale:
            problems = validate_fmu(str(paths[m]))
            if problems:
                raise BuildError(f"{m}.fmu does not validate: " + "; ".join(problems))
            platforms = supported_platforms(str(paths[m]))
            if platforms != [PLATFORM]:
                raise BuildError(f"{m}.fmu claims the platforms {platforms}, not [{PLATFORM!r}]")
    for m in stale:
        manifest[m] = {"hash": hashes[m], "guid": guid(hashes[m]),
                       "python": python["executable"],
                       **({"robots": {k: str(v) for k, v in sorted(robots.items())}}
                          if robots and "plant" in MODELS[m][2] else {}),
                       "built": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    tmp = dest / f".manifest.{os.getpid()}.json"
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, dest / "manifest.json")
    log(f"built {', '.join(stale)} in {built:.1f} s"
        f"{' (validated)' if validate else ''} for {python['executable']} -> {dest}")
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dest", default=str(DIST), help="output folder (default fmus/dist)")
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    parser.add_argument("--no-validate", action="store_true", help="skip fmpy validation")
    parser.add_argument("--python", metavar="PATH",
                        help="the Python the FMUs start in a non-Python host (default: this one)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--python-info", help=argparse.SUPPRESS)
    parser.add_argument("--loader", help=argparse.SUPPRESS)
    parser.add_argument("--robots-json", default="{}", help=argparse.SUPPRESS)
    parser.add_argument("--robot", action="append", default=[], metavar="NAME=PATH.urdf",
                        help="bundle your robot (PATH.urdf and the PATH.toml beside it) into the "
                             "FMUs as NAME, repeatable")
    parser.add_argument("models", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        build_models(Path(args.dest), args.models, json.loads(args.python_info), Path(args.loader),
                     json.loads(args.robots_json))
        return 0
    try:
        build_all(args.dest, force=args.force, validate=not args.no_validate, python=args.python,
                  robots=parse_robots(args.robot))
    except BuildError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
