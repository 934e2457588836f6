"""rifi export-ssp: the archive is read by fmpy.ssp and, run Jacobi-style from what it holds
alone (a small master below, on fmpy, that never imports cosim.sim.master), equals rifi's
algorithm = "jacobi" run of the same scenario."""

import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import find_components, get_connections, read_ssd

import build_fmus
from cosim.cli import main
from cosim.export.ssp import export_ssp
from cosim.sim.master import run
from cosim.scenario import Scenario

SCEN = Path(__file__).resolve().parent.parent / "scenarios"

XI = [5.0, 0.0, 0.0, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def scenario():
    build_fmus.build_all(log=lambda *a: None)
    sc = Scenario.load(SCEN / "dual_arm_step.toml")
    raw = {k: v for k, v in sc.raw.items() if k != "events"}       # SSP carries no events
    sc = Scenario(raw, sc.path).with_values({"stop_time": 0.4, "algorithm": "jacobi",
                                             "arm1.xi": XI, "arm2.xi": XI})
    return sc


@pytest.fixture(scope="module")
def archive(scenario, tmp_path_factory):
    return export_ssp(scenario, tmp_path_factory.mktemp("ssp") / "system.ssp")


def _typed_set(fmu, var, value):
    if var.type == "Real":
        fmu.setReal([var.valueReference], [float(value)])
    elif var.type in ("Integer", "Enumeration"):
        fmu.setInteger([var.valueReference], [int(value)])
    elif var.type == "Boolean":
        fmu.setBoolean([var.valueReference], [value in (True, "true", 1)])
    else:
        fmu.setString([var.valueReference], [str(value)])


def jacobi_from_ssp(path):
    """A Jacobi master built from the SSP alone: outputs of plant-like FMUs (no feedthrough)
    at t_k, every input from them and from the feedthrough outputs read at t_k-1, then the
    feedthrough outputs with the new inputs; t_0 propagated along the feedthrough."""
    ssd = read_ssd(str(path))              # validates against the SSP 1.0 schema
    comps = find_components(ssd.system)
    root = extract(str(path))
    info = {}
    for c in comps:
        fmu_path = f"{root}/{c.source}"
        md = read_model_description(fmu_path)
        unzip = extract(fmu_path)
        f = FMU2Slave(guid=md.guid, unzipDirectory=unzip, instanceName=c.name,
                      modelIdentifier=md.coSimulation.modelIdentifier)
        f.instantiate()
        variables = {v.name: v for v in md.modelVariables}
        for pb in c.parameterBindings:
            for ps in pb.parameterValues:
                for p in ps.parameters:
                    _typed_set(f, variables[p.name], p.value)
        feeds = {o.variable.name: {d.name for d in (o.dependencies or [])} for o in md.outputs}
        info[c.name] = (f, variables, feeds)
    conns = [(a.parent.name, a.name, b.parent.name, b.name) for a, b in get_connections(ssd.system)]
    stop = 0.4
    h = 0.005
    connected_in = {(di, dv) for _, _, di, dv in conns}

    def feedthrough(i, name):
        return any((i, d) in connected_in for d in info[i][2].get(name, ()))

    V = {}

    def get(i, n):
        f, var, _ = info[i]
        V[i, n] = f.getReal([var[n].valueReference])[0]

    def put(si, sv, di, dv):
        f, var, _ = info[di]
        f.setReal([var[dv].valueReference], [V[si, sv]])

    for f, _, _ in info.values():
        f.setupExperiment(startTime=0.0, stopTime=stop)
        f.enterInitializationMode()
    plain = [(si, sv) for si, sv, _, _ in conns if not feedthrough(si, sv)]
    for si, sv in plain:
        get(si, sv)
    for si, sv, di, dv in conns:
        if (si, sv) in V:
            put(si, sv, di, dv)
    for f, _, _ in info.values():
        f.exitInitializationMode()
    n = int(round(stop / h))
    q1 = []
    for k in range(n + 1):
        V.clear()
        for si, sv in plain:
            get(si, sv)
        if k == 0:                         # along the feedthrough (Gauss-Seidel)
            pending, set_inputs = list(conns), set()
            while pending:
                moved = False
                for c in list(pending):
                    si, sv, di, dv = c
                    if (si, sv) not in V and all((si, d) in set_inputs for d in info[si][2][sv]
                                                 if (si, d) in connected_in):
                        get(si, sv)
                    if (si, sv) in V:
                        put(*c)
                        set_inputs.add((di, dv))
                        pending.remove(c)
                        moved = True
                assert moved, "algebraic loop"
        else:
            for c in conns:
                si, sv, di, dv = c
                if (si, sv) not in V:
                    V[si, sv] = last[si, sv]
                put(*c)
            for si, sv, _, _ in conns:
                if feedthrough(si, sv):
                    get(si, sv)
        last = dict(V)
        q1.append([V["plant", f"{n}[{j}]"] for n in ("q1", "wrench1") for j in range(1, 7)])
        if k < n:
            for f, _, _ in info.values():
                f.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    for f, _, _ in info.values():
        f.terminate()
        f.freeInstance()
    return np.array(q1)


def test_archive_holds_every_fmu_connection_and_value(scenario, archive):
    ssd = read_ssd(str(archive))
    comps = {c.name: c for c in find_components(ssd.system)}
    assert sorted(comps) == sorted(scenario.instances)
    got = sorted((a.parent.name, a.name, b.parent.name, b.name) for a, b in get_connections(ssd.system))
    assert got == sorted(tuple(c) for c in scenario.connections)
    with zipfile.ZipFile(archive) as z:
        names = set(z.namelist())
        ssd_text = z.read("SystemStructure.ssd").decode()
    assert {"resources/ArmController.fmu", "resources/DualArmObjectPlant.fmu"} <= names
    assert 'stepSize="0.005"' in ssd_text and 'algorithm="jacobi"' in ssd_text
    inst = scenario.instances["arm1"]
    values = {p.name: p.value for pb in comps["arm1"].parameterBindings
              for ps in pb.parameterValues for p in ps.parameters}
    assert float(values["kappa"]) == inst.parameters["kappa"] and float(values["xi[1]"]) == 5.0
    assert values["mode"] == "dual"


def test_ssp_run_equals_rifis_jacobi_run(scenario, archive):
    ref = run(scenario, log=False)
    assert ref.ok, ref.message
    got = jacobi_from_ssp(archive)
    want = np.hstack([ref["plant.q1"], ref["plant.wrench1"]])
    assert got.shape == want.shape == (81, 12)
    assert np.ptp(want[:, 6:], axis=0).max() > 1.0    # the force rose to xi: a real comparison
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_fmpys_own_ssp_master_cannot_run_it_and_we_say_why(archive):
    """fmpy.ssp.simulate_ssp sets every connected input to 0.0 at the first step and ignores
    parameter bindings: the controllers get q = 0 (the wrist singularity).  Documented."""
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        simulate_ssp(str(archive), stop_time=0.02, step_size=0.005)


def test_cli_prints_what_ssp_cannot_carry(tmp_path, capsys):
    out = tmp_path / "s.ssp"
    assert main(["export-ssp", str(SCEN / "dual_arm_step.toml"), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "s.scenario.json: 12 timed override(s)" in text and "stop condition(s)" in text
    assert out.exists() and (tmp_path / "s.scenario.json").exists()
    assert main(["export-ssp", str(SCEN / "dual_arm_step.toml"), "-o", str(tmp_path / "s.zip")]) == 2
