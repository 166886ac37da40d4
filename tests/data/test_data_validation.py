"""Validation: every error names file and row; splices and time gaps split, never glue."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.data.config import LoadConfig
from atd3_sumo.data.formats import sample_files
from atd3_sumo.data.formats.raw_ngsim import load_raw_ngsim
from atd3_sumo.data.formats.reconstructed import load_reconstructed
from atd3_sumo.data.formats.us101_reference import load_us101_reference
from atd3_sumo.data.table import DataValidationError, IngestReport, validate_pairs

STRICT = LoadConfig(on_invalid="raise")
PAIR = "i80_1600-1615_f1_l2_t0.csv"


def edited(path, edit):
    """Rewrite a CSV after ``edit(frame)`` changed it in place."""
    frame = pd.read_csv(path)
    edit(frame)
    frame.to_csv(path, index=False)
    return path


def test_missing_column(tmp_path):
    path = edited(sample_files.write_reconstructed(tmp_path / PAIR), lambda f: f.pop("spacing"))
    with pytest.raises(DataValidationError, match=r"i80_.*missing column\(s\) \['spacing'\]"):
        load_reconstructed(path)


def test_nan_raises_or_rejects_with_row(tmp_path):
    # Data row 50 is frame index 49.
    path = edited(
        sample_files.write_us101(tmp_path / "train1.csv"),
        lambda f: f.__setitem__("b", f["b"].where(f.index != 49)),
    )
    with pytest.raises(DataValidationError, match=r"train1.csv, row 50: missing value.*speed_mps"):
        load_us101_reference(path, STRICT)
    report = IngestReport()
    assert load_us101_reference(path, report=report).empty
    (issue,) = report.of_kind("rejected_pair")
    assert issue.row == 50 and "NaN" in issue.message


@pytest.mark.parametrize(
    ("shift", "what"), [(0.0, "duplicated time stamp"), (-0.1, "non-increasing time stamp")]
)
def test_time_stamps_must_increase(tmp_path, shift, what):
    def edit(f):
        f.loc[100, "t"] = f.loc[99, "t"] + shift

    path = edited(sample_files.write_reconstructed(tmp_path / PAIR), edit)
    with pytest.raises(DataValidationError, match=rf"{PAIR}, row 101: {what}"):
        load_reconstructed(path, STRICT)


def test_irregular_time_step(tmp_path):
    path = edited(
        sample_files.write_reconstructed(tmp_path / PAIR),
        lambda f: f.__setitem__("t", f["t"] + np.where(f.index >= 100, 0.05, 0.0)),
    )
    with pytest.raises(DataValidationError, match="row 101: time step 0.1500 s is not a multiple"):
        load_reconstructed(path, STRICT)


def test_time_gap_splits(tmp_path):
    path = sample_files.write_reconstructed(tmp_path / PAIR)
    frame = pd.read_csv(path)
    frame.drop(index=range(100, 110)).to_csv(path, index=False)  # 1 s of missing frames
    report = IngestReport()
    table = load_reconstructed(path, report=report)
    assert list(table.groupby("pair_id", sort=False).size()) == [100, 390]
    (split,) = report.of_kind("split")
    assert "time gap of 1.1 s between rows 100 and 101" in split.message


def test_position_splice_splits(tmp_path):
    def splice(f):  # both vehicles jump back 600 m from data row 201 on, as in train28
        f.loc[200:, ["a", "c"]] -= 600.0

    path = edited(sample_files.write_us101(tmp_path / "train9.csv"), splice)
    report = IngestReport()
    table = load_us101_reference(path, STRICT, report)
    assert list(table.groupby("pair_id", sort=False).size()) == [200, 300]
    (split,) = report.of_kind("split")
    assert split.row == 201
    assert "follower position jumps back by 598.8 m" in split.message
    assert "leader position jumps back" in split.message
    # Forward-difference accelerations never span the splice.
    assert np.abs(table.accel_mps2).max() < 1.0


def test_speed_unit_mismatch_names_the_unit(tmp_path):
    table = load_reconstructed(sample_files.write_reconstructed(tmp_path / PAIR))
    table = table.drop(columns="dv_mps")
    wrong = table.assign(speed_mps=table.speed_mps / 0.44704)  # m/s -> mph, positions m
    with pytest.raises(DataValidationError, match=r"speeds look like mph.*ratio 2.237"):
        validate_pairs(wrong, LoadConfig(), IngestReport())


def test_raw_speeds_in_mph_are_caught(tmp_path):
    path = edited(
        sample_files.write_raw_ngsim(tmp_path / "raw.csv"),
        lambda f: f.__setitem__("v_Vel", f["v_Vel"] * 0.681818),  # ft/s -> mph
    )
    with pytest.raises(
        DataValidationError, match=r"raw.csv: follower speed.*mph while positions are in feet"
    ):
        load_raw_ngsim(path)


def test_negative_gap(tmp_path):
    def overlap(f):
        f.loc[29, "spacing"] = -1.0
        f.loc[29, "x_leader"] = f.loc[29, "x_follower"] + f.loc[29, "leader_length"] - 1.0

    path = edited(sample_files.write_reconstructed(tmp_path / PAIR), overlap)
    with pytest.raises(DataValidationError, match=r"row 30: negative gap -0.305 m"):
        load_reconstructed(path, STRICT)


def test_front_to_front_spacing_is_not_a_gap(tmp_path):
    def front_to_front(f):
        f["spacing"] = f["x_leader"] - f["x_follower"]

    path = edited(sample_files.write_reconstructed(tmp_path / PAIR), front_to_front)
    with pytest.raises(DataValidationError, match="row 1: gap .*front-to-front spacing"):
        load_reconstructed(path, STRICT)


def test_leader_change(tmp_path):
    def truck(f):  # a 40 ft truck replaces the leader from data row 200
        f.loc[199:, "leader_length"] = 40.0
        f["spacing"] = f["x_leader"] - f["x_follower"] - f["leader_length"]

    path = edited(sample_files.write_reconstructed(tmp_path / PAIR, length_m=4.0), truck)
    with pytest.raises(DataValidationError, match=r"row 200: leader change .*leader length"):
        load_reconstructed(path, STRICT)


def test_reversed_dv_sign_is_refused(tmp_path):
    path = edited(
        sample_files.write_reconstructed(tmp_path / PAIR),
        lambda f: f.__setitem__("dv", -f["dv"]),
    )
    with pytest.raises(DataValidationError, match="row 1: dv is not v_follower - v_leader"):
        load_reconstructed(path)


def test_raw_duplicated_frame(tmp_path):
    path = sample_files.write_raw_ngsim(tmp_path / "raw.csv", n_rows=200)
    frame = pd.read_csv(path)
    pd.concat([frame, frame.iloc[[250]]]).to_csv(path, index=False)  # vehicle 2 again
    with pytest.raises(DataValidationError, match=r"raw.csv, row 601: duplicated time stamp"):
        load_raw_ngsim(path, STRICT)
