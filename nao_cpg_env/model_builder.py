"""Generate the open NAO MJCF (``assets/nao/nao.xml``) from the facts in ``assets/nao/``: the model builder.

Every number of the model comes from ``nao_h25_v50.json`` (kinematics, inertials,
joint limits, URDF efforts and velocities) or ``model_params.json`` (foot outline,
motor data, servo gains, contact and solver settings, stand and arm postures).
The stand keyframe is settled by simulating the pose for a moment and rounding.

    python scripts/build/build_model.py            # (re)write assets/nao/nao.xml
    python scripts/build/build_model.py --check    # exit 1 if the committed file is stale
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.paths import asset_path

FACTS = asset_path("nao", "nao_h25_v50.json")
PARAMS = asset_path("nao", "model_params.json")
OUTPUT = asset_path("nao") / "nao.xml"

HEAD_ARM_JOINTS = (
    "HeadYaw", "HeadPitch",
    "LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw",
    "RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw",
)
FSR_CORNERS = ("FL", "FR", "RL", "RR")  # front/rear, left/right
_FSR_FRAME = {"FL": "FrontLeft", "FR": "FrontRight", "RL": "RearLeft", "RR": "RearRight"}
# Visual primitives per link: (type, size, fromto-or-pos). Visual only, no mass, no contact.
_VISUALS = {
    "torso": ("box", (0.045, 0.055, 0.085), (-0.005, 0.0, 0.025)),
    "Head": ("sphere", (0.058,), (-0.002, 0.0, 0.055)),
    "Neck": ("capsule", (0.015,), (0, 0, 0, 0, 0, -0.03)),
    "LShoulder": ("sphere", (0.022,), (0.0, 0.0, 0.0)),
    "RShoulder": ("sphere", (0.022,), (0.0, 0.0, 0.0)),
    "LBicep": ("capsule", (0.022,), (0, 0, 0, 0.09, 0.015, 0)),
    "RBicep": ("capsule", (0.022,), (0, 0, 0, 0.09, -0.015, 0)),
    "LForeArm": ("capsule", (0.019,), (0, 0, 0, 0.056, 0, 0)),
    "RForeArm": ("capsule", (0.019,), (0, 0, 0, 0.056, 0, 0)),
    "l_wrist": ("capsule", (0.017,), (0, 0, 0, 0.055, 0, -0.005)),
    "r_wrist": ("capsule", (0.017,), (0, 0, 0, 0.055, 0, -0.005)),
    "LPelvis": ("sphere", (0.02,), (0.0, 0.0, 0.0)),
    "RPelvis": ("sphere", (0.02,), (0.0, 0.0, 0.0)),
    "LThigh": ("capsule", (0.03,), (0, 0, -0.005, 0, 0, -0.095)),
    "RThigh": ("capsule", (0.03,), (0, 0, -0.005, 0, 0, -0.095)),
    "LTibia": ("capsule", (0.026,), (0, 0, -0.01, 0, 0, -0.095)),
    "RTibia": ("capsule", (0.026,), (0, 0, -0.01, 0, 0, -0.095)),
}


def _f(x: float) -> str:
    """Text of a float to 10 significant digits (stable across runs, no trailing noise)."""
    text = f"{float(x):.10g}"
    return "0" if text in ("0", "-0") else text


def _v(values) -> str:
    return " ".join(_f(v) for v in values)


def _axis_angle_quat(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def load_facts(facts_path: Path = FACTS, params_path: Path = PARAMS) -> tuple[dict, dict]:
    """Read the two fact files; ``FileNotFoundError`` / ``ValueError`` name what is missing."""
    out = []
    for path in (facts_path, params_path):
        if not path.exists():
            raise FileNotFoundError(f"model facts file {path} not found")
        out.append(json.loads(path.read_text()))
    facts, params = out
    joints = {j["name"]: j for j in facts["joints"]}
    for name in LEG_JOINTS + HEAD_ARM_JOINTS:
        if name not in joints:
            raise ValueError(f"{facts_path.name}: joint {name!r} missing")
    return facts, params


def _drive(joint: str, params: dict) -> dict:
    suffix = joint[1:]  # strip L/R
    for key in ("pitch_drive", "roll_drive"):
        if suffix in params["motors"][key]["joints"]:
            return params["motors"][key]
    raise ValueError(f"no motor drive listed for joint {joint!r} in model_params.json")


def joint_armature(joint: str, params: dict) -> float:
    """Reflected rotor inertia J_rotor * N^2 (split in two for the coupled HipYawPitch pair)."""
    arm = params["motors"]["rotor_inertia"] * _drive(joint, params)["reduction"] ** 2
    return arm / 2 if joint.endswith("HipYawPitch") else arm


def joint_damping(joint: dict) -> float:
    """URDF effort / URDF velocity: slope of the torque-speed line (halved for HipYawPitch)."""
    d = joint["effort"] / joint["velocity"]
    return d / 2 if joint["name"].endswith("HipYawPitch") else d


class _Writer:
    def __init__(self) -> None:
        self.lines: list[str] = []
        self.depth = 0

    def open(self, tag: str, **attrs) -> None:
        self.lines.append("  " * self.depth + f"<{tag}{self._attrs(attrs)}>")
        self.depth += 1

    def close(self, tag: str) -> None:
        self.depth -= 1
        self.lines.append("  " * self.depth + f"</{tag}>")

    def leaf(self, tag: str, **attrs) -> None:
        self.lines.append("  " * self.depth + f"<{tag}{self._attrs(attrs)}/>")

    def comment(self, text: str) -> None:
        self.lines.append("  " * self.depth + f"<!-- {text} -->")

    @staticmethod
    def _attrs(attrs: dict) -> str:
        return "".join(f' {k.rstrip("_")}="{v}"' for k, v in attrs.items() if v is not None)


def _foot_box(side: str, fo: dict) -> tuple[list[float], list[float]]:
    """Centre and half-sizes of a foot box in its ankle frame."""
    y_min, y_max = fo["left_y_min"], fo["left_y_max"]
    if side == "r":
        y_min, y_max = -y_max, -y_min
    t = fo["box_thickness"]
    centre = [(fo["x_min"] + fo["x_max"]) / 2, (y_min + y_max) / 2, -fo["sole_below_ankle"] + t / 2]
    half = [(fo["x_max"] - fo["x_min"]) / 2, (y_max - y_min) / 2, t / 2]
    return centre, half


def _fsr_site(side: str, corner: str, joints: dict, fo: dict) -> tuple[list[float], list[float]]:
    """Touch-site box around one FSR, reaching the nearest sole corner (where box contacts lie)."""
    name = f"{'L' if side == 'l' else 'R'}Foot/FSR/{_FSR_FRAME[corner]}_sensor_fixedjoint"
    if name not in joints:
        raise ValueError(f"nao_h25_v50.json: FSR frame {name!r} missing")
    p = joints[name]["xyz"]
    centre_box, half_box = _foot_box(side, fo)
    cx = centre_box[0] + (half_box[0] if corner[0] == "F" else -half_box[0])
    cy = centre_box[1] + (half_box[1] if corner[1] == "L" else -half_box[1])
    margin = 0.003
    half = [abs(cx - p[0]) + margin, abs(cy - p[1]) + margin, fo["box_thickness"] / 2 + margin]
    return [p[0], p[1], p[2]], half


def generate_xml(facts: dict, params: dict, stand_qpos: np.ndarray | None = None) -> str:
    """MJCF text of the model; ``stand_qpos`` (settled) fills the stand keyframe if given."""
    links = facts["links"]
    joints = {j["name"]: j for j in facts["joints"]}
    children: dict[str, list[dict]] = {}
    for j in facts["joints"]:
        children.setdefault(j["parent"], []).append(j)
    fo, con, opt, servo = params["foot_outline"], params["contact"], params["option"], params["servo"]
    welded = params["welded_posture"]

    w = _Writer()
    w.lines.append("<!-- Generated by scripts/build_model.py from assets/nao/nao_h25_v50.json and "
                   "assets/nao/model_params.json. Do not edit by hand. -->")
    w.open("mujoco", model="nao_h25_v50_open")
    w.leaf("compiler", angle="radian", autolimits="true", inertiafromgeom="false")
    w.leaf("option", timestep=_f(opt["timestep"]), integrator=opt["integrator"], solver=opt["solver"],
           iterations=str(opt["iterations"]), ls_iterations=str(opt["ls_iterations"]), cone=con["cone"])
    w.leaf("size", memory="2M")
    w.open("visual")
    w.leaf("global", offwidth="1280", offheight="720")
    w.leaf("headlight", ambient="0.4 0.4 0.4", diffuse="0.6 0.6 0.6")
    w.close("visual")
    w.open("asset")
    w.leaf("texture", name="sky", type="skybox", builtin="gradient", rgb1="0.55 0.7 0.85", rgb2="0.1 0.12 0.16",
           width="256", height="256")
    w.leaf("texture", name="grid", type="2d", builtin="checker", rgb1="0.85 0.85 0.85", rgb2="0.7 0.7 0.7",
           width="256", height="256")
    w.leaf("material", name="grid", texture="grid", texrepeat="8 8")
    w.leaf("material", name="body", rgba="0.92 0.92 0.92 1")
    w.leaf("material", name="joint", rgba="0.35 0.35 0.4 1")
    w.leaf("material", name="foot", rgba="0.9 0.55 0.2 1")
    w.close("asset")
    w.open("default")
    w.open("default", class_="visual")
    w.leaf("geom", contype="0", conaffinity="0", group="1", material="body")
    w.close("default")
    w.open("default", class_="fsr")
    w.leaf("site", type="box", group="4", rgba="0.2 0.8 0.2 0.4")
    w.close("default")
    w.close("default")

    w.open("worldbody")
    w.leaf("light", name="sun", pos="0 0 3", dir="0 0 -1", directional="true")
    w.leaf("geom", name="floor", type="plane", size="0 0 0.05", material="grid", contype="1", conaffinity="2",
           condim=str(con["condim"]), friction=_v(con["friction"]), solref=_v(con["solref"]),
           solimp=_v(con["solimp"]))

    def body(link: str, pos, quat=None, joint: dict | None = None) -> None:
        w.open("body", name=link, pos=_v(pos), quat=None if quat is None else _v(quat))
        if link == "torso":
            w.leaf("freejoint", name="root")
            w.leaf("camera", name="track", mode="trackcom", pos="0.9 -0.9 0.35", xyaxes="0.707 0.707 0 -0.2 0.2 0.96")
        if joint is not None:
            w.leaf("joint", name=joint["name"], type="hinge", axis=_v(joint["axis"]),
                   range=_v([joint["lower"], joint["upper"]]),
                   armature=_f(joint_armature(joint["name"], params)), damping=_f(joint_damping(joint)))
        ln = links[link]
        w.leaf("inertial", pos=_v(ln["com"]), mass=_f(ln["mass"]), fullinertia=_v(ln["inertia_about_com"]))
        if link in _VISUALS:
            kind, size, where = _VISUALS[link]
            key = "fromto" if len(where) == 6 else "pos"
            w.leaf("geom", class_="visual", type=kind, size=_v(size), **{key: _v(where)})
        if link in ("l_ankle", "r_ankle"):
            side = link[0]
            centre, half = _foot_box(side, fo)
            w.leaf("geom", name=f"{side}_foot", type="box", pos=_v(centre), size=_v(half), material="foot",
                   contype="2", conaffinity="3" if con["foot_foot"] else "1", condim=str(con["condim"]), friction=_v(con["friction"]),
                   solref=_v(con["solref"]), solimp=_v(con["solimp"]))
            sole = joints[f"{'L' if side == 'l' else 'R'}Leg_effector_fixedjoint"]["xyz"]
            w.leaf("site", name=f"{side}_sole", pos=_v(sole), size="0.005")
            for corner in FSR_CORNERS:
                p, half_s = _fsr_site(side, corner, joints, fo)
                w.leaf("site", name=f"{'L' if side == 'l' else 'R'}Fsr{corner}", class_="fsr", pos=_v(p),
                       size=_v(half_s))
        if link == "torso":
            acc = joints["Accelerometer_sensor_fixedjoint"]["xyz"]
            gyr = joints["Gyrometer_sensor_fixedjoint"]["xyz"]
            w.leaf("site", name="imu_accelerometer", pos=_v(acc), size="0.004")
            w.leaf("site", name="imu_gyrometer", pos=_v(gyr), size="0.004")
        for child in children.get(link, []):
            cname = child["name"]
            if child["type"] == "fixed" or child["child"] not in links or links[child["child"]]["mass"] < 1e-4:
                continue
            if any(abs(a) > 0 for a in child["rpy"]):
                raise ValueError(f"joint {cname!r}: non-zero rpy is not supported by the generator")
            if cname in welded:
                body(child["child"], child["xyz"], _axis_angle_quat(child["axis"], welded[cname]))
            elif cname in LEG_JOINTS:
                body(child["child"], child["xyz"], joint=child)
            else:
                raise ValueError(f"joint {cname!r} is neither a leg joint nor in welded_posture")
        w.close("body")

    sole_drop = _zero_pose_sole_drop(joints)
    body("torso", [0.0, 0.0, sole_drop])
    w.close("worldbody")

    w.open("equality")
    w.comment("One motor drives both HipYawPitch joints: RHipYawPitch = LHipYawPitch.")
    w.leaf("joint", name="hip_yaw_pitch_coupling", joint1="RHipYawPitch", joint2="LHipYawPitch",
           polycoef="0 1 0 0 0", solref="0.004 1")
    w.close("equality")

    w.open("actuator")
    w.comment("Position servos, ctrl = target angle (rad). RHipYawPitch has no actuator (coupled).")
    for name in LEG_JOINTS:
        if name == "RHipYawPitch":
            continue
        j = joints[name]
        w.leaf("position", name=name, joint=name, kp=_f(servo["kp"]), kv=_f(servo["kv"]) if servo["kv"] else None,
               ctrlrange=_v([j["lower"], j["upper"]]), forcerange=_v([-j["effort"], j["effort"]]))
    w.close("actuator")

    w.open("sensor")
    for name in LEG_JOINTS:
        w.leaf("jointpos", name=f"{name}_pos", joint=name)
    for name in LEG_JOINTS:
        w.leaf("jointvel", name=f"{name}_vel", joint=name)
    w.leaf("gyro", name="gyrometer", site="imu_gyrometer")
    w.leaf("accelerometer", name="accelerometer", site="imu_accelerometer")
    for side in "LR":
        for corner in FSR_CORNERS:
            w.leaf("touch", name=f"{side}Fsr{corner}", site=f"{side}Fsr{corner}")
    w.close("sensor")

    if stand_qpos is not None:
        ctrl = stand_ctrl_from_params(params)
        w.open("keyframe")
        w.leaf("key", name="stand", qpos=_v(stand_qpos), ctrl=_v(ctrl))
        w.close("keyframe")
    w.close("mujoco")
    return "\n".join(w.lines) + "\n"


def _zero_pose_sole_drop(joints: dict) -> float:
    """Height of the torso origin above the sole in the zero pose (sum of the leg's z offsets)."""
    chain = ("LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll",
             "LLeg_effector_fixedjoint")
    return -sum(joints[n]["xyz"][2] for n in chain)


def stand_leg_angles(params: dict) -> dict[str, float]:
    """Stand angle of each of the twelve leg joints."""
    legs = params["stand"]["legs"]
    return {name: float(legs[name[1:]]) for name in LEG_JOINTS}


def stand_ctrl_from_params(params: dict) -> list[float]:
    angles = stand_leg_angles(params)
    return [angles[n] for n in LEG_JOINTS if n != "RHipYawPitch"]


def settle_stand(xml_without_key: str, params: dict) -> np.ndarray:
    """Simulate the stand pose held by the servos and return the settled, rounded qpos."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(xml_without_key)
    data = mujoco.MjData(model)
    angles = stand_leg_angles(params)
    for name, angle in angles.items():
        data.qpos[model.joint(name).qposadr[0]] = angle
    mujoco.mj_kinematics(model, data)
    sole_z = min(data.site_xpos[model.site("l_sole").id][2], data.site_xpos[model.site("r_sole").id][2])
    data.qpos[2] -= sole_z
    data.ctrl[:] = stand_ctrl_from_params(params)
    for _ in range(int(round(params["stand"]["settle_time"] / model.opt.timestep))):
        mujoco.mj_step(model, data)
    qpos = data.qpos.copy()
    qpos[0:2] = 0.0
    qpos[3:7] = qpos[3:7] / np.linalg.norm(qpos[3:7])
    hyp_l, hyp_r = model.joint("LHipYawPitch").qposadr[0], model.joint("RHipYawPitch").qposadr[0]
    qpos[hyp_r] = qpos[hyp_l]  # the coupled pair starts exactly equal
    return np.round(qpos, params["stand"]["decimals"]) + 0.0


def build(facts_path: Path = FACTS, params_path: Path = PARAMS) -> str:
    """Full MJCF text, stand keyframe included."""
    facts, params = load_facts(facts_path, params_path)
    draft = generate_xml(facts, params)
    return generate_xml(facts, params, settle_stand(draft, params))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, default=OUTPUT, help="MJCF file to write")
    parser.add_argument("--check", action="store_true", help="only compare with the existing file")
    args = parser.parse_args(argv)
    text = build()
    if args.check:
        same = args.output.exists() and args.output.read_text() == text
        print(f"{args.output}: {'up to date' if same else 'STALE (run scripts/build/build_model.py)'}")
        return 0 if same else 1
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text)
    print(f"wrote {args.output} ({len(text)} bytes)")
    return 0

