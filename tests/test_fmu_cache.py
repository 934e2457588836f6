"""The per-user FMU cache (cosim/fmu/cache.py): a second process reuses the extracted folder
and the parsed model description of the same FMU bytes, a changed FMU gets its own entry, a
damaged entry is only a miss, and RIFI_CACHE_DIR=off restores per-process extraction."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.usefixtures("fmus_built")

PROBE = """
import sys, json
sys.path.insert(0, {root!r})
from cosim.sim import slave
from cosim.fmu import info as scenario
info = scenario.model_info({fmu!r})
d = slave._unzip({fmu!r})
print(json.dumps({{"dir": d, "owned": slave._EXTRACTED[scenario.file_key({fmu!r})][1],
                  "vars": len(info.vars), "guid": info.guid, "path": str(info.path)}}))
"""


def _probe(fmu, cache):
    import json
    env = {**os.environ, "RIFI_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", PROBE.format(root=str(ROOT), fmu=str(fmu))],
                         capture_output=True, text=True, env=env, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_second_process_reuses_the_extraction_and_the_description(tmp_path):
    fmu = tmp_path / "a" / "CommsDelay.fmu"
    fmu.parent.mkdir()
    shutil.copy(ROOT / "fmus" / "dist" / "CommsDelay.fmu", fmu)
    cache = tmp_path / "cache"
    first, second = _probe(fmu, cache), _probe(fmu, cache)
    assert first["dir"] == second["dir"] and not first["owned"]
    assert Path(first["dir"]).parent == cache / "fmu"
    assert (Path(first["dir"]) / "modelDescription.xml").is_file()
    assert first["vars"] == second["vars"] > 0 and first["guid"] == second["guid"]
    assert len(list((cache / "model").glob("*.pickle"))) == 1
    # the same bytes under another path: the same entries, the path is the caller's
    other = tmp_path / "b.fmu"
    shutil.copy(fmu, other)
    third = _probe(other, cache)
    assert third["dir"] == first["dir"] and third["path"] == str(other.resolve())


def test_another_fmu_gets_its_own_entry_and_damage_is_a_miss(tmp_path):
    cache = tmp_path / "cache"
    a = _probe(ROOT / "fmus" / "dist" / "CommsDelay.fmu", cache)
    b = _probe(ROOT / "fmus" / "dist" / "SurfaceContactPlant.fmu", cache)
    assert a["dir"] != b["dir"] and a["guid"] != b["guid"]
    for p in (cache / "model").glob("*.pickle"):
        p.write_bytes(b"not a pickle")
    again = _probe(ROOT / "fmus" / "dist" / "CommsDelay.fmu", cache)
    assert again["guid"] == a["guid"] and again["vars"] == a["vars"]


def test_off_extracts_per_process(tmp_path):
    r = _probe(ROOT / "fmus" / "dist" / "CommsDelay.fmu", "off")
    assert r["owned"] and not Path(r["dir"]).exists()     # removed at the process's exit
