"""`rifi info FMU|SCENARIO`: every variable of an FMU (as its modelDescription.xml declares it)
or of every instance of a scenario at the scenario's values."""

import json
from pathlib import Path

import pytest
from fmpy import read_model_description

from cosim.cli import main

pytestmark = pytest.mark.usefixtures("fmus_built")
ROOT = Path(__file__).resolve().parent.parent
DIST = ROOT / "fmus" / "dist"


def test_fmu_json_has_every_scalar_of_the_model_description(capsys):
    fmu = DIST / "ArmController.fmu"
    assert main(["info", str(fmu), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    md = read_model_description(str(fmu))
    causality = [v["causality"] for v in got["variables"]]
    assert causality == sorted(causality, key=["parameter", "input", "output"].index)
    assert {v["name"] for v in got["variables"]} == {v.name for v in md.modelVariables}
    by = {v["name"]: v for v in got["variables"]}
    assert by["kappa"]["unit"] == "1" and by["kappa"]["min"] == 0.0 and by["kappa"]["min_exclusive"]
    assert by["tau[1]"]["causality"] == "output" and by["tau[1]"]["unit"] == "N.m"
    assert got["model"] == "ArmController" and got["guid"] == md.guid


def test_fmu_text_groups_vectors_and_shows_ranges(capsys):
    assert main(["info", str(DIST / "SignalSource.fmu")]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line for line in out[2:]}
    assert "offset[7]" in rows and "y[7]" in rows and "offset[1]" not in rows
    assert "> 0" in rows["duration"] and "Hz" in rows["frequency"]


def test_scenario_shows_the_scenario_values_with_set(capsys):
    scen = ROOT / "scenarios" / "single_arm_sine.toml"
    assert main(["info", str(scen), "--set", "arm1.kappa=3.5", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert set(got["instances"]) == {"arm1", "plant", "force"}
    arm = {v["name"]: v for v in got["instances"]["arm1"]["variables"]}
    src = {v["name"]: v for v in got["instances"]["force"]["variables"]}
    assert arm["kappa"]["start"] == 3.5 and src["shape"]["start"] == "sine"
    assert src["frequency"]["start"] == 2.0


@pytest.mark.parametrize("args", [["info", "missing.fmu"], ["info", "missing.toml"],
                                  ["info", str(DIST / "CommsDelay.fmu"), "--set", "x=1"]])
def test_bad_targets_are_exit_2(args, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
