"""Loaders by property: real NGSIM pieces, corrupted at random, load to a valid pair table or
raise DataValidationError naming the file (and the row, and the column where one is to
blame). No other exception, and no corruption of a used value passes unnoticed."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from atd3_sumo.data.config import LoadConfig
from atd3_sumo.data.formats.discover import LOADERS
from atd3_sumo.data.formats.raw_ngsim import NUMERIC as RAW_NUMERIC
from atd3_sumo.data.formats.reconstructed import COLUMNS as RECONSTRUCTED_COLUMNS
from atd3_sumo.data.formats.us101_reference import COLUMNS as US101_COLUMNS
from atd3_sumo.data.paths import default_source_dir
from atd3_sumo.data.table import (
    NUMERIC_COLUMNS,
    PAIR_COLUMNS,
    DataValidationError,
    IngestReport,
    validate_pairs,
)

NGSIM = default_source_dir()
pytestmark = pytest.mark.skipif(
    not NGSIM.is_dir(), reason=f"NGSIM sources not found at {NGSIM} (set ATD3_NGSIM_DIR)"
)
RECONSTRUCTED = "i80_1600-1615_f13_l15_t132.csv"
RAW_VEHICLES = (479, 486, 493)  # 493 follows 486 for 153 frames: one pair of the real file
LAYOUTS = {
    # layout: (file name of the piece, columns the loader computes with, speed, position)
    "i80_reconstructed": (RECONSTRUCTED, RECONSTRUCTED_COLUMNS, "v_follower", "x_follower"),
    "us101_atd3_reference": ("train1.csv", US101_COLUMNS, "b", "a"),
    "ngsim_raw": ("i80_raw_coifman_li_2017.csv", RAW_NUMERIC, "v_Vel", "Local_Y"),
}
CORRUPTIONS = (
    "text", "nan", "inf", "delete_row", "duplicate_row", "shuffle_times", "drop_column",
    "rename_column", "scale_speed", "scale_position", "cut_mid_line", "empty", "binary",
)
FILE_WIDE = re.compile(
    r"missing column|empty file|not a text file|not a readable CSV|speed / \(Δposition/Δt\)"
)
"""File-wide problems: no single row is to blame."""
SETTINGS = settings(
    max_examples=100, deadline=None, derandomize=True, database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


class Pieces(dict):
    """layout -> (frame, csv text), with a short repr for hypothesis' reports."""

    def __repr__(self) -> str:
        return f"Pieces({sorted(self)})"


@pytest.fixture(scope="module")
def pieces() -> Pieces:
    """Small pieces of the real files, one per layout: layout -> (frame, csv text)."""
    recon = pd.read_csv(NGSIM / "i80_reconstructed" / RECONSTRUCTED).head(300)
    us101 = pd.read_csv(NGSIM / "us101_atd3_reference" / "train1.csv").head(300)
    raw = pd.read_csv(NGSIM / "i80_raw_coifman_li_2017.csv")
    raw = raw[raw.Vehicle_ID.isin(RAW_VEHICLES)].reset_index(drop=True)
    frames = {"i80_reconstructed": recon, "us101_atd3_reference": us101, "ngsim_raw": raw}
    return Pieces({k: (f, f.to_csv(index=False)) for k, f in frames.items()})


def corrupt(frame: pd.DataFrame, text: str, kind: str, draw, scaled: dict) -> tuple[bytes, dict]:
    """The bytes of a corrupted copy of a source and what was done (row is 1-based);
    ``scaled``: the column a 'scale_speed' or 'scale_position' corruption scales."""
    f = frame.copy()
    row = draw(st.integers(0, len(f) - 1))
    what = {"kind": kind, "row": row + 1}
    if kind in ("text", "nan", "inf"):
        col = draw(st.sampled_from(list(f.columns)))
        value = {"text": draw(st.sampled_from(["abc", "12,5", "1e", "--", "True"])),
                 "nan": "", "inf": draw(st.sampled_from(["inf", "-inf"]))}[kind]
        f = f.astype({col: object})
        f.loc[row, col] = value
        what["column"] = col
    elif kind == "delete_row":
        f = f.drop(index=row)
    elif kind == "duplicate_row":
        f = pd.concat([f.iloc[: row + 1], f.iloc[row:]])
    elif kind == "shuffle_times":
        n = draw(st.integers(2, 30))
        order = np.arange(len(f))
        block = order[row : row + n]
        order[row : row + n] = np.random.default_rng(draw(st.integers(0, 99))).permutation(block)
        f = f.iloc[order]
    elif kind in ("drop_column", "rename_column"):
        col = draw(st.sampled_from(list(f.columns)))
        f = f.drop(columns=col) if kind == "drop_column" else f.rename(columns={col: col + "_x"})
        what["column"] = col
    elif kind in ("scale_speed", "scale_position"):
        col = what["column"] = scaled[kind]
        f[col] = f[col] * draw(st.sampled_from([0.3048, 0.447]))
    elif kind == "cut_mid_line":
        cut = draw(st.integers(1, len(text) - 1))
        return text[:cut].encode(), what
    elif kind == "empty":
        return b"", what
    elif kind == "binary":
        return draw(st.binary(min_size=1, max_size=400)), what
    return f.to_csv(index=False).encode(), what


def check_outcome(layout: str, path, what: dict) -> None:
    """The loader returns a valid pair table or raises DataValidationError saying where."""
    report = IngestReport()
    try:
        table = LOADERS[layout](path, LoadConfig(), report)
    except DataValidationError as exc:
        message = str(exc)
        event(f"{what['kind']}: DataValidationError")
        assert str(path) in message
        assert re.search(r", row \d+", message) or FILE_WIDE.search(message), message
        if what["kind"] == "text" and what["used"]:
            assert f"column {what['column']!r}" in message and "is not a number" in message
            if layout != "ngsim_raw":  # raw rows are read in any order but named as stored
                assert f"row {what['row']}," in message
        return
    event(f"{what['kind']}: {'empty ' * table.empty}table")
    # A value the loader uses that was made text, or a unit slip, must never load.
    assert not (what["kind"] == "text" and what["used"]), what
    assert what["kind"] not in ("scale_speed", "scale_position", "empty", "binary"), what
    assert list(table.columns) == list(PAIR_COLUMNS)
    assert np.isfinite(table[[*NUMERIC_COLUMNS, "dv_mps", "accel_mps2"]].to_numpy(float)).all()
    again = validate_pairs(table.drop(columns="dv_mps"), LoadConfig(on_invalid="raise"),
                           IngestReport())
    pd.testing.assert_frame_equal(again, table)
    assert all(i.row is not None for i in report.of_kind("rejected_pair"))
    if what["kind"] in ("nan", "inf") and what["used"] and what["column"] != "dv" \
            and layout != "ngsim_raw":  # dv only tells the layout (ΔV comes from the speeds)
        # the corrupted row is never kept: its pair is rejected and reported with that row
        assert what["row"] not in set(table.row)
        assert what["row"] in {i.row for i in report.of_kind("rejected_pair")}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@SETTINGS
@given(kind=st.sampled_from(CORRUPTIONS), data=st.data())
def test_corrupted_real_file_loads_valid_or_names_the_problem(
    pieces, tmp_path_factory, layout, kind, data
):
    name, used, speed, position = LAYOUTS[layout]
    frame, text = pieces[layout]
    scaled = {"scale_speed": speed, "scale_position": position}
    content, what = corrupt(frame, text, kind, data.draw, scaled)
    what["used"] = what.get("column") in used
    path = tmp_path_factory.mktemp(layout) / name
    path.write_bytes(content)
    try:
        check_outcome(layout, path, what)
    finally:
        shutil.rmtree(path.parent)


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_uncorrupted_piece_loads(pieces, tmp_path, layout):
    name = LAYOUTS[layout][0]
    (tmp_path / name).write_text(pieces[layout][1])
    table = LOADERS[layout](tmp_path / name, LoadConfig(on_invalid="raise"), IngestReport())
    assert len(table) >= 150
