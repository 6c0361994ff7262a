"""The embedded procedural text-to-motion backend (no weights).

A caption becomes a plan of motion primitives (``text_plan``), the plan a timeline of body
channels with per-sample variation (``motions``), and the channels HumanML3D joints by
kinematics (``body``).
"""

from __future__ import annotations

import dataclasses
import re
import zlib

import numpy as np

from s3 import humanml3d as hm
from s3.humanml3d import MotionClip

from s3.generation.base import GenerationError, GeneratorBackend
from s3.generation.procedural import motions as mo
from s3.generation.procedural.body import Pose, forward_kinematics
from s3.generation.procedural.text_plan import Action, plan_text

MIN_SECONDS, MAX_SECONDS = 2.0, 10.0
_DIRECTIONS = {"forward": 0.0, "backward": np.pi, "left": np.pi / 2, "right": -np.pi / 2,
               "diag_left": np.pi / 4, "diag_right": -np.pi / 4}
_GESTURE_COUNTS = {"wave": (2, 4), "clap": (3, 6), "punch": (3, 5), "throw": (1, 1),
                   "golf": (1, 1), "drum": (5, 8), "stretch": (1, 1), "raise": (1, 1),
                   "reach_up": (1, 1), "hand_to": (1, 1), "arm_circles": (3, 4), "flap": (3, 5),
                   "shake": (4, 6), "pour": (1, 1), "look_around": (2, 3)}


class ProceduralBackend(GeneratorBackend):
    """Procedural text-to-motion: deterministic in (prompt, seed), varied across seeds."""

    name = "procedural"

    def generate(self, prompt: str, seed: int) -> MotionClip:
        if not prompt or not prompt.strip():
            raise GenerationError("the prompt is empty")
        plan = plan_text(prompt)
        tempo_scale = 1.0
        for _ in range(3):
            rng = np.random.default_rng([zlib.crc32(prompt.encode()), int(seed) & 0xFFFFFFFF])
            pose, notes = _realize(plan, rng, tempo_scale)
            seconds = pose.root.shape[0] / hm.FPS
            if seconds <= MAX_SECONDS:
                break
            tempo_scale *= min(1.6, seconds / MAX_SECONDS * 1.02)
        if pose.root.shape[0] > MAX_SECONDS * hm.FPS:
            keep = int(MAX_SECONDS * hm.FPS)
            pose = mo.concat([_slice(pose, 0, keep)])
            notes.append(f"cut to {MAX_SECONDS:.0f} s")
        joints = hm.normalize(forward_kinematics(pose))
        return MotionClip(joints=joints, fps=hm.FPS, generator=self.name, seed=int(seed),
                          note="; ".join(notes), ballistic=pose.ballistic.copy())


def _slice(pose: Pose, a: int, b: int) -> Pose:
    return Pose(**{f: getattr(pose, f)[a:b] for f in Pose.__dataclass_fields__})


def _side(action: Action, rng: np.random.Generator) -> int:
    return action.side if action.side is not None else int(rng.integers(0, 2))


def _count(action: Action, rng: np.random.Generator, lo: int, hi: int) -> int:
    if action.count is not None:
        return max(1, min(action.count, 10))
    if action.several:
        return int(rng.integers(3, 6))
    return int(rng.integers(lo, hi + 1))


def _turn_angle(action: Action, rng: np.random.Generator, default: float = 0.0) -> float:
    if action.turn in ("left", "counterclockwise"):
        return np.radians(rng.uniform(75, 105))
    if action.turn in ("right", "clockwise"):
        return -np.radians(rng.uniform(75, 105))
    if action.turn == "around":
        return float(rng.choice([-1, 1])) * np.radians(rng.uniform(160, 200))
    return default


def _body_segment(action: Action, state: mo.State, rng: np.random.Generator, tempo: float
                  ) -> tuple[mo.Segment, str]:
    """The whole-body segment of ``action`` and a short description of what was sampled."""
    p = action.primitive
    if p in ("walk", "step", "sidestep", "circle", "march", "stairs", "jog", "run", "skip"):
        gait = mo.GAITS[{"step": "walk", "sidestep": "stroll", "circle": "walk", "stairs": "march"}.get(p, p)]
        direction = action.direction
        if p == "sidestep" and direction in ("forward", "left_or_right"):
            direction = "left" if rng.random() < 0.5 else "right"
        if direction == "left_or_right":
            direction = "left" if rng.random() < 0.5 else "right"
        length = {"walk": (0.25, 0.38), "step": (0.2, 0.35), "sidestep": (0.18, 0.28),
                  "circle": (0.22, 0.32), "march": (0.0, 0.0), "stairs": (0.0, 0.0),
                  "jog": (0.45, 0.65), "run": (0.65, 0.9), "skip": (0.35, 0.5)}[p]
        step_length = rng.uniform(*length) if length[1] > 0 else 0.0
        if direction == "backward":
            step_length *= 0.7
        if direction == "in_place":
            step_length, direction = 0.0, "forward"
        default_steps = {"step": (2, 4), "sidestep": (3, 6), "circle": (12, 16), "run": (6, 10),
                         "jog": (6, 10), "march": (6, 9), "stairs": (6, 9), "skip": (5, 8)}.get(p, (4, 8))
        steps = action.steps or (_count(action, rng, 2, 4) * 2 if action.count and p == "sidestep"
                                 else int(rng.integers(default_steps[0], default_steps[1] + 1)))
        turn = _turn_angle(action, rng)
        if p == "circle":
            sign = -1.0 if action.turn in ("right", "clockwise") else (
                1.0 if action.turn in ("left", "counterclockwise") else float(rng.choice([-1, 1])))
            turn = sign * 2 * np.pi * rng.uniform(0.9, 1.0)
        seg = mo.locomotion(state, rng, gait, steps=steps, step_length=step_length,
                            direction=_DIRECTIONS.get(direction, 0.0), turn=turn, tempo=tempo)
        return seg, f"{p} {steps} steps of {step_length:.2f} m {direction}" + (
            f", turning {np.degrees(turn):+.0f} deg" if turn else "")
    if p in ("turn", "spin"):
        angle = _turn_angle(action, rng, default=float(rng.choice([-1, 1])) * np.radians(rng.uniform(75, 105)))
        if p == "spin":
            sign = np.sign(angle) if action.turn else float(rng.choice([-1, 1]))
            angle = sign * 2 * np.pi
        steps = int(np.ceil(abs(angle) / np.radians(50))) + 1
        seg = mo.locomotion(state, rng, mo.GAITS["walk"], steps=steps, step_length=0.0,
                            turn=angle, tempo=tempo * (1.3 if p == "spin" else 1.0))
        return seg, f"{p} {np.degrees(angle):+.0f} deg in {steps} steps"
    if p in ("jump", "hop", "jumping_jacks"):
        count = _count(action, rng, *({"jump": (1, 2), "hop": (2, 4), "jumping_jacks": (2, 4)}[p]))
        height = rng.uniform(0.1, 0.3) if p == "jump" else rng.uniform(0.06, 0.12)
        distance, direction = 0.0, 0.0
        if p != "jumping_jacks" and action.direction != "in_place" and re.search(
                r"\b(forward|ahead|front|across|over|far|long)\b", action.clause):
            distance = rng.uniform(0.25, 0.6) if p == "jump" else rng.uniform(0.1, 0.2)
        if action.direction == "left_or_right":
            action = dataclasses.replace(action, direction=str(rng.choice(["left", "right"])))
        if action.direction in ("left", "right", "backward"):
            distance = rng.uniform(0.2, 0.4) if p == "jump" else 0.12
            direction = _DIRECTIONS[action.direction]
        one_foot = _side(action, rng) if p == "hop" else None
        jumps = 2 * count if p == "jumping_jacks" else count  # a jack is out and back in
        seg = mo.jump(state, rng, count=jumps, height=height, distance=distance,
                      direction=direction, spread=0.22 if p == "jumping_jacks" else 0.0,
                      arms_up=p == "jumping_jacks", tempo=tempo, one_foot=one_foot)
        return seg, f"{p} x{count}, {height:.2f} m high, {distance:.2f} m"
    if p == "bounce":
        count = _count(action, rng, 3, 5)
        return mo.posture(state, rng, "bounce", depth=rng.uniform(0.04, 0.08), hold=0.0,
                          tempo=tempo * 2.5, count=count), f"bounce x{count}"
    if p == "kick":
        side, count = _side(action, rng), _count(action, rng, 1, 2)
        height = rng.uniform(0.35, 0.75)
        return (mo.kick(state, rng, side=side, count=count, height=height, tempo=tempo),
                f"kick x{count} with the {'left' if side == 0 else 'right'} leg to {height:.2f} m")
    if p == "balance":
        side = _side(action, rng)
        hold = rng.uniform(1.5, 3.5)
        return (mo.balance(state, rng, side=side, hold=hold, tempo=tempo,
                           knee_up=rng.uniform(0.15, 0.35)),
                f"balance on the {'left' if side == 0 else 'right'} leg for {hold:.1f} s")
    if p in ("squat", "crouch", "sit", "kneel", "lunge", "bend", "pick_up"):
        depth = {"squat": (0.2, 0.45), "crouch": (0.25, 0.35), "sit": (0.35, 0.45),
                 "kneel": (0.28, 0.36), "lunge": (0.15, 0.3), "bend": (0.03, 0.08),
                 "pick_up": (0.25, 0.35)}[p]
        hold = {"squat": (0.2, 1.0), "crouch": (1.0, 2.0), "sit": (1.0, 2.5), "kneel": (1.5, 2.5),
                "lunge": (0.4, 1.0), "bend": (0.4, 1.0), "pick_up": (0.3, 0.8)}[p]
        d, h = rng.uniform(*depth), rng.uniform(*hold)
        count = _count(action, rng, 1, 1)
        side = _side(action, rng)
        seg = mo.posture(state, rng, p, depth=d, hold=h, tempo=tempo, side=side, count=count)
        return seg, f"{p} x{count} to {d:.2f} m lower, holding {h:.1f} s"
    if p == "dance":
        seg = mo.locomotion(state, rng, mo.GAITS["stroll"], steps=int(rng.integers(6, 10)),
                            step_length=rng.uniform(0.0, 0.12),
                            direction=float(rng.choice([np.pi / 2, -np.pi / 2])),
                            turn=float(rng.uniform(-1.0, 1.0)), tempo=tempo * 1.2)
        n = seg.pose.root.shape[0]
        t = np.arange(n) / hm.FPS
        seg.pose.spine_roll += np.radians(10) * np.sin(2 * np.pi * 0.9 * t) * mo.envelope(n, 10)
        kind = str(rng.choice(["arm_circles", "flap", "raise", "wave"]))
        amplitude = rng.uniform(0.8, 1.2)
        for count in (4, 3, 2, 1):  # as many repetitions as fit in the steps
            g = mo.gesture(kind, rng, side=None, count=count, tempo=tempo, amplitude=amplitude)
            if g.weight.shape[0] <= n:
                mo.apply_gesture(seg.pose, g, 0)
                break
        return seg, f"dance with {kind}"
    if p == "stop":
        return mo.idle(state, rng.uniform(0.8, 1.3), rng), "stop"
    seconds = float(action.count or rng.uniform(2.0, 3.0)) if p == "idle" else 2.0
    return mo.idle(state, min(seconds, 6.0), rng), f"stand {seconds:.1f} s"


def _gesture(action: Action, rng: np.random.Generator, tempo: float) -> tuple[mo.Gesture, str]:
    lo, hi = _GESTURE_COUNTS[action.primitive]
    count = _count(action, rng, lo, hi)
    side: int | None
    if action.both or action.primitive in ("clap", "golf", "drum", "flap", "look_around", "punch"):
        side = None
    elif action.side is not None:
        side = action.side
    elif action.primitive in ("raise", "stretch", "reach_up", "arm_circles") and rng.random() < 0.6:
        side = None
    else:
        side = int(rng.integers(0, 2))
    g = mo.gesture(action.primitive, rng, side=side, count=count, tempo=tempo,
                   amplitude=rng.uniform(0.85, 1.15), target=action.target)
    who = "both arms" if side is None else ("left arm" if side == 0 else "right arm")
    extra = f" to the {action.target}" if action.target else ""
    return g, f"{action.primitive}{extra} x{count} ({who})"


def _realize(plan, rng: np.random.Generator, tempo_scale: float) -> tuple[Pose, list[str]]:
    state = mo.State.initial()
    poses: list[Pose] = []
    notes: list[str] = []
    descriptions: list[str] = []
    steps = _merge_sit_stand(plan.steps)
    for step in steps:
        for a in step:
            if a.matched_by.startswith("similar:"):
                notes.append(f"unknown '{a.matched_by[8:]}' -> nearest primitive '{a.primitive}'")
            elif a.matched_by == "default":
                notes.append(f"no known action in '{a.clause}' -> idle standing")
        body = [a for a in step if not a.is_gesture]
        gestures = [a for a in step if a.is_gesture]
        tempo = np.clip((body[0].speed if body else gestures[0].speed) * rng.uniform(0.85, 1.15)
                        * tempo_scale, 0.4, 2.2)
        made = [_gesture(a, rng, tempo) for a in gestures]
        if body:
            seg, desc = _body_segment(body[0], state, rng, tempo)
        else:
            length = max(g.weight.shape[0] for g, _ in made) / hm.FPS
            seg, desc = mo.idle(state, length, rng), ""
        longest = max((g.weight.shape[0] for g, _ in made), default=0)
        if longest > seg.pose.root.shape[0]:  # the legs wait for the arms to finish
            rest = mo.idle(seg.end, (longest - seg.pose.root.shape[0] + 1) / hm.FPS, rng)
            seg = mo.Segment(mo.concat([seg.pose, rest.pose]), np.concatenate(
                [seg.planted, rest.planted]), rest.end)
        n = seg.pose.root.shape[0]
        for g, gdesc in made:
            length = g.weight.shape[0]
            start = 0
            # Repeat a gesture that is shorter than the legs' segment, whole repetitions only,
            # so the arms are back at rest when the segment ends.
            while start + length <= n:
                mo.apply_gesture(seg.pose, g, start)
                start += length
            desc = f"{desc} + {gdesc}" if desc else gdesc
        descriptions.append(desc)
        poses.append(seg.pose)
        state = seg.end
    pose = mo.concat(poses)
    mo.smooth_angles(pose)
    seconds = pose.root.shape[0] / hm.FPS
    if seconds < MIN_SECONDS:
        pose = mo.concat([pose, mo.idle(state, MIN_SECONDS - seconds + 0.05, rng).pose])
    notes.insert(0, "plan: " + " | ".join(descriptions))
    return pose, notes


def _merge_sit_stand(steps: list[list[Action]]) -> list[list[Action]]:
    """'sits down then stands up' is one sit (down, hold, up), not two."""
    out: list[list[Action]] = []
    for step in steps:
        if (out and len(step) == 1 and step[0].primitive == "sit" and step[0].rising
                and any(a.primitive in ("sit", "kneel", "crouch", "squat") for a in out[-1])):
            continue
        out.append(step)
    return out
