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

Everything a user can get wrong about the path (a folder that is a file, no permission, a
read-only or full file system, ``-o`` naming the scenario or any file that is not an MCAP, a
device) is an :class:`~cosim.errors.OutputError` raised before the FMUs start: exit status 2.
The rule is every command's, implemented once in :mod:`cosim.output`; this module is the
run's use of it.
"""

from __future__ import annotations

from cosim.output import MCAP, MCAP_MAGIC, PARTIAL, Claim, check_file, make_folder, space_error
from cosim.output import claim as _claim

__all__ = ["check_target", "claim", "Claim", "space_error", "MCAP_MAGIC", "PARTIAL"]


def check_target(path, protect=()):
    """The target path of a run's log (an MCAP), its folder created, or OutputError naming
    it and what is wrong.  protect: paths the output must not be (the scenario file)."""
    p = check_file(path, MCAP, protect)
    make_folder(p.parent, p)
    return p


def claim(path, protect=()):
    """Check the target, then create and lock ``<target>.partial``; returns a Claim
    (cosim.output.claim for an MCAP)."""
    return _claim(path, MCAP, protect)
