"""Loaders: unit conversion on real rows (hand numbers), splices, raw NGSIM pairs, layouts."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.data.config import LoadConfig
from atd3_sumo.data.formats import sample_files
from atd3_sumo.data.formats.discover import detect_layout, discover
from atd3_sumo.data.formats.raw_ngsim import FULL_LAYOUT, load_raw_ngsim
from atd3_sumo.data.formats.reconstructed import load_reconstructed
from atd3_sumo.data.formats.us101_reference import load_us101_reference
from atd3_sumo.data.paths import default_source_dir
from atd3_sumo.data.table import PAIR_COLUMNS, DataValidationError, IngestReport
from atd3_sumo.units import FT_TO_M

NGSIM = default_source_dir()
needs_ngsim = pytest.mark.skipif(
    not NGSIM.is_dir(), reason=f"NGSIM sources not found at {NGSIM} (set ATD3_NGSIM_DIR)"
)
approx = pytest.approx


@needs_ngsim
def test_reconstructed_real_row_in_si():
    table = load_reconstructed(NGSIM / "i80_reconstructed/i80_1600-1615_f13_l15_t132.csv")
    assert list(table.columns) == list(PAIR_COLUMNS)
    r = table.iloc[0]
    # Data row 1: t 13.2, x_follower 72.45038675 ft, v_follower 22.9705137 ft/s,
    # a_follower -0.390990463 ft/s², v_leader 21.56922096 ft/s, spacing 46.80193595 ft,
    # dv +1.40129274 ft/s (= v_F - v_L in the source).
    assert r.t_s == approx(13.2)
    assert r.position_m == approx(22.0828778814)  # 72.45038675 × 0.3048
    assert r.speed_mps == approx(7.00141257576)  # 22.9705137 × 0.3048
    assert r.accel_mps2 == approx(-0.1191738931)
    assert r.gap_m == approx(14.2652300776)  # spacing is already the net gap
    assert r.dv_mps == approx(-0.4271140272)  # paper's sign: V_L - V_F < 0 here
    assert r.accel_source == "recorded"
    assert r.driver_id == "I-80:1600-1615:13" and r.leader_id == "15"


@needs_ngsim
def test_us101_real_row_in_si():
    table = load_us101_reference(NGSIM / "us101_atd3_reference/train1.csv")
    r = table.iloc[0]
    # Data row 1: a 20.1603864 m, b 20.46817636 mph, c 40.2393912 m, d 16.44545016 mph.
    assert r.position_m == approx(20.1603864)  # metres already
    assert r.speed_mps == approx(9.1500935600)  # 20.46817636 × 0.44704
    assert r.leader_speed_mps == approx(7.3517740395)
    assert r.gap_m == approx(15.5790048)  # 40.2393912 - 20.1603864 - 4.5 m default length
    assert r.t_s == 0.0 and r.driver_id == "US-101:us101_atd3_reference:train1"
    assert (table.accel_source == "forward_difference").all()
    v = table.speed_mps.to_numpy()
    assert table.accel_mps2.to_numpy()[:-1] == approx(np.diff(v) / 0.1)


@needs_ngsim
def test_us101_length_is_a_parameter():
    cfg = LoadConfig(default_leader_length_m=6.0)
    table = load_us101_reference(NGSIM / "us101_atd3_reference/train1.csv", cfg)
    assert table.gap_m.iloc[0] == approx(40.2393912 - 20.1603864 - 6.0)


@needs_ngsim
def test_train28_splice_is_split_and_reported():
    report = IngestReport()
    table = load_us101_reference(NGSIM / "us101_atd3_reference/train28.csv", report=report)
    sizes = table.groupby("pair_id", sort=False).size()
    assert list(sizes.index) == [
        "US-101:us101_atd3_reference:train28/1",
        "US-101:us101_atd3_reference:train28/2",
    ]
    assert list(sizes) == [373, 519]  # data rows 1..373 and 374..892
    assert table.driver_id.nunique() == 1  # one driver: never on two sides of the split
    (split,) = report.of_kind("split")
    assert split.row == 374 and "between rows 373 and 374" in split.message
    assert "jumps back by 62" in split.message


@needs_ngsim
def test_raw_coifman_pairs():
    report = IngestReport()
    table = load_raw_ngsim(NGSIM / "i80_raw_coifman_li_2017.csv", report=report)
    messages = " | ".join(i.message for i in report.of_kind("note"))
    assert "lateral criterion is same Lane_ID" in messages
    assert "default leader length 4.5 m" in messages
    # Data row 24660: vehicle 493, frame 2053, Local_Y 1245.240 ft, v_Vel 23.5151 ft/s,
    # v_Acc -0.6863 ft/s², leader 486 at Local_Y 1286.780 ft (data row 24212).
    r = table[table.row == 24660].iloc[0]
    assert r.t_s == approx(205.3) and r.leader_id == "486"
    assert r.position_m == approx(379.549152)
    assert r.speed_mps == approx(7.16740248)
    assert r.accel_mps2 == approx(-0.20918424)
    assert r.leader_position_m == approx(392.210544)
    assert r.gap_m == approx(392.210544 - 379.549152 - 4.5)
    sizes = table.groupby("pair_id").size()
    assert sizes.min() >= 150  # at least 15 s
    assert sizes.max() < 410  # camera 6 covers 276 ft: no pair lasts one full episode
    assert (table.groupby("pair_id").leader_id.nunique() == 1).all()
    assert table.gap_m.max() < 120.0


def test_raw_full_layout_uses_local_x_and_length(tmp_path):
    path = sample_files.write_raw_ngsim(tmp_path / "trajectories-0400-0415.csv", n_rows=300)
    raw = pd.read_csv(path)
    # Vehicle 3 drifts 10 ft sideways (3.05 m > 2.5 m) in the same Lane_ID from frame 250:
    # only Local_X can see it, so its pair with vehicle 2 ends after 150 frames (15 s).
    raw.loc[(raw.Vehicle_ID == 3) & (raw.Frame_ID >= 250), "Local_X"] += 10.0
    raw.to_csv(path, index=False)
    report = IngestReport()
    table = load_raw_ngsim(path, report=report)
    sizes = table.groupby("pair_id").size()
    assert dict(sizes) == {"unknown:0400-0415:2->1@10.0": 300, "unknown:0400-0415:3->2@10.0": 150}
    notes = " | ".join(i.message for i in report.of_kind("note"))
    assert "|Local_X offset| < 2.5 m" in notes and "default leader length" not in notes
    leader = raw[raw.Vehicle_ID == 1].set_index("Frame_ID")
    follower = raw[raw.Vehicle_ID == 2].set_index("Frame_ID")
    gap_ft = leader.Local_Y - follower.Local_Y - leader.v_Length
    pair = table[table.driver_id == "unknown:0400-0415:2"]
    assert pair.gap_m.to_numpy() == approx(gap_ft.to_numpy() * FT_TO_M)


def test_raw_leader_change_and_short_runs(tmp_path):
    path = sample_files.write_raw_ngsim(tmp_path / "raw.csv", n_rows=400, full=False)
    raw = pd.read_csv(path)
    # Frames run 100..499. From frame 400 vehicle 3 reports vehicle 1 as its leader: "same
    # leader throughout" ends its pair with 2 after 300 rows; the 100 rows behind 1 last
    # under 15 s and are dropped.
    raw.loc[(raw.Vehicle_ID == 3) & (raw.Frame_ID >= 400), "Preceding"] = 1
    raw.to_csv(path, index=False)
    table = load_raw_ngsim(path)
    assert dict(table.groupby("pair_id").size()) == {
        "unknown:raw:2->1@10.0": 400,
        "unknown:raw:3->2@10.0": 300,
    }


def test_raw_header_less_txt(tmp_path):
    csv = sample_files.write_raw_ngsim(tmp_path / "a.csv", n_rows=200)
    txt = tmp_path / "trajectories-0500-0515.txt"
    pd.read_csv(csv).to_csv(txt, sep=" ", header=False, index=False)
    assert detect_layout(txt) == "ngsim_raw"
    table = load_raw_ngsim(txt)
    assert table.pair_id.nunique() == 2 and len(table) == 400
    assert len(FULL_LAYOUT) == 18


def test_reconstructed_without_manifest(tmp_path):
    path = sample_files.write_reconstructed(tmp_path / "i80_1700-1715_f42_l40_t100.csv")
    table = load_reconstructed(path)
    assert table.driver_id.iloc[0] == "I-80:1700-1715:42" and table.leader_id.iloc[0] == "40"
    odd = sample_files.write_reconstructed(tmp_path / "pair.csv")
    with pytest.raises(DataValidationError, match="manifest.csv is absent.*<site>_<period>_f"):
        load_reconstructed(odd)


def test_reconstructed_manifest_names_the_driver(tmp_path):
    sample_files.write_reconstructed(tmp_path / "pair.csv")
    pd.DataFrame(
        [{"file": "pair.csv", "site": "I-80", "period": "1600-1615", "follower": 7, "leader": 5}]
    ).to_csv(tmp_path / "manifest.csv", index=False)
    assert load_reconstructed(tmp_path / "pair.csv").driver_id.iloc[0] == "I-80:1600-1615:7"


def test_discovery_is_recursive_and_mixed(tmp_path):
    (tmp_path / "a" / "b").mkdir(parents=True)
    sample_files.write_reconstructed(tmp_path / "a" / "i80_1600-1615_f1_l2_t0.csv")
    sample_files.write_us101(tmp_path / "a" / "b" / "train1.csv")
    sample_files.write_raw_ngsim(tmp_path / "raw.csv")
    (tmp_path / "a" / "notes.csv").write_text("x,y\n1,2\n")
    (tmp_path / "README.md").write_text("not data")
    layouts = {f.name: f.layout for f in discover([tmp_path])}
    root = tmp_path.name
    assert layouts == {
        f"{root}/a/i80_1600-1615_f1_l2_t0.csv": "i80_reconstructed",
        f"{root}/a/b/train1.csv": "us101_atd3_reference",
        f"{root}/raw.csv": "ngsim_raw",
        f"{root}/a/notes.csv": None,
    }
    with pytest.raises(FileNotFoundError):
        discover([tmp_path / "missing"])
