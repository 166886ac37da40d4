"""The plain leader-follower format (docs/data_formats.md): round trips and clear refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.data.config import EpisodeConfig, LoadConfig, PrepareConfig
from atd3_sumo.data.formats import sample_files
from atd3_sumo.data.formats.discover import detect_layout, discover
from atd3_sumo.data.formats.openacc import load_openacc
from atd3_sumo.data.formats.plain import load_plain
from atd3_sumo.data.prepare import load_episodes, prepare
from atd3_sumo.data.table import PAIR_COLUMNS, DataValidationError, IngestReport

STRICT = LoadConfig(on_invalid="raise")
VICOLUNGO = (Path(__file__).resolve().parents[2].parent / "shared" / "openacc" / "vicolungo"
             / "JRC-VC_280219_part2.csv.gz")
SHORT = PrepareConfig(episodes=EpisodeConfig(warmup_steps=10, sim_steps=90))


def edited(path: Path, edit) -> Path:
    """Rewrite a plain file after ``edit(frame)`` changed it in place."""
    frame = pd.read_csv(path, dtype={"driver": str})
    edit(frame)
    frame.to_csv(path, index=False)
    return path


def test_full_file_round_trips_unchanged(tmp_path):
    (tmp_path / "test_track").mkdir()
    path = sample_files.write_plain(tmp_path / "test_track" / "run1.csv.gz", drivers=("anna", "7"))
    assert detect_layout(path) == "plain"
    table = load_plain(path)
    raw = pd.read_csv(path, dtype={"driver": str})
    assert list(table.columns) == list(PAIR_COLUMNS)
    assert sorted(table.driver_id.unique()) == ["test_track:7", "test_track:anna"]
    assert set(table.site) == {"test_track"}  # the folder names the site
    for plain_col, col in (("t_s", "t_s"), ("follower_speed_mps", "speed_mps"),
                           ("leader_speed_mps", "leader_speed_mps"), ("gap_m", "gap_m"),
                           ("follower_accel_mps2", "accel_mps2"),
                           ("follower_position_m", "position_m"),
                           ("leader_position_m", "leader_position_m")):
        assert np.array_equal(table[col].to_numpy(), raw[plain_col].to_numpy()), col
    assert (table.accel_source == "recorded").all()
    assert table.leader_id.iloc[0] == "car-ahead-of-anna"


@pytest.mark.skipif(not VICOLUNGO.is_file(), reason=f"{VICOLUNGO} not found")
def test_a_canonical_table_written_plain_reads_back_the_same(tmp_path):
    table = load_openacc(VICOLUNGO)
    plain = pd.DataFrame({
        "driver": table.driver_id.str.rsplit(":", n=1).str[1],
        "site": table.site, "leader": table.leader_id, "t_s": table.t_s,
        "follower_speed_mps": table.speed_mps, "leader_speed_mps": table.leader_speed_mps,
        "gap_m": table.gap_m, "follower_accel_mps2": table.accel_mps2,
        "follower_position_m": table.position_m, "leader_position_m": table.leader_position_m,
        "leader_length_m": table.leader_length_m,
    })
    plain.to_csv(tmp_path / "vicolungo.csv", index=False)
    back = load_plain(tmp_path / "vicolungo.csv")
    numbers = ["t_s", "speed_mps", "leader_speed_mps", "gap_m", "dv_mps", "position_m",
               "leader_position_m", "leader_length_m", "accel_mps2"]
    assert np.allclose(back[numbers].to_numpy(), table[numbers].to_numpy(), rtol=0, atol=1e-9)
    assert back.driver_id.nunique() == 4 and set(back.site) == {"OpenACC motorway"}
    assert back.pair_id.nunique() == 4


def test_minimal_columns_and_site_column(tmp_path):
    path = sample_files.write_plain(tmp_path / "drone.csv", n_rows=400, drivers=("a", "b"))
    frame = pd.read_csv(path)[["driver", "t_s", "follower_speed_mps", "leader_speed_mps",
                               "gap_m"]]
    frame.assign(site="Drone A9").to_csv(path, index=False)
    report = IngestReport()
    table = load_plain(path, report=report)
    assert set(table.driver_id) == {"Drone A9:a", "Drone A9:b"}
    assert (table.accel_source == "forward_difference").all()
    # The leader position is built from the gap: Δ(gap) must follow the speeds, and does.
    notes = " | ".join(i.message for i in report.of_kind("note"))
    assert "no positions" in notes and "default leader length 4.5 m" in notes
    es = load_episodes([path], SHORT)
    assert len(es) == 8 and set(es.site) == {"Drone A9"}


def test_missing_gap_column_is_named(tmp_path):
    path = edited(sample_files.write_plain(tmp_path / "p.csv"), lambda f: f.pop("gap_m"))
    with pytest.raises(DataValidationError, match=r"p.csv: missing column\(s\) \['gap_m'\] of the "
                       r"plain leader-follower format \(docs/data_formats.md"):
        load_plain(path)


def test_a_column_in_another_unit_is_named(tmp_path):
    def feet(f):
        f["gap_ft"] = f.pop("gap_m") / 0.3048

    path = edited(sample_files.write_plain(tmp_path / "p.csv"), feet)
    with pytest.raises(DataValidationError, match="'gap_ft' is not SI: convert it to 'gap_m'"):
        load_plain(path)


def test_kmh_under_an_mps_name_is_caught(tmp_path):
    def kmh(f):
        f.pop("follower_position_m")
        f.pop("leader_position_m")
        for col in ("follower_speed_mps", "leader_speed_mps"):
            f[col] *= 3.6

    path = edited(sample_files.write_plain(tmp_path / "p.csv", speed_mps=30.0), kmh)
    with pytest.raises(DataValidationError, match=r"speeds reach 10\d\.\d m/s.*km/h"):
        load_plain(path)


def test_four_hz_file_is_refused_saying_what_to_do(tmp_path):
    path = sample_files.write_plain(tmp_path / "probe.csv", dt_s=0.25)
    with pytest.raises(DataValidationError, match=r"probe.csv: rows are 0.25 s apart \(4 Hz\), "
                       r"but episodes, the replay and the policy all step at 0.1 s.*resample"):
        load_plain(path)


def test_non_monotonic_time_is_named(tmp_path):
    def swap(f):
        f.loc[[100, 101], "t_s"] = f.loc[[101, 100], "t_s"].to_numpy()

    path = edited(sample_files.write_plain(tmp_path / "p.csv", drivers=("a", "b")), swap)
    with pytest.raises(DataValidationError, match=r"p.csv, row 102: non-increasing time stamp"):
        load_plain(path, STRICT)
    report = IngestReport()
    table = load_plain(path, report=report)
    assert set(table.driver_id) == {f"{tmp_path.name}:b"}
    (issue,) = report.of_kind("rejected_pair")
    assert issue.row == 102 and "non-increasing" in issue.message


def test_blank_driver_and_half_positions_are_refused(tmp_path):
    path = edited(sample_files.write_plain(tmp_path / "p.csv"),
                  lambda f: f.__setitem__("driver", f.driver.where(f.index != 9)))
    with pytest.raises(DataValidationError, match=r"row 10, column 'driver': empty"):
        load_plain(path)
    path = edited(sample_files.write_plain(tmp_path / "q.csv"),
                  lambda f: f.pop("leader_position_m"))
    with pytest.raises(DataValidationError, match="'follower_position_m' without its partner"):
        load_plain(path)


def test_bad_input_writes_nothing_half_way(tmp_path):
    src = tmp_path / "mine"
    src.mkdir()
    sample_files.write_plain(src / "good.csv", n_rows=300)
    sample_files.write_plain(src / "bad.csv", n_rows=300, drivers=("b",), dt_s=0.25)
    cache = tmp_path / "cache"
    with pytest.raises(DataValidationError, match="0.25 s apart"):
        prepare([src], cache, PrepareConfig(load=STRICT, episodes=SHORT.episodes))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # no cache, no temp dir
    prepared = prepare([src], cache, SHORT)  # reject mode: the bad file is listed, not used
    (rejected,) = prepared.report.of_kind("rejected_file")
    assert rejected.file.endswith("bad.csv") and "resample" in rejected.message
    assert set(prepared.split("train").driver_id) == {"mine:anna"}
    assert {f.layout for f in discover([src])} == {"plain"}
