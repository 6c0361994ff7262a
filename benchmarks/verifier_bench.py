"""Benchmark of the rollout verifier: CPU per 5 s candidate (blends included), batched or not.

Run: ./s3 bench verifier
Prints, for 5 s references with their 3 s + 2 s stance blends (10 s simulated, 2000 physics
steps at 200 Hz, 500 policy ticks at 50 Hz): physics alone (PD to a fixed pose, no policy), the
'pd' policy one at a time and 8 in lockstep, and the wall time for 8 candidates. SONIC's network
cost per tick is printed by ./s3 bench sonic; here full SONIC rollouts with full-size random
networks (the real layer widths; a random policy falls, so rollouts are held to full length).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from s3 import g1_spec
from s3.elastic_band import ElasticBand
from s3.g1_model import load_g1
from s3.pd_control import PDCommand, pd_torque
from s3.robot_reference import RobotReference

from s3.policies.pd import PDPolicy
from s3.rollout import rollout_batch


def still_reference(seconds: float = 5.0) -> RobotReference:
    n = int(seconds * 50)
    q = np.tile(g1_spec.DEFAULT_STANCE, (n, 1))
    return RobotReference(joint_pos=q, joint_vel=np.zeros_like(q),
                          base_pos=np.tile([0.0, 0.0, 0.757], (n, 1)),
                          base_quat=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), retargeter="bench")


def main() -> None:
    g1 = load_g1()
    # Physics alone: 2000 steps of explicit PD on the band (it stays up, so nothing stops early).
    data = g1.make_data()
    band = ElasticBand(g1.pelvis_id, anchor=np.array([0, 0, g1.nominal_pelvis_height]))
    cmd = PDCommand(q_target=g1_spec.DEFAULT_STANCE.copy())
    t0 = time.process_time()
    for _ in range(2000):
        data.ctrl[g1.actuator_ids] = pd_torque(cmd, data.qpos[g1.qpos_adr], data.qvel[g1.dof_adr])
        band.apply(g1.model, data)
        mujoco.mj_step(g1.model, data)
    physics = time.process_time() - t0
    print(f"physics alone: {physics:.3f} s CPU per 10 s simulated (2000 steps, "
          f"{physics / 2000 * 1e6:.0f} us per step)")
    refs = [still_reference() for _ in range(8)]
    # 'pd' falls during the blend-in and stops early; hold the robots up to time full rollouts.
    t0 = time.process_time()
    rollout_batch(g1, PDPolicy(), refs[:1], stop_after_fall=False)
    one = time.process_time() - t0
    t0, w0 = time.process_time(), time.perf_counter()
    rollout_batch(g1, PDPolicy(), refs, stop_after_fall=False)
    eight, wall = time.process_time() - t0, time.perf_counter() - w0
    print(f"'pd' rollout, full 10 s: {one:.3f} s CPU one at a time; {eight / 8:.3f} s CPU per "
          f"candidate with 8 in lockstep; wall for 8 candidates {wall:.2f} s (one process)")
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "s3_verifier" / "test"))
    import sonic_models
    from s3.policies.sonic import SonicPolicy
    with tempfile.TemporaryDirectory() as folder:
        sonic_models.write_random(folder, small=False, dynamic_batch=False)
        for rebatch, prune, label in ((False, False, "batch 1 as released, looped"),
                                      (False, True, "batch 1 as released, looped"),
                                      (True, False, "batch 1 release given a batch axis"),
                                      (True, True, "batch 1 release given a batch axis")):
            policy = SonicPolicy(folder, threads=1, prune_encoder=prune,
                                 batch_fixed_models=rebatch)
            t0 = time.process_time()
            rollout_batch(g1, policy, refs[:1], stop_after_fall=False)
            one = time.process_time() - t0
            t0, w0 = time.process_time(), time.perf_counter()
            rollout_batch(g1, policy, refs, stop_after_fall=False)
            eight, wall = time.process_time() - t0, time.perf_counter() - w0
            print(f"'sonic' full-size random nets, {label}, encoder "
                  f"{'pruned' if prune else 'full'}: {one:.2f} s CPU per candidate one at a "
                  f"time; {eight / 8:.2f} s CPU per candidate 8 in lockstep; wall for 8 "
                  f"{wall:.2f} s (one process)")


if __name__ == "__main__":
    main()
