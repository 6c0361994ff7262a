"""The per-sample table: CSV round trip (NaN kept) and the per-sample cache."""

import math

import numpy as np
import pytest

from s3.errors import S3Error
from s3_eval.table import (CachedSample, FIELD_NAMES, SampleRow, key_of, load_all, load_cached,
                           read_csv, save_sample, write_csv)


def a_row(**changes) -> SampleRow:
    values = dict(prompt_id=3, caption='a person walks, then "waves"', category="locomotion",
                  excluded=False, low_pelvis=True, source="generated", sample=1, seed=1234,
                  retargeter="direction", policy="wbc", error="", gate="CAUTION", upright=True,
                  tracked=False, tracked_strict=False, gate_strict="REJECT", e=0.1234567891234,
                  min_pelvis_height=0.61, max_tilt=0.2, base_error_max=float("nan"),
                  k_trunk_lean=0.3, k_pelvis_excursion=1.5, k_min_pelvis_height=0.7,
                  k_flight_fraction=0.0, k_peak_joint_rate=6.5, k_start_deviation=0.2)
    values.update(changes)
    return SampleRow(**values)


def same(a: SampleRow, b: SampleRow) -> bool:
    for name in FIELD_NAMES:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float) and math.isnan(x):
            if not (isinstance(y, float) and math.isnan(y)):
                return False
        elif x != y or type(x) is not type(y):
            return False
    return True


def test_the_csv_round_trips_every_field_and_keeps_nan(tmp_path):
    rows = [a_row(), a_row(sample=2, seed=99, error="generation failed: x, y", gate="",
                           e=float("nan"), upright=False, caption="line\nbreak")]
    back = read_csv(write_csv(rows, tmp_path / "samples.csv"))
    assert len(back) == 2 and all(same(a, b) for a, b in zip(rows, back))
    assert math.isnan(back[0].base_error_max) and math.isnan(back[1].e)


def test_a_csv_of_other_columns_is_refused(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(S3Error, match="header"):
        read_csv(path)
    with pytest.raises(S3Error, match="no sample table"):
        read_csv(tmp_path / "missing.csv")


def test_the_cache_holds_the_row_and_arrays_under_its_key(tmp_path):
    row = a_row()
    sample = CachedSample(row=row, joints_generated=np.random.default_rng(0).normal(size=(5, 22, 3)),
                          qpos_reference=np.ones((5, 36)), qpos_rollout=np.zeros((4, 36)), fps=50.0)
    save_sample(tmp_path, sample)
    back = load_cached(tmp_path, key_of(row))
    assert back is not None and same(back.row, row) and back.fps == 50.0
    np.testing.assert_array_equal(back.joints_generated, sample.joints_generated)
    assert back.qpos_reference.shape == (5, 36) and back.qpos_rollout.shape == (4, 36)
    assert load_cached(tmp_path, key_of(a_row(retargeter="position"))) is None
    assert load_cached(tmp_path, key_of(a_row(seed=7))) is None
    assert [s.row.seed for s in load_all(tmp_path)] == [1234]
