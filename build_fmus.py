"""Build every FMU into fmus/dist/ and validate it (``rifi build`` = ``python build_fmus.py``).

Each FMU is built with pythonfmu 0.7.0 from a staging folder that holds:

* the adapter under its own script module name (``rifi_arm_controller.py`` ...): pythonfmu
  imports the script by name into one module cache per process, so two FMUs must never
  share a script name;
* the shared adapter machinery (package ``fmus``: ``__init__``, ``errors``, ``_table``);
* the project packages the FMU needs (``controllers``, ``plant``), so a copied FMU runs
  anywhere that has numpy/scipy/pin (``resources/requirements.txt``, for
  ``pythonfmu deploy``);
* ``rifi_build.json``: model, source hash, GUID (uuid5 of the hash: same sources, same GUID).

The bundled packages keep their names.  pythonfmu puts each FMU's ``resources`` first on
``sys.path`` and Python caches a package once per process, so in one process every FMU
uses the first ``controllers`` / ``plant`` / ``fmus`` imported (from the first FMU loaded,
or from the source tree if the process imported it before).  FMUs of one build carry
identical copies, so this is harmless; do not mix FMUs of different builds in one process.

Idempotent and fast: a model is rebuilt only if the hash of its inputs (its sources,
this file, the pythonfmu version, pyproject's dependency pins) differs from the one stored
in ``fmus/dist/manifest.json`` or its FMU is missing.  The builds run in one subprocess
(pythonfmu's builder imports the scripts and leaves them in ``sys.modules`` / ``sys.path``;
the caller's process stays clean).  Each new FMU must pass ``fmpy.validation.validate_fmu``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
import uuid
from pathlib import Path

try:
    import fcntl
except ImportError:          # Windows: no lock, builds must not run concurrently
    fcntl = None

ROOT = Path(__file__).resolve().parent
DIST = ROOT / "fmus" / "dist"
MACHINERY = ("fmus/__init__.py", "fmus/errors.py", "fmus/_table.py")
#: import name -> distribution name, for resources/requirements.txt
DISTRIBUTIONS = {"numpy": "numpy", "scipy": "scipy", "pinocchio": "pin"}
_NAMESPACE = uuid.UUID("6f1c0a52-8d7e-4a3b-9f55-2f0c1d4e7a10")

__all__ = ["build_all", "BuildError", "DIST"]


class BuildError(RuntimeError):
    """An FMU failed to build or to validate; the message names the model."""


def _models():
    sys.path.insert(0, str(ROOT))
    try:
        from fmus import MODELS
    finally:
        sys.path.remove(str(ROOT))
    return MODELS


def _py_files(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*.py") if "__pycache__" not in p.parts)


def _inputs(model: str) -> list[Path]:
    """Every file whose content goes into the FMU of ``model``."""
    module, _script, packages = _models()[model]
    files = [ROOT / (module.replace(".", "/") + ".py"), Path(__file__).resolve(), ROOT / "pyproject.toml"]
    files += [ROOT / m for m in MACHINERY]
    for pkg in packages:
        files += _py_files(pkg)
    return files


def source_hash(model: str) -> str:
    import pythonfmu
    h = hashlib.sha256(f"{model}\0pythonfmu {pythonfmu.__version__}\0".encode())
    for f in _inputs(model):
        h.update(str(f.relative_to(ROOT)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def requirements(packages) -> str:
    """requirements.txt lines for the third-party imports of the bundled packages."""
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    spec = {re.split(r"[<>=!~ \[]", d, 1)[0]: d for d in deps}
    needed = set()
    for pkg in packages:
        for f in _py_files(pkg):
            for name in re.findall(r"^\s*(?:import|from)\s+(\w+)", f.read_text(), re.M):
                if name in DISTRIBUTIONS:
                    needed.add(DISTRIBUTIONS[name])
    head = "# third-party packages imported by the bundled code (pythonfmu itself is bundled)\n"
    return head + "".join(f"{spec.get(d, d)}\n" for d in sorted(needed))


def _read_manifest(dest: Path) -> dict:
    try:
        return json.loads((dest / "manifest.json").read_text())
    except (OSError, ValueError):
        return {}


def build_all(dest: str | os.PathLike = DIST, force: bool = False, validate: bool = True,
              log=print, models=None) -> dict[str, Path]:
    """Build the stale FMUs into ``dest`` (all of them if ``force``); return model -> path.

    ``models`` limits the build to some model names (default: all of fmus.MODELS).
    Raises BuildError if a build fails or an FMU does not validate.
    """
    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    with open(dest / ".build.lock", "w") as lock:
        if fcntl is not None:      # concurrent builders (parallel test sessions) take turns
            fcntl.flock(lock, fcntl.LOCK_EX)
        return _build_locked(dest, force, validate, log, models)


def _build_locked(dest: Path, force, validate, log, models) -> dict[str, Path]:
    manifest = _read_manifest(dest)
    models = list(_models()) if models is None else list(models)
    hashes = {m: source_hash(m) for m in models}
    stale = [m for m in models
             if force or manifest.get(m, {}).get("hash") != hashes[m] or not (dest / f"{m}.fmu").exists()]
    paths = {m: dest / f"{m}.fmu" for m in models}
    if not stale:
        log(f"FMUs up to date in {dest}")
        return paths
    t0 = time.perf_counter()
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--dest", str(dest), *stale]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if run.returncode != 0:
        raise BuildError(f"building {', '.join(stale)} failed:\n{run.stdout}{run.stderr}")
    built = time.perf_counter() - t0
    if validate:
        from fmpy.validation import validate_fmu
        for m in stale:
            problems = validate_fmu(str(paths[m]))
            if problems:
                raise BuildError(f"{m}.fmu does not validate: " + "; ".join(problems))
    for m in stale:
        manifest[m] = {"hash": hashes[m], "guid": str(uuid.uuid5(_NAMESPACE, hashes[m])),
                       "built": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    tmp = dest / f".manifest.{os.getpid()}.json"
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, dest / "manifest.json")
    log(f"built {', '.join(stale)} in {built:.1f} s"
        f"{' (validated)' if validate else ''} -> {dest}")
    return paths


def _stage(model: str, where: Path) -> Path:
    """Lay out the script, machinery and bundled packages of ``model`` in ``where``."""
    module, script, packages = _models()[model]
    shutil.copy2(ROOT / (module.replace(".", "/") + ".py"), where / f"{script}.py")
    (where / "fmus").mkdir()
    for m in MACHINERY:
        shutil.copy2(ROOT / m, where / m)
    for pkg in packages:
        shutil.copytree(ROOT / pkg, where / pkg,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "tests"))
    (where / "requirements.txt").write_text(requirements(packages))
    digest = source_hash(model)
    (where / "rifi_build.json").write_text(json.dumps(
        {"model": model, "source_hash": digest, "guid": str(uuid.uuid5(_NAMESPACE, digest))}) + "\n")
    return where / f"{script}.py"


def _worker(dest: Path, models: list[str]) -> None:
    """Build ``models`` with pythonfmu (runs in the subprocess started by build_all)."""
    from pythonfmu.builder import FmuBuilder
    for model in models:
        _m, script, packages = _models()[model]
        with tempfile.TemporaryDirectory(prefix=f"rifi_{model}_") as tmp:
            stage = Path(tmp)
            script_file = _stage(model, stage)
            project = [stage / "fmus", stage / "requirements.txt", stage / "rifi_build.json"]
            project += [stage / p for p in packages]
            out = dest / f".{model}.{os.getpid()}.partial.fmu"
            try:
                FmuBuilder.build_FMU(script_file, dest=out, project_files=project)
            finally:
                # the builder leaves the stage on sys.path and its modules in sys.modules:
                # forget them, or the next model imports packages from a deleted folder
                sys.path[:] = [p for p in sys.path if p != str(stage)]
                for name in list(sys.modules):
                    if name.split(".")[0] in (script, *packages):
                        del sys.modules[name]
            os.replace(out, dest / f"{model}.fmu")     # never leave a half-written FMU


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dest", default=str(DIST), help="output folder (default fmus/dist)")
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    parser.add_argument("--no-validate", action="store_true", help="skip fmpy validation")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("models", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        _worker(Path(args.dest), args.models)
        return 0
    try:
        build_all(args.dest, force=args.force, validate=not args.no_validate)
    except BuildError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
