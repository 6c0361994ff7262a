"""Amazon FAR's holosoma G1 29-DoF ONNX policies: loading a file and the facts its metadata and
the holosoma-inference wheel's configuration give (joint order, gains, default pose, scales).

Facts used (holosoma-inference 0.1.3):

- every file's metadata: ``dof_names`` (the policy's joint order; for the G1 files it is MuJoCo
  order, but it is mapped by name, never assumed), ``kp`` and ``kd`` (N m/rad, N m s/rad, in
  that order: the PD gains the policy was trained with, kp = armature (2 pi 10 Hz)^2);
  ``command_ranges`` on the locomotion files; ``experiment_config`` (the training
  configuration) on the PPO tracker only.
- default pose: the wheel's G1 ``default_dof_angles``, which equal ``g1_spec.DEFAULT_STANCE``;
  checked against ``experiment_config`` where the file carries one.
- action: ``q_target = default + scale * action``. Locomotion: scale 0.25 (the wheel's task
  ``policy_action_scale``). Tracker: per joint 0.25 effort / kp (``action_scales_by_effort_limit
  _over_p_gain``), with the training efforts below.
- rates: policy 50 Hz (the wheel's ``rl_rate``); the PPO tracker's training config says 200 Hz
  physics with decimation 4, i.e. 50 Hz, as S3 runs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from s3 import g1_spec
from s3.assets import holosoma_policy_path

from s3.policies.base import PolicyError

LOCO_FILES = {"fastsac": "loco/g1_29dof/fastsac_g1_29dof.onnx",
              "ppo": "loco/g1_29dof/ppo_g1_29dof.onnx"}
"""Velocity-command locomotion policies, by training algorithm."""
TRACKER_FILES = {"fastsac": "wbt/fastsac_g1_29dof_dancing.onnx",
                 "ppo": "wbt/ppo_g1_29dof_dancing.onnx"}
"""Whole-body trackers with an embedded dance, by training algorithm."""

DEFAULT_ANGLES = g1_spec.DEFAULT_STANCE
"""(29,) rad, MuJoCo order: holosoma's G1 default pose (identical to S3's stance)."""
TRAINING_EFFORT = np.array([88.0, 139.0, 88.0, 139.0, 50.0, 50.0] * 2 + [88.0, 50.0, 50.0]
                           + [25.0] * 5 + [5.0] * 2 + [25.0] * 5 + [5.0] * 2)
"""(29,) N m, MuJoCo order: holosoma's G1 training effort limits (``dof_effort_limit_list``;
hip pitch 88, hip roll 139, as mjlab's actuators). They set the tracker's action scale."""
LOCO_ACTION_SCALE = 0.25
"""rad per unit action of the locomotion policies."""
ACTION_CLIP = 100.0
"""Raw actions are clipped to +-this (the wheel's and the training's ``action_clip_value``)."""
OBS_CLIP = 100.0
"""Observations are clipped to +-this (the training's ``clip_observations``)."""


@dataclass
class HolosomaFile:
    """One loaded ONNX policy.

    session: onnxruntime session.  path: the file.  metadata: its decoded metadata (JSON values).
    to_mujoco: (29,) int, ``mujoco_array = file_array[..., to_mujoco]``.
    to_file: (29,) int, ``file_array = mujoco_array[..., to_file]``.
    kp, kd: (29,) N m/rad, N m s/rad, MuJoCo order (from the metadata).
    """

    session: object
    path: Path
    metadata: dict
    to_mujoco: np.ndarray
    to_file: np.ndarray
    kp: np.ndarray
    kd: np.ndarray

    def input_names(self) -> list[str]:
        return [i.name for i in self.session.get_inputs()]

    def output_names(self) -> list[str]:
        return [o.name for o in self.session.get_outputs()]


def joint_maps(file_names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(to_mujoco, to_file) index arrays between a file's joint order and MuJoCo order; raises
    PolicyError naming the joints when the names are not exactly the G1's 29."""
    if sorted(file_names) != sorted(g1_spec.JOINT_NAMES) or len(file_names) != g1_spec.NUM_JOINTS:
        missing = sorted(set(g1_spec.JOINT_NAMES) - set(file_names))
        extra = sorted(set(file_names) - set(g1_spec.JOINT_NAMES))
        raise PolicyError(f"the policy's dof_names are not the G1's 29 joints "
                          f"(missing {missing}, unknown {extra})")
    to_mujoco = np.array([file_names.index(n) for n in g1_spec.JOINT_NAMES], dtype=np.int64)
    to_file = np.array([g1_spec.JOINT_NAMES.index(n) for n in file_names], dtype=np.int64)
    return to_mujoco, to_file


def decode_metadata(raw: dict[str, str]) -> dict:
    """ONNX custom metadata (JSON strings) as Python values; undecodable values stay strings."""
    out = {}
    for key, value in raw.items():
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def load_holosoma_file(relative: str, inputs: tuple[str, ...], threads: int = 1) -> HolosomaFile:
    """Load one of the cached holosoma files (``relative`` as in ``LOCO_FILES``); ``inputs``
    are the input names the caller feeds. Raises SetupError when the cache lacks it (naming
    ``./s3 setup``) and PolicyError when its I/O or metadata are not what S3 expects."""
    import onnxruntime as ort
    path = holosoma_policy_path(relative)
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    names = tuple(i.name for i in session.get_inputs())
    if names != inputs:
        raise PolicyError(f"{path.name} has inputs {names}, expected {inputs}")
    metadata = decode_metadata(dict(session.get_modelmeta().custom_metadata_map))
    for key in ("dof_names", "kp", "kd"):
        if key not in metadata:
            raise PolicyError(f"{path.name} has no {key!r} in its metadata")
    to_mujoco, to_file = joint_maps(list(metadata["dof_names"]))
    kp = np.asarray(metadata["kp"], dtype=float)
    kd = np.asarray(metadata["kd"], dtype=float)
    if kp.shape != (29,) or kd.shape != (29,) or (kp <= 0).any() or (kd < 0).any():
        raise PolicyError(f"{path.name}: kp/kd metadata must be 29 gains, kp > 0, kd >= 0")
    _check_default_angles(metadata, path)
    return HolosomaFile(session=session, path=path, metadata=metadata, to_mujoco=to_mujoco,
                        to_file=to_file, kp=kp[to_mujoco], kd=kd[to_mujoco])


def _check_default_angles(metadata: dict, path: Path) -> None:
    """A file whose training configuration names another default pose is refused: the
    observation subtracts the default and the action adds it."""
    config = metadata.get("experiment_config")
    if not isinstance(config, dict):
        return
    angles = config.get("robot", {}).get("init_state", {}).get("default_joint_angles")
    if not angles:
        return
    trained = np.array([angles[n] for n in g1_spec.JOINT_NAMES])
    if np.abs(trained - DEFAULT_ANGLES).max() > 1e-6:
        raise PolicyError(f"{path.name} was trained around another default pose than "
                          "holosoma's G1 default_dof_angles")


def tracker_action_scale(kp_mujoco: np.ndarray) -> np.ndarray:
    """(29,) rad per unit action of a tracker: 0.25 effort / kp, MuJoCo order."""
    return 0.25 * TRAINING_EFFORT / kp_mujoco
