"""Scenario loading and validation (cosim/scenario.py), against the built FMUs."""

import re
from pathlib import Path

import pytest

from cosim.errors import AlgebraicLoopError, ScenarioError
from cosim.sim.master import schedule
from cosim.scenario import Scenario, parse_value

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"
SHIPPED = ["single_arm_step", "single_arm_step_delay", "dual_arm_step", "dual_arm_step_delay",
           "dual_arm_motion", "dual_arm_motion_delay"]


pytestmark = pytest.mark.usefixtures("fmus_built")   # tests/conftest.py


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


BASE = """
step_size = 0.005
stop_time = 0.05
[instances.arm1]
fmu = "ArmController"
[instances.arm1.parameters]
mode = "single"
sample_period = 0.005
[instances.plant]
fmu = "SurfaceContactPlant"
[[connections]]
from = "plant.q"
to = "arm1.q"
[[connections]]
from = "plant.wrench"
to = "arm1.wrench"
[[connections]]
from = "arm1.tau"
to = "plant.tau"
"""


def _bad(tmp_path, text, key, expected):
    """Loading fails with a ScenarioError naming the file, the key path and what was expected."""
    p = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as ei:
        Scenario.load(p)
    e = ei.value
    msg = str(e)
    assert str(p) in msg, msg
    assert e.key == key, msg
    assert re.search(expected, e.expected), msg
    assert "expected" in msg
    return e


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_load_and_schedule(name):
    sc = Scenario.load(SCEN / f"{name}.toml")
    assert sc.step_size == 0.005
    assert set(sc.instances) <= {"arm1", "arm2", "plant", "link"}
    for n, inst in sc.instances.items():
        if inst.model.model_name == "ArmController":
            # section V: D_bar with its first element halved
            assert sc.value(f"{n}.D_bar") == [2.57 * 0.5, 6.79, 1.16, 0.2, 0.19, 0.18]
            assert sc.value(f"{n}.b_ratio") == 62.9 and sc.value(f"{n}.k_ratio") == 631.0
    layers = schedule(sc)
    assert layers


def test_dual_arm_is_ordered_at_variable_level():
    """arm1 <-> arm2 exchange peer data: a cycle at FMU level, none at variable level."""
    sc = Scenario.load(SCEN / "dual_arm_step.toml")
    fmu_edges = {(a, c) for a, _, c, _ in sc.connections if a != c}
    assert ("arm1", "arm2") in fmu_edges and ("arm2", "arm1") in fmu_edges
    order = [(k, i, v) for gets, sets in schedule(sc)
             for k, lst in (("get", gets), ("set", sets)) for i, v in lst]
    pos = {(i, v): n for n, (_, i, v) in enumerate(order)}
    # share_* depend on q and wrench only: they are read before the peer inputs are set,
    # and tau after them
    assert pos["arm1", "q[1]"] < pos["arm1", "share_wrench[1]"] < pos["arm2", "peer_wrench[1]"]
    assert pos["arm2", "peer_wrench[1]"] < pos["arm2", "tau[1]"] < pos["plant", "tau2[1]"]
    assert pos["plant", "q1[1]"] < pos["arm1", "q[1]"]


def test_vectors_slices_and_lists(tmp_path):
    sc = Scenario.load(SCEN / "dual_arm_step_delay.toml")
    conns = {(a, b): (c, d) for a, b, c, d in sc.connections}
    assert conns["arm1", "share_ee_pose[7]"] == ("link", "u[13]")
    assert conns["arm2", "share_wrench[1]"] == ("link", "u[14]")
    assert conns["link", "y[1]"] == ("arm2", "peer_wrench[1]")
    assert conns["link", "y[26]"] == ("arm1", "peer_ee_pose[7]")
    assert len(sc.connections) == 6 * 6 + 4 * 13


def test_with_values_overrides_without_editing():
    sc = Scenario.load(SCEN / "dual_arm_motion.toml")
    sc2 = sc.with_values({"arm1.kappa": 0.9, "arm1.xi": [20, 0, 0, 0, 0, 0],
                          "plant.object_weight": 30, "stop_time": 0.5, "algorithm": "jacobi"})
    assert sc2.value("arm1.kappa") == 0.9 and sc.value("arm1.kappa") == 2.0
    assert sc2.value("arm1.xi") == [20.0, 0, 0, 0, 0, 0]
    assert sc2.instances["arm1"].inputs["xi[1]"] == 20.0
    assert sc2.value("plant.object_weight") == 30.0
    assert sc2.stop_time == 0.5 and sc2.n_steps == 100 and sc2.algorithm == "jacobi"
    with pytest.raises(ScenarioError, match="arm1.nope"):
        sc.with_values({"arm1.nope": 1})
    with pytest.raises(ScenarioError, match=r"got 'D_bra' \(did you mean 'D_bar'\?\)"):
        sc.with_values({"arm1.D_bra": 1})
    with pytest.raises(ScenarioError, match=r"got 'plnt' \(did you mean 'plant'\?\)"):
        sc.with_values({"plnt.object_weight": 30})
    with pytest.raises(ScenarioError, match=r"\[log\] keys .* got 'compresion' \(did you mean 'compression'"):
        sc.with_values({"log.compresion": "none"})
    with pytest.raises(ScenarioError, match=r"top-level key .* got 'stop_tim' \(did you mean 'stop_time'"):
        sc.with_values({"stop_tim": 1.0})
    with pytest.raises(ScenarioError, match=r"parameters\.kappa \(override arm1\.kappa\)"):
        sc.with_values({"arm1.kappa": "big"})


def test_parse_value():
    assert parse_value("0.9") == 0.9
    assert parse_value("[20,0,0,0,0,0]") == [20, 0, 0, 0, 0, 0]
    assert parse_value("true") is True
    assert parse_value("compliant") == "compliant"
    assert parse_value('"weld"') == "weld"


def test_bad_unknown_top_key(tmp_path):
    _bad(tmp_path, "step = 1\n" + BASE, "step", "one of the keys")
    e = _bad(tmp_path, BASE.replace("stop_time", "stop_tme"), "stop_tme", "one of the keys")
    assert e.hint == "stop_time" and "did you mean 'stop_time'?" in str(e)


def test_bad_unknown_instance_key(tmp_path):
    _bad(tmp_path, BASE.replace('fmu = "SurfaceContactPlant"',
                                'fmu = "SurfaceContactPlant"\nparams = {}'),
         "instances.plant.params", "one of the keys")


def test_bad_wrong_type(tmp_path):
    _bad(tmp_path, BASE.replace("stop_time = 0.05", 'stop_time = "soon"'),
         "stop_time", "finite number")
    _bad(tmp_path, BASE.replace('mode = "single"', 'mode = "single"\nkappa = "two"'),
         "instances.arm1.parameters.kappa", "number")
    _bad(tmp_path, BASE.replace('mode = "single"', 'mode = "single"\nD_bar = [1, 2]'),
         "instances.arm1.parameters.D_bar", "array of 6")


def test_bad_missing_fmu(tmp_path):
    e = _bad(tmp_path, BASE.replace('"SurfaceContactPlant"', '"NoSuchPlant"'),
             "instances.plant.fmu", "existing FMU file")
    assert "NoSuchPlant.fmu" in str(e)


def test_bad_unknown_variable(tmp_path):
    e = _bad(tmp_path, BASE.replace('mode = "single"', 'mode = "single"\nkapa = 2.0'),
             "instances.arm1.parameters.kapa", "variable of ArmController")
    assert e.hint == "kappa"
    e = _bad(tmp_path, BASE.replace('from = "plant.q"', 'from = "plant.qq"'),
             "connections[0].from", "variable of SurfaceContactPlant")
    assert e.hint == "q"
    e = _bad(tmp_path, BASE.replace('from = "plant.q"', 'from = "plant.wrnch[2:4]"'),
             "connections[0].from", "variable of SurfaceContactPlant")
    assert e.hint == "wrench"                    # a vector's name, without the slice
    e = _bad(tmp_path, BASE.replace('from = "plant.q"', 'from = "plnt.q"'),
             "connections[0].from", "an instance among")
    assert e.hint == "plant"
    e = _bad(tmp_path, BASE.replace('mode = "single"', 'mode = "single"\nxyzzy = 2.0'),
             "instances.arm1.parameters.xyzzy", "variable of ArmController")
    assert e.hint is None and "did you mean" not in str(e)   # nothing close: no guess


def test_bad_parameter_is_not_an_input(tmp_path):
    _bad(tmp_path, BASE.replace('mode = "single"', 'mode = "single"\n[instances.arm1.inputs]\nkappa = 2.0'),
         "instances.arm1.inputs.kappa", "causality input")


def test_bad_connection_to_non_input(tmp_path):
    _bad(tmp_path, BASE.replace('to = "arm1.q"', 'to = "arm1.tau"'),
         "connections[0].to", "an input")
    _bad(tmp_path, BASE.replace('from = "plant.q"', 'from = "arm1.xi"'),
         "connections[0].from", "an output")


def test_bad_connection_types(tmp_path):
    text = BASE.replace('from = "plant.q"\nto = "arm1.q"', 'from = "plant.in_contact"\nto = "arm1.q[1]"')
    text += '[[connections]]\nfrom = "plant.q[2:6]"\nto = "arm1.q[2:6]"\n'
    _bad(tmp_path, text, "connections[0].to", "type Boolean")


def test_bad_connection_length(tmp_path):
    _bad(tmp_path, BASE.replace('to = "arm1.q"', 'to = "arm1.q[1:5]"'),
         "connections[0].to", "6 scalars")


def test_bad_input_with_two_sources(tmp_path):
    _bad(tmp_path, BASE + '[[connections]]\nfrom = "plant.qd"\nto = "arm1.q"\n',
         "connections[3].to", "one source")


def test_bad_step_size_differs_from_sample_period(tmp_path):
    _bad(tmp_path, BASE.replace("step_size = 0.005", "step_size = 0.01").replace(
        "stop_time = 0.05", "stop_time = 0.1"),
        "instances.arm1.parameters.sample_period", "step_size")
    # the FMU's start value counts when the scenario does not set it
    _bad(tmp_path, BASE.replace("sample_period = 0.005\n", "").replace(
        "step_size = 0.005", "step_size = 0.001"), "step_size", "sample_period")


def test_bad_events_and_stop(tmp_path):
    _bad(tmp_path, BASE + '[[events]]\nt = 0.01\nset = { "arm1.q" = [0,0,0,0,0,0] }\n',
         'events[0].set."arm1.q"', "unconnected input or a tunable parameter")
    _bad(tmp_path, BASE + '[[events]]\nt = 0.01\nset = { "arm1.D_bar" = [1,1,1,1,1,1] }\n',
         'events[0].set."arm1.D_bar"', "tunable parameter")
    _bad(tmp_path, BASE + '[[stop]]\nsignal = "plant.wrench"\nabs_max = 1\nnorm_max = 2\n',
         "stop[0]", "exactly one")
    _bad(tmp_path, BASE + '[[stop]]\nsignal = "plant.tau"\nabs_max = 1\n',
         "stop[0].signal", "Real output")


def test_bad_algorithm_and_time_grid(tmp_path):
    _bad(tmp_path, 'algorithm = "newton"\n' + BASE, "algorithm", "one of")
    _bad(tmp_path, BASE.replace("stop_time = 0.05", "stop_time = 0.0525"), "stop_time",
         "integer number of step_size")


def test_log_compression(tmp_path):
    assert Scenario.load(_write(tmp_path, BASE)).log_compression == "lz4"
    sc = Scenario.load(_write(tmp_path, BASE + '[log]\ncompression = "none"\n'))
    assert sc.log_compression == "none"
    assert sc.with_values({"log.compression": "zstd"}).log_compression == "zstd"
    _bad(tmp_path, BASE + '[log]\ncompression = "gzip"\n', "log.compression", "lz4, zstd, none")
    with pytest.raises(ScenarioError, match="log.compression"):
        sc.with_values({"log.compression": "fast"})
    assert sc.with_values({"log.topics": ["/arm1/joints"]}).log_topics == ["/arm1/joints"]
    with pytest.raises(ScenarioError, match="log.topics"):
        sc.with_values({"log.topics": ["/nope"]})


def test_bad_toml(tmp_path):
    _bad(tmp_path, "step_size = \n", "<file>", "valid TOML")


def test_algebraic_loop_named(tmp_path):
    """Two CommsDelay instances with delay 0 feeding each other: a real algebraic loop."""
    text = """
step_size = 0.005
stop_time = 0.05
[instances.a]
fmu = "CommsDelay"
parameters = { delay_samples = 0 }
[instances.b]
fmu = "CommsDelay"
parameters = { delay_samples = 0 }
[[connections]]
from = "a.y[1]"
to = "b.u[1]"
[[connections]]
from = "b.y[1]"
to = "a.u[1]"
"""
    sc = Scenario.load(_write(tmp_path, text))
    with pytest.raises(AlgebraicLoopError) as ei:
        schedule(sc)
    assert ei.value.cycle == ["a.u[1]", "a.y[1]", "b.u[1]", "b.y[1]", "a.u[1]"]
    assert "a.y[1] -> b.u[1] -> b.y[1]" in str(ei.value)
    # one sample of delay in the ring breaks it (rifi DirectFeedthrough vendor annotation)
    sc1 = sc.with_values({"b.delay_samples": 1})
    assert schedule(sc1)
