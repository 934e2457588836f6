"""What every rifi command writes, and how: one rule for every output path.

Every command that writes (``rifi run -o``, ``review --recover/--plot/--csv/--foxglove-layout``,
``export-ssp -o``, ``urdf -o``, ``sweep -o``, ``reproduce -o``, ``build --dest``,
``explain-bounds -o``) goes through this module:

1. **Checked before the work starts.**  :func:`check_file` (one file) and :func:`check_dir` (a
   folder and the files the command plans to write in it) raise
   :class:`~cosim.errors.OutputError` (exit status 2, the path and the reason named) for a path
   that is empty, a folder where a file is wanted or a file where a folder is wanted, a folder
   on the way that is a file, a read-only file system, a folder without write permission, a
   full device, the command's own input, or a file that is not what the command writes.
   Nothing is created by a check.
2. **Never overwriting what is not ours.**  An existing file is replaced only if it is of the
   kind the command writes, recognised by its content (never by its name alone; an empty file
   holds nothing to lose and is replaced):

   ======================  =============================================================
   kind                    recognised as ours when
   ======================  =============================================================
   MCAP ``.mcap``          it starts with the MCAP magic ``\\x89MCAP0\\r\\n``
   PNG ``.png``            it starts with the PNG signature ``\\x89PNG\\r\\n\\x1a\\n``
   SSP ``.ssp``            it is a zip archive holding ``SystemStructure.ssd``
   FMU ``.fmu``            it is a zip archive holding ``modelDescription.xml``
   Parquet ``.parquet``    it starts with ``PAR1`` (a truncated table is still ours)
   sweep CSV               its header's first column is ``point`` (``sweep.csv``)
   review CSV              its header's first column is ``time`` (``rifi review --csv``)
   URDF ``.urdf``          its first 4 KiB hold a ``<robot`` element
   report ``.md``          its first line is the title ``rifi reproduce`` writes
   JSON ``.json``          a JSON object (at most 64 MiB) with the keys rifi writes in that
                           file: the OSP scenario (``events``, ``end``), the Foxglove layout
                           (``configById``), ``sweep.json`` (``sweep``, ``executor``),
                           ``results.json`` (``runs``, ``bounds``), ``explain_bounds*.json``
                           (``targets``, ``model``), the build's ``manifest.json`` (an object
                           of objects each holding ``hash``)
   lock file               only an empty one (rifi never writes into its lock files)
   TOML                    never: rifi writes no TOML, so a scenario is never an output
   ======================  =============================================================

   A file name must end as its kind says (``-o x.toml`` is no MCAP path).
3. **Atomic where it is one file.**  :func:`atomic` yields a hidden temporary path in the
   target's folder (same file system, same suffix); once the writer is done the file is
   synced and :func:`os.replace`-d onto the target, so a reader sees the previous whole file
   or the new one.  A writer that fails removes its temporary file (and any folder it
   created), and the previous file is kept.  :func:`staged` does the same for a folder of
   files whose names the writer chooses (``--csv``): they are written into a hidden stage
   folder inside the target, checked, then each renamed into place.  :func:`claim` is the
   long-lived variant of ``rifi run``: ``X.mcap.partial`` under an exclusive ``flock``,
   renamed by :meth:`Claim.commit` (see ``cosim/sim/output.py`` for the run's protocol).
4. **One line, exit status 2.**  A full device while writing (ENOSPC, EDQUOT) is a
   :class:`~cosim.errors.DiskFullError`, "no space left on the device of PATH"; a file system
   turned read-only is named as such; other errors pass through unchanged.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import secrets
import shutil
import stat
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from cosim.errors import DiskFullError, OutputError

__all__ = ["Kind", "FOLDER", "MCAP", "PNG", "SSP", "FMU", "PARQUET", "SWEEP_CSV", "REVIEW_CSV",
           "URDF", "REPORT_MD", "OSP_SCENARIO", "FOXGLOVE_LAYOUT", "SWEEP_JSON", "RESULTS_JSON",
           "EXPLAIN_JSON", "MANIFEST", "LOCK", "check_file", "check_dir", "make_folder",
           "atomic", "atomic_all", "write_text", "write_bytes", "copy_file", "staged", "is_disk_full",
           "output_error", "claim", "Claim", "space_error", "MCAP_MAGIC", "PARTIAL"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PARTIAL = ".partial"
_JSON_LIMIT = 64 * 2 ** 20


@dataclass(frozen=True)
class Kind:
    """What a command writes at a path: ``label`` for messages ("an MCAP file"), ``what`` an
    existing file must be to be replaced ("an MCAP"), the name endings allowed (empty: any)
    and ``ours(path)``, the recognition by content (module docstring)."""
    label: str
    what: str
    suffixes: tuple
    ours: Callable[[Path], bool]


def _head(path, n):
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except OSError:
        return b""


def _magic(magic):
    return lambda p: _head(p, len(magic)) == magic


def _zip_holding(member):
    def ours(p):
        try:
            with zipfile.ZipFile(p) as z:
                return member in z.namelist()
        except (OSError, zipfile.BadZipFile, ValueError):
            return False
    return ours


def _first_cell(*names):
    def ours(p):
        line = _head(p, 65536).split(b"\n", 1)[0].decode("utf-8", "replace")
        return line.split(",", 1)[0].strip().strip('"') in names
    return ours


def _text_holding(text, at_start=False):
    def ours(p):
        head = _head(p, 4096).decode("utf-8", "replace")
        return head.startswith(text) if at_start else text in head
    return ours


def _json_object(keys=(), test=None):
    def ours(p):
        try:
            if os.stat(p).st_size > _JSON_LIMIT:
                return False
            doc = json.loads(Path(p).read_bytes())
        except (OSError, ValueError, RecursionError):
            return False
        return isinstance(doc, dict) and all(k in doc for k in keys) \
            and (test is None or test(doc))
    return ours


#: a folder a command writes into (a planned entry of :func:`check_dir`)
FOLDER = Kind("a folder", "a folder", (), lambda p: False)
MCAP = Kind("an MCAP file", "an MCAP", (".mcap",), _magic(MCAP_MAGIC))
PNG = Kind("a PNG image", "a PNG image", (".png",), _magic(PNG_MAGIC))
SSP = Kind("an SSP archive", "an SSP archive (a zip holding SystemStructure.ssd)", (".ssp",),
           _zip_holding("SystemStructure.ssd"))
FMU = Kind("an FMU", "an FMU (a zip holding modelDescription.xml)", (".fmu",),
           _zip_holding("modelDescription.xml"))
PARQUET = Kind("a Parquet table", "a Parquet file", (".parquet",), _magic(b"PAR1"))
SWEEP_CSV = Kind("a sweep table", "a table of rifi sweep (first column 'point')", (".csv",),
                 _first_cell("point"))
REVIEW_CSV = Kind("a CSV export", "a CSV of rifi review (first column 'time')", (".csv",),
                  _first_cell("time"))
URDF = Kind("a URDF", "a URDF (no <robot> element)", (".urdf",), _text_holding("<robot"))
REPORT_MD = Kind("a reproduction report", "a report of rifi reproduce", (".md",),
                 _text_holding("# Reproduction of section V", at_start=True))
OSP_SCENARIO = Kind("an OSP scenario file", "an OSP scenario file of rifi", (".json",),
                    _json_object(("events", "end")))
FOXGLOVE_LAYOUT = Kind("a Foxglove layout", "a Foxglove layout (no configById)", (".json",),
                       _json_object(("configById",)))
SWEEP_JSON = Kind("a sweep record", "a sweep.json of rifi sweep", (".json",),
                  _json_object(("sweep", "executor")))
RESULTS_JSON = Kind("a results file", "a results.json of rifi reproduce", (".json",),
                    _json_object(("runs", "bounds")))
EXPLAIN_JSON = Kind("an explain-bounds record", "a record of rifi explain-bounds", (".json",),
                    _json_object(("targets", "model")))
MANIFEST = Kind("a build manifest", "a manifest.json of rifi build", (".json",), _json_object(
    test=lambda doc: all(isinstance(v, dict) and "hash" in v for v in doc.values())))
LOCK = Kind("a lock file", "an empty lock file", (), lambda p: False)


# --------------------------------------------------------------------------- checks
def _nonempty(path):
    if str(path).strip() == "":
        raise OutputError(path, "a path (got an empty string)")
    return Path(path)


def check_file(path, kind, protect=()) -> Path:
    """The target path of one file of ``kind``, or OutputError naming it and what is wrong
    (see the module docstring).  protect: paths the output must not be (the inputs).
    Creates nothing."""
    p = _nonempty(path)
    if kind.suffixes and not str(p).lower().endswith(kind.suffixes):
        raise OutputError(p, f"a file name ending in {' or '.join(kind.suffixes)}")
    for other in protect:
        if other is not None and p.exists() and Path(other).exists() \
                and os.path.samefile(p, other):
            raise OutputError(p, f"a file other than the input {other}")
    _check_existing(p, kind)
    _check_folder(p.parent, p)
    return p


def _check_existing(p, kind):
    if not (p.exists() or p.is_symlink()):
        return
    st = p.stat() if p.exists() else None
    if kind is FOLDER:
        if st is None or not stat.S_ISDIR(st.st_mode):
            raise OutputError(p, "a folder (it exists and is not a directory)")
        return
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise OutputError(p, f"{kind.label} (it is a folder)")
    if st is None or not stat.S_ISREG(st.st_mode):
        raise OutputError(p, "a regular file (it exists and is not one)")
    if st.st_size and not kind.ours(p):
        raise OutputError(p, f"{kind.label} or a new file: it exists and is not {kind.what}, "
                             "so it is not overwritten")


def _check_folder(d, target):
    """OutputError unless files can be written in folder d (existing or to be created)."""
    q = Path(d)
    while not q.exists():
        if q.is_symlink():
            raise OutputError(target, f"a path in a folder ({q} is a broken link)")
        if q.parent == q:
            break
        q = q.parent
    if not q.is_dir():
        raise OutputError(target, f"a path in a folder ({q} is a file, not a directory)")
    try:
        vfs = os.statvfs(q)
    except OSError as e:
        raise OutputError(target, f"a writable folder ({q}: {e.strerror})") from None
    if vfs.f_flag & os.ST_RDONLY:
        raise OutputError(target, f"a writable folder ({q}: read-only file system)")
    if not os.access(q, os.W_OK | os.X_OK):
        raise OutputError(target, f"a writable folder ({q}: permission denied)")
    free = vfs.f_bfree if os.geteuid() == 0 else vfs.f_bavail
    if free == 0 and vfs.f_blocks > 0:
        raise DiskFullError(target)


def check_dir(path, planned=None) -> Path:
    """The target folder, or OutputError: the folder (existing or to be created) must be a
    folder one can write in, and every entry of ``planned`` ({relative name: Kind}, FOLDER
    for a sub-folder) that exists must be what the command writes there.  Creates nothing."""
    d = _nonempty(path)
    _check_existing(d, FOLDER)
    _check_folder(d, d)
    for name, kind in (planned or {}).items():
        p = d / name
        _check_existing(p, kind)
        if kind is not FOLDER:
            _check_existing(p.parent, FOLDER)
    return d


# --------------------------------------------------------------------------- errors while writing
def is_disk_full(exc) -> bool:
    """True for ENOSPC / EDQUOT, also when only the message says so (a compiler's, a
    subprocess's report)."""
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    return "No space left on device" in str(exc) or "Disk quota exceeded" in str(exc)


def output_error(exc, target):
    """The OutputError an exception raised while writing target means, or None (not one)."""
    if isinstance(exc, OutputError):
        return exc
    if isinstance(exc, Exception) and is_disk_full(exc):
        return DiskFullError(target)
    if isinstance(exc, OSError) and exc.errno == errno.EROFS:
        return OutputError(target, f"a writable folder ({Path(target).parent}: read-only file "
                                   "system)")
    return None


def make_folder(d, target=None) -> list:
    """Create folder d and its missing parents; returns the folders created (outermost
    first), OutputError (naming target, default d) when that fails."""
    d, target = Path(d), target if target is not None else d
    missing = []
    q = d
    while not q.is_dir():
        missing.append(q)
        if q.parent == q:
            break
        q = q.parent
    created = []
    try:
        for q in reversed(missing):
            q.mkdir()
            created.append(q)
    except (FileExistsError, NotADirectoryError):
        _remove_folders(created)
        raise OutputError(target, f"a path in a folder ({q} is a file, not a directory)") \
            from None
    except OSError as e:
        _remove_folders(created)
        raise (output_error(e, target)
               or OutputError(target, f"a folder that can be created ({q}: {e.strerror})")) \
            from None
    return created


def _remove_folders(created):
    for q in reversed(created):
        with contextlib.suppress(OSError):
            q.rmdir()


def _discard(path):
    with contextlib.suppress(OSError):
        os.unlink(path)


def _sync(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _temp_beside(target):
    """A new hidden, empty file in target's folder whose name ends as target's does."""
    while True:
        tmp = target.with_name(f".{target.name}.{os.getpid()}-{secrets.token_hex(3)}.tmp"
                               f"{target.suffix}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666))
            return tmp
        except FileExistsError:
            continue


# --------------------------------------------------------------------------- writing
@contextlib.contextmanager
def atomic(path, kind, protect=()):
    """``with atomic(target, KIND) as tmp: write(tmp)``: the target checked, a temporary
    file beside it for the writer, then synced and renamed onto the target (checked again:
    nothing that is not ours appeared meanwhile).  On any error the temporary file and the
    folders made for it are removed and the previous file is kept; a full device or a file
    system turned read-only is the OutputError that names the target."""
    target = check_file(path, kind, protect)
    created = make_folder(target.parent, target)
    tmp = None
    try:
        tmp = _temp_beside(target)
        yield tmp
        _sync(tmp)
        _check_existing(target, kind)
        os.replace(tmp, target)
    except BaseException as e:
        if tmp is not None:
            _discard(tmp)
        _remove_folders(created)
        err = output_error(e, target)
        if err is not None and err is not e:
            raise err from None
        raise


@contextlib.contextmanager
def atomic_all(targets):
    """:func:`atomic` for several files that go together: ``targets`` [(path, Kind)], yields
    their temporary paths; none is renamed into place before every one is written."""
    with contextlib.ExitStack() as stack:
        yield [stack.enter_context(atomic(p, kind)) for p, kind in targets]


def write_bytes(path, kind, data: bytes) -> Path:
    """data written atomically at path (see :func:`atomic`)."""
    with atomic(path, kind) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return Path(path)


def write_text(path, kind, text: str) -> Path:
    """text (UTF-8) written atomically at path (see :func:`atomic`)."""
    return write_bytes(path, kind, text.encode("utf-8"))


def copy_file(src, path, kind) -> Path:
    """A copy of src (bytes and times) written atomically at path."""
    with atomic(path, kind, protect=[src]) as tmp:
        shutil.copyfile(src, tmp)
        shutil.copystat(src, tmp)
    return Path(path)


@contextlib.contextmanager
def staged(path, kind_of):
    """``with staged(DIR, kind_of) as stage: write files into stage``: a folder of files
    whose names the writer chooses.  They are written into a hidden stage folder inside DIR;
    then each is checked against DIR/NAME (``kind_of(name)``: its Kind) before any is moved,
    and each is renamed into DIR.  On any error the stage (and the folders made for it) is
    removed and DIR is as it was."""
    d = check_dir(path)
    created = make_folder(d)
    stage = None
    try:
        stage = d / f".rifi-stage-{os.getpid()}-{secrets.token_hex(3)}"
        stage.mkdir()
        yield stage
        names = sorted(p.name for p in stage.iterdir())
        for n in names:
            _check_existing(d / n, kind_of(n))
        for n in names:
            _sync(stage / n)
        for n in names:
            os.replace(stage / n, d / n)
    except BaseException as e:
        _remove_folders(created)
        err = output_error(e, d)
        if err is not None and err is not e:
            raise err from None
        raise
    finally:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)


# --------------------------------------------------------------------------- rifi run's log
def space_error(path, need_bytes):
    """None, or what is wrong if the folder of path has less than need_bytes free."""
    free = shutil.disk_usage(Path(path).parent).free
    if need_bytes > free:
        return (f"a log that fits on the disk: about {need_bytes / 1e9:.3g} GB are needed, "
                f"{free / 1e9:.3g} GB are free at {Path(path).parent}")
    return None


class Claim:
    """An exclusive, locked ``.partial`` beside the target; see :func:`claim`."""

    def __init__(self, target, fd):
        self.target = Path(target)
        self.partial = Path(str(target) + PARTIAL)
        self._fd = fd
        self.stream = os.fdopen(fd, "r+b", closefd=False)
        self.committed = False

    @property
    def fd(self):
        """The locked ``.partial``'s descriptor (None once released): the log writers' zygote
        passes it on to the writer process."""
        return self._fd

    def commit(self):
        """Rename the finished ``.partial`` onto the target (atomic), then drop the lock."""
        self.stream.flush()
        os.fsync(self._fd)
        os.replace(self.partial, self.target)
        self.committed = True
        self.release()

    def release(self):
        """Close and unlock; an uncommitted ``.partial`` stays where it is."""
        if self._fd is None:
            return
        try:
            self.stream.close()
        finally:
            os.close(self._fd)      # closing the descriptor drops the flock
            self._fd = None


def claim(path, kind=MCAP, protect=()) -> Claim:
    """Check the target, then create and lock ``<target>.partial``; returns a :class:`Claim`.

    Raises OutputError when the path is bad, when another process is writing the same
    target (the lock is held), or when a ``.partial`` of a run that was killed is in the way."""
    target = check_file(path, kind, protect)
    make_folder(target.parent, target)
    partial = str(target) + PARTIAL
    for _ in range(3):
        try:
            fd = os.open(partial, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as e:
            raise output_error(e, target) or OutputError(
                target, f"a writable path ({partial}: {e.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise OutputError(target, "a file no other run is writing: another rifi run "
                                  f"holds {partial} (wait for it, or choose another -o)") \
                    from None
            raise OutputError(target, f"a lockable file ({partial}: {e.strerror})") from None
        # the lock may be on a file the previous holder renamed away in the meantime
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(partial))
        except FileNotFoundError:
            same = False
        if not same:
            os.close(fd)
            continue
        if os.fstat(fd).st_size > 0:
            os.close(fd)
            raise OutputError(target, f"a free path: {partial} is left from a run that did "
                              "not finish; keep it with `rifi review "
                              f"{partial} --recover OTHER.mcap`, or delete it")
        return Claim(target, fd)
    raise OutputError(target, f"a stable path ({partial} keeps being replaced)")
