"""URDF of a scenario's PUMA 560 arms, from plant/puma560.py (`rifi urdf`).

    rifi urdf [SCENARIO] [-o DIR]     writes DIR/armN.urdf for every arm of the scenario's plant
                                      (no SCENARIO: both arms of the dual-arm layout)

Link frames are those of plant/puma560.py and of the log's /tf topic: ``armN/base`` (DH frame
0), ``armN/link1`` .. ``armN/link6`` (standard DH frames) and ``armN/tool``.  A URDF joint
rotates its child link's frame about an axis through that frame's origin, but DH frame K sits
at L_K = Tz(d) Tx(a) Rx(alpha) from joint K's axis (off it when a != 0): so each revolute
joint K turns a massless link ``armN/axisK`` (Pinocchio's joint frame, on DH frame K-1), and
a fixed joint at L_K carries ``armN/linkK``, which holds link K's inertial exactly as the
module states it (mass, COM and principal moments in DH frame K).  Pinocchio merges the fixed
joints, so the URDF loads to the plant's model.

What URDF cannot hold: the rotor inertia G^2 Jm (Pinocchio armature, part of the plant's
D(q)) and the asymmetric, smoothed Coulomb friction.  The viscous friction G^2 B is written as
each joint's <dynamics damping>.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path


__all__ = ["HELP", "ArmSpec", "arm_specs", "default_arm_specs", "plant_instance", "urdf", "configure",
           "main"]

HELP = "write a URDF of each PUMA 560 of a scenario (plant/puma560.py's kinematics and inertias)"

EXIT_OK, EXIT_BAD_INPUT = 0, 2


@dataclass(frozen=True)
class ArmSpec:
    """One arm as the plant builds it: /tf index, base (world -> DH frame 0), tool (flange ->
    tool point), pedestal; ``key`` names the scenario variables they came from."""
    index: int
    base: object      # pin.SE3
    tool: object      # pin.SE3
    pedestal: bool
    key: str


def default_arm_specs():
    """Both arms of the dual-arm layout (plant/layout.py), no pedestal."""
    import pinocchio as pin
    from plant import layout
    return [ArmSpec(1, pin.SE3(layout.BASE1), pin.SE3(layout.GRASP_TOOL), False, "layout.BASE1"),
            ArmSpec(2, pin.SE3(layout.BASE2), pin.SE3(layout.GRASP_TOOL), False, "layout.BASE2")]


def plant_instance(scenario):
    """(instance name, model name) of the scenario's plant, or (None, None)."""
    for name, inst in scenario.instances.items():
        if inst.model.model_name in ("DualArmObjectPlant", "SurfaceContactPlant"):
            return name, inst.model.model_name
    return None, None


def _controller_index(scenario):
    """arm_index of the first ArmController (the /tf index of a single-arm plant), else 1."""
    for name, inst in scenario.instances.items():
        if inst.model.model_name == "ArmController" and "arm_index" in inst.model.vars:
            v = scenario.value(f"{name}.arm_index")
            if isinstance(v, int) and v > 0:
                return v
    return 1


def _pose(scenario, ref):
    """The scenario's 7-number pose 'instance.variable' as pin.SE3; ScenarioError if bad."""
    from plant.errors import PlantError
    from plant.puma560 import pose_to_se3
    from cosim.errors import ScenarioError
    value = scenario.value(ref)
    try:
        return pose_to_se3(value, ref)
    except PlantError as e:
        raise ScenarioError(scenario.path, ref, "a pose [x y z qx qy qz qw] with a non-zero "
                            f"quaternion ({e})", value) from None


def arm_specs(scenario):
    """The arms of the scenario's plant, with the plant's own base, tool and pedestal (the
    plant computes the /tf link poses from these).  No plant: the ArmControllers' values."""
    plant, model = plant_instance(scenario)
    if model == "DualArmObjectPlant":
        ped = bool(scenario.value(f"{plant}.pedestal"))
        return [ArmSpec(i, _pose(scenario, f"{plant}.base{i}"), _pose(scenario, f"{plant}.tool{i}"),
                        ped, f"{plant}.base{i}") for i in (1, 2)]
    if model == "SurfaceContactPlant":
        return [ArmSpec(_controller_index(scenario), _pose(scenario, f"{plant}.base"),
                        _pose(scenario, f"{plant}.tool"), bool(scenario.value(f"{plant}.pedestal")),
                        f"{plant}.base")]
    specs = []
    for name, inst in scenario.instances.items():
        if inst.model.model_name == "ArmController":
            i = int(scenario.value(f"{name}.arm_index"))
            specs.append(ArmSpec(i, _pose(scenario, f"{name}.base"), _pose(scenario, f"{name}.tool"),
                                 bool(scenario.value(f"{name}.pedestal")), f"{name}.base"))
    return sorted(specs, key=lambda s: s.index)


# -- URDF text ---------------------------------------------------------------------------------
def _f(x):
    return repr(float(x))   # shortest round trip: the 1e-9 comparisons hold exactly


def _origin(M):
    """<origin> of a pin.SE3 (URDF: rpy = fixed-axis roll, pitch, yaw = pin's matrixToRpy)."""
    import pinocchio as pin
    xyz = " ".join(map(_f, M.translation))
    rpy = " ".join(map(_f, pin.rpy.matrixToRpy(M.rotation)))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _inertial(k):
    """Link k's (0-based) inertial as plant/puma560.py states it, in DH frame k+1."""
    from plant.puma560 import LINK_COM, LINK_INERTIA, LINK_MASS
    ixx, iyy, izz = map(_f, LINK_INERTIA[k])
    com = " ".join(map(_f, LINK_COM[k]))
    return (f'    <inertial><origin xyz="{com}" rpy="0 0 0"/><mass value="{_f(LINK_MASS[k])}"/>\n'
            f'      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>'
            f'</inertial>\n')


def _fixed(name, parent, child, M):
    return (f'  <joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
            f'{_origin(M)}</joint>\n')


def urdf(arm=1, base=None, tool=None, pedestal=False):
    """URDF text of one PUMA 560.

    arm: the /tf index N (link names ``armN/...``) or an :class:`ArmSpec` (then base, tool and
    pedestal come from it).  base: world -> DH frame 0 (pin.SE3, 4x4 or 7-vector; default the
    layout's BASE1 / BASE2 for arm 1 / 2); tool: flange -> tool point (default GRASP_TOOL).
    Kinematics, limits and inertias are read from plant/puma560.py's model of that arm.
    """
    from plant import layout
    from plant.puma560 import VISCOUS, Puma560, as_se3
    if isinstance(arm, ArmSpec):
        arm, base, tool, pedestal = arm.index, arm.base, arm.tool, arm.pedestal
    if base is None:
        base = layout.BASE2 if arm == 2 else layout.BASE1
    robot = Puma560(pedestal=pedestal, tool=layout.GRASP_TOOL if tool is None else tool,
                    base=as_se3(base, "base"), friction=False)
    m = robot.model
    p = f"arm{arm}/"
    out = [f'<?xml version="1.0"?>\n<!-- PUMA 560 arm {arm} from plant/puma560.py '
           f'(standard DH; pedestal {bool(pedestal)}); generated by rifi urdf -->\n'
           f'<robot name="arm{arm}">\n  <link name="world"/>\n',
           _fixed(f"{p}base_joint", "world", f"{p}base", robot.base), f'  <link name="{p}base"/>\n']
    parent = f"{p}base"
    for k, (jid, fid) in enumerate(zip(robot.joint_ids, robot.link_frames)):
        j = k + 1
        limit = (f'<limit lower="{_f(m.lowerPositionLimit[k])}" upper="{_f(m.upperPositionLimit[k])}" '
                 f'effort="{_f(m.effortLimit[k])}" velocity="{_f(m.velocityLimit[k])}"/>')
        # joint K's axis is z of DH frame K-1: identity origin on the parent link
        out.append(f'  <joint name="{p}joint{j}" type="revolute"><parent link="{parent}"/>'
                   f'<child link="{p}axis{j}"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>'
                   f'{limit}<dynamics damping="{_f(VISCOUS[k])}"/></joint>\n')
        out.append(f'  <link name="{p}axis{j}"/>\n')
        out.append(_fixed(f"{p}link{j}_dh", f"{p}axis{j}", f"{p}link{j}", m.frames[fid].placement))
        out.append(f'  <link name="{p}link{j}">\n{_inertial(k)}  </link>\n')
        parent = f"{p}link{j}"
    out.append(_fixed(f"{p}tool_joint", parent, f"{p}tool", robot.tool))
    out.append(f'  <link name="{p}tool"/>\n</robot>\n')
    return "".join(out)


# -- CLI ---------------------------------------------------------------------------------------
def configure(parser):
    parser.add_argument("scenario", nargs="?", help="scenario TOML file (default: the two arms "
                        "of the dual-arm layout, plant/layout.py)")
    parser.add_argument("-o", "--output", metavar="DIR", default=".",
                        help="folder to write armN.urdf into (default: the current folder)")
    parser.add_argument("--set", action="append", default=[], metavar="INSTANCE.VARIABLE=VALUE",
                        help="override a scenario value (as rifi run), repeatable")


def main(args) -> int:
    """Write DIR/armN.urdf for each arm; 0 done, 2 bad input (message names the file/key)."""
    from cosim.errors import ScenarioError
    try:
        if args.scenario is None:
            if args.set:
                raise ScenarioError("--set", args.set[0], "a SCENARIO to apply it to")
            specs = default_arm_specs()
        else:
            from cosim.cli import load_scenario
            specs = arm_specs(load_scenario(args.scenario, args.set))
        if not specs:
            raise ScenarioError(args.scenario, "instances", "an arm (a DualArmObjectPlant, "
                                "SurfaceContactPlant or ArmController instance)")
        texts = {f"arm{s.index}.urdf": urdf(s) for s in specs}
    except ScenarioError as e:
        print(f"rifi urdf: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.output)
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, text in texts.items():
            (out / name).write_text(text)
    except OSError as e:
        print(f"rifi urdf: -o {out}: cannot write there ({e.strerror or e})", file=sys.stderr)
        return EXIT_BAD_INPUT
    for name in texts:
        print(out / name)
    return EXIT_OK
