"""Load the G1 into a MuJoCo scene with S3's physical parameters.

The default model is the mjlab wheel's G1 (no floor, no actuators, zero armature). Loading adds a
flat floor and a light, one ``<motor>`` per body joint (torque in N m, ``ctrlrange`` = the effort
limit), SONIC's per-joint armature, and 200 Hz physics. Every policy writes torques computed by
the explicit PD of :mod:`s3.pd_control` into ``data.ctrl`` once per physics step, which is how
SONIC's sim2sim and the real motor drivers apply kp/kd.

A user MJCF (for example SONIC's own ``g1_29dof_with_hand.xml``) replaces the default through one
argument. It must have the 29 body joints by name and a free joint; its own actuators are replaced
by S3's, and joints beyond the 29 (Dex3 hand fingers) are removed, which welds those bodies to
their parents: SONIC's scene says its hand model is not stable in simulation, and no S3 policy
drives fingers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from s3 import g1_spec
from s3.assets import default_g1_mjcf
from s3.errors import ModelError

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}


@dataclass(frozen=True)
class G1ModelConfig:
    """How to build the simulated G1.

    Attributes:
        mjcf: path of a robot MJCF to use instead of the default mjlab G1 (``None``: default).
        physics_dt: s, physics step; 0.005 (200 Hz) as in SONIC's training and sim2sim.
        integrator: ``implicitfast`` (default), ``euler`` or ``rk4``. implicitfast treats the
            joint armature and contact damping implicitly, which keeps 200 Hz stable; the PD
            torques themselves are explicit either way.
        floor_friction: sliding friction of the floor (SONIC's scene uses 1.0).
        add_floor: add a flat floor plane at z = 0 (skipped if the MJCF already has a plane).
    """

    mjcf: str | Path | None = None
    physics_dt: float = g1_spec.PHYSICS_DT
    integrator: str = "implicitfast"
    floor_friction: float = 1.0
    add_floor: bool = True


@dataclass
class G1Model:
    """A compiled G1 scene and the indices S3 needs, all in MuJoCo (== Unitree motor) order.

    Attributes:
        model: the compiled MuJoCo model.
        source: path of the robot MJCF it came from.
        qpos_adr: (29,) indices of the body joints in ``data.qpos``.
        dof_adr: (29,) indices of the body joints in ``data.qvel``.
        actuator_ids: (29,) actuator index driving each body joint (``data.ctrl``, N m).
        pelvis_id, torso_id: body ids.
        foot_ids: (2,) body ids (left, right); foot_geom_ids: collision geoms of each foot.
        hand_ids: (2,) body ids (left, right).
        floor_geom_id: id of the floor plane.
        nominal_pelvis_height: m, pelvis height at which the default stance stands with the
            lowest sole point on z = 0 (kinematic, no load).
    """

    model: mujoco.MjModel
    source: Path
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuator_ids: np.ndarray
    pelvis_id: int
    torso_id: int
    foot_ids: tuple[int, int]
    foot_geom_ids: tuple[tuple[int, ...], tuple[int, ...]]
    hand_ids: tuple[int, int]
    floor_geom_id: int
    nominal_pelvis_height: float = 0.0

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    def make_data(self) -> mujoco.MjData:
        """New ``MjData`` at the default stance, standing on the floor, facing +X."""
        data = mujoco.MjData(self.model)
        self.reset_to_stance(data)
        return data

    def reset_to_stance(self, data: mujoco.MjData, pelvis_xy: tuple[float, float] = (0.0, 0.0),
                        yaw: float = 0.0) -> None:
        """Put ``data`` at rest in the default stance with both soles on z = 0."""
        mujoco.mj_resetData(self.model, data)
        data.qpos[0:2] = pelvis_xy
        data.qpos[2] = self.nominal_pelvis_height
        data.qpos[3:7] = (np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0))
        data.qpos[self.qpos_adr] = g1_spec.DEFAULT_STANCE
        mujoco.mj_forward(self.model, data)

    def joint_positions(self, data: mujoco.MjData) -> np.ndarray:
        """(29,) rad, body joint angles, MuJoCo order."""
        return data.qpos[self.qpos_adr].copy()

    def joint_velocities(self, data: mujoco.MjData) -> np.ndarray:
        """(29,) rad/s, body joint speeds, MuJoCo order."""
        return data.qvel[self.dof_adr].copy()

    def floor_is_plane_z0(self) -> bool:
        """Whether the floor is the horizontal plane z = 0 of the world (what the loader adds;
        an MJCF's own plane may lie elsewhere), which kinematic floor checks assume."""
        model, floor = self.model, self.floor_geom_id
        return (model.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE
                and model.geom_bodyid[floor] == 0 and not model.geom_pos[floor].any()
                and np.array_equal(model.geom_quat[floor], [1.0, 0.0, 0.0, 0.0]))

    def feet_in_contact(self, data: mujoco.MjData) -> tuple[bool, bool]:
        """Whether each foot (left, right) touches the floor in ``data``'s current contacts."""
        touching = [False, False]
        for i in range(data.ncon):
            c = data.contact[i]
            pair = (int(c.geom1), int(c.geom2))
            if self.floor_geom_id not in pair:
                continue
            other = pair[1] if pair[0] == self.floor_geom_id else pair[0]
            for side in (0, 1):
                if other in self.foot_geom_ids[side]:
                    touching[side] = True
        return touching[0], touching[1]


def load_g1(config: G1ModelConfig | None = None) -> G1Model:
    """Build the G1 scene described by ``config`` (default: the mjlab G1 on a flat floor).

    Raises:
        ModelError: the MJCF is missing, unreadable, or lacks the joints/bodies S3 needs.
        SetupError: the default model has not been fetched (the message says to run ./s3).
    """
    config = config or G1ModelConfig()
    if config.integrator not in _INTEGRATORS:
        raise ModelError(f"unknown integrator {config.integrator!r}; "
                         f"use one of {sorted(_INTEGRATORS)}")
    path = Path(config.mjcf) if config.mjcf else default_g1_mjcf()
    if not path.is_file():
        raise ModelError(f"robot model file not found: {path}; pass an existing MJCF path "
                         "(or leave it empty for the default mjlab G1)")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # MuJoCo raises ValueError with the parser's message
        raise ModelError(f"cannot parse robot model {path}: {str(exc).strip()}; "
                         "check that it is a valid MJCF and its meshes are beside it") from exc
    _check_joints(spec, path)
    _configure(spec, config)
    try:
        model = spec.compile()
    except Exception as exc:
        raise ModelError(f"cannot compile robot model {path}: {str(exc).strip()}; "
                         "a mesh file it names may be missing or corrupt") from exc
    g1 = _index(model, path)
    g1.nominal_pelvis_height = _nominal_pelvis_height(g1)
    return g1


def _check_joints(spec: mujoco.MjSpec, path: Path) -> None:
    names = {j.name for j in spec.joints}
    missing = [n for n in g1_spec.JOINT_NAMES if n not in names]
    if missing:
        raise ModelError(
            f"robot model {path} lacks {len(missing)} of the 29 G1 body joints "
            f"({', '.join(missing[:6])}{', ...' if len(missing) > 6 else ''}); "
            "S3 needs a G1 29-DoF MJCF with Unitree's joint names")
    free = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    if not free:
        raise ModelError(f"robot model {path} has no free joint; the pelvis must float "
                         f"(a <freejoint name='{g1_spec.FREE_JOINT}'/> in the pelvis body)")
    bodies = {b.name for b in spec.bodies}
    needed = (g1_spec.PELVIS_BODY, g1_spec.TORSO_BODY, *g1_spec.FOOT_BODIES, *g1_spec.HAND_BODIES)
    lacking = [b for b in needed if b not in bodies]
    if lacking:
        raise ModelError(f"robot model {path} lacks the bodies {', '.join(lacking)}; "
                         "S3 needs Unitree's G1 body names")


def _configure(spec: mujoco.MjSpec, config: G1ModelConfig) -> None:
    # S3 owns actuation: drop the file's actuators, then the joints no S3 policy drives, and
    # the sensors that named either.
    body_joints = set(g1_spec.JOINT_NAMES)
    for sensor in list(spec.sensors):
        if (sensor.objtype == mujoco.mjtObj.mjOBJ_ACTUATOR
                or (sensor.objtype == mujoco.mjtObj.mjOBJ_JOINT
                    and sensor.objname not in body_joints)):
            spec.delete(sensor)
    for actuator in list(spec.actuators):
        spec.delete(actuator)
    for joint in list(spec.joints):
        if joint.type != mujoco.mjtJoint.mjJNT_FREE and joint.name not in body_joints:
            spec.delete(joint)
    joints = {j.name: j for j in spec.joints}
    for i, name in enumerate(g1_spec.JOINT_NAMES):
        joint = joints[name]
        joint.armature = float(g1_spec.ARMATURE[i])
        # Damping and friction of the motors are part of the PD law, not of the joint.
        joint.damping = np.zeros(3)
        joint.frictionloss = 0.0
        joint.range = (float(g1_spec.JOINT_LOWER[i]), float(g1_spec.JOINT_UPPER[i]))
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        motor = spec.add_actuator(name=name.removesuffix("_joint") + "_motor", target=name,
                                  trntype=mujoco.mjtTrn.mjTRN_JOINT)
        limit = float(g1_spec.EFFORT_LIMIT[i])
        motor.ctrlrange = (-limit, limit)
        motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    spec.option.timestep = config.physics_dt
    spec.option.integrator = _INTEGRATORS[config.integrator]
    has_plane = any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in spec.worldbody.geoms)
    if config.add_floor and not has_plane:
        floor = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                        size=(0.0, 0.0, 0.05))
        floor.friction = (config.floor_friction, 0.005, 0.0001)
        floor.rgba = (0.25, 0.3, 0.35, 1.0)
        spec.worldbody.add_light(name="sun", pos=(0.0, 0.0, 3.0), dir=(0.0, 0.0, -1.0),
                                 diffuse=(0.7, 0.7, 0.7))
        spec.visual.headlight.ambient = (0.35, 0.35, 0.35)


def _index(model: mujoco.MjModel, path: Path) -> G1Model:
    def body(name: str) -> int:
        return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))

    joint_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in g1_spec.JOINT_NAMES]
    actuators = np.full(g1_spec.NUM_JOINTS, -1, dtype=np.int64)
    for a in range(model.nu):
        j = int(model.actuator_trnid[a, 0])
        if j in joint_ids:
            actuators[joint_ids.index(j)] = a
    floors = [g for g in range(model.ngeom)
              if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE and model.geom_bodyid[g] == 0]
    if not floors:
        raise ModelError(f"robot scene from {path} has no floor plane; "
                         "load it with add_floor=True")
    feet = (body(g1_spec.FOOT_BODIES[0]), body(g1_spec.FOOT_BODIES[1]))
    foot_geoms = tuple(
        tuple(g for g in range(model.ngeom) if model.geom_bodyid[g] == f
              and (model.geom_contype[g] or model.geom_conaffinity[g]))
        for f in feet)
    for side, geoms in zip(("left", "right"), foot_geoms):
        if not geoms:
            raise ModelError(f"robot model {path}: the {side} foot has no collision geometry")
    return G1Model(
        model=model, source=path,
        qpos_adr=np.array([model.jnt_qposadr[j] for j in joint_ids], dtype=np.int64),
        dof_adr=np.array([model.jnt_dofadr[j] for j in joint_ids], dtype=np.int64),
        actuator_ids=actuators,
        pelvis_id=body(g1_spec.PELVIS_BODY), torso_id=body(g1_spec.TORSO_BODY),
        foot_ids=feet, foot_geom_ids=foot_geoms,  # type: ignore[arg-type]
        hand_ids=(body(g1_spec.HAND_BODIES[0]), body(g1_spec.HAND_BODIES[1])),
        floor_geom_id=floors[0])


def _nominal_pelvis_height(g1: G1Model) -> float:
    """Pelvis height that puts the default stance's lowest sole point on the floor."""
    data = mujoco.MjData(g1.model)
    probe_height = 1.5
    data.qpos[2] = probe_height
    data.qpos[3] = 1.0
    data.qpos[g1.qpos_adr] = g1_spec.DEFAULT_STANCE
    mujoco.mj_forward(g1.model, data)
    fromto = np.zeros(6)
    gaps = [mujoco.mj_geomDistance(g1.model, data, g, g1.floor_geom_id, 10.0, fromto)
            for side in g1.foot_geom_ids for g in side]
    return probe_height - float(min(gaps))
