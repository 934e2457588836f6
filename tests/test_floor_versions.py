"""The floors in pyproject.toml are true: a fresh virtual environment with exactly the floor
version of every runtime dependency (parsed from pyproject.toml) and rifi itself (no
dependencies) runs scenarios/single_arm_step.toml on the built FMUs and reads its log back.

pythonfmu FMUs run their model code in the Python that loads them, so the plant and the
controller inside the FMUs run on the floor numpy, scipy and pinocchio as well as the master
(fmpy, through cosim.fmu.fmi), the log (mcap, orjson) and the review (matplotlib).  dask and
pyarrow are installed at their floors but not exercised here (``rifi sweep``: run
tests/test_sweep.py in such an environment for them).

It makes a new venv each time (about 1 GB, removed afterwards): about 25 s on the 2-core
machine, most of it making the venv and installing the wheels, with pip's cache warm or a fresh
PIP_CACHE_DIR alike (passed on, like every PIP_ variable; this machine's package index
serves files from its disk, so downloading them from PyPI would add to it).  It therefore
stays in the default run.
"""

import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

pytestmark = pytest.mark.usefixtures("fmus_built")

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = "scenarios/single_arm_step.toml"
_REQ = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(\[[^\]]*\])?\s*(.*)$")


def floors():
    """[(distribution name, extras, floor version)] of pyproject.toml's runtime dependencies,
    in its order; every one must have a ``>=`` floor."""
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    out = []
    for d in deps:
        name, extras, spec = _REQ.match(d.split(";")[0]).groups()
        floor = re.search(r">=\s*([^,\s]+)", spec)
        assert floor, f"pyproject.toml: {d!r} has no >= floor"
        out.append((name, extras or "", floor.group(1)))
    return out


def test_every_dependency_has_a_floor():
    names = [n.lower() for n, _e, _f in floors()]
    assert {"fmpy", "pythonfmu", "numpy", "scipy", "pin", "mcap"} <= set(names)


_READ_BACK = """
import json, sys
from importlib.metadata import version
from cosim.review.load import load
run = load(sys.argv[1])
rec = run.record                               # the log's `run` record (RunRecord)
print(json.dumps({"status": run.status, "message": run.message,
                  "points": int(rec.points), "versions": rec.versions,
                  "installed": {n: version(n) for n in json.loads(sys.argv[2])}}))
"""


def _env():
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PYTHON", "VIRTUAL_ENV", "PIP_REQUIRE_VIRTUALENV"))}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    return env


def _run(cmd, timeout, **kw):
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout,
                       env=_env(), **kw)
    assert r.returncode == 0, f"{' '.join(map(str, cmd))}: exit {r.returncode}\n" \
                              f"{r.stdout[-2000:]}\n{r.stderr[-4000:]}"
    return r


@pytest.fixture
def floor_venv(tmp_path):
    """A new venv with the floors and rifi (editable, no dependencies); removed after."""
    venv = tmp_path / "floor-venv"
    py = venv / "bin" / "python"
    try:
        _run([sys.executable, "-m", "venv", venv], 120)
        # --no-compile: the .pyc of ~60 packages would cost a third of the install
        _run([py, "-m", "pip", "install", "--quiet", "--no-compile",
              *[f"{n}{e}=={v}" for n, e, v in floors()]], 1200)
        _run([py, "-m", "pip", "install", "--quiet", "--no-compile", "--no-deps", "-e", ROOT],
             600)
        yield venv
    finally:
        shutil.rmtree(venv, ignore_errors=True)


def test_a_scenario_runs_and_reviews_on_the_floor_versions(floor_venv, tmp_path):
    py, rifi = floor_venv / "bin" / "python", floor_venv / "bin" / "rifi"
    out = tmp_path / "x.mcap"
    run = _run([rifi, "run", SCENARIO, "-o", out], 600, cwd=ROOT)
    assert "completed" in run.stdout + run.stderr
    # --plot with --json: the JSON on stdout (--plot alone prints only the file it wrote)
    review = _run([rifi, "review", out, "--json", "--plot", tmp_path / "x.png"], 600, cwd=tmp_path)
    assert json.loads(review.stdout)["runs"][0]["summary"]["status"] == "completed"
    assert (tmp_path / "x.png").stat().st_size > 0

    names = [n for n, _e, _v in floors()]
    back = _run([py, "-c", _READ_BACK, out, json.dumps(names)], 600, cwd=tmp_path)
    got = json.loads(back.stdout.strip().splitlines()[-1])
    assert got["status"] == "completed", got["message"]
    assert got["points"] == 201
    want = {n: v for n, _e, v in floors()}
    # exactly the floors were installed (pip pads 0.7 as 0.7.0) and the run recorded them
    assert {n: _norm(v) for n, v in got["installed"].items()} == \
        {n: _norm(v) for n, v in want.items()}
    assert got["versions"]["fmpy"] == want["fmpy"] and got["versions"]["numpy"] == want["numpy"]


def _norm(v):
    """'0.7' and '0.7.0' alike."""
    parts = v.split(".")
    while len(parts) > 1 and parts[-1] == "0":
        parts.pop()
    return ".".join(parts)
