"""What one FMU holds and how it is bundled (build_fmus.py drives it: ``rifi build``).

Build-time only, like fmus/_docs.py: no FMU bundles this module. Each FMU is built with
pythonfmu 0.7.0 from a staging folder that holds:

* the entry script pythonfmu imports, under a module name of its own build
  (``rifi_arm_controller_<hash>.py``): three lines that import the adapter class from the
  private package (``fmus/arm_controller.py`` there).  pythonfmu 0.7.0 compiles and runs the
  script's source again at every fmi2Instantiate: an adapter defined in it was made anew, and
  kept, at each one (see ``pythonfmu_entry`` in ``fmus/_pythonfmu.py``);
* the shared adapter machinery (package ``fmus``: ``__init__``, ``errors``, ``_layout``,
  ``_pythonfmu``, ``_table``, ``_rows``, ``_model_description``: MACHINERY) and
  the project packages the FMU needs (``controllers``, ``plant``), all inside one private
  package ``rifi_<Model>_<hash>`` with their imports rewritten to it: two rifi FMUs in one
  process never share the project's code through ``sys.modules`` (FMUs of one build with the
  same sources share the same name, i.e. the same code).  pythonfmu's own package is shared
  by every FMU of a process; an FMU refuses to start beside another pythonfmu version;
* ``resources/requirements.txt`` (the third-party packages the bundled code imports) and
  ``rifi_build.json``: model, source hash, GUID (uuid5 of the hash: same sources, same GUID);
* in the bundled ``plant/native/build/``, the plant's compiled sub-step loop (plant/native:
  ``rifi_dynamics-<key>.so`` and its record, found beside the bundled package at run time), and
  in ``controllers/native/build/`` the compiled impedance law (controllers/native), when
  :func:`compile_dynamics` could build them; without them the Python code runs.

pythonfmu's zip is then completed (:func:`build_models`, ``_finish``):

* ``binaries/linux64/<Model>.so`` is rifi's loader (``fmus/native/rifi_loader.c``, compiled
  here for the target interpreter's Python version) and pythonfmu's binary moves to
  ``<Model>_pythonfmu.so`` beside it: the loader starts the right Python in any FMI host
  (see the C file for why pythonfmu's binary cannot do this alone);
* every other platform folder of ``binaries/`` is dropped (pythonfmu ships a win64 DLL
  too): the loader is Linux x86-64 only, so the FMU claims linux64 and nothing else
  (``fmpy info`` lists the platforms from these folders);
* ``resources/rifi_python.txt``: the interpreter the FMU was built for (``--python``, default
  this one), its libpython and the modules to check at start-up;
* ``documentation/index.html`` (``fmus/_docs.py``): for a user of the FMU, its variables by
  causality, the calling order it implements, how to see its error messages in a host, and
  how to load it.

The hash of a model's inputs (:func:`source_hash`: its sources, build_fmus.py and this file, the
loader's C source, fmus/_docs.py, the target Python, the pythonfmu version, pyproject's
dependency pins, the user's robots, the native library it bundles) names its private package and
its GUID.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import uuid
import zipfile
from pathlib import Path

from fmus import MODELS

__all__ = ["BuildError", "ROOT", "MACHINERY", "LOADER", "DOCS", "DISTRIBUTIONS", "DATA_SUFFIXES", "NATIVES",
           "PLATFORM", "python_info", "source_hash", "private_package", "guid", "requirements",
           "compile_loader", "compile_dynamics", "native_record", "build_models"]

ROOT = Path(__file__).resolve().parent.parent
#: the build's own sources: in every FMU's hash, not bundled as code
BUILD_SCRIPT = ROOT / "build_fmus.py"
BUNDLER = Path(__file__).resolve()
MACHINERY = ("fmus/__init__.py", "fmus/errors.py", "fmus/_layout.py", "fmus/_pythonfmu.py",
             "fmus/_table.py", "fmus/_rows.py", "fmus/_model_description.py")
LOADER = ROOT / "fmus" / "native" / "rifi_loader.c"
DOCS = ROOT / "fmus" / "_docs.py"     # makes documentation/index.html (not bundled as code)
#: import name -> distribution name, for resources/requirements.txt
DISTRIBUTIONS = {"numpy": "numpy", "scipy": "scipy", "pinocchio": "pin"}
_NAMESPACE = uuid.UUID("6f1c0a52-8d7e-4a3b-9f55-2f0c1d4e7a10")
#: what the loader needs to know of the target interpreter (run by that interpreter)
_PY_INFO = r"""
import json, os, sys, sysconfig
v = sysconfig.get_config_var
lib = ""
if v("Py_ENABLE_SHARED"):
    for name in (v("INSTSONAME"), v("LDLIBRARY")):
        if name and os.path.exists(os.path.join(v("LIBDIR") or "", name)):
            lib = os.path.join(v("LIBDIR"), name)
            break
print(json.dumps({"executable": sys.executable, "version": "%d.%d" % sys.version_info[:2],
                  "include": sysconfig.get_paths()["include"], "libpython": lib}))
"""


class BuildError(RuntimeError):
    """An FMU failed to build or to validate; the message names the model."""


def _py_files(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*.py") if "__pycache__" not in p.parts)


#: data files the bundled packages read at run time (the robots: plant/robots/NAME.urdf + .toml;
#: */native/*.cpp and *.hpp, whose hash the compiled libraries' records are checked against)
DATA_SUFFIXES = (".urdf", ".toml", ".cpp", ".hpp")


def _data_files(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*") if p.suffix in DATA_SUFFIXES
                  and "__pycache__" not in p.parts and "tests" not in p.parts)


def _inputs(model: str) -> list[Path]:
    """Every file of the project whose content goes into the FMU of ``model`` (the user's
    robots of --robot are hashed by source_hash)."""
    module, _script, packages = MODELS[model]
    files = [ROOT / (module.replace(".", "/") + ".py"), BUILD_SCRIPT, BUNDLER, ROOT / "pyproject.toml",
             LOADER, DOCS]
    files += [ROOT / m for m in MACHINERY]
    for pkg in packages:
        files += _py_files(pkg) + _data_files(pkg)
    return files


def python_info(python: str | os.PathLike | None = None) -> dict:
    """executable, version, include folder and libpython of ``python`` (default: this one)."""
    exe = str(python or sys.executable)
    try:
        run = subprocess.run([exe, "-c", _PY_INFO], capture_output=True, text=True, timeout=60)
    except OSError as e:
        raise BuildError(f"--python {exe}: cannot run it ({e.strerror})") from None
    if run.returncode != 0:
        raise BuildError(f"--python {exe}: not a working Python: {run.stderr.strip()[-300:]}")
    info = json.loads(run.stdout)
    if not info["libpython"]:
        print(f"warning: {exe} has no shared libpython (built without --enable-shared): its "
              "FMUs run only inside a Python process", file=sys.stderr)
    return info


def source_hash(model: str, python: dict | None = None, robots: dict | None = None) -> str:
    import pythonfmu
    python = python or python_info()
    h = hashlib.sha256(f"{model}\0pythonfmu {pythonfmu.__version__}\0".encode())
    h.update(json.dumps(python, sort_keys=True).encode() + b"\0")
    for f in _inputs(model):
        h.update(str(f.relative_to(ROOT)).encode() + b"\0" + f.read_bytes() + b"\0")
    for pkg in MODELS[model][2]:        # the compiled libraries it bundles (or none)
        if pkg in NATIVES:
            rec = native_record(pkg)
            h.update(f"native {pkg} {rec['library'] if rec else 'none'}".encode() + b"\0")
    if robots and "plant" in MODELS[model][2]:
        for name in sorted(robots):       # the user's robots, by the name the FMU gives them
            urdf = Path(robots[name])
            for f in (urdf, urdf.with_suffix(".toml")):
                h.update(f"robot {name}{f.suffix}".encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def private_package(model: str, digest: str) -> str:
    """The top-level package that holds the bundled code of one build of ``model``."""
    return f"rifi_{model}_{digest[:12]}"


def guid(digest: str) -> str:
    """The GUID of the FMU whose sources hash to ``digest``: uuid5 of it (same sources, same GUID)."""
    return str(uuid.uuid5(_NAMESPACE, digest))


def _imports(model: str) -> list[str]:
    """The third-party modules (DISTRIBUTIONS) that the code bundled into ``model`` imports."""
    needed = set()
    for f in _inputs(model):
        if f.suffix == ".py" and f not in (BUILD_SCRIPT, BUNDLER, DOCS):
            needed.update(n for n in re.findall(r"^\s*(?:import|from)\s+(\w+)", f.read_text(), re.M)
                          if n in DISTRIBUTIONS)
    return sorted(needed)


def requirements(model: str) -> str:
    """requirements.txt lines for the third-party imports of the code bundled into ``model``."""
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    spec = {re.split(r"[<>=!~ \[]", d, 1)[0]: d for d in deps}
    head = "# third-party packages imported by the bundled code (pythonfmu itself is bundled)\n"
    return head + "".join(f"{spec.get(DISTRIBUTIONS[n], DISTRIBUTIONS[n])}\n" for n in _imports(model))


def compile_loader(python: dict, where: Path) -> Path:
    """fmus/native/rifi_loader.c compiled for ``python``'s version (cached by content)."""
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"          # the FMI 2.0 headers
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise BuildError("no C compiler: the FMUs' loader (fmus/native/rifi_loader.c) needs one; "
                         "install gcc (Debian: apt-get install gcc) or set CC")
    flags = ["-shared", "-fPIC", "-O2", "-std=gnu11", "-Wall", "-Wextra", "-Werror",
             "-Wno-unused-parameter", "-Wno-format-truncation",
             f"-I{python['include']}", f"-I{headers}",
             "-Wl,-z,defs", "-Wl,-Bsymbolic", "-ldl", "-lpthread"]
    key = hashlib.sha256(LOADER.read_bytes() + json.dumps([cc, flags]).encode()).hexdigest()[:16]
    out = where / f"rifi_loader-py{python['version']}-{key}.so"
    if out.exists():
        return out
    where.mkdir(parents=True, exist_ok=True)
    tmp = where / f".{out.name}.{os.getpid()}"
    run = subprocess.run([cc, str(LOADER), "-o", str(tmp), *flags], capture_output=True, text=True)
    if run.returncode != 0:
        raise BuildError(f"compiling {LOADER.relative_to(ROOT)} with {cc} failed:\n{run.stderr}")
    os.replace(tmp, out)
    return out


#: the compiled parts of the bundled packages: package -> the module that builds and loads it
NATIVES = {"plant": "plant.native", "controllers": "controllers.native"}


def _native(package="plant"):
    import importlib
    sys.path.insert(0, str(ROOT))
    try:
        return importlib.import_module(NATIVES[package])
    finally:
        sys.path.remove(str(ROOT))


def compile_dynamics(log=print, packages=tuple(NATIVES)) -> dict:
    """The compiled parts of ``packages`` (plant/native: the plants' sub-step loops;
    controllers/native: the impedance law), built into their build/ folders (cached by content;
    ~90 s and ~50 s the first time, the two at once), {package: path or None}. None comes with a
    warning that says what is missing (no g++, no headers): those FMUs then run the Python code."""
    from concurrent.futures import ThreadPoolExecutor

    def one(pkg):
        native = _native(pkg)
        try:
            return native.build(log=log)
        except native.NativeBuildError as e:
            print(f"warning: the FMUs will run {pkg}'s Python code: {e}", file=sys.stderr)
            return None

    with ThreadPoolExecutor(max_workers=len(packages) or 1) as pool:   # the compilers' processes
        return dict(zip(packages, pool.map(one, packages)))


def native_record(package="plant") -> dict | None:
    """The record of ``package``'s compiled library built from its current sources, or None."""
    return _native(package).record()


def _copy_native(private: Path, package: str) -> None:
    """The current compiled library of ``package`` and its record into the bundled
    PACKAGE/native/build/."""
    lib = _native(package).LIBRARY
    rec = lib.record()
    if rec is None:
        return
    dest = private / package / "native" / lib.BUILD.name
    dest.mkdir(parents=True, exist_ok=True)
    for name in (rec["library"], lib.RECORD.name):
        shutil.copy2(lib.BUILD / name, dest / name)


def _ignore_in_bundle(folder, names):
    """What the bundled packages leave out: caches, tests, the native build folders (the
    current library alone is copied, _copy_native)."""
    out = {n for n in names if n in ("__pycache__", "tests") or n.endswith(".pyc")}
    if "build" in names and any(Path(folder).resolve() == ROOT / pkg / "native" for pkg in NATIVES):
        out.add("build")
    return out


_BUNDLED_IMPORT = re.compile(r"^([ \t]*)(from|import)[ \t]+(controllers|plant|fmus)\b", re.M)


def _privatise(path: Path, private: str) -> None:
    """Rewrite the absolute imports of the bundled packages to the private package."""
    def move(m):
        if m.group(2) == "import":
            raise BuildError(f"{path.name}: write 'from {m.group(3)} import ...' (bundled code "
                             f"is moved to a private package; 'import {m.group(3)}' would miss it)")
        return f"{m.group(1)}from {private}.{m.group(3)}"
    path.write_text(_BUNDLED_IMPORT.sub(move, path.read_text()))


#: the entry script (comments only besides the code: pythonfmu runs it at every instantiation)
_ENTRY = """\
# The {model} FMU's entry module: pythonfmu imports it, and runs this source again at each
# fmi2Instantiate to find the class, so the adapter itself is in {private}.{module}.
from {private}.fmus._pythonfmu import pythonfmu_entry
pythonfmu_entry(globals())
from {private}.{module} import {model}
"""


def _stage(model: str, where: Path, python: dict, robots: dict | None = None) -> tuple[Path, Path]:
    """Lay out the script and the private package of ``model`` in ``where`` (the user's
    robots copied into its plant/robots/)."""
    module, script, packages = MODELS[model]
    digest = source_hash(model, python, robots)
    private = where / private_package(model, digest)
    (private / "fmus").mkdir(parents=True)
    (private / "__init__.py").write_text(
        f'"""rifi code bundled into the {model} FMU, build {digest[:12]}."""\n')
    for m in MACHINERY:
        shutil.copy2(ROOT / m, private / m)
    for pkg in packages:
        shutil.copytree(ROOT / pkg, private / pkg, ignore=_ignore_in_bundle)
    for pkg in packages:
        if pkg in NATIVES:
            _copy_native(private, pkg)
    if robots and "plant" in packages:
        for name, urdf in sorted(robots.items()):
            urdf = Path(urdf)
            shutil.copyfile(urdf, private / "plant" / "robots" / f"{name}.urdf")
            shutil.copyfile(urdf.with_suffix(".toml"), private / "plant" / "robots" / f"{name}.toml")
    adapter = module.replace(".", "/") + ".py"                   # e.g. fmus/arm_controller.py
    shutil.copy2(ROOT / adapter, private / adapter)
    script_file = where / f"{script}_{digest[:12]}.py"
    script_file.write_text(_ENTRY.format(model=model, private=private.name, module=module))
    for f in [script_file, *private.rglob("*.py")]:
        _privatise(f, private.name)
    import pythonfmu
    (where / "requirements.txt").write_text(requirements(model))
    (where / "rifi_build.json").write_text(json.dumps(
        {"model": model, "source_hash": digest, "guid": guid(digest),
         "package": private.name, "pythonfmu": pythonfmu.__version__}) + "\n")
    return script_file, private


def _python_record(model: str, python: dict) -> str:
    """resources/rifi_python.txt: what the loader reads (key=value lines)."""
    imports = _imports(model)
    return "".join(f"{k}={v}\n" for k, v in (
        ("model", model), ("executable", python["executable"]), ("version", python["version"]),
        ("libpython", python["libpython"]), ("imports", " ".join(imports)),
        ("packages", ", ".join(DISTRIBUTIONS[n] for n in imports) or "nothing beyond the standard library")))


#: the only platform folder of binaries/ a built FMU keeps (fmus/native/rifi_loader.c is
#: Linux x86-64 only; FMI 2.0 names that platform linux64)
PLATFORM = "linux64"


def _kept_binary(name: str) -> bool:
    """False for a zip entry under binaries/ that is not binaries/linux64/ (or the folder itself)."""
    if not name.startswith("binaries/"):
        return True
    return name.startswith(f"binaries/{PLATFORM}/") or name == "binaries/"


def _finish(partial: Path, out: Path, model: str, loader: Path, python: dict) -> None:
    """pythonfmu's zip + the loader in front of its binary + the Python record + the docs."""
    from fmus._docs import index_html
    pythonfmu_so = f"binaries/linux64/{model}.so"
    tmp = out.with_suffix(".finishing")
    with zipfile.ZipFile(partial) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if not _kept_binary(item.filename):
                continue                  # a platform the loader does not exist for
            name = f"binaries/linux64/{model}_pythonfmu.so" if item.filename == pythonfmu_so \
                else item.filename
            zout.writestr(zipfile.ZipInfo(name, item.date_time), zin.read(item),
                          zipfile.ZIP_DEFLATED)
        zout.write(loader, pythonfmu_so)
        for name, data in _bytecode(zin, python["executable"]):
            zout.writestr(name, data)
        record = _python_record(model, python)
        zout.writestr("resources/rifi_python.txt", record)
        stamp = json.loads(zin.read("resources/rifi_build.json"))
        packages = dict(line.split("=", 1) for line in record.splitlines())["packages"]
        zout.writestr("documentation/index.html", index_html(
            model, zin.read("modelDescription.xml"), python["version"], packages,
            stamp["package"]))
    os.replace(tmp, out)
    partial.unlink()


_COMPILE = """
import compileall, py_compile, sys
ok = compileall.compile_dir(sys.argv[1], ddir=sys.argv[2], quiet=1, workers=1,
                            invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)
sys.exit(0 if ok else 1)
"""


def _bytecode(zin: zipfile.ZipFile, executable: str):
    """(zip name, bytes) of the bundled modules compiled by the FMU's own interpreter.

    An FMU is extracted to a new folder in every process, so Python would compile its
    bundled sources on every start (~0.1-0.3 s for controllers/, plant/, fmus/; pythonfmu
    packs no __pycache__).  Unchecked-hash .pyc files are used as they are: the FMU's
    sources never change after the build.  Another interpreter version ignores them."""
    with tempfile.TemporaryDirectory(prefix="rifi_pyc_") as tmp:
        root = Path(tmp)
        for item in zin.infolist():
            if item.filename.startswith("resources/") and item.filename.endswith(".py"):
                f = root / item.filename
                f.parent.mkdir(parents=True, exist_ok=True)
                f.write_bytes(zin.read(item))
        run = subprocess.run([executable, "-c", _COMPILE, str(root / "resources"), "resources"],
                             capture_output=True, text=True)
        if run.returncode != 0:
            raise BuildError(f"compiling the bundled modules with {executable}: "
                             f"{(run.stdout + run.stderr).strip()[-300:]}")
        return [(str(f.relative_to(root)), f.read_bytes())
                for f in sorted(root.rglob("__pycache__/*.pyc"))]


def build_models(dest: Path, models: list[str], python: dict, loader: Path, robots=None) -> None:
    """Build ``models`` with pythonfmu into ``dest`` (runs in the subprocess that
    build_fmus.build_all starts: ``build_fmus.py --worker``)."""
    from pythonfmu.builder import FmuBuilder
    sys.path.insert(0, str(ROOT))      # fmus._docs
    for model in models:
        with tempfile.TemporaryDirectory(prefix=f"rifi_{model}_") as tmp:
            stage = Path(tmp)
            script_file, private = _stage(model, stage, python, robots)
            project = [private, stage / "requirements.txt", stage / "rifi_build.json"]
            out = dest / f".{model}.{os.getpid()}.partial.fmu"
            try:
                FmuBuilder.build_FMU(script_file, dest=out, project_files=project)
            finally:
                # the builder leaves the stage on sys.path and its modules in sys.modules:
                # forget them, or the next model imports packages from a deleted folder
                sys.path[:] = [p for p in sys.path if p != str(stage)]
                for name in list(sys.modules):
                    if name.split(".")[0] in (script_file.stem, private.name):
                        del sys.modules[name]
            _finish(out, dest / f"{model}.fmu", model, loader, python)  # never a half-written FMU

