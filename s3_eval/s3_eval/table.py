"""The per-sample table of an evaluation run and its per-sample cache.

One ``SampleRow`` per prompt x sample x retargeter. The CSV (``write_csv`` / ``read_csv``) is
what the report reads; the cache (one ``.npz`` per sample key under ``<out>/cache/``) holds the
row and the arrays the semantic evaluator projects back to the 22 HumanML3D joints.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from s3.errors import S3Error
from s3.risk_features import FEATURE_NAMES

SOURCES = ("generated", "real")
"""``generated``: the generator's sample of the caption; ``real``: a captured motion (the control)."""


@dataclass(frozen=True)
class SampleRow:
    """One rollout of one sample of one prompt under one retargeter.

    error: "" when generation, retargeting and rollout all ran, else why one failed (the
        verdict fields are then NaN / False / "").
    source: "generated" | "real" (``SOURCES``). seed: the generator seed of the sample; of a
        real motion, a number of its name (``s3_eval.run.motion_seed``), which tells apart two
        motions with one caption.
    gate, gate_strict: "PASS" | "CAUTION" | "REJECT" (``s3.criteria.GATE_NAMES``).
    e: rad, the verdict's mean joint tracking error. min_pelvis_height: m; max_tilt: rad;
        base_error_max: m (``s3.criteria.Verdict``).
    k_*: the six kinematic risk features of the sample (``s3.risk_features``).
    """

    prompt_id: int
    caption: str
    category: str
    excluded: bool
    low_pelvis: bool
    source: str
    sample: int
    seed: int
    retargeter: str
    policy: str
    error: str
    gate: str
    upright: bool
    tracked: bool
    tracked_strict: bool
    gate_strict: str
    e: float
    min_pelvis_height: float
    max_tilt: float
    base_error_max: float
    k_trunk_lean: float
    k_pelvis_excursion: float
    k_min_pelvis_height: float
    k_flight_fraction: float
    k_peak_joint_rate: float
    k_start_deviation: float


FIELD_NAMES = tuple(f.name for f in fields(SampleRow))
RISK_FIELDS = tuple(f"k_{name}" for name in FEATURE_NAMES)
"""The row's kinematic risk feature columns, in ``s3.risk_features.FEATURE_NAMES`` order."""
_TYPES = {f.name: f.type for f in fields(SampleRow)}
assert set(RISK_FIELDS) <= set(FIELD_NAMES)


def _to_text(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # round-trips exactly; NaN -> "nan"
    return str(value)


def _from_text(name: str, text: str):
    kind = _TYPES[name]
    if kind == "bool":
        if text not in ("true", "false"):
            raise S3Error(f"column {name!r}: {text!r} is not true/false")
        return text == "true"
    if kind == "int":
        return int(text)
    if kind == "float":
        return float(text)
    return text


def row_to_dict(row: SampleRow) -> dict:
    return dataclasses.asdict(row)


def row_from_dict(values: dict) -> SampleRow:
    missing = [n for n in FIELD_NAMES if n not in values]
    if missing:
        raise S3Error(f"a sample row lacks the fields {missing}")
    return SampleRow(**{n: values[n] for n in FIELD_NAMES})


def write_csv(rows: list[SampleRow], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(FIELD_NAMES)
        for row in rows:
            writer.writerow([_to_text(getattr(row, n)) for n in FIELD_NAMES])
    return path


def read_csv(path: str | Path) -> list[SampleRow]:
    path = Path(path)
    if not path.is_file():
        raise S3Error(f"no sample table at {path}")
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or tuple(header) != FIELD_NAMES:
            raise S3Error(f"{path}: the header is not the SampleRow fields {list(FIELD_NAMES)}")
        return [SampleRow(**{n: _from_text(n, t) for n, t in zip(FIELD_NAMES, line)})
                for line in reader]


# -- the per-sample cache ---------------------------------------------------------------------

@dataclass(frozen=True)
class CacheKey:
    """What makes a sample's result: the same key is never computed twice."""

    caption: str
    source: str
    seed: int
    retargeter: str
    policy: str

    def digest(self) -> str:
        text = json.dumps(dataclasses.asdict(self), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:24]


def key_of(row: SampleRow) -> CacheKey:
    return CacheKey(row.caption, row.source, row.seed, row.retargeter, row.policy)


@dataclass(frozen=True)
class CachedSample:
    """A sample's row and arrays.

    joints_generated: (T, 22, 3) m Z-up, the generator's output (HumanML3D joint order) at
        the generator's rate, ``s3.humanml3d.FPS`` (20 fps); for a real motion, the span of it
        its caption describes.
    qpos_reference: (T_ref, 36) free joint (xyz m, quaternion wxyz) + 29 joints rad, MuJoCo
        order: the retargeted reference as rolled out, stance blends included (held on its
        final stance to T' frames when the policy's clock lagged).
    qpos_rollout: (T', 36) the simulated achieved trajectory, same layout; frame k is judged
        against qpos_reference frame k (T' < T_ref: the robot fell and the rollout stopped).
    fps: frames per second of qpos_reference and qpos_rollout (the robot rate, 50).
    Arrays are empty (0 frames) where the stage that makes them failed.
    """

    row: SampleRow
    joints_generated: np.ndarray
    qpos_reference: np.ndarray
    qpos_rollout: np.ndarray
    fps: float


def cache_path(cache_dir: str | Path, key: CacheKey) -> Path:
    return Path(cache_dir) / f"{key.digest()}.npz"


def save_sample(cache_dir: str | Path, sample: CachedSample) -> Path:
    """Write atomically (a run killed mid-write leaves no half file that looks cached)."""
    path = cache_path(cache_dir, key_of(sample.row))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    row_json = json.dumps(row_to_dict(sample.row), allow_nan=True)
    np.savez(tmp, row=np.array(row_json),
             joints_generated=np.asarray(sample.joints_generated, dtype=np.float64).reshape(-1, 22, 3),
             qpos_reference=np.asarray(sample.qpos_reference, dtype=np.float64).reshape(-1, 36),
             qpos_rollout=np.asarray(sample.qpos_rollout, dtype=np.float64).reshape(-1, 36),
             fps=np.array(float(sample.fps)))
    tmp.replace(path)
    return path


def load_sample(path: str | Path) -> CachedSample:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            row = row_from_dict(json.loads(str(data["row"])))
            return CachedSample(row=row, joints_generated=data["joints_generated"],
                                qpos_reference=data["qpos_reference"],
                                qpos_rollout=data["qpos_rollout"], fps=float(data["fps"]))
    except (OSError, KeyError, ValueError) as exc:
        raise S3Error(f"{path}: not a readable sample cache file ({exc})") from exc


def load_cached(cache_dir: str | Path, key: CacheKey) -> CachedSample | None:
    """The cached sample of ``key``, or None when it was not computed yet."""
    path = cache_path(cache_dir, key)
    return load_sample(path) if path.is_file() else None


def load_all(cache_dir: str | Path) -> list[CachedSample]:
    """Every sample in a cache folder (file name order)."""
    return [load_sample(p) for p in sorted(Path(cache_dir).glob("*.npz"))
            if not p.name.endswith(".tmp.npz")]


def nan_row_values() -> dict:
    """The verdict and feature fields of a row whose sample failed before its verdict."""
    values: dict = {}
    for f in fields(SampleRow):
        if f.name in ("gate", "gate_strict"):
            values[f.name] = ""
        elif f.type == "float":
            values[f.name] = math.nan
        elif f.name in ("upright", "tracked", "tracked_strict"):
            values[f.name] = False
    return values
