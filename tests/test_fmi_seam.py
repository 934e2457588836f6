"""cosim.fmu.fmi is the one place that knows how fmpy binds the FMI C functions: no other file
reads FMU2Slave's private table or its library's exports, an fmpy without the table is named
with the version needed, and that version is pyproject.toml's floor."""

import re
import tomllib
from pathlib import Path

import fmpy
import pytest

from cosim.fmu import fmi

ROOT = Path(__file__).resolve().parent.parent
SEAM = ROOT / "cosim" / "fmu" / "fmi.py"

#: what only the seam may touch: fmpy's private table, the shared library object and what
#: pythonfmu's binary exports, fmpy's pre-0.3.26 binding helper
PRIVATE = re.compile(r"\._functions\b|\.dll\.|finalizePythonInterpreter|_fmi2Function")


def _sources():
    for top in ("cosim", "plant", "controllers", "fmus", "benchmarks", "tests"):
        yield from (p for p in (ROOT / top).rglob("*.py") if "dist" not in p.parts)
    yield ROOT / "build_fmus.py"


def test_only_the_seam_knows_fmpys_private_binding():
    me = Path(__file__).resolve()
    bad = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}"
           for p in _sources() if p.resolve() not in (SEAM, me)
           for n, line in enumerate(p.read_text().splitlines(), 1) if PRIVATE.search(line)]
    assert not bad, "\n".join(bad)


def test_an_fmpy_without_the_table_is_named_with_the_version_needed():
    class OldSlave:          # what an fmpy <= 0.3.25 FMU2Slave looks like to the seam
        dll = None
    with pytest.raises(fmi.FmpyVersionError) as e:
        fmi.functions(OldSlave())
    assert f"fmpy >= {fmi.FMPY_FLOOR}" in str(e.value)
    assert f"fmpy {fmpy.__version__}" in str(e.value)


def test_the_seams_floor_is_pyprojects():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    spec = next(d for d in deps if re.match(r"fmpy\b", d, re.I))
    assert re.search(r">=\s*([\w.]+)", spec).group(1) == fmi.FMPY_FLOOR
