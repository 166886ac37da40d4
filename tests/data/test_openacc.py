"""OpenACC: the published campaign format (Vicolungo), the metre pair files (AstaZero),
units declared per source, gzipped discovery, human-only stretches, small-site splits."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.data.config import EpisodeConfig, LoadConfig, PrepareConfig
from atd3_sumo.data.episodes import cut_episodes
from atd3_sumo.data.formats import sample_files
from atd3_sumo.data.formats.discover import detect_layout, discover
from atd3_sumo.data.formats.openacc import campaign_site, load_openacc
from atd3_sumo.data.formats.reconstructed import load_reconstructed
from atd3_sumo.data.prepare import prepare
from atd3_sumo.data.table import PAIR_COLUMNS, DataValidationError, IngestReport
from atd3_sumo.units import FT_TO_M

OPENACC = Path(__file__).resolve().parents[2].parent / "shared" / "openacc"
VICOLUNGO = OPENACC / "vicolungo" / "JRC-VC_280219_part2.csv.gz"
ASTAZERO = OPENACC / "astazero_pairs"
needs_openacc = pytest.mark.skipif(
    not OPENACC.is_dir(), reason=f"OpenACC sources not found at {OPENACC}"
)
CAMPAIGN = "JRC-VC_010119_part1.csv.gz"  # a Vicolungo-style name: site 'OpenACC motorway'


def segments(table: pd.DataFrame) -> dict[str, tuple[int, int]]:
    """First and last data row of every segment."""
    g = table.groupby("pair_id", sort=False)["row"]
    return {p: (int(a), int(b)) for p, a, b in zip(g.min().index, g.min(), g.max(), strict=True)}


@needs_openacc
def test_vicolungo_file_gives_four_human_pairs_at_motorway_speeds():
    report = IngestReport()
    table = load_openacc(VICOLUNGO, report=report)
    assert list(table.columns) == list(PAIR_COLUMNS)
    assert detect_layout(VICOLUNGO) == "openacc"
    drivers = [f"OpenACC motorway:JRC-VC_280219_part2:{f}" for f in (2, 3, 4, 5)]
    assert sorted(table.driver_id.unique()) == drivers
    assert table.pair_id.nunique() == 4 and set(table.site) == {"OpenACC motorway"}
    assert (table.groupby("driver_id").size() == 3744).all()  # every row: all Human, no gap
    v = table.speed_mps.to_numpy()
    assert np.percentile(v, 5) > 22.0 and v.max() < 39.5 and np.median(v) == pytest.approx(31, 0.02)
    # gap = IVS{i} of the file, unchanged (already bumper to bumper, metres)
    raw = pd.read_csv(VICOLUNGO, skiprows=5)
    for i in (1, 2, 3, 4):
        pair = table[table.leader_id == str(i)]
        assert pair.gap_m.to_numpy() == pytest.approx(raw[f"IVS{i}"].to_numpy())
        assert pair.speed_mps.to_numpy() == pytest.approx(raw[f"Speed{i + 1}"].to_numpy())
        assert pair.leader_speed_mps.to_numpy() == pytest.approx(raw[f"Speed{i}"].to_numpy())
    assert (table.accel_source == "forward_difference").all()
    assert not report.of_kind("split") and not report.of_kind("rejected_pair")


@needs_openacc
def test_astazero_pair_files_are_metres_by_their_manifest():
    report = IngestReport()
    tables = [load_reconstructed(p, report=report) for p in sorted(ASTAZERO.glob("*.csv.gz"))]
    table = pd.concat(tables, ignore_index=True)
    assert len(tables) == 8 and table.driver_id.nunique() == 8
    assert set(table.site) == {"OpenACC track"} and set(table.source) == {"openacc_pairs"}
    assert "OpenACC track:040719_platoon3:2" in set(table.driver_id)
    v = table.speed_mps.to_numpy()
    assert 12.0 < np.percentile(v, 5) < 14.0 and 28.0 < v.max() < 30.0  # 13-30 m/s, not ft/s
    assert np.median(v) == pytest.approx(17.5, abs=1.0)
    raw = pd.read_csv(ASTAZERO / "oa_pair_040719_platoon3_f2_Tesla_Model3.csv.gz")
    first = table[table.driver_id == "OpenACC track:040719_platoon3:2"]
    assert first.gap_m.to_numpy() == pytest.approx(raw.spacing.to_numpy())  # no conversion
    notes = {i.message for i in report.of_kind("note")}
    assert notes == {"lengths in m (manifest.csv units)"}
    assert {f.layout for f in discover([ASTAZERO])} == {"openacc_pairs", "manifest"}


def test_acc_rows_are_left_out_and_reported(tmp_path):
    rows = sample_files.openacc_rows(500, 3)
    rows.loc[100:199, "Driver3"] = "ACC"  # the follower of pair 2->3 hands over to ACC
    rows.loc[300:349, "Driver1"] = "ACC"  # a leader on ACC: still human car following
    report = IngestReport()
    table = load_openacc(sample_files.write_openacc(tmp_path / CAMPAIGN, rows, acc=2),
                         report=report)
    stem = "OpenACC motorway:JRC-VC_010119_part1"
    assert segments(table) == {
        f"{stem}:2->1@1000.0": (1, 500),
        f"{stem}:3->2@1000.0": (1, 100),
        f"{stem}:3->2@1020.0": (201, 500),
    }
    (note,) = [i.message for i in report.of_kind("note") if "pair 2->3" in i.message]
    assert "100 row(s) in 1 stretch(es) with the follower driven by ACC" in note
    assert not any("pair 1->2" in i.message for i in report.issues)


def test_no_segment_crosses_a_blank_row_an_empty_cell_or_a_time_jump(tmp_path):
    rows = sample_files.openacc_rows(600, 3)
    # Data rows of the file below: an empty line is row 201, so index k >= 200 is row k + 2.
    rows.loc[150] = np.nan  # a row of empty cells: row 151
    rows.loc[300, "IVS2"] = np.nan  # one empty cell, row 302: only pair 2->3 is cut
    rows = rows.drop(index=range(400, 410))  # 1 s missing: row 402 is 1.1 s after row 401
    path = sample_files.write_openacc(tmp_path / CAMPAIGN.removesuffix(".gz"), rows)
    lines = path.read_text().splitlines()
    lines.insert(6 + 200, "")  # an empty line, as a hand edit may leave
    path.write_text("\n".join(lines) + "\n")
    report = IngestReport()
    table = load_openacc(path, report=report)
    seg = segments(table)
    assert [seg[p] for p in seg if ":2->1" in p] == [(1, 150), (152, 200), (202, 401),
                                                    (402, 591)]
    assert [seg[p] for p in seg if ":3->2" in p] == [(1, 150), (152, 200), (202, 301),
                                                    (303, 401), (402, 591)]
    assert len(report.of_kind("split")) == 2  # the time jump, once in each pair
    for _, part in table.groupby("pair_id"):
        assert (np.diff(part.row) == 1).all()
        assert np.diff(part.t_s) == pytest.approx(0.1)
    episodes = cut_episodes(table, EpisodeConfig(warmup_steps=5, sim_steps=40), IngestReport())
    # 45-row windows: segments of 150, 49, 200, 190 rows and of 150, 49, 100, 99, 190 rows
    assert len(episodes) == (3 + 1 + 4 + 4) + (3 + 1 + 2 + 2 + 4)
    assert np.diff(episodes.position_m, axis=1).max() < 4.0  # never across a jump


def test_gzipped_and_plain_csv_read_the_same(tmp_path):
    rows = sample_files.openacc_rows(300, 3)
    (tmp_path / "gz").mkdir()
    (tmp_path / "csv").mkdir()
    gz = sample_files.write_openacc(tmp_path / "gz" / CAMPAIGN, rows)
    csv = sample_files.write_openacc(tmp_path / "csv" / CAMPAIGN.removesuffix(".gz"), rows)
    assert {f.layout for f in discover([tmp_path])} == {"openacc"}
    a, b = load_openacc(gz), load_openacc(csv)
    pd.testing.assert_frame_equal(a.drop(columns="file"), b.drop(columns="file"))


def test_driver_id_is_per_file_and_follower_position(tmp_path):
    rows = sample_files.openacc_rows(300, 4)
    one = load_openacc(sample_files.write_openacc(tmp_path / "VC-JRC_280219_part1.csv", rows))
    two = load_openacc(sample_files.write_openacc(tmp_path / "VC-JRC_280219_part2.csv", rows))
    ids = set(one.driver_id) | set(two.driver_id)
    assert len(ids) == 6 and "OpenACC motorway:VC-JRC_280219_part2:4" in ids
    assert campaign_site("ASta_040719_platoon10") == "OpenACC track"
    assert campaign_site("Somewhere_010119") == "OpenACC"


def test_missing_ivs_column_is_named(tmp_path):
    rows = sample_files.openacc_rows(300, 3).drop(columns="IVS2")
    with pytest.raises(DataValidationError, match=r"missing column\(s\) \['IVS2'\]"):
        load_openacc(sample_files.write_openacc(tmp_path / CAMPAIGN, rows))


def metre_pairs(root: Path, units: str | None = "m", n: int = 2, **kw) -> Path:
    """``n`` OpenACC-style metre pair files and their manifest (``units`` column unless
    None); keyword arguments go to :func:`sample_files.write_reconstructed`."""
    root.mkdir(parents=True, exist_ok=True)
    manifest = []
    for f in range(2, 2 + n):
        name = f"oa_pair_010119_platoon1_f{f}_Car.csv"
        sample_files.write_reconstructed(root / name, speed_mps=25.0, seed=f, **kw)
        manifest.append({"dataset": "openacc", "src": "ASta_010119_platoon1",
                         "run": "010119_platoon1", "follower_position": f,
                         "leader_position": f - 1, "acc_engaged": False,
                         "path": f"oa_cf_pairs/{name}", **({"units": units} if units else {})})
    pd.DataFrame(manifest).to_csv(root / "manifest.csv", index=False)
    return root


def test_manifest_units_win_over_the_option(tmp_path):
    root = metre_pairs(tmp_path / "pairs", m_per_unit=1.0)
    path = root / "oa_pair_010119_platoon1_f2_Car.csv"
    for cfg in (LoadConfig(), LoadConfig(pair_units="ft")):
        table = load_reconstructed(path, cfg)
        assert table.speed_mps.mean() == pytest.approx(25.0, abs=0.6)
    assert table.driver_id.iloc[0] == "OpenACC track:010119_platoon1:2"
    undeclared = metre_pairs(tmp_path / "bare", units=None, m_per_unit=1.0)
    path = undeclared / "oa_pair_010119_platoon1_f2_Car.csv"
    # Metres read as feet stay plausible (7.6 m/s): only the declaration can tell.
    assert load_reconstructed(path).speed_mps.mean() == pytest.approx(25.0 * FT_TO_M, abs=0.2)
    assert load_reconstructed(path, LoadConfig(pair_units="m")).speed_mps.mean() == (
        pytest.approx(25.0, abs=0.6))


def test_feet_declared_as_metres_are_caught(tmp_path):
    root = metre_pairs(tmp_path / "pairs")  # the files are written in feet
    with pytest.raises(DataValidationError, match=r"follower speeds reach 8\d\.\d m/s.*feet read "
                       r"as metres.*declare units ft"):
        load_reconstructed(root / "oa_pair_010119_platoon1_f2_Car.csv")
    ngsim_like = sample_files.write_reconstructed(
        tmp_path / "i80_1600-1615_f1_l2_t0.csv", speed_mps=25.0)
    with pytest.raises(DataValidationError, match="feet read as metres"):
        load_reconstructed(ngsim_like, LoadConfig(pair_units="m"))


def test_positions_and_speeds_in_different_units_are_caught(tmp_path):
    root = metre_pairs(tmp_path / "pairs", m_per_unit=1.0)
    path = root / "oa_pair_010119_platoon1_f2_Car.csv"
    frame = pd.read_csv(path)
    for col in ("v_follower", "v_leader", "a_follower", "dv"):
        frame[col] /= FT_TO_M  # speeds in ft/s, positions in m
    frame.to_csv(path, index=False)
    with pytest.raises(DataValidationError, match=r"speeds look like ft/s while positions are "
                       r"in m \(ratio 3.281\)"):
        load_reconstructed(path)


def test_unknown_unit_and_acc_engaged_pairs(tmp_path):
    root = metre_pairs(tmp_path / "pairs", m_per_unit=1.0)
    manifest = pd.read_csv(root / "manifest.csv")
    manifest.loc[0, "units"] = "km"
    manifest.loc[1, "acc_engaged"] = True
    manifest.to_csv(root / "manifest.csv", index=False)
    with pytest.raises(DataValidationError, match=r"units 'km' \(manifest.csv units\) is not "
                       r"one of \['ft', 'm'\]"):
        load_reconstructed(root / "oa_pair_010119_platoon1_f2_Car.csv")
    report = IngestReport()
    assert load_reconstructed(root / "oa_pair_010119_platoon1_f3_Car.csv", report=report).empty
    (skipped,) = report.of_kind("skipped_file")
    assert "drove with ACC" in skipped.message


def test_small_site_split_and_cli_units(tmp_path, capsys):
    """Four Vicolungo-sized drivers split 2/1/1 (the default 0.7/0.15/0.15 rounded, at
    least one driver in each split); `--units` reaches the pair loader."""
    src = tmp_path / "src"
    src.mkdir()
    sample_files.write_openacc(src / CAMPAIGN, sample_files.openacc_rows(300, 5))
    metre_pairs(src / "track", units=None, n=3, m_per_unit=1.0, n_rows=300)
    argv = ["data", "prepare", "--source", str(src), "--cache", str(tmp_path / "c"),
            "--episode-steps", "90", "--units", "m"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    for split, n in (("train", 2), ("validation", 1), ("test", 1)):
        assert f"{split:<11}{'OpenACC motorway':<18}{n:>8}" in out
    assert "openacc: 1 files, 4 drivers" in out and "openacc_pairs: 3 files" in out
    assert "lengths in m (--units)" in out
    prepared = prepare([src], tmp_path / "c", PrepareConfig(
        load=LoadConfig(pair_units="m"), episodes=EpisodeConfig(sim_steps=90)))
    assert prepared.cache_hit  # the CLI's settings are the config's
    track = prepared.split("train").where_site("OpenACC track")
    assert 24 < track.speed_mps.mean() < 26  # metres, as declared
    with pytest.raises(SystemExit) as exit_:
        main([*argv[:-1], "km"])
    assert exit_.value.code == 2 and "invalid choice: 'km'" in capsys.readouterr().err


@needs_openacc
@pytest.mark.slow
def test_prepare_openacc_with_ngsim_keeps_ngsim_splits(tmp_path):
    """Adding sites never moves a driver of another site: each site shuffles on its own."""
    from atd3_sumo.data.paths import default_source_dir

    ngsim = default_source_dir()
    alone = prepare([ngsim], tmp_path / "a")
    both = prepare([ngsim, OPENACC], tmp_path / "b")
    for split in ("train", "validation", "test"):
        a, b = alone.split(split), both.split(split)
        for site in ("I-80", "US-101"):
            assert np.array_equal(a.where_site(site).gap_m, b.where_site(site).gap_m)
    counts = both.manifest["counts"]
    assert [counts[s]["OpenACC motorway"]["drivers"] for s in ("train", "validation", "test")] \
        == [2, 1, 1]
    assert [counts[s]["OpenACC track"]["drivers"] for s in ("train", "validation", "test")] \
        == [6, 1, 1]


def test_copy_of_campaign_as_csv_and_gz_is_refused(tmp_path):
    rows = sample_files.openacc_rows(450, 3)
    sample_files.write_openacc(tmp_path / CAMPAIGN, rows)
    sample_files.write_openacc(tmp_path / CAMPAIGN.removesuffix(".gz"), rows)
    prepared = prepare([tmp_path], tmp_path / "cache")
    (rejected,) = prepared.report.of_kind("rejected_file")
    assert "already loaded" in rejected.message  # same pair ids: one recording twice
    assert prepared.manifest["by_source"]["openacc"]["drivers"] == 2
