"""cosim/export/urdf.py: the URDF loads back (Pinocchio) to plant/puma560.py's arm, and `rifi urdf`."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from cosim import cli
from cosim.scenario import Scenario
from cosim.export.urdf import ArmSpec, arm_specs, default_arm_specs, urdf
from plant.puma560 import ARMATURE, VISCOUS, Puma560, pose_to_se3

ROOT = Path(__file__).resolve().parent.parent
SINGLE = ROOT / "scenarios" / "single_arm_step.toml"
DUAL = ROOT / "scenarios" / "dual_arm_step.toml"
TOL = 1e-9
N_Q = 20


def _specs():
    """The layout's two arms, the single-arm scenario's arm, and a pedestal arm on an odd base."""
    odd = ArmSpec(3, pose_to_se3([0.3, -0.2, 0.1, 0.1, 0.2, 0.3, 0.9]),
                  pose_to_se3([0.01, 0.02, 0.15, 0.0, 0.3, 0.0, 0.95]), True, "test")
    return default_arm_specs() + arm_specs(Scenario.load(SINGLE)) + [odd]


def _pair(spec):
    """(URDF model, data, plant arm) of one spec."""
    model = pin.buildModelFromXML(urdf(spec))
    robot = Puma560(pedestal=spec.pedestal, tool=spec.tool, base=spec.base, friction=False)
    return model, model.createData(), robot


def _random_q(robot, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(robot.lower, robot.upper, size=(n, 6))


@pytest.mark.parametrize("spec", _specs(), ids=lambda s: f"arm{s.index}")
def test_forward_kinematics_of_every_link_frame_and_the_tool(spec):
    model, data, robot = _pair(spec)
    p = f"arm{spec.index}/"
    assert model.nq == 6
    assert [model.names[j] for j in range(1, 7)] == [f"{p}joint{k}" for k in range(1, 7)]
    names = [f"{p}link{k}" for k in range(1, 7)] + [f"{p}tool"]
    fids = [model.getFrameId(n) for n in names]
    assert all(f < len(model.frames) for f in fids)
    plant_fids = robot.link_frames + [robot.tool_frame]
    for q in _random_q(robot, N_Q, spec.index):
        pin.framesForwardKinematics(model, data, q)
        pin.framesForwardKinematics(robot.model, robot.data, q)
        for name, f, g in zip(names, fids, plant_fids):
            err = np.abs(data.oMf[f].homogeneous - robot.data.oMf[g].homogeneous).max()
            assert err < TOL, (name, q, err)


@pytest.mark.parametrize("spec", _specs(), ids=lambda s: f"arm{s.index}")
def test_mass_matrix_and_gravity_match_the_plant(spec):
    """URDF has no rotor inertia: crba of the URDF plus diag(G^2 Jm) is the plant's D(q)."""
    model, data, robot = _pair(spec)
    assert np.all(model.armature == 0.0)
    for q in _random_q(robot, N_Q, 10 + spec.index):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        D = robot.inertia(q)
        assert np.abs(M + np.diag(ARMATURE) - D).max() < TOL
        assert np.abs(M - D).max() > 1.0   # the armature matters: the test can tell it apart
        g = pin.computeGeneralizedGravity(model, data, q)
        assert np.abs(g - robot.gravity(q)).max() < TOL


def test_link_inertias_limits_and_damping_are_the_plants():
    spec = default_arm_specs()[1]
    model, _, robot = _pair(spec)
    for j in range(1, 7):
        a, b = model.inertias[j], robot.model.inertias[j]
        assert abs(a.mass - b.mass) < TOL
        assert np.abs(a.lever - b.lever).max() < TOL
        assert np.abs(a.inertia - b.inertia).max() < TOL
    for name in ("lowerPositionLimit", "upperPositionLimit", "effortLimit", "velocityLimit"):
        assert np.array_equal(getattr(model, name), getattr(robot.model, name)), name
    assert np.array_equal(model.damping, VISCOUS)


def test_arm_specs_follow_the_plant_parameters():
    sc = Scenario.load(DUAL)
    specs = arm_specs(sc)
    assert [s.index for s in specs] == [1, 2]
    for s in specs:
        base = pose_to_se3(sc.value(f"plant.base{s.index}"))
        assert np.abs(s.base.homogeneous - base.homogeneous).max() < TOL
    moved = arm_specs(sc.with_values({"plant.base2": [1.0, 0.4, 0.1, 0.0, 0.0, 1.0, 0.0]}))
    assert np.allclose(moved[1].base.translation, [1.0, 0.4, 0.1])


# -- CLI -------------------------------------------------------------------------------------
def test_cli_writes_both_layout_arms_by_default(tmp_path, capsys):
    assert cli.main(["urdf", "-o", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm1.urdf", "arm2.urdf"]
    m = pin.buildModelFromXML((tmp_path / "arm2.urdf").read_text())
    assert m.getFrameId("arm2/tool") < len(m.frames)


def test_cli_writes_the_scenarios_arm(tmp_path):
    assert cli.main(["urdf", str(SINGLE), "-o", str(tmp_path / "out")]) == 0
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["arm1.urdf"]


@pytest.mark.parametrize("argv, named", [
    (["urdf", "no/such.toml"], "no/such.toml"),
    (["urdf", str(DUAL), "--set", "plant.base1=[0,0,0,0,0,0,0]"], "plant.base1"),
    (["urdf", str(DUAL), "--set", "plant.bse1=[0,0,0,0,0,0,1]"], "bse1"),
    (["urdf", "--set", "plant.base1=[0,0,0,0,0,0,1]"], "--set"),
])
def test_cli_bad_input_exits_2_naming_the_file_and_key(argv, named, tmp_path, capsys):
    assert cli.main(argv + ["-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_cli_unwritable_output_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cli.main(["urdf", "-o", str(blocker)]) == 2
    assert str(blocker) in capsys.readouterr().err
