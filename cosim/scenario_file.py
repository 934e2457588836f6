"""Reading a scenario or sweep file as a file: a regular file below a size limit, UTF-8 TOML
of bounded nesting, every failure a :class:`~cosim.errors.ScenarioError` naming the file
(key ``<file>``) and what was expected; and a ``--set`` value parsed the same way."""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path

from cosim.errors import ScenarioError

__all__ = ["read_toml", "read_text", "parse_value", "depth", "MAX_FILE_BYTES", "MAX_DEPTH"]

#: The largest scenario or sweep file read (bytes).  The shipped files are 1-6 kB and a
#: scenario of 1000 generated [[events]] is about 100 kB; 4 MiB (45 000 events) is loaded and
#: checked in about 5 s with some 40 MB for the parsed tables (10 times the text), while a
#: wrong file (a log, a core dump, /dev/zero's endless zeros) is refused before it is read.
MAX_FILE_BYTES = 4 * 2 ** 20

#: The deepest nesting of tables and arrays in a file or a --set value.  The formats need 4
#: (instances.NAME.parameters.VARIABLE, an array in an inline table of [[events]]); the
#: parser recurses once per level of arrays and inline tables and Python's copies of the data
#: once per level of any kind (dotted keys too), so a deeper file would end in RecursionError.
MAX_DEPTH = 32

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def _read_bytes(path, what):
    """The file's bytes: a regular file of at most MAX_FILE_BYTES, read without blocking on a
    FIFO or a device (opened non-blocking, then checked on the open descriptor)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise ScenarioError(path, "<file>", f"a readable {what}", e.strerror or str(e)) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = next((k for test, k in _KINDS if test(st.st_mode)), "not a regular file")
            raise ScenarioError(path, "<file>", f"a regular file ({what})", kind)
        if st.st_size > MAX_FILE_BYTES:
            raise ScenarioError(path, "<file>", f"a {what} of at most {MAX_FILE_BYTES} bytes "
                                f"({MAX_FILE_BYTES // 2 ** 20} MiB)", f"{st.st_size} bytes")
        chunks, size = [], 0
        while size <= MAX_FILE_BYTES:       # a file that grows while it is read stops here
            chunk = os.read(fd, min(1 << 20, MAX_FILE_BYTES + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as e:
        raise ScenarioError(path, "<file>", f"a readable {what}", e.strerror or str(e)) from None
    finally:
        os.close(fd)
    if size > MAX_FILE_BYTES:
        raise ScenarioError(path, "<file>", f"a {what} of at most {MAX_FILE_BYTES} bytes",
                            "a file that grew beyond it while it was read")
    return b"".join(chunks)


def read_text(path, what="text file") -> str:
    """The UTF-8 text of a file read as :func:`read_toml` reads one (a regular file below
    MAX_FILE_BYTES): e.g. a SignalSource's CSV table."""
    data = _read_bytes(path, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError(path, "<file>", f"a UTF-8 {what}", f"byte {e.start} is not UTF-8") from None


def depth(value) -> int:
    """How deeply tables (dicts) and arrays (lists) nest in value (a scalar: 0), counted
    without recursion and stopping past MAX_DEPTH."""
    deepest, todo = 0, [(value, 0)]
    while todo:
        v, d = todo.pop()
        if isinstance(v, dict):
            v = list(v.values())
        elif not isinstance(v, list):
            continue
        deepest = max(deepest, d + 1)
        if deepest > MAX_DEPTH:
            return deepest
        todo.extend((x, d + 1) for x in v)
    return deepest


def _toml(text):
    """(tomllib.loads(text), None), or (None, (what was expected, what was found)): malformed
    TOML, an integer of more digits than Python converts (a ValueError), nesting deeper than
    MAX_DEPTH (or than Python's recursion limit, inside the parser)."""
    nested = (f"tables and arrays nested at most {MAX_DEPTH} levels deep", "deeper nesting")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        return None, ("valid TOML", str(e))
    except RecursionError:
        return None, nested
    except ValueError as e:          # e.g. an integer of more than 4300 digits
        return None, ("valid TOML", str(e))
    if depth(raw) > MAX_DEPTH:
        return None, nested
    return raw, None


def read_toml(path, what="TOML file"):
    """(the parsed TOML of the file at path, its text).  ScenarioError (key ``<file>``) when
    it is not a readable regular file of at most MAX_FILE_BYTES, not UTF-8, not TOML or
    nested deeper than MAX_DEPTH."""
    path = Path(path)
    data = _read_bytes(path, what)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise ScenarioError(path, "<file>", f"UTF-8 text ({what})",
                            f"byte 0x{data[e.start]:02x} on line {line}") from None
    raw, why = _toml(text)
    if raw is None:
        raise ScenarioError(path, "<file>", f"{why[0]} ({what})", why[1])
    return raw, text


def parse_value(text):
    """A --set value: one TOML value ('0.9', '[20,0,0,0,0,0]', 'true', '"weld"'); anything
    else (not TOML, more than one value, nested deeper than MAX_DEPTH) is a bare string."""
    raw, _why = _toml(f"v = {text}")
    if raw is None or list(raw) != ["v"]:
        return text
    return raw["v"]
