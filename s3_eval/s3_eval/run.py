"""The evaluation runner: every prompt x N samples x retargeters, generated, retargeted and
rolled out once, cached per sample, parallel over cores.

A *unit* of work is one prompt of one source: its N samples are generated together (batched
backends sample them as one batch), each is retargeted by every retargeter, and the N x R
references are rolled out in lockstep (bit-identical to one at a time: the verifier's
lockstep test), so rows do not depend on the number of workers. Each row is saved to the
per-sample cache (``s3_eval.table``) as its unit finishes; a unit whose rows are all cached is
not recomputed, so an interrupted run resumes where it stopped.

The stages run as the graph runs them: the candidate and reference bounds of ``s3.bounds``
(the retargeter's and verifier's checks), ``s3.retarget`` for the references, the risk
features of ``s3.risk_features`` from the clip and its reference, ``s3.rollout``
under the verifier's default policy. With ``graph=True`` the rollouts go to the verifier pool
of a running graph instead (``s3_eval.graph_pool``).

Sources: ``generated`` (the generator backend, seeds ``base_seed + i`` for sample i, as the
generator node numbers a request's candidates) and, with ``motions``, ``real``: the prompt's
captured motion (``Prompt.motion``: a HumanML3D id or file stem in the folder) through the
``file`` backend, trimmed to the caption's span, as the control. A recording is one motion,
so a real prompt has one sample (sample 0), whose seed names the motion (``motion_seed``: two
motions with one caption, common in HumanML3D, are two cache keys).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from s3 import bounds
from s3 import humanml3d as hm
from s3.criteria import GATE_NAMES
from s3.errors import S3Error
from s3.humanml3d import MotionClip
from s3.risk_features import risk_features
from s3.robot_reference import RobotReference

from s3_eval.captions import Prompt
from s3_eval.table import (RISK_FIELDS, CachedSample, CacheKey, SampleRow, cache_path,
                           load_cached, nan_row_values, save_sample)

DEFAULT_RETARGETERS = ("direction", "position")
"""The graph's retargeters (``s3.graph``)."""
DEFAULT_POLICY = "wbc"
"""The verifier's default policy (its ``policy`` parameter)."""
DEFAULT_GENERATOR = "procedural"
"""The graph's generator backend (``s3.graph``); momask when its files are given."""
MOTION_SUFFIXES = (".npy", ".bvh")


@dataclass(frozen=True)
class RunConfig:
    """What an evaluation run does. ``generator_options``: keyword arguments of the backend
    (momask: checkpoints, clip, device). ``sonic_model_dir``: for ``policy="sonic"``."""

    n: int = 8
    retargeters: tuple[str, ...] = DEFAULT_RETARGETERS
    policy: str = DEFAULT_POLICY
    generator: str = DEFAULT_GENERATOR
    generator_options: dict = field(default_factory=dict)
    motions: str = ""
    base_seed: int = 0
    sonic_model_dir: str = ""
    graph: bool = False


@dataclass(frozen=True)
class Unit:
    """One prompt of one source: ``seeds[i]`` is sample i's seed."""

    prompt: Prompt
    source: str
    seeds: tuple[int, ...]
    motion_file: str = ""


def check_config(config: RunConfig) -> None:
    """Raise S3Error naming what is wrong with ``config`` (before any work starts)."""
    from s3.policies.registry import POLICIES
    from s3.generation import BACKENDS
    from s3.retarget.registry import RETARGETERS
    if config.n < 1:
        raise S3Error(f"--n is {config.n}; at least 1 sample per prompt is needed")
    if not config.retargeters:
        raise S3Error("no retargeter given; known: " + ", ".join(RETARGETERS))
    unknown = [r for r in config.retargeters if r not in RETARGETERS]
    if unknown:
        raise S3Error(f"unknown retargeters {unknown}; known: {', '.join(RETARGETERS)}")
    if len(set(config.retargeters)) != len(config.retargeters):
        raise S3Error(f"retargeters {list(config.retargeters)} name one twice")
    if config.policy not in POLICIES:
        raise S3Error(f"unknown policy {config.policy!r}; known: {', '.join(POLICIES)}")
    if config.generator not in BACKENDS or config.generator == "file":
        raise S3Error(f"generator {config.generator!r}: expected one of "
                      f"{', '.join(b for b in BACKENDS if b != 'file')} (real motions go "
                      "through the file backend with --motions)")
    if config.motions and not Path(config.motions).is_dir():
        raise S3Error(f"--motions {config.motions}: not a folder")


def motion_file(folder: str | Path, name: str) -> str:
    """The file of motion ``name`` in ``folder`` (``name``, ``name.npy`` or ``name.bvh``), or ''."""
    if not name:
        return ""
    folder = Path(folder)
    for candidate in (folder / name, *(folder / f"{name}{s}" for s in MOTION_SUFFIXES)):
        if candidate.is_file() and candidate.suffix in MOTION_SUFFIXES:
            return str(candidate)
    return ""


def motion_seed(name: str) -> int:
    """The seed field of a real motion's row: a stable number of its name (>= 0, int64)."""
    return int(hashlib.sha256(name.encode()).hexdigest()[:15], 16)


def plan_units(prompts: Sequence[Prompt], config: RunConfig) -> list[Unit]:
    """The generated unit of every prompt, then the real unit of every prompt with a motion."""
    seeds = tuple(config.base_seed + i for i in range(config.n))
    units = [Unit(p, "generated", seeds) for p in prompts]
    if config.motions:
        for p in prompts:
            path = motion_file(config.motions, p.motion)
            if path:
                units.append(Unit(p, "real", (motion_seed(p.motion),), motion_file=path))
    return units


def unit_keys(unit: Unit, config: RunConfig) -> list[CacheKey]:
    return [CacheKey(unit.prompt.caption, unit.source, seed, r, config.policy)
            for seed in unit.seeds for r in config.retargeters]


def is_cached(unit: Unit, config: RunConfig, cache_dir: Path) -> bool:
    return all(cache_path(cache_dir, k).is_file() for k in unit_keys(unit, config))


# -- the stages, in a worker ---------------------------------------------------------------------

class Stages:
    """The models of one process: robot, policy, retargeters, generator (loaded once)."""

    def __init__(self, config: RunConfig) -> None:
        from s3.g1_model import G1ModelConfig, load_g1
        from s3.retarget.registry import make_retargeter
        self.config = config
        self.g1 = load_g1(G1ModelConfig())
        self.retargeters = {name: make_retargeter(name, self.g1) for name in config.retargeters}
        self._policy = None
        self._generator = None
        self._file = None

    def policy(self):
        if self._policy is None:
            from s3.policies.registry import make_policy
            self._policy = make_policy(self.config.policy, self.config.sonic_model_dir,
                                       g1=self.g1)
        return self._policy

    def generator(self):
        if self._generator is None:
            from s3.generation import make_backend
            self._generator = make_backend(self.config.generator,
                                           **self.config.generator_options)
        return self._generator

    def file_backend(self):
        if self._file is None:
            from s3.generation import make_backend
            self._file = make_backend("file", roots=[self.config.motions])
        return self._file


def generate(stages: Stages, unit: Unit) -> list[MotionClip | str]:
    """One clip per seed of ``unit``, or the reason it could not be made."""
    if unit.source == "real":
        try:
            return [real_clip(stages.file_backend().generate(unit.motion_file, 0), unit.prompt)]
        except Exception as exc:  # noqa: BLE001 - S3Error, or a bug: this motion fails, not the run
            return [f"real motion {Path(unit.motion_file).name}: {exc}"]
    try:
        backend = stages.generator()
        clips = list(backend.generate_batch(unit.prompt.caption, list(unit.seeds)))
    except S3Error as exc:
        return [f"generation failed: {exc}"] * len(unit.seeds)
    except Exception as exc:  # noqa: BLE001 - a backend bug fails this prompt, not the run
        return [f"generation failed: error {exc!r}"] * len(unit.seeds)
    out: list[MotionClip | str] = []
    for clip in clips:
        try:
            bounds.check_candidate(clip.joints, clip.fps)
            hm.validate(clip.joints)
            out.append(clip)
        except (S3Error, ValueError) as exc:
            out.append(f"candidate refused: {exc}")
    return out


def real_clip(clip: MotionClip, prompt: Prompt) -> MotionClip:
    """The span of a real motion its caption describes (HumanML3D start/end), in the contract."""
    if prompt.end_s <= prompt.start_s or prompt.end_s <= 0.0:
        return clip
    first, last = int(round(prompt.start_s * clip.fps)), int(round(prompt.end_s * clip.fps))
    joints = clip.joints[first:last + 1]
    if joints.shape[0] < 2:
        raise S3Error(f"the caption's span {prompt.start_s}-{prompt.end_s} s holds no motion")
    return replace(clip, joints=hm.normalize(joints),
                   ballistic=clip.ballistic[first:last + 1] if clip.ballistic.size else clip.ballistic)


def qpos_of(base_pos: np.ndarray, base_quat: np.ndarray, joint_pos: np.ndarray) -> np.ndarray:
    """(T, 36): free joint (xyz m, quaternion wxyz) + 29 joints rad, MuJoCo order."""
    return np.concatenate([base_pos, base_quat, joint_pos], axis=1)


def as_sent(ref: RobotReference) -> RobotReference:
    """``ref`` as a RobotReference message carries it to a verifier (float32 arrays, s3_msgs):
    in-process rollouts then equal the graph's, and ``--graph`` gives the same rows."""
    def f32(a: np.ndarray) -> np.ndarray:
        return np.asarray(a, dtype=np.float32).astype(np.float64)
    return replace(ref, joint_pos=f32(ref.joint_pos), joint_vel=f32(ref.joint_vel),
                   base_pos=f32(ref.base_pos), base_quat=f32(ref.base_quat),
                   fps=float(np.float32(ref.fps)))


@dataclass
class Pending:
    """A (sample, retargeter) waiting for its rollout."""

    row: dict
    clip: MotionClip | None
    reference: RobotReference | None


RolloutFn = Callable[[list[RobotReference]], list]
"""References -> one RolloutResult-like per reference (``verdict``, ``timeline``,
``achieved_q``, ``achieved_base_pos``, ``achieved_base_quat``, optional ``error``), or raises."""


def local_rollouts(stages: Stages, refs: list[RobotReference]) -> list:
    from s3.rollout import rollout_batch
    return rollout_batch(stages.g1, stages.policy(), refs)


def run_unit(stages: Stages, unit: Unit) -> list[CachedSample]:
    """Every (sample, retargeter) row of ``unit``, with its arrays, rolled out here."""
    return finish_unit(prepare_unit(stages, unit), lambda refs: local_rollouts(stages, refs))


def prepare_unit(stages: Stages, unit: Unit) -> list[Pending]:
    """Generation, retargeting and risk features of every (sample, retargeter) of ``unit``."""
    config = stages.config
    p = unit.prompt
    clips = generate(stages, unit)
    pending: list[Pending] = []
    for sample, (seed, clip) in enumerate(zip(unit.seeds, clips)):
        for name in config.retargeters:
            row = dict(prompt_id=p.prompt_id, caption=p.caption, category=p.category,
                       excluded=p.excluded, low_pelvis=p.low_pelvis, source=unit.source,
                       sample=sample, seed=seed, retargeter=name, policy=config.policy,
                       error="", **nan_row_values())
            if isinstance(clip, str):
                pending.append(Pending({**row, "error": clip}, None, None))
                continue
            try:
                ref = stages.retargeters[name].retarget(clip)
                bounds.check_reference(ref.base_pos, ref.fps)
            except Exception as exc:  # noqa: BLE001 - S3Error or a bug: this row fails, not the run
                why = str(exc) if isinstance(exc, S3Error) else f"error {exc!r}"
                pending.append(Pending({**row, "error": f"retargeting failed: {why}"}, clip, None))
                continue
            feats = risk_features(clip.joints, ref).as_array()
            row.update(dict(zip(RISK_FIELDS, (float(v) for v in feats))))
            pending.append(Pending(row, clip, as_sent(ref)))
    return pending


def finish_unit(pending: list[Pending], rollouts: RolloutFn) -> list[CachedSample]:
    """The rows and arrays of a prepared unit, its references rolled out by ``rollouts``."""
    todo = [q for q in pending if q.reference is not None]
    results: list = []
    if todo:
        try:
            results = rollouts([q.reference for q in todo])
        except S3Error:
            raise  # the run cannot go on (policy unavailable, no graph): say why, stop
        except Exception as exc:  # noqa: BLE001 - a policy failure fails the unit's rows, not the run
            for q in todo:
                q.row["error"] = f"rollout failed: {exc!r}"
            todo = []
    by_id = {id(q): r for q, r in zip(todo, results)}
    out = []
    for q in pending:
        joints = q.clip.joints if q.clip is not None else np.zeros((0, 22, 3))
        ref_qpos = rollout_qpos = np.zeros((0, 36))
        result = by_id.get(id(q))
        if result is not None and getattr(result, "error", ""):
            q.row["error"] = f"rollout failed: {result.error}"
        elif result is not None:
            v = result.verdict
            q.row.update(gate=GATE_NAMES[v.gate], upright=bool(v.upright), tracked=bool(v.tracked),
                         tracked_strict=bool(v.tracked_strict),
                         gate_strict=GATE_NAMES[v.gate_strict], e=float(v.tracking_error),
                         min_pelvis_height=float(v.min_pelvis_height),
                         max_tilt=float(v.max_tilt), base_error_max=float(v.base_error_max))
            r = result.timeline.reference
            ref_qpos = qpos_of(r.base_pos, r.base_quat, r.joint_pos)
            rollout_qpos = qpos_of(result.achieved_base_pos, result.achieved_base_quat,
                                   result.achieved_q)
        fps = float(q.reference.fps) if q.reference is not None else float(hm.FPS)
        out.append(CachedSample(row=SampleRow(**q.row), joints_generated=joints,
                                qpos_reference=ref_qpos, qpos_rollout=rollout_qpos, fps=fps))
    return out


# -- the run --------------------------------------------------------------------------------------

_STAGES: Stages | None = None


def _worker_init(config: RunConfig) -> None:
    global _STAGES
    _STAGES = Stages(config)


def _worker_run(unit: Unit) -> list[CachedSample]:
    assert _STAGES is not None
    return run_unit(_STAGES, unit)


def _worker_prepare(unit: Unit) -> list[Pending]:
    assert _STAGES is not None
    return prepare_unit(_STAGES, unit)


def prepared(todo: list[Unit], config: RunConfig, workers: int) -> Iterator[list[Pending]]:
    """``prepare_unit`` of each unit of ``todo`` (as they finish), over ``workers`` processes."""
    return _over_workers(prepare_unit, _worker_prepare, todo, config, workers)


def _over_workers(job: Callable, worker_job: Callable, todo: list[Unit], config: RunConfig,
                  workers: int) -> Iterator:
    """``job(stages, unit)`` of each unit of ``todo`` here, or ``worker_job(unit)`` in
    ``workers`` processes; the results as they finish."""
    if workers == 1:
        stages = Stages(config)
        for unit in todo:
            yield job(stages, unit)
        return
    with _pool(config, min(workers, len(todo))) as pool:
        yield from pool.imap_unordered(worker_job, todo, chunksize=1)


def _pool(config: RunConfig, workers: int):
    # One thread per worker process: the processes are the parallelism.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    ctx = multiprocessing.get_context("spawn")
    return ctx.Pool(workers, initializer=_worker_init, initargs=(config,))


def write_manifest(out_dir: Path, config: RunConfig) -> None:
    """Refuse to mix runs whose samples differ beyond the cache key (generator, its files)."""
    path = out_dir / "run.json"
    mine = {"generator": config.generator,
            "generator_options": {k: str(v) for k, v in config.generator_options.items()},
            "motions": str(Path(config.motions).resolve()) if config.motions else ""}
    if path.is_file():
        theirs = json.loads(path.read_text())
        for name in ("generator", "generator_options"):
            if theirs.get(name) != mine[name]:
                raise S3Error(f"{out_dir} holds a run with {name} {theirs.get(name)!r}, this one "
                              f"has {mine[name]!r}: their cached samples differ; use another --out")
        if mine["motions"] and theirs.get("motions") not in ("", mine["motions"]):
            raise S3Error(f"{out_dir} holds a run with --motions {theirs['motions']}; "
                          "use another --out")
        mine["motions"] = mine["motions"] or theirs.get("motions", "")
    out_dir.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(mine, indent=1))


def run(prompts: Sequence[Prompt], config: RunConfig, out_dir: str | Path, workers: int = 1,
        progress: bool = True) -> list[SampleRow]:
    """Run (or resume) the evaluation; the rows of every unit, in prompt, source, sample,
    retargeter order."""
    check_config(config)
    if not prompts:
        raise S3Error("no prompts to evaluate")
    if workers < 1:
        raise S3Error(f"--workers is {workers}; at least 1 is needed")
    out_dir = Path(out_dir)
    cache_dir = out_dir / "cache"
    write_manifest(out_dir, config)
    units = plan_units(prompts, config)
    todo, planned = [], set()
    for unit in units:  # prompts sharing a caption share its generated samples
        keys = tuple(unit_keys(unit, config))
        if keys not in planned and not is_cached(unit, config, cache_dir):
            todo.append(unit)
        planned.add(keys)
    from tqdm import tqdm
    bar = tqdm(total=sum(len(u.seeds) for u in todo) * len(config.retargeters),
               unit="rollout", desc="s3 eval", disable=not progress or not todo, smoothing=0.05)
    try:
        for samples in _computed(todo, config, workers):
            for s in samples:
                save_sample(cache_dir, s)
            bar.update(len(samples))
    finally:
        bar.close()
    rows = []
    for unit in units:
        for key in unit_keys(unit, config):
            cached = load_cached(cache_dir, key)
            if cached is None:
                raise S3Error(f"sample {key} missing from {cache_dir} after the run")
            rows.append(_relabelled(cached.row, unit.prompt))
    return rows


def _relabelled(row: SampleRow, prompt: Prompt) -> SampleRow:
    """A cached row with this run's prompt labels (the cache key is the caption; ids and rule
    labels belong to the prompt set)."""
    return replace(row, prompt_id=prompt.prompt_id, category=prompt.category,
                   excluded=prompt.excluded, low_pelvis=prompt.low_pelvis)


def _computed(todo: list[Unit], config: RunConfig, workers: int):
    """The samples of each unit of ``todo`` as they finish."""
    if not todo:
        return
    if config.graph:
        from s3_eval.graph_pool import graph_units
        yield from graph_units(prepared(todo, config, workers), finish_unit, config.policy)
        return
    yield from _over_workers(run_unit, _worker_run, todo, config, workers)
