"""Building rifi's compiled parts: one :class:`NativeLibrary` per library (the plants' sub-step
loops, plant/native; the controller's law, controllers/native), all built the same way.

g++ (or $CXX) compiles the sources (in parallel, then one link) with Pinocchio's, Eigen's and
Boost's headers from the cmeel wheels (``cmeel.prefix/include`` beside a sys.path entry, where pin,
cmeel-eigen and cmeel-boost install them); header-only, nothing of libpinocchio is linked. The
library is cached in its ``build/`` folder under a content key (the sources and headers, the
compiler and its version, the flags, the headers' Pinocchio version), with a JSON record naming the
current one; a file lock serialises concurrent builders. ``make build`` (build_fmus.py) builds
them, and the FMUs that bundle a library's package carry it.
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from ..errors import PlantError

__all__ = ["NativeBuildError", "NativeLibrary", "include_dirs", "compiler", "FLAGS"]

#: -O3: ~20 % faster than -O2 (5.6 against 7.0 us a sub-step), the same numbers; -ffp-contract=off:
#: no fused multiply-add, the Python loop's roundings; the BOOST_* limits are
#: the compile definitions Pinocchio's CMake target exports (pinocchioTargets.cmake)
FLAGS = ("-O3", "-fPIC", "-std=c++17", "-DNDEBUG", "-ffp-contract=off",
         "-fvisibility=hidden", "-Wno-deprecated-declarations",
         "-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
         "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", "-DBOOST_FUSION_INVOKE_MAX_ARITY=12")
LINK_FLAGS = ("-shared", "-s")


class NativeBuildError(PlantError):
    """A native library cannot be built here; the message names what is missing."""


def include_dirs(what="plant/native"):
    """[prefix/include, prefix/include/eigen3] of the cmeel prefix with Pinocchio's, Boost's and
    Eigen's headers; NativeBuildError naming the missing ones."""
    prefixes = [Path(p) / "cmeel.prefix" / "include" for p in sys.path if p]
    need = {"pinocchio/multibody.hpp": "pinocchio's C++ headers (the pin wheel: pip install pin)",
            "boost/variant.hpp": "Boost's headers (cmeel-boost, a dependency of pin)",
            "eigen3/Eigen/Core": "Eigen's headers (pip install cmeel-eigen)"}
    for inc in prefixes:
        if all((inc / f).exists() for f in need):
            return [inc, inc / "eigen3"]
    found = [i for i in prefixes if i.is_dir()]
    missing = [why for f, why in need.items() if not any((i / f).exists() for i in found)]
    missing_text = "; ".join(missing) or "one prefix with all of them"
    where = ", ".join(map(str, found)) or "no cmeel.prefix/include on sys.path"
    raise NativeBuildError(f"cannot build {what}: missing {missing_text} (searched {where})")


def compiler(what="plant/native", fallback="the plant runs its Python loop"):
    """(path, version line) of the C++ compiler: $CXX, g++ or c++; NativeBuildError if none."""
    cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    path = shutil.which(cxx) if cxx else None
    if not path:
        raise NativeBuildError(f"no C++ compiler{f' ({cxx!r}, $CXX)' if cxx else ''}: {what} needs "
                               f"g++ (Debian: apt-get install g++) or set CXX; {fallback} without it")
    run = subprocess.run([path, "--version"], capture_output=True, text=True)
    return path, (run.stdout.splitlines() or [""])[0]


def _headers_version(inc):
    for line in (inc / "pinocchio" / "config.hpp").read_text().splitlines():
        if line.split()[:3] == ["#", "define", "PINOCCHIO_VERSION"] or \
                line.split()[:2] == ["#define", "PINOCCHIO_VERSION"]:
            return line.split()[-1].strip('"')
    return "unknown"


class NativeLibrary:
    """One compiled library: its sources, the headers it includes (both in the content key), its
    build folder and the name of its files (``STEM-KEY.SUFFIX`` and ``STEM.json``); ``flags`` and
    ``link_flags`` beside the common ones (a CPython extension adds Python's include folder);
    ``what`` and ``fallback`` word its errors ("plant/native", "the plant runs its Python loop")."""

    def __init__(self, sources, headers, build_dir, stem, suffix=".so", flags=(), link_flags=(),
                 what="plant/native", fallback="the plant runs its Python loop"):
        self.SOURCES, self.HEADERS = tuple(sources), tuple(headers)
        self.BUILD = Path(build_dir)
        self.RECORD = self.BUILD / f"{stem}.json"
        self.stem, self.suffix = stem, suffix
        self.flags, self.link_flags = tuple(flags), tuple(link_flags)
        self.what, self.fallback = what, fallback

    def source_digest(self):
        """sha256 of the sources and the headers (names and contents), None if one is missing."""
        h = hashlib.sha256()
        try:
            for f in (*self.SOURCES, *self.HEADERS):
                h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
        except OSError:
            return None
        return h.hexdigest()

    def record(self):
        """The build record if it names a library of the current sources that exists, else None
        (no compiler or pinocchio needed: what the FMU bundler copies)."""
        try:
            rec = json.loads(self.RECORD.read_text())
        except (OSError, ValueError):
            return None
        digest = self.source_digest()
        if (digest is None or rec.get("source") != digest
                or not (self.BUILD / rec.get("library", "")).is_file()):
            return None
        return rec

    def library_path(self):
        """The built library of these sources, or None (never compiles)."""
        rec = self.record()
        return None if rec is None else self.BUILD / rec["library"]

    def build(self, force=False, log=None):
        """Compile the sources into BUILD unless the library of these sources, compiler, flags
        and headers is there; return its path. NativeBuildError if g++ or the headers are absent."""
        inc = include_dirs(self.what)
        cxx, version = compiler(self.what, self.fallback)
        flags = [*FLAGS, *self.flags, *(f"-I{i}" for i in inc)]
        link = [*LINK_FLAGS, *self.link_flags]
        pin_version = _headers_version(inc[0])
        digest = self.source_digest()
        key = hashlib.sha256(json.dumps([digest, cxx, version, flags, link, pin_version]).encode()
                             ).hexdigest()[:16]
        out = self.BUILD / f"{self.stem}-{key}{self.suffix}"
        self.BUILD.mkdir(parents=True, exist_ok=True)
        import fcntl
        with open(self.BUILD / ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)        # concurrent builders take turns
            if force or not out.exists():
                if log:
                    log(f"compiling {', '.join(s.name for s in self.SOURCES)} with {cxx} (~1 min, "
                        "~3 GB of memory each)")
                self._compile(cxx, flags, link, out)
            rec = {"library": out.name, "source": digest, "pinocchio": pin_version,
                   "compiler": version}
            tmp = self.BUILD / f".record.{os.getpid()}"
            tmp.write_text(json.dumps(rec, indent=1) + "\n")
            os.replace(tmp, self.RECORD)
            for old in self.BUILD.glob(f"{self.stem}-*{self.suffix}"):   # earlier builds (a
                if old != out:                                         # loaded one stays mapped)
                    old.unlink(missing_ok=True)
        return out

    def _compile(self, cxx, flags, link, out):
        """Each source to an object file, all at once (each instantiates its own Pinocchio
        algorithms), then one link."""
        import tempfile
        with tempfile.TemporaryDirectory(dir=self.BUILD, prefix=".objects.") as tmpdir:
            objs = [Path(tmpdir) / f"{src.stem}.o" for src in self.SOURCES]
            runs = [subprocess.Popen([cxx, "-c", str(src), "-o", str(obj), *flags],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                    for src, obj in zip(self.SOURCES, objs)]
            failed = []
            for src, run in zip(self.SOURCES, runs):
                _, err = run.communicate()
                if run.returncode != 0:
                    failed.append(f"{src.name}:\n{err[-3000:]}")
            if failed:
                raise NativeBuildError(f"compiling with {cxx} failed: " + "\n".join(failed))
            tmp = self.BUILD / f".{out.name}.{os.getpid()}"
            run = subprocess.run([cxx, *map(str, objs), "-o", str(tmp), *link],
                                 capture_output=True, text=True)
            if run.returncode != 0:
                tmp.unlink(missing_ok=True)
                raise NativeBuildError(f"linking {out.name} with {cxx} failed:\n{run.stderr[-3000:]}")
            os.replace(tmp, out)
