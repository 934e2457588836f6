"""The FMUs outside rifi: a C host with an empty environment, fmpy alone, a bad environment.

tests/fmi_host.c is a small FMI 2.0 host in C (dlopen RTLD_LAZY | RTLD_LOCAL, as FMI tools
load FMUs), compiled here with the system C compiler and run with ``env -i``: no
LD_PRELOAD, no PYTHONHOME/PYTHONPATH, no venv on PATH.
"""

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

import build_fmus

MODELS = ("ArmController", "SurfaceContactPlant", "DualArmObjectPlant", "CommsDelay")
EMPTY_ENV = {"PATH": "/usr/bin:/bin"}
H = 0.005
STEPS = 200                      # 1 s at 5 ms
#: inputs the host sets before initialization and at every step (name -> value)
INPUTS = {"CommsDelay": {"u[1]": 3.5, "u[2]": -1.25, "u[26]": 0.75}, "ArmController": {"xi[3]": -5.0}}


@pytest.fixture(scope="module")
def dist():
    return build_fmus.build_all(log=lambda *a: None)


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler: `make test` installs gcc (Makefile: sysdeps)")
    out = tmp_path_factory.mktemp("host") / "fmi_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([cc, "-O1", "-Wall", "-Werror", f"-I{headers}", str(Path(__file__).with_name("fmi_host.c")),
                    "-o", str(out), "-ldl"], check=True)
    return out


@pytest.fixture(scope="module")
def unzipped(dist, tmp_path_factory):
    root = tmp_path_factory.mktemp("fmus")
    dirs = {}
    for m in MODELS:
        d = root / m
        with zipfile.ZipFile(dist[m]) as z:
            z.extractall(d)
        dirs[m] = d
    return dirs


def _spec(model, d, inputs=None):
    md = read_model_description(str(d))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    inputs = INPUTS.get(model, {}) if inputs is None else inputs
    ins = [f"{vr[n]}={v!r}" for n, v in inputs.items()]
    spec = ",".join([str(d), model, md.guid, str(len(outs)), *map(str, outs), str(len(ins)), *ins])
    return spec, md, outs


def _run_host(host, specs, order="forward", unload=1, env=EMPTY_ENV):
    return subprocess.run([str(host), str(STEPS), repr(H), order, str(unload), *specs],
                          capture_output=True, text=True, env=env, timeout=300)


def _parse(stdout):
    out = {}
    for line in stdout.splitlines():
        model, vr, value = line.split()
        out.setdefault(model, {})[int(vr)] = float(value)
    return out


def _fmpy_outputs(model, d, md, outs):
    """The host's call sequence made by fmpy in this process."""
    vr = {v.name: v.valueReference for v in md.modelVariables}
    ins = [(vr[n], v) for n, v in INPUTS.get(model, {}).items()]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(d), modelIdentifier=model, instanceName=model)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    if ins:
        fmu.setReal([a for a, _ in ins], [b for _, b in ins])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for k in range(STEPS):
        if ins:
            fmu.setReal([a for a, _ in ins], [b for _, b in ins])
        fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
    values = dict(zip(outs, fmu.getReal(outs)))
    fmu.terminate()
    fmu.freeInstance()
    return values


@pytest.fixture(scope="module")
def alone(host, unzipped):
    """Each FMU alone in the C host with an empty environment: (result, spec, md, outs)."""
    runs = {}
    for m in MODELS:
        spec, md, outs = _spec(m, unzipped[m])
        runs[m] = (_run_host(host, [spec]), spec, md, outs)
    return runs


@pytest.mark.parametrize("model", MODELS)
def test_fmu_runs_one_second_in_a_c_host_with_an_empty_environment(alone, unzipped, model):
    run, _spec_, md, outs = alone[model]
    assert run.returncode == 0, run.stderr[-2000:]
    got = _parse(run.stdout)[model]
    assert sorted(got) == sorted(outs)
    want = _fmpy_outputs(model, unzipped[model], md, outs)
    a = np.array([got[v] for v in outs])
    b = np.array([want[v] for v in outs])
    assert np.all(np.isfinite(a))
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    if model == "CommsDelay":      # the delay carried the inputs through
        vr = {v.name: v.valueReference for v in md.modelVariables}
        assert got[vr["y[1]"]] == 3.5 and got[vr["y[26]"]] == 0.75


@pytest.mark.parametrize("order", ["forward", "reverse"])
def test_all_four_in_one_c_process_then_freed_and_unloaded_in_any_order(host, alone, order):
    specs = [alone[m][1] for m in MODELS]
    run = _run_host(host, specs if order == "forward" else specs[::-1], order=order)
    assert run.returncode == 0, run.stderr[-2000:]
    together = _parse(run.stdout)
    for m in MODELS:       # each runs its own code: the same outputs as alone
        assert together[m] == _parse(alone[m][0].stdout)[m]


def test_each_fmu_runs_its_own_bundled_code(unzipped):
    """All four in one Python process: each FMU's modules come from its own folder."""
    code = f"""
import json, sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
dirs = {json.dumps({m: str(d) for m, d in unzipped.items()})}
seen = {{}}
for m, d in dirs.items():
    md = read_model_description(d)
    f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=m, instanceName=m)
    f.instantiate()
    pkg = json.load(open(d + "/resources/rifi_build.json"))["package"]
    seen[m] = {{n: getattr(sys.modules[n], "__file__", None) for n in sys.modules
               if n.split(".")[0] == pkg}}
    seen[m]["#package"] = pkg
seen["#bare"] = [n for n in ("controllers", "plant", "fmus") if n in sys.modules]
print(json.dumps(seen))
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    seen = json.loads(run.stdout)
    assert seen.pop("#bare") == []          # no FMU's code under the project's own names
    packages = {m: s.pop("#package") for m, s in seen.items()}
    assert len(set(packages.values())) == 4
    for m, mods in seen.items():
        assert f"{packages[m]}.fmus._table" in mods
        for name, path in mods.items():
            assert path is None or path.startswith(str(unzipped[m])), (m, name, path)
    assert f"{packages['DualArmObjectPlant']}.plant.puma560" in seen["DualArmObjectPlant"]
    assert f"{packages['ArmController']}.plant.puma560" in seen["ArmController"]


def test_an_fmu_that_failed_is_freed_and_unloaded_without_a_crash(host, alone, unzipped):
    """q = 0 (the wrist singularity) makes the controller fail in its first step; the other
    three FMUs of the process and the failed one are then freed and unloaded."""
    bad, _, _ = _spec("ArmController", unzipped["ArmController"], {f"q[{i}]": 0.0 for i in range(1, 7)})
    specs = [alone["SurfaceContactPlant"][1], bad, alone["DualArmObjectPlant"][1], alone["CommsDelay"][1]]
    for order in ("forward", "reverse"):
        run = _run_host(host, specs, order=order)
        assert run.returncode == 1, (run.returncode, run.stderr[-2000:])   # not a signal
        assert "singular" in run.stderr and "fmi2DoStep returned 4" in run.stderr


@pytest.mark.parametrize("model", MODELS)
def test_fmu_simulates_alone_with_its_default_start_values(dist, model):
    res = fmpy.simulate_fmu(str(dist[model]), stop_time=1.0, output_interval=H, output=None)
    assert len(res) == STEPS + 1
    for name in res.dtype.names:
        assert np.all(np.isfinite(res[name].astype(float))), name


def test_a_python_without_numpy_is_a_clear_fmi_error_not_a_crash(host, alone, tmp_path):
    bare = tmp_path / "bare"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True)
    env = dict(EMPTY_ENV, RIFI_PYTHON=str(bare / "bin" / "python"))
    run = _run_host(host, [alone["SurfaceContactPlant"][1]], env=env)
    assert run.returncode == 3, (run.returncode, run.stderr)     # fmi2Instantiate returned NULL
    assert "cannot import numpy" in run.stderr and str(bare) in run.stderr
    assert "RIFI_PYTHON" in run.stderr and "No module named 'numpy'" in run.stderr


def test_a_missing_python_is_named(host, alone, tmp_path):
    env = dict(EMPTY_ENV, RIFI_PYTHON=str(tmp_path / "nope" / "python"))
    run = _run_host(host, [alone["CommsDelay"][1]], env=env)
    assert run.returncode == 3
    assert "nope/python (RIFI_PYTHON) does not exist" in run.stderr


def test_the_fmu_records_the_python_it_was_built_for(dist):
    with zipfile.ZipFile(dist["ArmController"]) as z:
        record = dict(line.split("=", 1) for line in z.read("resources/rifi_python.txt").decode().splitlines())
        names = set(z.namelist())
        doc = z.read("documentation/index.html").decode()
    assert "tau[1..6]" in doc and "eq. 19" in doc and "RIFI_PYTHON" in doc and "t_k" in doc
    assert record["executable"] == sys.executable
    assert record["imports"].split() == ["numpy", "pinocchio", "scipy"]
    assert record["version"] == "%d.%d" % sys.version_info[:2]
    assert {"binaries/linux64/ArmController.so", "binaries/linux64/ArmController_pythonfmu.so",
            "documentation/index.html"} <= names


FMU_ONLY = ("fmpy", "pythonfmu", "numpy", "scipy", "pin")


@pytest.fixture(scope="module")
def fmu_only_python():
    """A virtual environment with only fmpy, pythonfmu, numpy, scipy and pin (not rifi),
    at this environment's versions; kept in build/ between sessions (about a minute to make)."""
    from importlib.metadata import version
    pins = [f"{d}=={version(d)}" for d in FMU_ONLY]
    where = build_fmus.ROOT / "build" / "fmu-only-venv"
    stamp = where / "rifi-pins.txt"
    py = where / "bin" / "python"
    if not (stamp.exists() and stamp.read_text() == "\n".join(pins) and py.exists()):
        shutil.rmtree(where, ignore_errors=True)
        subprocess.run([sys.executable, "-m", "venv", str(where)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "--quiet", *pins], check=True,
                       timeout=900)
        stamp.write_text("\n".join(pins))
    return py


_SIMULATE = """
import json, sys
import fmpy
out = {}
for path in sys.argv[1:]:
    res = fmpy.simulate_fmu(path, stop_time=1.0, output_interval=0.005, output=None)
    out[path] = {n: float(res[n][-1]) for n in res.dtype.names}
print(json.dumps(out))
"""


def test_every_fmu_runs_in_an_environment_without_rifi(dist, fmu_only_python, tmp_path):
    paths = [str(dist[m]) for m in MODELS]
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    check = subprocess.run([str(fmu_only_python), "-c", "import cosim"], cwd=tmp_path, env=env,
                           capture_output=True, text=True)
    assert check.returncode != 0                  # rifi is not importable there
    run = subprocess.run([str(fmu_only_python), "-c", _SIMULATE, *paths], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    there = json.loads(run.stdout.strip().splitlines()[-1])
    here = json.loads(subprocess.run([sys.executable, "-c", _SIMULATE, *paths], cwd=tmp_path,
                                     capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1])
    assert there.keys() == here.keys()
    for p in paths:
        assert there[p] == pytest.approx(here[p], rel=1e-12, abs=1e-12), p


def _other_python():
    mine = "python%d.%d" % sys.version_info[:2]
    for minor in range(8, 15):
        name = f"python3.{minor}"
        found = shutil.which(name) or next(iter(Path("/root/.pyenv/versions").glob(f"3.{minor}.*/bin/{name}")), None)
        if name != mine and found:
            return str(found)
    return None


def test_a_python_of_another_version_is_refused_by_name(host, alone):
    other = _other_python()
    if other is None:
        pytest.skip("no Python of another version on this machine")
    run = _run_host(host, [alone["CommsDelay"][1]], env=dict(EMPTY_ENV, RIFI_PYTHON=other))
    assert run.returncode == 3
    assert f"{other} is not a Python %d.%d" % sys.version_info[:2] in run.stderr
    assert "rifi build --python" in run.stderr


def test_an_fmu_refuses_to_run_beside_another_pythonfmu(tmp_path):
    from fmus.comms_delay import CommsDelay
    from fmus.errors import FmuError
    (tmp_path / "rifi_build.json").write_text(json.dumps({"pythonfmu": "0.0.1"}))
    with pytest.raises(FmuError, match="built with pythonfmu 0.0.1, but the process already runs"):
        CommsDelay(instance_name="link", resources=str(tmp_path))
    (tmp_path / "rifi_build.json").write_text(json.dumps({"pythonfmu": __import__("pythonfmu").__version__}))
    CommsDelay(instance_name="link", resources=str(tmp_path))
