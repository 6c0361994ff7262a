"""``wbc``: a training-free, model-based whole-body tracking controller (task-space inverse dynamics).

Each 50 Hz tick, per robot, the controller copies the robot's state into a private ``MjData``,
reads MuJoCo's joint-space inertia ``M`` (armature included) and bias forces ``h`` (Coriolis,
centrifugal, gravity), the Jacobians of the pelvis, the feet, the sole corners and the centre of
mass, and solves one dense QP (``daqp``, through ``wbc_qp``)::

    x = [beta (16 per stance foot), qdd (35)]
    min  sum_k w_k |J_k qdd - a_k|^2 + w_beta |beta|^2 + w_qdd |qdd|^2
    s.t. M_u qdd + h_u = (Jc^T G beta)_u                   (floating-base rows: Newton-Euler)
         -tau_max <= M_a qdd + h_a - (Jc^T G beta)_a <= tau_max   (effort limits)
         beta >= 0                                           (friction pyramid, unilateral)

where the contact force at each of the 4 sole corners of a stance foot is ``G beta``, ``G``
the 4 edges ``n +- mu t1, n +- mu t2`` of a linearised friction cone, and the actuated-row
torque ``tau = M_a qdd + h_a - (Jc^T G beta)_a`` is eliminated (the variables are 35 + 16 per
stance foot instead of 35 + 16 + 29). The QP is always feasible in exact arithmetic (zero
force, zero torque, free fall satisfies every constraint); a solver failure (or a non-finite
result) nevertheless never raises: the last good QP torque is held for up to
``fallback_hold_ticks`` ticks, then the command falls back to a stiff PD to the reference;
every failed tick is counted in ``infeasible_count`` (per robot).

Tasks (desired accelerations ``a_k`` are PD laws; drift terms ``Jdot qdot`` are neglected,
which is accurate at the speeds the verifier cares about):

- stance feet: 6-D foot acceleration = -kd_stance * foot velocity (very high weight, a soft
  version of the rigid contact constraint, so no equality can make the QP infeasible);
- centre of mass: horizontal control through the divergent component of motion of the linear
  inverted pendulum (xi = c + v/omega; desired CoP = xi + dcm_gain (xi - target), clamped into
  the support box; c_ddot = omega^2 (c - CoP)); target = the actual sole centres weighted by the
  weight shares the schedule previews ``com_lookahead`` s ahead (the weight moves onto the next
  stance foot before the other lifts); vertical: PD toward the reference CoM height above the
  reference's ground;
- pelvis orientation toward the reference pelvis orientation;
- swing feet: 6-D pose toward the reference foot pose (horizontal position taken relative to
  the stance foot, so a robot that lags its reference still steps beside itself), moved
  sideways by the DCM's lateral offset (capture step) and kept ``min_step_width`` apart;
- joints: ``qdd = kp (q_ref - q) + kd (dq_ref - dq) + qdd_ref``; upper body weighted fully,
  legs weakly (their motion is set by the feet, CoM and pelvis tasks; the leg term is a
  posture regulariser).

Locomotion (``planner``, the default): the controller keeps the reference's clock (it never
pauses, ``reference_lag`` stays 0). The contact schedule is derived once, at ``reset``, from the
reference (``wbc_contacts``: a foot is in contact where its sole is within 3 cm of the local
ground, the lowest sole nearby, and moves slower than 0.5 m/s; a walk has no flight phase; very
short phases are merged). Each tick the CoP is planned over the next ``preview`` s: the
reference's footholds (widened to ``min_step_width`` where it walks on a line or crosses its
legs), each moved by its foot's offset (a stance foot's actual one, a swing foot's planned
correction; later phases keep less of it along the heading, ``offset_decay``), and the DCM
target is the bounded LIPM DCM of that plan (``wbc_dcm``), kept inside the support in double
support (``dcm_lead_double``). The CoP that tracks it, p_plan + (1 + dcm_gain)(xi - xi_plan), is
clamped into the support. A swing foot lands, at the reference's touchdown time, on the reference's
foothold moved by the stance foot's offset and by the DCM error predicted at touchdown
(``wbc_footsteps``, LIPM about the stance sole; the error is taken against the plan with that
foot on its uncorrected foothold, ``step_from_nominal``, so the step absorbs all of it; where
that correction saturates, the foothold is still kept behind and outside the predicted DCM,
``capture_lead``), along a
straight path from where it lifted off that arrives at the touchdown, under a height bump of
the reference's swing height that is back on the floor at ``swing_land`` of the swing and
below it by the touchdown (the foot lands on time). In the simulation
a foot is a stance foot when the schedule says so AND its lowest sole corner is within
``touch_margin`` of the floor (kinematic, as on the robot, which senses no contact); a foot the
schedule releases stays planted while the other has not landed.

The older design (``planner=False``, ``schedule=None``): the CoM target is the actual sole
centres weighted by the weight shares the schedule previews (``com_lookahead``); swing feet
follow the reference foot shifted by the stance feet's offset, moved by lateral and forward
capture steps (``step_gain``, ``step_gain_x``); the schedule is taken over the floor with
``contact_height`` / ``contact_speed``; a lift-off gate keeps a foot planted until the DCM is
well onto the other sole (``liftoff_margin_x``) and meanwhile pauses the reference clock (at
most ``max_pause`` s per lift-off). In single support the CoP is projected onto the stance sole
polygon (``cop_hull_single``) in both designs.

Actuation: ``tau_ff`` = QP torque minus the low-gain PD term at the current state, and the PD
targets are the reference joints with ``pd_gain_fraction`` of SONIC's kp/kd. At the tick the
motors therefore apply exactly the QP torque; during the 20 ms the command is held (4 physics
steps) the low-gain PD adds joint stiffness and damping toward the reference, which keeps the
held torque from drifting the robot away (pure torque held open-loop for 20 ms is less robust).

Rate: 50 Hz, the verifier's control rate (the rollout holds each command for 4 physics steps);
one QP per robot per tick, ~0.45 ms CPU with its assembly and the plan, of which the QP
(``wbc_qp``: LAPACK's Cholesky of the acceleration cost, then DAQP warm-started from the last
tick's active set) is ~0.16 ms with its assembly and MuJoCo's forward pieces ~0.03 ms; a 5 s
clip (10 s simulated with the stance blends) costs ~0.4 s CPU, of which the 2000 physics
steps with the held PD are ~0.15-0.18 s and the rollout's setup and loop ~0.04 s
(``benchmarks/wbc_cpu_bench.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from s3 import g1_spec
from s3.g1_model import G1Model, load_g1
from s3.robot_reference import RobotReference

from s3.policies.base import Policy, PolicyCommand, RobotState
from s3.policies import wbc_dcm, wbc_footsteps
from s3.policies.wbc_qp import WholeBodyQP
from s3.policies.wbc_contacts import (ContactScheduleConfig, contact_phases, contact_schedule,
                                      local_ground, next_touchdown)

_LEGS = np.arange(0, 12)
_UPPER = np.arange(12, 29)
# The QP's contact points of a sole (``_sole_corners``: x0y0, x0y1, x1y0, x1y1 in the foot frame),
# listed counter-clockwise seen from above.
_SOLE_CCW = (0, 2, 3, 1)


@dataclass
class WBCConfig:
    """Gains and weights of the ``wbc`` controller (SI units; accelerations in m/s^2, rad/s^2).

    Attributes:
        mu: friction coefficient of the linearised cone (the floor has 1.0; margin kept).
        w_stance: weight of the stance-foot zero-acceleration task (near-constraint).
        kd_stance: 1/s, damping of residual stance-foot velocity.
        w_com_xy, w_com_z: weights of the CoM task; kp_com, kd_com its PD gains.
        com_margin: m, the CoM target is kept this far inside the support box.
        w_pelvis: weight of pelvis orientation; kp_pelvis, kd_pelvis its gains.
        w_swing: weight of the swing-foot pose task; kp_swing, kd_swing its gains.
        w_joint_upper, w_joint_legs: weights of joint tracking (waist + arms, legs).
        kp_joint, kd_joint: joint-tracking PD gains (rad/s^2 per rad, per rad/s).
        w_qdd: Tikhonov regulariser on accelerations; w_beta: on contact-force coefficients
            (per N^2, forces are ~100 N so this is tiny in effect but keeps H positive definite).
        pd_gain_fraction: fraction of SONIC's kp/kd used for the low-gain PD around the reference.
        contact_height: m, reference foot within this of its ground counts as contact.
        contact_speed: m/s, reference foot slower than this counts as contact.
        touch_margin: m, a simulated sole whose lowest corner is this close to the floor counts as
            touching.
        fallback_gain_fraction: fraction of SONIC's kp/kd of the PD used when the QP fails.
        fallback_hold_ticks: a failed QP first reuses the last good QP torque (with the
            low-gain PD) for up to this many ticks in a row, then falls back to the stiff PD.
        com_lookahead, com_smoothing: s, the horizontal CoM target is the reference's support
            centre this far in the future, averaged over a window of com_smoothing (the weight
            shifts ahead of each lift-off).
        com_from_feet: True: the horizontal CoM target is the actual sole centres weighted by
            the previewed weight shares of the schedule (robust when the robot lags its
            reference); False: the previewed reference support centre, shifted by the stance
            feet's offset from the reference.
        dcm_gain: horizontal CoM control through the divergent component of motion
            (xi = c + v/omega of the linear inverted pendulum): the desired centre of pressure is
            xi + dcm_gain (xi - target), clamped into the support box shrunk by ``cop_margin`` m,
            and the CoM acceleration is omega^2 (c - CoP). 0 disables it (plain CoM PD).
        cop_hull_single, cop_hull_margin: in single support the desired CoP is projected onto
            the stance sole's contact-point polygon (its vertices pulled cop_hull_margin m
            towards its centre) instead of being clamped into the polygon's world-axis box,
            which for a yawed or stepping foot contains points no contact force can produce;
            in double support the world box (shrunk by cop_margin) is kept.
        sole_margin_x, sole_margin_y: m, the QP's contact points are the sole corners moved
            this far inwards (the planned CoP keeps off the edges). Along the foot 0: a walk
            that lags needs the CoP on the very heel to accelerate (the 0.5 m/s walk falls
            with 2 cm).
        liftoff_com_tolerance: m, a foot due to lift stays planted until the CoM and its DCM
            are within this of the other foot's contact-point box (the sole shrunk by
            sole_margin_x/y, and along the foot by liftoff_margin_x), horizontally.
        liftoff_margin_x: m, the lift-off gate's region on the other foot is its contact-point
            box shortened this much at the heel and at the toe: the DCM must be well onto the
            next stance foot, not on its heel, before the rear foot lifts. (A DCM that starts
            single support on the heel has no CoP behind it to drive it forward and the robot
            stalls and falls backwards; this was why forward walking fell.)
        held_to_next_foot: while a lift-off is held back, the horizontal CoM/DCM target is the
            centre of that gate region (rather than the previewed weight shares), so the DCM
            is driven to exactly where the gate releases the step.
        max_pause: s; while a lift-off is held back, the controller's reference clock pauses
            (the swing then starts from the reference's lift-off, not mid-swing), for at most
            this long per lift-off; 0 disables pausing.
        step_gain, max_step_shift, min_step_width: capture stepping; the swing foot target
            moves sideways by step_gain times the lateral offset of the DCM from the stance
            sole centre (at most max_step_shift m), and stays at least min_step_width m
            beside the stance foot.
        step_gain_x, dcm_step_offset, max_step_shift_x, max_step_time: forward capture
            stepping (along the pelvis heading): the DCM at the swing foot's scheduled
            touchdown is predicted with the LIPM about the stance sole centre,
            xi_td = p + (xi - p) exp(omega T), T the time to the reference's touchdown (at most
            max_step_time s); the swing sole centre moves by step_gain_x times
            (xi_td - dcm_step_offset - reference sole centre) along the heading, at most
            max_step_shift_x m: a robot whose DCM lags the reference takes a shorter step, one
            whose DCM runs ahead a longer one (dcm_step_offset m: the DCM stays that far ahead
            of the new foot at touchdown, as in steady LIPM walking). Active together with the
            lateral capture step (step_gain > 0).
        swing_from_dcm: instead, place the swing foot where the reference places it relative
            to the reference's own DCM, applied to the actual DCM (step_gain times that
            correction, at most max_step_shift m per axis).
        landing_depth, landing_speed: m, m/s; a swing foot the schedule says is down but that
            does not touch yet is sent this far below its reference, at least this fast.
        planner: True: locomotion on the reference's own clock (``wbc_dcm``, ``wbc_footsteps``):
            the horizontal CoM follows the reference's DCM trajectory (previewed from the CoP
            of its contact schedule, world frame) through the CoP p_ref + (1 + dcm_gain) e,
            each swing lands on the reference's foothold moved by the predicted DCM error, and
            neither the lift-off gate nor the clock pause is used. False: the older design
            (weight-share CoM target, capture steps, lift-off gate, clock pause).
        schedule: thresholds of the contact schedule (``wbc_contacts``); None: the older
            schedule (``contact_height`` over the lowest sole of the clip, ``contact_speed``).
        step_gain_dcm: footstep correction per m of DCM error predicted at touchdown
            (dimensionless; 1 keeps the error, above 1 also removes it over the step).
        max_step_correction: m, bound of that correction per horizontal axis.
        max_reach: m, a swing target stays within this of the stance foot (horizontally).
        offset_decay: the planner follows the reference relative to the robot's stance feet (the
            offset of the stance feet from the reference's, m, moves the DCM target, the CoP
            reference and the footholds); each step removes this fraction of that offset
            (dimensionless per step), so the base converges back onto the reference's path.
        preview: s, horizon of the DCM preview over the planned footholds.
        swing_arrive: the swing foot is over its foothold at this fraction of the swing
            (dimensionless), then only comes down. 1: the foot decelerates over the whole swing;
            an early arrival decelerates the leg hard late in single support, and the angular
            momentum that takes is paid for by the CoM's forward acceleration (the QP then
            achieves ~0 of a demanded 1.5 m/s^2 and the walk falls behind its reference).
        swing_lead: s, the swing foot's height follows the reference's this far ahead (the
            foot tracks with a lag; a late touchdown lets the DCM run away).
        step_from_nominal: True: a swing foot's correction is the predicted DCM error against
            the plan with that foot on its uncorrected foothold (the full error moves the foot);
            False: against the plan that already holds the correction (a fixed point at about
            half the error).
        swing_land: below 1, the swing sole follows its own height profile instead of the
            reference's (``wbc_footsteps.swing_height``): a bump of the reference's swing height
            (within swing_height_min..swing_height_max m) back on the floor at this fraction of
            the swing, then landing_depth m below it by the scheduled touchdown (touchdowns on
            time: 0-2 frames late instead of 2-7 on the 0.5 m/s walk). 1: the reference's height
            brought down onto the floor at the touchdown.
        capture_lead, capture_lead_lateral: m; where the footstep correction saturates
            (``max_step_correction``), the foothold still keeps the DCM predicted at touchdown at
            least capture_lead ahead of it (along the pelvis heading) and capture_lead_lateral
            inside it (towards the other foot): a lagging walk (CMU 07_01) otherwise planted a
            foot ahead of its DCM and fell backwards over it. Where the correction is within its
            bound (the suite's walks) nothing changes.
        dcm_lead_double: m, in double support the DCM target stays within this of the support
            box: a reference whose feet slide into a stride during the blend-in (the robot's
            stay put) does not lean the robot past what its first step can catch.
    """

    mu: float = 0.7
    w_stance: float = 1000.0
    kd_stance: float = 20.0
    w_com_xy: float = 300.0
    w_com_z: float = 30.0
    kp_com: float = 100.0
    kd_com: float = 20.0
    com_margin: float = 0.02
    w_pelvis: float = 3.0
    kp_pelvis: float = 100.0
    kd_pelvis: float = 20.0
    w_swing: float = 30.0
    kp_swing: float = 150.0
    kd_swing: float = 25.0
    w_joint_upper: float = 1.0
    w_joint_legs: float = 0.05
    kp_joint: float = 150.0
    kd_joint: float = 25.0
    w_qdd: float = 1e-4
    w_beta: float = 1e-6
    pd_gain_fraction: float = 0.2
    contact_height: float = 0.03
    contact_speed: float = 0.4
    touch_margin: float = 0.01
    fallback_gain_fraction: float = 1.0
    fallback_hold_ticks: int = 5
    com_lookahead: float = 0.3
    com_smoothing: float = 0.2
    com_from_feet: bool = True
    liftoff_com_tolerance: float = 0.0
    liftoff_margin_x: float = 0.035
    held_to_next_foot: bool = True
    landing_depth: float = 0.03
    step_gain: float = 0.8
    max_pause: float = 0.6
    swing_from_dcm: bool = False
    max_step_shift: float = 0.2
    min_step_width: float = 0.16
    landing_speed: float = 0.2
    step_gain_x: float = 0.5
    dcm_step_offset: float = 0.03
    max_step_shift_x: float = 0.15
    max_step_time: float = 0.6
    dcm_gain: float = 3.0
    sole_margin_x: float = 0.0
    sole_margin_y: float = 0.01
    cop_margin: float = 0.01
    cop_hull_single: bool = True
    cop_hull_margin: float = 0.0
    planner: bool = True
    schedule: ContactScheduleConfig | None = field(default_factory=ContactScheduleConfig)
    step_gain_dcm: float = 1.0
    max_step_correction: float = 0.25
    max_reach: float = 0.6
    offset_decay: float = 0.3
    offset_decay_lateral: float = 0.0
    preview: float = 1.5
    swing_arrive: float = 1.0
    swing_lead: float = 0.04
    dcm_lead_double: float = -0.02
    step_from_nominal: bool = True
    swing_land: float = 0.85
    swing_height_min: float = 0.04
    swing_height_max: float = 0.12
    capture_lead: float = 0.03
    capture_lead_lateral: float = 0.05


@dataclass
class _RefKinematics:
    """Per-frame forward kinematics of one reference (world frame)."""

    com: np.ndarray          # (T, 3)
    foot_pos: np.ndarray     # (T, 2, 3) foot body origin
    foot_rot: np.ndarray     # (T, 2, 3, 3)
    foot_vel: np.ndarray     # (T, 2, 3)
    sole_min: np.ndarray     # (T, 2) lowest sole-corner height
    contact: np.ndarray      # (T, 2) bool schedule
    support_mid: np.ndarray  # (T, 2) xy centre of the reference's stance feet
    anchor: np.ndarray       # (T, 2) xy CoM anchor: support centre averaged over a look-ahead
    anchor_vel: np.ndarray   # (T, 2) its rate
    load: np.ndarray         # (T, 2) previewed share of the weight on each foot (sums to 1)
    com_vel: np.ndarray      # (T, 3) reference CoM velocity
    ground: float            # m, height of the floor the reference stands on (the scene's plane)
    qdd: np.ndarray          # (T, 29) joint accelerations
    cop: np.ndarray          # (T, 2) m, reference CoP (stance sole centres), world xy
    dcm: np.ndarray          # (T, 2) m, reference DCM previewed from ``cop``, world xy
    omega: np.ndarray        # (T,) 1/s, LIPM frequency of the reference CoM height
    touchdown: np.ndarray    # (T, 2) int, next frame each foot is in contact (T: never)
    floor: np.ndarray        # (T,) m, local ground under the reference (lowest sole nearby)
    phase: np.ndarray        # (T, 2) int, contact phase index of each foot (-1 in swing)
    upcoming: np.ndarray     # (T, 2) int, the phase a foot is in or lands in next
    footholds: list[np.ndarray]  # per foot (P_s, 2) m, xy sole centre at each phase's start
                                 # (moved apart to min_step_width where the reference's are closer)
    sole_centre: np.ndarray  # (T, 2, 2) m, xy of each reference sole's centre
    base_rot: np.ndarray     # (T, 3, 3) reference pelvis orientation (world from body)
    steady: np.ndarray       # (T,) bool, both feet stay in the same contact phase over the
                             # planner's preview window from this frame on
    foothold_centre: np.ndarray  # (T, 2) m, centre of the stance feet's footholds per frame
    foothold_share: np.ndarray   # (T, 2), each stance foot's share of it (``wbc_dcm``)


@dataclass
class _Robot:
    data: mujoco.MjData
    ref: RobotReference
    kin: _RefKinematics
    qp: WholeBodyQP
    infeasible: int = 0
    last_tau: np.ndarray | None = None
    delay: int = 0       # frames the reference clock is behind the rollout's
    paused: int = 0      # consecutive frames of the current pause
    released: list[bool] = field(default_factory=lambda: [False, False])  # lift-off latched
    failed_in_a_row: int = 0
    was_stance: list[bool] = field(default_factory=lambda: [True, True])
    lift_frame: list[int] = field(default_factory=lambda: [0, 0])
    lift_pos: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))  # m, foot xy at lift-off
    offset: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))  # m, planned - ref foothold


@dataclass
class _Tick:
    """What one control tick reads of a robot's simulation state (world frame)."""

    qvel: np.ndarray         # (nv,) generalised velocity (MuJoCo's: base linear, gyro, joints)
    h: np.ndarray            # (nv,) bias forces (Coriolis, centrifugal, gravity)
    foot_pos: np.ndarray     # (2, 3) m, foot body origins
    world: np.ndarray        # (2, 9, 3) m, per foot: sole corners, QP contact points, sole centre
    touching: list[bool]     # per foot, on the floor (``_touching``)
    com: np.ndarray          # (3,) m, whole-body CoM
    vcom: np.ndarray         # (3,) m/s, its velocity
    omega: float             # 1/s, LIPM frequency of the CoM height (above z = 0)
    rot_pelvis: np.ndarray   # (3, 3) pelvis orientation (world from body)


def _hull(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (monotone chain) of (n, 2) points."""
    p = sorted(map(tuple, pts))
    if len(p) < 3:
        return np.array(p)

    def half(seq):
        out: list[tuple] = []
        for q in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 1e-12:
                out.pop()
            out.append(q)
        return out[:-1]

    return np.array(half(p) + half(p[::-1]))


def _edges_of(h: list[list[float]]) -> list[tuple[float, float]]:
    """The edges of polygon ``h`` (n vertices (x, y)): vertex i to vertex i + 1 (cyclic)."""
    n = len(h)
    return [(h[(i + 1) % n][0] - h[i][0], h[(i + 1) % n][1] - h[i][1]) for i in range(n)]


def _ccw_polygon(pts: np.ndarray, order: tuple[int, ...] | None) -> list[list[float]] | None:
    """``pts`` (n, 2) in the order ``order`` when that is a strictly convex counter-clockwise
    polygon (as vertices (x, y)), else None."""
    if order is None or len(order) != len(pts):
        return None
    h = pts[list(order)].tolist()
    e = _edges_of(h)
    n = len(e)
    turns = (e[i][0] * e[(i + 1) % n][1] - e[i][1] * e[(i + 1) % n][0] for i in range(n))
    return h if all(t > 1e-12 for t in turns) else None


def _into_hull(x: np.ndarray, pts: np.ndarray, margin: float,
               order: tuple[int, ...] | None = None) -> np.ndarray:
    """``x`` moved to the nearest point of the convex hull of ``pts`` shrunk by ``margin``
    (vertices pulled that far towards the centroid), unchanged when it lies inside. ``order``:
    the indices that list ``pts`` counter-clockwise around their hull when the caller knows them
    (a sole's corners; checked, the hull is computed when they are not). (Plain floats: a sole
    has 4 corners, and numpy's per-call cost made this 60 us a tick.)"""
    h = _ccw_polygon(pts, order)
    if h is None:
        h = _hull(pts).tolist()
    if len(h) < 3:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return np.clip(x, lo, hi)
    if margin > 0.0:
        v = np.array(h)
        c = v.mean(axis=0)
        r = v - c
        n = np.linalg.norm(r, axis=1, keepdims=True)
        h = (c + r * np.maximum(n - margin, 0.0) / np.maximum(n, 1e-9)).tolist()
    e = _edges_of(h)
    px, py = float(x[0]), float(x[1])
    if all(ex * (py - ay) - ey * (px - ax) >= 0.0 for (ax, ay), (ex, ey) in zip(h, e)):
        return x
    best, nearest = math.inf, (px, py)
    for (ax, ay), (ex, ey) in zip(h, e):
        t = min(max(((px - ax) * ex + (py - ay) * ey) / max(ex * ex + ey * ey, 1e-12), 0.0), 1.0)
        qx, qy = ax + t * ex, ay + t * ey
        dist = (qx - px) * (qx - px) + (qy - py) * (qy - py)
        if dist < best:
            best, nearest = dist, (qx, qy)
    return np.array(nearest)


def _steady(phase: np.ndarray, window: int) -> np.ndarray:
    """(T,) bool, per frame: both feet are in contact (``phase`` (T, 2) int >= 0) and stay in
    the same phase over the ``window`` frames from it on (the window held on the last frame)."""
    t = phase.shape[0]
    changes = np.concatenate([[0], np.cumsum((phase[1:] != phase[:-1]).any(axis=1))])
    last = np.minimum(np.arange(t) + window - 1, t - 1)
    return (changes[last] == changes) & (phase >= 0).all(axis=1)


def _rotation_vector(rot: np.ndarray) -> np.ndarray:
    """(3,) rad, axis times angle of the rotation matrix ``rot`` (3, 3) (MuJoCo's conversions:
    the controller calls this twice a tick, scipy's Rotation costs ~0.3 ms a call)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(9))   # (reshape copies only a non-contiguous rot)
    vel = np.empty(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


def _sole_corners(model: mujoco.MjModel, geoms: tuple[int, ...]) -> np.ndarray:
    """(4, 3) sole corners of a foot in its body frame, from the capsules of its collision geoms."""
    ends, radius = [], 0.0
    for g in geoms:
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        axis = rot.reshape(3, 3)[:, 2]
        half = model.geom_size[g][1] if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0
        ends += [model.geom_pos[g] + axis * half, model.geom_pos[g] - axis * half]
        radius = max(radius, float(model.geom_size[g][0]))
    pts = np.array(ends)
    z = float(pts[:, 2].mean()) - radius
    x0, x1 = pts[:, 0].min(), pts[:, 0].max()
    y0, y1 = pts[:, 1].min(), pts[:, 1].max()
    return np.array([[x0, y0, z], [x0, y1, z], [x1, y0, z], [x1, y1, z]])


class WBCPolicy(Policy):
    """Task-space inverse-dynamics QP tracking controller; see the module docstring."""

    name = "wbc"
    uses_base_state = True

    def __init__(self, g1: G1Model | None = None, config: WBCConfig | None = None) -> None:
        self.g1 = g1 or load_g1()
        self.config = config or WBCConfig()
        m = self.g1.model
        self._corners = [_sole_corners(m, self.g1.foot_geom_ids[s]) for s in (0, 1)]
        # Contact points of the QP: the corners moved inwards, so the centre of pressure the QP
        # plans stays strictly inside the real sole (the torque is then held for 20 ms).
        self._contact_pts = []
        for c in self._corners:
            centre = c.mean(axis=0)
            shrunk = c.copy()
            for ax, margin in ((0, self.config.sole_margin_x), (1, self.config.sole_margin_y)):
                half = np.abs(c[:, ax] - centre[ax])
                shrunk[:, ax] = centre[ax] + np.sign(c[:, ax] - centre[ax]) * np.maximum(half - margin, 0.0)
            self._contact_pts.append(shrunk)
        # Lift-off gate region: the contact points pulled a further liftoff_margin_x towards the
        # sole centre along the foot (the DCM must be well onto the next foot, not on its heel).
        self._gate_pts = []
        for c in self._contact_pts:
            centre = c.mean(axis=0)
            g = c.copy()
            half = np.abs(c[:, 0] - centre[0])
            g[:, 0] = (centre[0] + np.sign(c[:, 0] - centre[0])
                       * np.maximum(half - self.config.liftoff_margin_x, 0.0))
            self._gate_pts.append(g)
        mu = self.config.mu
        # Friction-pyramid edges (world frame, floor normal +z), (3, 4).
        self._edges = np.array([[mu, -mu, 0.0, 0.0], [0.0, 0.0, mu, -mu], [1.0, 1.0, 1.0, 1.0]])
        self._robots: list[_Robot] = []
        # m, height of each foot's body origin above the floor when its sole lies flat on it.
        self._flat_height = [float(-c[:, 2].min()) for c in self._corners]
        self._tau_max = np.asarray(g1_spec.EFFORT_LIMIT, dtype=float)
        self._kp_pd = self.config.pd_gain_fraction * np.asarray(g1_spec.KP, dtype=float)
        self._kd_pd = self.config.pd_gain_fraction * np.asarray(g1_spec.KD, dtype=float)
        nv = m.nv
        if not self.g1.floor_is_plane_z0():   # the kinematic touch test measures from z = 0
            raise ValueError("wbc expects the floor to be the plane z = 0")
        if not np.allclose(m.opt.gravity, (0.0, 0.0, -wbc_dcm.GRAVITY)):
            raise ValueError(f"wbc's pendulum model assumes gravity {wbc_dcm.GRAVITY} m/s^2 along -z; "
                             f"the model's is {m.opt.gravity}")
        if not (np.array_equal(self.g1.dof_adr, np.arange(6, nv)) and nv == 6 + 29
                and np.array_equal(self.g1.qpos_adr, np.arange(7, m.nq)) and m.nq == 7 + 29):
            raise ValueError("wbc expects the free joint followed by the 29 actuated joints in "
                             f"MuJoCo order; the model's joint dofs are {self.g1.dof_adr}, "
                             f"their qpos {self.g1.qpos_adr}")
        self._M = np.zeros((nv, nv))
        self._jp = np.zeros((3, nv))
        self._jcom = np.zeros((3, nv))
        self._contact_jac = np.zeros((3 * 8, nv))
        w = np.zeros(29)
        w[_LEGS] = self.config.w_joint_legs
        w[_UPPER] = self.config.w_joint_upper
        self._w_joint = w
        # Diagonal of the QP's acceleration Hessian from the joint task and the regulariser.
        self._hq_diag = np.concatenate([np.zeros(6), w]) + self.config.w_qdd
        self._w_com = np.array([self.config.w_com_xy, self.config.w_com_xy, self.config.w_com_z])
        # Stacked task rows (2 feet x 6, CoM 3, pelvis 3): Jacobians, accelerations, weights.
        self._task_jac = np.zeros((18, nv))
        self._task_acc = np.zeros(18)
        self._task_w = np.zeros(18)
        self._no_forces = np.zeros((nv, 0))
        self._foot_ids = np.asarray(self.g1.foot_ids)
        # Per foot in its body frame: 4 sole corners, 4 QP contact points, the sole centre.
        self._foot_pts = np.stack([np.concatenate([c, p, c.mean(axis=0, keepdims=True)])
                                   for c, p in zip(self._corners, self._contact_pts)])
        self._world = np.zeros((2, 9, 3))

    @property
    def infeasible_count(self) -> np.ndarray:
        """(B,) int, ticks per robot whose QP failed and fell back to PD."""
        return np.array([r.infeasible for r in self._robots], dtype=np.int64)

    def reference_lag(self, robots: int) -> np.ndarray:
        """(B,) int, frames each robot's reference clock has paused so far (``max_pause``)."""
        if robots != len(self._robots):
            raise ValueError(f"reference_lag asked for {robots} robots; the policy tracks "
                             f"{len(self._robots)}")
        return np.array([r.delay for r in self._robots], dtype=np.int64)

    # ------------------------------------------------------------------ reset
    def reset(self, references: list[RobotReference]) -> None:
        self._robots = []
        for r in references:
            data = mujoco.MjData(self.g1.model)   # (each tick writes its whole state before use)
            self._robots.append(_Robot(data=data, ref=r, kin=self._kinematics(r, data),
                                       qp=WholeBodyQP(self.g1.model.nv, self.config.w_beta,
                                                      self._tau_max)))

    def _kinematics(self, ref: RobotReference, d: mujoco.MjData) -> _RefKinematics:
        """The reference's kinematics and contact schedule, once per rollout (``d``: scratch)."""
        g1, m, cfg = self.g1, self.g1.model, self.config
        t = ref.num_frames
        com = np.zeros((t, 3))
        foot_pos = np.zeros((t, 2, 3))
        foot_rot = np.zeros((t, 2, 3, 3))
        base_rot = np.zeros((t, 9))
        for k in range(t):
            mujoco.mju_quat2Mat(base_rot[k], ref.base_quat[k])
            d.qpos[0:3] = ref.base_pos[k]
            d.qpos[3:7] = ref.base_quat[k]
            d.qpos[g1.qpos_adr] = ref.joint_pos[k]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            com[k] = d.subtree_com[g1.pelvis_id]
            foot_pos[k] = d.xpos[self._foot_ids]
            foot_rot[k] = d.xmat[self._foot_ids].reshape(2, 3, 3)
        # Sole corners of both feet at every frame, (T, 2, 4, 3) world.
        pts = foot_pos[:, :, None, :] + self._foot_pts[:, :4] @ foot_rot.transpose(0, 1, 3, 2)
        sole_min = pts[..., 2].min(axis=2)
        corners_xy = pts[..., :2].mean(axis=2)
        # The reference lives in S3's world, whose floor is the scene's plane: a minimum over
        # the whole timeline let one sunk frame (a blend, a kneel) lift every other frame's
        # feet off the "ground", so frame 0 of a standing start had no stance foot.
        ground = float(m.geom_pos[g1.floor_geom_id, 2])
        foot_vel = np.gradient(foot_pos, 1.0 / ref.fps, axis=0) if t > 1 else np.zeros_like(foot_pos)
        speed = np.linalg.norm(foot_vel, axis=2)
        if cfg.schedule is not None:
            contact = contact_schedule(sole_min, foot_vel, ref.fps, cfg.schedule)
        else:
            contact = (sole_min - ground < cfg.contact_height) & (speed < cfg.contact_speed)
        n_on = contact.sum(axis=1)[:, None]
        mid = np.where(n_on > 0, (corners_xy * contact[..., None]).sum(axis=1) / np.maximum(n_on, 1),
                       corners_xy.mean(axis=1))
        # CoM anchor: the support centre previewed ``com_lookahead`` s ahead and smoothed over
        # ``com_smoothing`` s, so the weight shifts onto the next stance foot before the other
        # one lifts off and reaches that foot's centre during single support.
        n_look = int(round(cfg.com_lookahead * ref.fps))
        half = max(0, int(round(0.5 * cfg.com_smoothing * ref.fps)))
        idx = np.arange(t)
        anchor = np.zeros((t, 2))
        share = np.where(contact.any(axis=1, keepdims=True),
                         contact / np.maximum(contact.sum(axis=1, keepdims=True), 1), 0.5)
        load = np.zeros((t, 2))
        for j in range(-half, half + 1):
            anchor += mid[np.clip(idx + n_look + j, 0, t - 1)]
            load += share[np.clip(idx + n_look + j, 0, t - 1)]
        anchor /= 2 * half + 1
        load /= 2 * half + 1
        anchor_vel = np.gradient(anchor, 1.0 / ref.fps, axis=0) if t > 1 else np.zeros_like(anchor)
        qdd = np.gradient(ref.joint_vel, 1.0 / ref.fps, axis=0) if t > 1 else np.zeros_like(ref.joint_vel)
        sched = cfg.schedule or ContactScheduleConfig()
        floor = local_ground(sole_min, ref.fps, sched.ground_window) if cfg.planner else np.full(t, ground)
        cop = wbc_dcm.reference_cop(contact, corners_xy, com[:, :2])
        phase, upcoming, starts = contact_phases(contact)
        footholds = [corners_xy[starts[f], f] if starts[f].size else np.zeros((1, 2)) for f in (0, 1)]
        yaw = 2.0 * np.arctan2(ref.base_quat[:, 3], ref.base_quat[:, 0])
        lateral = np.stack([-np.sin(yaw), np.cos(yaw)], axis=1)
        footholds = wbc_footsteps.widened_footholds(footholds, starts, phase, lateral,
                                                    cfg.min_step_width)
        omega = wbc_dcm.omega_of(com[:, 2] - floor)
        dcm = wbc_dcm.reference_dcm(cop, omega, ref.fps)
        foothold_centre, foothold_share = wbc_dcm.foothold_frames(phase, footholds)
        return _RefKinematics(com=com, foot_pos=foot_pos, foot_rot=foot_rot, foot_vel=foot_vel,
                              sole_min=sole_min, contact=contact, support_mid=mid, anchor=anchor,
                              anchor_vel=anchor_vel, load=load,
                              com_vel=np.gradient(com, 1.0 / ref.fps, axis=0) if t > 1
                              else np.zeros_like(com), ground=ground, qdd=qdd, cop=cop, dcm=dcm,
                              omega=omega, touchdown=next_touchdown(contact),
                              floor=floor, phase=phase, upcoming=upcoming, footholds=footholds,
                              sole_centre=corners_xy, base_rot=base_rot.reshape(t, 3, 3),
                              steady=_steady(phase, max(int(cfg.preview * ref.fps), 1)),
                              foothold_centre=foothold_centre, foothold_share=foothold_share)

    # ------------------------------------------------------------------ act
    def act(self, state: RobotState, frame: np.ndarray) -> PolicyCommand:
        b = len(self._robots)
        q_t = np.zeros((b, 29))
        dq_t = np.zeros((b, 29))
        kp = np.array([self._kp_pd] * b)    # (np.tile's wrapper costs more at b = 1)
        kd = np.array([self._kd_pd] * b)
        tau = np.zeros((b, 29))
        for i, rob in enumerate(self._robots):
            # The reference clock pauses while a lift-off is held back (see ``max_pause``).
            k = int(min(max(int(frame[i]) - rob.delay, 0), rob.ref.num_frames - 1))
            q_ref, dq_ref = rob.ref.joint_pos[k], rob.ref.joint_vel[k]
            q_t[i], dq_t[i] = q_ref, dq_ref
            try:
                tau_qp = self._solve(rob, state, i, k)
            except (np.linalg.LinAlgError, ValueError, FloatingPointError):
                tau_qp = None
            if tau_qp is None:
                rob.infeasible += 1
                rob.failed_in_a_row += 1
                if rob.last_tau is None or rob.failed_in_a_row > self.config.fallback_hold_ticks:
                    # Safe fallback: stiff PD to the reference (what the 'pd' policy does).
                    f = self.config.fallback_gain_fraction
                    kp[i] = f * np.asarray(g1_spec.KP)
                    kd[i] = f * np.asarray(g1_spec.KD)
                    continue
                tau_qp = rob.last_tau      # a brief failure: hold the last QP torque
            else:
                rob.failed_in_a_row = 0
                rob.last_tau = tau_qp
            pd_now = self._kp_pd * (q_ref - state.q[i]) + self._kd_pd * (dq_ref - state.dq[i])
            tau[i] = tau_qp - pd_now
        return PolicyCommand(q_target=q_t, dq_target=dq_t, kp=kp, kd=kd, tau_ff=tau)

    def _forward(self, d: mujoco.MjData) -> None:
        """The parts of MuJoCo's forward pass the QP reads, bit for bit what mj_fwdPosition and
        mj_fwdVelocity compute for them, without the constraint assembly (a third of their
        cost): body poses, the CoM, the joint-space inertia (armature included) into ``self._M``
        and the bias forces ``qfrc_bias``."""
        m = self.g1.model
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, d.qfrc_bias)
        mujoco.mj_fullM(m, d, self._M)

    def _solve(self, rob: _Robot, state: RobotState, i: int, k: int) -> np.ndarray | None:
        """(29,) N m, the QP's joint torques for robot ``i`` at reference frame ``k``; None when
        the QP has no solution."""
        tick = self._read(rob, state, i)
        stance, held_target = self._stance_feet(rob, tick, k)
        base_shift = self._base_shift(rob, tick, state, i, k, stance)
        for s in (0, 1):
            if rob.was_stance[s] and not stance[s]:   # lift-off: where the foot left from
                rob.lift_pos[s] = tick.foot_pos[s, :2]
                rob.lift_frame[s] = k
            rob.was_stance[s] = stance[s]
        plan = self._plan(rob, rob.data, k, stance, tick.omega) if self.config.planner else None
        # The weighted tasks, stacked: rows of J (task Jacobians), a (desired accelerations) and
        # w (weights); the cost is sum_rows w (J qdd - a)^2, assembled in one product.
        r, nc, support = self._foot_tasks(rob, tick, k, stance, plan, base_shift)
        r = self._com_task(rob, tick, k, r, support, plan, base_shift, held_target)
        r = self._pelvis_task(rob, tick, k, r)
        return self._qp_torque(rob, tick, state, i, k, r, nc)

    def _read(self, rob: _Robot, state: RobotState, i: int) -> _Tick:
        """Robot ``i``'s state copied into its ``MjData`` and what the tasks read of it; the
        joint-space inertia goes to ``self._M``, the CoM Jacobian to ``self._jcom``."""
        g1, m, d = self.g1, self.g1.model, rob.data
        d.qpos[0:3] = state.base_pos[i]
        d.qpos[3:7] = state.base_quat[i]
        d.qpos[7:] = state.q[i]
        d.qvel[0:3] = state.base_lin_vel[i]
        d.qvel[3:6] = state.gyro[i]
        d.qvel[6:] = state.dq[i]
        self._forward(d)
        xpos, xmat = d.xpos, d.xmat     # (each access of MjData's arrays makes a new view)
        foot_pos = xpos[self._foot_ids]
        world = foot_pos[:, None, :] + self._foot_pts @ xmat[self._foot_ids].reshape(2, 3, 3).transpose(0, 2, 1)
        self._world = world
        qvel = d.qvel.copy()
        com = d.subtree_com[g1.pelvis_id].copy()
        mujoco.mj_jacSubtreeCom(m, d, self._jcom, g1.pelvis_id)
        return _Tick(qvel=qvel, h=d.qfrc_bias.copy(), foot_pos=foot_pos, world=world,
                     touching=self._touching(world), com=com, vcom=self._jcom @ qvel,
                     omega=wbc_dcm.omega_of(float(com[2])),
                     rot_pelvis=xmat[g1.pelvis_id].reshape(3, 3))

    def _stance_feet(self, rob: _Robot, tick: _Tick, k: int) -> tuple[list[bool], np.ndarray | None]:
        """Per foot, whether it is a stance foot this tick (scheduled and touching, or kept down
        while the other is due but has not landed), and the CoM target (2,) m while the older
        design's lift-off gate holds a foot (else None). The gate keeps a foot the schedule
        releases planted while the CoM is not yet over the other foot, so the robot never lifts
        a foot it is leaning on; it pauses the reference clock (``max_pause``)."""
        g1, d, cfg, kin = self.g1, rob.data, self.config, rob.kin
        touching = tick.touching
        stance = [bool(kin.contact[k, s]) and touching[s] for s in (0, 1)]
        held = False
        held_target = None   # while a lift-off is held: centre of the other foot's gate region
        for s in (0, 1):
            if kin.contact[k, s]:
                rob.released[s] = False
        for s in (0, 1):
            o = 1 - s
            if not (touching[s] and not stance[s] and kin.contact[k, o]):
                continue
            if not stance[o]:   # the other foot is due but has not landed yet: keep this one
                stance[s] = True
                continue
            if cfg.planner:     # the footstep planner absorbs the DCM error; no gate, no pause
                continue
            if rob.released[s]:  # this lift-off already happened (latched)
                continue
            body = g1.foot_ids[o]
            pts = (d.xpos[body] + self._gate_pts[o] @ d.xmat[body].reshape(3, 3).T)[:, :2]
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            # Capturable on the other foot: its DCM lies within that foot's CoP region.
            xi = tick.com[:2] + tick.vcom[:2] / tick.omega
            tol = cfg.liftoff_com_tolerance
            outside = bool(np.any(xi < lo - tol) or np.any(xi > hi + tol))
            if outside and rob.paused < cfg.max_pause * rob.ref.fps:
                stance[s] = True
                held = True
                held_target = 0.5 * (lo + hi)
            else:
                rob.released[s] = True
        if held and cfg.max_pause > 0.0:
            rob.delay += 1
            rob.paused += 1
        else:
            rob.paused = 0
        return stance, held_target

    def _base_shift(self, rob: _Robot, tick: _Tick, state: RobotState, i: int, k: int,
                    stance: list[bool]) -> np.ndarray | None:
        """(2,) m, the reference -> actual horizontal offset the older design moves its targets
        by: from the stance feet (the pelvis in flight). None where the planner does not use it."""
        if self.config.planner and (stance[0] or stance[1]):
            return None
        kin = rob.kin
        shifts = [tick.foot_pos[s, :2] - kin.foot_pos[k, s, :2] for s in (0, 1) if stance[s]]
        return (np.mean(shifts, axis=0) if shifts
                else state.base_pos[i, :2] - rob.ref.base_pos[k, :2])

    def _foot_tasks(self, rob: _Robot, tick: _Tick, k: int, stance: list[bool],
                    plan: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                    base_shift: np.ndarray | None) -> tuple[int, int, list[np.ndarray]]:
        """The feet's task rows from row 0: a stance foot held still (its four QP contact points'
        Jacobians into ``self._contact_jac``), a swing foot tracking its target pose. Returns
        the next free row, the number of contact points and each stance foot's points (4, 3) m."""
        g1, m, d, cfg, kin = self.g1, self.g1.model, rob.data, self.config, rob.kin
        J, a, w = self._task_jac, self._task_acc, self._task_w
        jc = self._contact_jac       # (3 nc, nv) point Jacobians of the stance contact points
        xi_now = tick.com[:2] + tick.vcom[:2] / tick.omega
        r = nc = 0
        support: list[np.ndarray] = []
        for s in (0, 1):
            body = g1.foot_ids[s]
            jp, jr, jf = J[r:r + 3], J[r + 3:r + 6], J[r:r + 6]
            mujoco.mj_jacBody(m, d, jp, jr, body)
            vf = jf @ tick.qvel
            if stance[s]:
                a[r:r + 6] = -cfg.kd_stance * vf
                w[r:r + 6] = cfg.w_stance
                pts = tick.world[s, 4:8]
                for c in range(4):
                    mujoco.mj_jac(m, d, jc[3 * nc:3 * nc + 3], None, pts[c], body)
                    nc += 1
                support.append(pts)
            else:
                v_des = kin.foot_vel[k, s].copy()
                if cfg.planner:
                    p_des = self._planned_swing(rob, d, s, k, stance, xi_now, tick.omega,
                                                tick.rot_pelvis, plan, v_des)
                else:
                    p_des = self._capture_swing(rob, d, s, k, stance, base_shift, tick.com[:2],
                                                tick.vcom, tick.omega, tick.rot_pelvis)
                if kin.contact[k, s] and not tick.touching[s]:
                    # Due to land but not down yet: reach for the floor.
                    p_des[2] -= cfg.landing_depth
                    v_des[2] = min(v_des[2], -cfg.landing_speed)
                rot = d.xmat[body].reshape(3, 3)
                e_rot = _rotation_vector(kin.foot_rot[k, s] @ rot.T)
                a[r:r + 3] = cfg.kp_swing * (p_des - tick.foot_pos[s]) + cfg.kd_swing * (v_des - vf[:3])
                a[r + 3:r + 6] = cfg.kp_swing * e_rot - cfg.kd_swing * vf[3:]
                w[r:r + 6] = cfg.w_swing
            r += 6
        return r, nc, support

    def _com_task(self, rob: _Robot, tick: _Tick, k: int, r: int, support: list[np.ndarray],
                  plan: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                  base_shift: np.ndarray | None, held_target: np.ndarray | None) -> int:
        """The CoM's task rows at row ``r``: its height from the reference, its horizontal
        acceleration from the DCM law (the CoP clamped into the support); returns the next row."""
        cfg, kin, com, vcom, world = self.config, rob.kin, tick.com, tick.vcom, tick.world
        com_des = kin.com[k].copy()
        com_des[2] -= kin.floor[k] if cfg.planner else kin.ground
        if support:
            pts3 = world[:, 4:8].reshape(8, 3) if len(support) == 2 else support[0]
            pts = pts3[:, :2]
            # The support's world box (xy) and its lowest point (z).
            lo3, hi3 = pts3.min(axis=0), pts3.max(axis=0)
            box_lo, box_hi = lo3[:2], hi3[:2]
            if cfg.planner:
                com_des[:2] = plan[1]
                if len(pts) > 4:   # double support: the DCM leads the support by at most this
                    com_des[:2] = np.minimum(np.maximum(com_des[:2], box_lo - cfg.dcm_lead_double),
                                             box_hi + cfg.dcm_lead_double)
            elif cfg.com_from_feet:
                # The previewed weight shares applied to the actual sole centres.
                centres = world[:, 8, :2]
                com_des[:2] = kin.load[k, 0] * centres[0] + kin.load[k, 1] * centres[1]
                if held_target is not None and cfg.held_to_next_foot:
                    com_des[:2] = held_target
            else:
                com_des[:2] = kin.anchor[k] + base_shift
            if not cfg.planner:   # (the planner's DCM target leads the support when walking)
                lo, hi = box_lo + cfg.com_margin, box_hi - cfg.com_margin
                com_des[:2] = np.clip(com_des[:2], np.minimum(lo, hi), np.maximum(lo, hi))
        else:
            com_des[:2] = kin.com[k, :2] + base_shift
        acc_com = cfg.kp_com * (com_des - com) - cfg.kd_com * vcom
        if support and cfg.dcm_gain > 0.0:
            # Horizontal: divergent-component-of-motion control (LIPM). xi = c + v / omega; the
            # CoP that drives xi to its target, clamped into the support box, sets c_ddot.
            omega = wbc_dcm.omega_of(float(com[2] - lo3[2]))
            xi = com[:2] + vcom[:2] / omega
            cop = xi + cfg.dcm_gain * (xi - com_des[:2])
            if cfg.planner:
                cop = wbc_dcm.dcm_cop(plan[0], xi, com_des[:2], cfg.dcm_gain)
            elif not cfg.com_from_feet:
                cop -= kin.anchor_vel[k] / omega
            if cfg.cop_hull_single and len(pts) <= 4:
                # Single support: the CoP region is the (yawed) sole itself, not its world box.
                cop = _into_hull(cop, pts, cfg.cop_hull_margin, _SOLE_CCW)
            else:
                lo, hi = box_lo + cfg.cop_margin, box_hi - cfg.cop_margin
                cop = np.minimum(np.maximum(cop, np.minimum(lo, hi)), np.maximum(lo, hi))
            acc_com[:2] = omega ** 2 * (com[:2] - cop)
        self._task_jac[r:r + 3] = self._jcom
        self._task_acc[r:r + 3] = acc_com
        self._task_w[r:r + 3] = self._w_com
        return r + 3

    def _pelvis_task(self, rob: _Robot, tick: _Tick, k: int, r: int) -> int:
        """The pelvis orientation's task rows at row ``r``; returns the next row."""
        cfg = self.config
        jr = self._task_jac[r:r + 3]
        mujoco.mj_jacBody(self.g1.model, rob.data, self._jp, jr, self.g1.pelvis_id)
        e_p = _rotation_vector(rob.kin.base_rot[k] @ tick.rot_pelvis.T)
        self._task_acc[r:r + 3] = cfg.kp_pelvis * e_p - cfg.kd_pelvis * (jr @ tick.qvel)
        self._task_w[r:r + 3] = cfg.w_pelvis
        return r + 3

    def _qp_torque(self, rob: _Robot, tick: _Tick, state: RobotState, i: int, k: int, r: int,
                   nc: int) -> np.ndarray | None:
        """Solve the QP over joint accelerations and friction-pyramid contact forces (the ``r``
        task rows, joint tracking and the regulariser as cost; the floating base's dynamics as
        equality, the effort limits as bounds): (29,) N m joint torques, None without a solution."""
        cfg, kin, nv = self.config, rob.kin, self.g1.model.nv
        M, h, jc = self._M, tick.h, self._contact_jac
        jt, wa = self._task_jac[:r], self._task_w[:r]
        hq = jt.T @ (wa[:, None] * jt)
        gq = -(jt.T @ (wa * self._task_acc[:r]))
        # Joint tracking (actuated coordinates) and the acceleration regulariser: diagonal.
        q_ref, dq_ref = rob.ref.joint_pos[k], rob.ref.joint_vel[k]
        acc_j = (cfg.kp_joint * (q_ref - state.q[i]) + cfg.kd_joint * (dq_ref - state.dq[i])
                 + kin.qdd[k])
        gq[6:] -= self._w_joint * acc_j
        hq.flat[::nv + 1] += self._hq_diag

        # Contact forces: generalized forces of the force coefficients, Jc^T G (nv, 4 nc).
        if nc:
            force_map = (jc[:3 * nc].reshape(nc, 3, nv).transpose(0, 2, 1) @ self._edges
                         ).transpose(1, 0, 2).reshape(nv, 4 * nc)
        else:
            force_map = self._no_forces
        solution = rob.qp.solve(hq, gq, M, h, force_map)
        if solution is None:
            return None
        beta, qdd = solution
        tau = M[6:] @ qdd + h[6:]
        if nc:
            tau -= force_map[6:] @ beta
        return np.minimum(np.maximum(tau, -self._tau_max), self._tau_max)

    def _capture_swing(self, rob: _Robot, d: mujoco.MjData, s: int, k: int, stance: list[bool],
                       base_shift: np.ndarray, com_xy: np.ndarray, vcom: np.ndarray,
                       omega_pre: float, rot_pelvis: np.ndarray) -> np.ndarray:
        """(3,) m, swing-foot target of the older design (``planner`` False): the reference
        foot shifted by the stance feet's offset, moved by the lateral and forward capture steps."""
        g1, cfg, kin = self.g1, self.config, rob.kin
        p_des = kin.foot_pos[k, s].copy()
        p_des[:2] += base_shift
        p_des[2] += -kin.ground
        o = 1 - s
        if stance[o] and cfg.step_gain > 0.0:
            # Capture step: move the swing foot sideways by the lateral offset of the
            # DCM from the stance sole centre, and never closer than min_step_width.
            ob = g1.foot_ids[o]
            centre = (d.xpos[ob] + d.xmat[ob].reshape(3, 3) @ self._corners[o].mean(axis=0))[:2]
            lat = rot_pelvis[:2, 1] / max(np.linalg.norm(rot_pelvis[:2, 1]), 1e-6)
            xi = com_xy + vcom[:2] / omega_pre
            if cfg.swing_from_dcm:
                # Place the foot where the reference places it relative to its own DCM.
                omega_ref = wbc_dcm.omega_of(float(kin.com[k, 2] - kin.ground))
                xi_ref = kin.com[k, :2] + kin.com_vel[k, :2] / omega_ref
                target = kin.foot_pos[k, s, :2] - xi_ref + xi
                corr = np.clip(target - p_des[:2], -cfg.max_step_shift, cfg.max_step_shift)
                p_des[:2] += cfg.step_gain * corr
            else:
                shift = float(np.clip(cfg.step_gain * (xi - centre) @ lat,
                                      -cfg.max_step_shift, cfg.max_step_shift))
                p_des[:2] += shift * lat
            if cfg.step_gain_x > 0.0:
                # Forward capture step: the sole centre lands where the DCM is predicted
                # at touchdown (LIPM about the stance sole centre) minus dcm_step_offset.
                fwd = rot_pelvis[:2, 0] / max(np.linalg.norm(rot_pelvis[:2, 0]), 1e-6)
                ahead = np.flatnonzero(kin.contact[k:, s])
                t_rem = min(ahead[0] if ahead.size else 0,
                            cfg.max_step_time * rob.ref.fps) / rob.ref.fps
                xi_td = centre + (xi - centre) * np.exp(omega_pre * t_rem)
                sole = p_des[:2] + (kin.foot_rot[k, s] @ self._corners[s].mean(axis=0))[:2]
                err = (xi_td - sole) @ fwd - cfg.dcm_step_offset
                p_des[:2] += float(np.clip(cfg.step_gain_x * err, -cfg.max_step_shift_x,
                                           cfg.max_step_shift_x)) * fwd
            side = 1.0 if s == 0 else -1.0   # left foot lies on +lat of the right one
            width = (p_des[:2] - d.xpos[ob, :2]) @ lat * side
            if width < cfg.min_step_width:
                p_des[:2] += (cfg.min_step_width - width) * side * lat
        return p_des

    def _sole_centre(self, s: int) -> np.ndarray:
        """(2,) m, xy of foot ``s``'s sole centre in the simulation, this tick."""
        return self._world[s, 8, :2]

    def _plan(self, rob: _Robot, d: mujoco.MjData, k: int, stance: list[bool],
              omega: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The CoP planned over the next ``preview`` s (world xy): each reference contact phase
        moved by its foot's offset (a stance foot's actual offset from the reference's foothold,
        a swing foot's planned correction), the CoP now the centre of the actual stance soles.
        Returns its CoP now (2,) m and DCM now (2,) m, and the nominal plan's CoP (H, 2) m, the
        same plan with each swing foot on its uncorrected foothold (``step_from_nominal``),
        whose DCM the footstep correction is measured against (``wbc_dcm.dcm_at``)."""
        kin = rob.kin
        t = kin.contact.shape[0]
        for s in (0, 1):
            if stance[s] and kin.phase[k, s] >= 0:
                rob.offset[s] = self._sole_centre(s) - kin.footholds[s][kin.phase[k, s]]
        n = max(int(self.config.preview * rob.ref.fps), 1)
        if kin.steady[k] and stance[0] and stance[1]:
            # Both feet stay on their current footholds over the window (standing, arm motions,
            # squats): the CoP is their centre and the bounded DCM sits on it.
            centre = 0.5 * (self._sole_centre(0) + self._sole_centre(1))
            return centre, centre, centre[None, :].repeat(n, axis=0)   # (broadcast_to: 10 us)
        # The window's frames, held on the last frame past the clip's end (a view when inside).
        idx = slice(k, k + n) if k + n <= t else np.minimum(np.arange(k, k + n), t - 1)
        yaw = 2.0 * np.arctan2(rob.ref.base_quat[k, 3], rob.ref.base_quat[k, 0])
        cfg = self.config
        swing = [s for s in (0, 1) if not stance[s] and stance[1 - s]]
        offsets = [rob.offset]
        if cfg.step_from_nominal and swing:
            # The footstep correction compares the predicted DCM with the plan in which the swing
            # foot lands uncorrected: measured against the corrected plan, whose DCM moves with
            # the correction, the step would absorb only part of the error.
            nominal = rob.offset.copy()
            for s in swing:
                nominal[s] = (1.0 - cfg.offset_decay) * rob.offset[1 - s]
            offsets.append(nominal)
        later = np.maximum(kin.phase[idx] - kin.upcoming[k], 0)
        cop = wbc_dcm.planned_cop(kin.foothold_centre[idx], kin.foothold_share[idx], later,
                                  np.array(offsets), yaw, 1.0 - cfg.offset_decay,
                                  1.0 - cfg.offset_decay_lateral, kin.com[idx, :2])
        if stance[0] or stance[1]:
            cop[:, 0] = (self._world[:, 8, :2].mean(axis=0) if stance[0] and stance[1]
                         else self._sole_centre(0 if stance[0] else 1))
        return cop[0, 0], wbc_dcm.dcm_at(cop[0], omega, rob.ref.fps, 0), cop[-1]

    def _planned_swing(self, rob: _Robot, d: mujoco.MjData, s: int, k: int, stance: list[bool],
                       xi: np.ndarray, omega: float, rot_pelvis: np.ndarray,
                       plan: tuple[np.ndarray, np.ndarray, np.ndarray],
                       v_des: np.ndarray) -> np.ndarray:
        """(3,) m, swing-foot target (``planner``): horizontally a path from where the foot
        lifted off to the planned foothold (the reference's, widened to ``min_step_width``, moved
        by the stance foot's offset less the fraction ``offset_decay`` and by the DCM error
        predicted at touchdown), vertically the reference's swing height brought down onto the
        floor at the scheduled touchdown. Writes the path's velocity into ``v_des`` (3,) m/s."""
        g1, cfg, kin = self.g1, self.config, rob.kin
        n = kin.contact.shape[0]
        ahead = min(k + int(round(cfg.swing_lead * rob.ref.fps)), n - 1)
        p_des = kin.foot_pos[k, s].copy()
        p_des[2] = kin.foot_pos[ahead, s, 2] - kin.floor[ahead]
        v_des[2] = kin.foot_vel[ahead, s, 2]
        o = 1 - s
        if not stance[o]:
            return p_des
        td = int(kin.touchdown[k, s])
        pivot = self._sole_centre(o)
        t_rem = min(td - k, cfg.max_step_time * rob.ref.fps) / rob.ref.fps
        xi_td = wbc_dcm.predicted_dcm(xi, pivot, omega, t_rem)
        xi_plan = wbc_dcm.dcm_at(plan[2], omega, rob.ref.fps, td - k)
        lat = rot_pelvis[:2, 1] / max(math.hypot(rot_pelvis[0, 1], rot_pelvis[1, 1]), 1e-6)
        side = 1.0 if s == 0 else -1.0
        j = min(int(kin.upcoming[k, s]), len(kin.footholds[s]) - 1)
        foothold = (kin.footholds[s][j] + (1.0 - cfg.offset_decay) * rob.offset[o]
                    + wbc_footsteps.step_correction(xi_td, xi_plan, cfg.step_gain_dcm,
                                                    cfg.max_step_correction))
        if (np.abs(cfg.step_gain_dcm * (xi_td - xi_plan)) > cfg.max_step_correction).any():
            # The correction saturated: the foot still lands where the DCM can go on over it.
            fwd = rot_pelvis[:2, 0] / max(math.hypot(rot_pelvis[0, 0], rot_pelvis[1, 0]), 1e-6)
            foothold = wbc_footsteps.capturable(foothold, xi_td, fwd, lat, side,
                                                cfg.capture_lead, cfg.capture_lead_lateral)
        foothold = wbc_footsteps.keep_clear(foothold, pivot, lat, side, cfg.min_step_width,
                                            cfg.max_reach)
        rob.offset[s] = foothold - kin.footholds[s][j]
        span = max(td - rob.lift_frame[s], 1)
        td_k = min(td, n - 1)
        # The foot body goes where it puts the planned sole centre (sole-to-body offset of the
        # reference's foot at touchdown).
        target = foothold + kin.foot_pos[td_k, s, :2] - kin.sole_centre[td_k, s]
        progress = (k - rob.lift_frame[s]) / span
        p_des[:2], v_des[:2] = wbc_footsteps.swing_path(
            rob.lift_pos[s], target, progress, span / rob.ref.fps, cfg.swing_arrive)
        # The reference's foot is still above the floor where the schedule lands it: bring the
        # height profile down so that the sole reaches the floor at the scheduled touchdown.
        if cfg.swing_land < 1.0:
            # Own height profile: on the floor at swing_land of the swing, then below it.
            lo, hi = rob.lift_frame[s], min(td, n - 1)
            peak = min(max(float((kin.sole_min[lo:hi + 1, s] - kin.floor[lo:hi + 1]).max()),
                           cfg.swing_height_min), cfg.swing_height_max)
            z, vz = wbc_footsteps.swing_height(progress, span / rob.ref.fps, peak, cfg.swing_land,
                                               cfg.landing_depth)
            p_des[2] = kin.floor[k] + self._flat_height[s] + z
            v_des[2] = vz
        else:
            above = kin.foot_pos[td_k, s, 2] - kin.floor[td_k] - self._flat_height[s]
            p_des[2] -= wbc_footsteps.smoothstep(progress) * max(above, 0.0)
        p_des[:2] = wbc_footsteps.keep_clear(p_des[:2], d.xpos[g1.foot_ids[o], :2], lat, side,
                                             cfg.min_step_width, cfg.max_reach)
        return p_des

    def _touching(self, world: np.ndarray) -> list[bool]:
        """Per foot: its lowest sole corner (of ``world`` (2, 9, 3), this tick's foot points) is
        within ``touch_margin`` of the floor. (Kinematic, as on the robot, which senses no
        contact: the floor is the plane z = 0 of the model.)"""
        z = world[:, :4, 2].tolist()
        margin = self.config.touch_margin
        return [min(z[0]) < margin, min(z[1]) < margin]
