"""The output file of a run: checked before any FMU starts, exclusive, and atomic.

A run never writes its target ``X.mcap`` in place.  :func:`claim` creates ``X.mcap.partial``
beside it and takes an exclusive ``flock`` on it; the log is written there and
:meth:`Claim.commit` renames it onto ``X.mcap`` once the MCAP is finished (summary and
footer written).  So:

* a reader of ``X.mcap`` sees the previous whole file or the new whole file, never half;
* a run that fails before its file is finished leaves the previous ``X.mcap`` untouched;
* a second run with the same ``-o`` while the first is writing is refused at once (the
  lock); the lock is the kernel's, so it is released when a process dies, even by SIGKILL;
* a ``.partial`` left by a killed run is never overwritten: it is the record of that run,
  readable message by message (``rifi review X.mcap.partial``, ``--recover``).

Everything a user can get wrong about the path (a folder that is a file, no permission,
``-o`` naming the scenario or any file that is not an MCAP, a device) is an
:class:`~cosim.errors.OutputError` raised before the FMUs start: exit status 2.
"""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
import stat
from pathlib import Path

from cosim.errors import OutputError

__all__ = ["claim", "Claim", "MCAP_MAGIC", "PARTIAL"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
PARTIAL = ".partial"


def _is_mcap(path):
    try:
        with open(path, "rb") as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


def check_target(path, protect=()):
    """The resolved target path, or OutputError naming it and what is wrong.

    protect: paths the output must not be (the scenario file)."""
    if str(path).strip() == "":
        raise OutputError(path, "a file path (got an empty string)")
    p = Path(path)
    if p.suffix != ".mcap":
        raise OutputError(p, "a file name ending in .mcap")
    for other in protect:
        if other is not None and p.exists() and Path(other).exists() \
                and os.path.samefile(p, other):
            raise OutputError(p, f"a file other than the input {other}")
    if p.exists() or p.is_symlink():
        st = p.stat() if p.exists() else None
        if st is None or not stat.S_ISREG(st.st_mode):
            raise OutputError(p, "a regular file (it exists and is not one)")
        if st.st_size and not _is_mcap(p):
            raise OutputError(p, "an MCAP file or a new file: it exists and is not an MCAP, "
                                 "so it is not overwritten")
    parent = p.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OutputError(p, f"a path in a folder ({_first_non_dir(parent)} is a file)") \
            from None
    except OSError as e:
        raise OutputError(p, f"a folder that can be created ({parent}: {e.strerror})") from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(p, f"a writable folder ({parent}: permission denied)")
    return p


def _first_non_dir(d):
    for q in [d, *d.parents][::-1]:
        if q.exists() and not q.is_dir():
            return q
    return d


def space_error(path, need_bytes):
    """None, or what is wrong if the folder of path has less than need_bytes free."""
    free = shutil.disk_usage(Path(path).parent).free
    if need_bytes > free:
        return (f"a log that fits on the disk: about {need_bytes / 1e9:.3g} GB are needed, "
                f"{free / 1e9:.3g} GB are free at {Path(path).parent}")
    return None


class Claim:
    """An exclusive, locked ``.partial`` beside the target; see the module docstring."""

    def __init__(self, target, fd):
        self.target = Path(target)
        self.partial = Path(str(target) + PARTIAL)
        self._fd = fd
        self.stream = os.fdopen(fd, "r+b", closefd=False)
        self.committed = False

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


def claim(path, protect=()):
    """Check the target, then create and lock ``<target>.partial``; returns a :class:`Claim`.

    Raises OutputError when the path is bad, when another run is writing the same target
    (the lock is held), or when a ``.partial`` of a run that was killed is in the way."""
    target = check_target(path, protect)
    partial = str(target) + PARTIAL
    for _ in range(3):
        try:
            fd = os.open(partial, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as e:
            raise OutputError(target, f"a writable path ({partial}: {e.strerror})") from None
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
