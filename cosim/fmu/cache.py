"""A per-user cache of what opening an FMU file costs every process: its extracted folder and
its parsed model description (each costs a process's start-up some milliseconds an FMU).

Entries are keyed by the SHA-256 of the FMU's bytes, so a rebuilt or copied FMU is never
confused with another; the parsed description also by the source of cosim/fmu/info.py, whose
classes it holds. The cache lives in ``$RIFI_CACHE_DIR``, else ``$XDG_CACHE_HOME/rifi``, else
``~/.cache/rifi``; ``RIFI_CACHE_DIR=off`` (or a folder that cannot be written) turns it off,
and everything is then extracted and parsed per process as before. Writers extract into a
private folder and rename it into place, so concurrent runs (a sweep's workers) never see a
half-written entry. Folders not used for PRUNE_DAYS are removed when a new one is added.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
import shutil
import tempfile
import time
from pathlib import Path

__all__ = ["root", "digest", "extracted", "load_pickle", "store_pickle"]

PRUNE_DAYS = 30
_DIGESTS = {}


def root() -> Path | None:
    """The cache folder (created), or None when the cache is off or cannot be written."""
    return _root(os.environ.get("RIFI_CACHE_DIR"), os.environ.get("XDG_CACHE_HOME"))


@functools.lru_cache(maxsize=8)
def _root(env, xdg):
    """root() for these environment values: looked up once a process, not at every FMU."""
    if env is not None and env.strip().lower() in ("", "off", "0", "none"):
        return None
    base = Path(env) if env else Path(xdg or Path.home() / ".cache") / "rifi"
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return base if os.access(base, os.W_OK | os.X_OK) else None


def digest(path, key) -> str:
    """SHA-256 of the file's bytes, memoised per ``key`` (cosim.scenario.file_key: path,
    mtime, size) so that a process hashes each file version once."""
    d = _DIGESTS.get(key)
    if d is None:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        d = _DIGESTS[key] = h.hexdigest()
    return d


def extracted(path, key, extract) -> tuple[str, bool]:
    """(folder, owned): the FMU's extracted folder from the cache, or ``extract(path)``'s
    fresh one when the cache is off (owned = True: the caller removes it at exit)."""
    base = root()
    if base is None:
        return str(extract(path)), True
    target = base / "fmu" / digest(path, key)
    if (target / "modelDescription.xml").is_file():
        os.utime(target)                          # last use, for pruning
        return str(target), False
    target.parent.mkdir(exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".new-", dir=target.parent)
    try:
        extract(path, unzipdir=tmp)
        os.rename(tmp, target)
    except OSError:                               # another process put it there first
        shutil.rmtree(tmp, ignore_errors=True)
        if not (target / "modelDescription.xml").is_file():
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _prune(target.parent, keep=target)
    return str(target), False


def _prune(folder: Path, keep: Path) -> None:
    old = time.time() - PRUNE_DAYS * 86400
    for p in folder.iterdir():
        try:
            if p != keep and p.stat().st_mtime < old:
                shutil.rmtree(p, ignore_errors=True)
        except OSError:
            pass


def load_pickle(kind: str, name: str):
    """The object stored under kind/name, or None (no cache, no entry, or unreadable)."""
    base = root()
    if base is None:
        return None
    try:
        with open(base / kind / f"{name}.pickle", "rb") as f:
            return pickle.load(f)
    except Exception:  # noqa: BLE001 - a damaged or stale entry is only a cache miss
        return None


def store_pickle(kind: str, name: str, obj) -> None:
    """Store obj under kind/name (atomically: written aside, then renamed); errors ignored."""
    base = root()
    if base is None:
        return
    folder = base / kind
    try:
        folder.mkdir(exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".new-", dir=folder)
        with os.fdopen(fd, "wb") as f:
            pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, folder / f"{name}.pickle")
    except OSError:
        pass
