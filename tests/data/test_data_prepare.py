"""prepare / load_split: cache round trip, cache hit, rebuild on change, atomic writes, CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.data.config import LoadConfig, PrepareConfig, SplitConfig
from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.data.formats import sample_files
from atd3_sumo.data.paths import default_cache_dir, default_source_dir
from atd3_sumo.data.prepare import format_summary, load_episodes, load_split, prepare
from atd3_sumo.data.table import DataValidationError

NGSIM = default_source_dir()


@pytest.fixture
def sources(tmp_path):
    """Two sites, five drivers each, one 500-row pair per driver (one episode each)."""
    root = tmp_path / "ngsim"
    (root / "i80").mkdir(parents=True)
    (root / "us101").mkdir()
    for i in range(5):
        sample_files.write_reconstructed(root / "i80" / f"i80_1600-1615_f{i}_l9{i}_t0.csv", seed=i)
        sample_files.write_us101(root / "us101" / f"train{i}.csv", seed=10 + i)
    return root


def files_of(cache):
    return {p.name: p.read_bytes() for p in cache.iterdir()}


def test_round_trip_and_manifest(sources, tmp_path):
    cache = tmp_path / "cache"
    prepared = prepare([sources], cache)
    assert not prepared.cache_hit and prepared.reason == "rebuilt: no cache yet"
    assert sorted(p.name for p in cache.iterdir()) == [
        "manifest.json",
        "test.npz",
        "train.npz",
        "validation.npz",
    ]
    manifest = json.loads((cache / "manifest.json").read_text())
    assert manifest["config"] == PrepareConfig().to_dict()
    assert len(manifest["sources"]) == 10 and all(
        len(s["sha256"]) == 64 for s in manifest["sources"]
    )
    assert manifest["counts"]["train"]["all"]["episodes"] == 6  # 0.7 × 5 drivers = 3.5 -> 3 + 3
    splits = {name: load_split(name, cache) for name in ("train", "validation", "test")}
    assert sum(len(s) for s in splits.values()) == 10
    assert all(s.n_steps == 410 for s in splits.values())
    assert np.array_equal(prepared.split("test").gap_m, splits["test"].gap_m)
    assert not list(tmp_path.glob(".cache.*"))  # no temporary directory left behind


def test_cache_hit_then_rebuild_on_changed_source_or_config(sources, tmp_path):
    cache = tmp_path / "cache"
    prepare([sources], cache)
    before = files_of(cache)
    again = prepare([sources], cache)
    assert again.cache_hit and "cache hit" in again.reason
    assert files_of(cache) == before
    path = sources / "us101" / "train3.csv"
    frame = pd.read_csv(path)
    frame.loc[5, "b"] += 0.001  # one changed digit
    frame.to_csv(path, index=False)
    changed = prepare([sources], cache)
    assert not changed.cache_hit
    assert changed.reason == "rebuilt: 1 source file(s) changed (ngsim/us101/train3.csv)"
    reseeded = prepare([sources], cache, PrepareConfig(split=SplitConfig(seed=1)))
    assert reseeded.reason == "rebuilt: config or cache format changed"


def test_unset_optional_setting_keeps_the_digest(sources, tmp_path):
    cache = tmp_path / "cache"
    first = prepare([sources], cache)
    assert "pair_units" not in first.manifest["config"]["load"]  # caches built before it match
    assert prepare([sources], cache, PrepareConfig(load=LoadConfig(pair_units=None))).cache_hit
    feet = prepare([sources], tmp_path / "feet", PrepareConfig(load=LoadConfig(pair_units="ft")))
    assert feet.manifest["digest"] != first.manifest["digest"]  # a setting made is a new key
    assert np.array_equal(feet.split("train").gap_m, first.split("train").gap_m)  # ft is NGSIM's


def test_failed_prepare_leaves_the_old_cache(sources, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    prepare([sources], cache)
    before = files_of(cache)
    bad = sources / "us101" / "train9.csv"
    sample_files.write_us101(bad)
    frame = pd.read_csv(bad)
    frame.loc[100, "b"] = np.nan
    frame.to_csv(bad, index=False)
    with pytest.raises(DataValidationError, match="train9.csv, row 101"):
        prepare([sources], cache, PrepareConfig(load=LoadConfig(on_invalid="raise")))
    assert files_of(cache) == before

    def broken_save(self, path):
        raise OSError("disk full")

    monkeypatch.setattr(EpisodeSet, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        prepare([sources], cache)
    assert files_of(cache) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "ngsim"]  # no temp dirs


def test_rejections_are_reported_not_hidden(sources, tmp_path):
    (sources / "us101" / "train7.csv").write_text("a,b,c,d\n1,2,3\n")  # a NaN in row 1
    (sources / "us101" / "odd.csv").write_text("x,y\n1,2\n")
    (sources / "copy" / "us101").mkdir(parents=True)  # same directory and file names
    shutil.copy(sources / "us101" / "train2.csv", sources / "copy" / "us101" / "train2.csv")
    # the same recording under another folder name would be a second driver (its id names
    # the folder), free to land in train and test: its SHA-256 gives it away
    (sources / "elsewhere").mkdir()
    shutil.copy(sources / "us101" / "train2.csv", sources / "elsewhere" / "train2.csv")
    flipped = sources / "i80" / "i80_1600-1615_f77_l78_t0.csv"
    frame = pd.read_csv(sample_files.write_reconstructed(flipped))
    frame.assign(dv=-frame.dv).to_csv(flipped, index=False)
    prepared = prepare([sources], tmp_path / "cache")
    report = prepared.report
    assert [i.file.endswith("train7.csv") for i in report.of_kind("rejected_pair")] == [True]
    assert [i.file.endswith("odd.csv") for i in report.of_kind("skipped_file")] == [True]
    rejected = {
        Path(i.file).relative_to(sources).as_posix(): i for i in report.of_kind("rejected_file")
    }
    # Files load in sorted order, so the copy comes first and the later ones are refused.
    assert sorted(rejected) == [
        "elsewhere/train2.csv", "i80/i80_1600-1615_f77_l78_t0.csv", "us101/train2.csv"
    ]
    for copy in ("elsewhere/train2.csv", "us101/train2.csv"):
        message = rejected[copy].message
        assert "same contents (SHA-256" in message and "only the first copy is kept" in message
        assert str(sources / "copy" / "us101" / "train2.csv") in message
    summary = format_summary(prepared)
    assert "rejected pairs: 1" in summary and "missing value (NaN)" in summary
    assert "rejected files: 3" in summary and "dv is not v_follower - v_leader" in summary
    assert summary.count("only the first copy is kept") == 2
    assert "skipped files: 1" in summary
    assert sum(len(prepared.split(n)) for n in ("train", "validation", "test")) == 10


def test_no_episode_at_all_fails_and_keeps_the_cache(sources, tmp_path):
    cache = tmp_path / "cache"
    prepare([sources], cache)
    before = files_of(cache)
    bad = tmp_path / "bad"
    bad.mkdir()
    frame = pd.read_csv(sources / "us101" / "train1.csv").astype({"b": object})
    frame.loc[3, "b"] = "fast"
    frame.to_csv(bad / "train1.csv", index=False)
    message = r"no 410-row episode in .*train1.csv, row 4, column 'b': 'fast' is not a number"
    with pytest.raises(DataValidationError, match=message):
        prepare([bad], cache)
    with pytest.raises(DataValidationError, match=message):
        load_episodes([bad])
    assert files_of(cache) == before


def test_load_split_without_cache_says_what_to_run(tmp_path):
    with pytest.raises(FileNotFoundError, match="run `atd3-sumo data prepare` first"):
        load_split("train", tmp_path / "nothing")
    with pytest.raises(ValueError, match="unknown split"):
        load_split("dev", tmp_path)


def test_no_sources_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no NGSIM file of a known layout"):
        prepare([tmp_path], tmp_path / "cache")


def test_default_dirs_follow_env(monkeypatch, tmp_path):
    monkeypatch.setenv("ATD3_NGSIM_DIR", str(tmp_path / "src"))
    monkeypatch.setenv("ATD3_DATA_DIR", str(tmp_path / "c"))
    assert default_source_dir() == tmp_path / "src" and default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("ATD3_NGSIM_DIR")
    monkeypatch.delenv("ATD3_DATA_DIR")
    assert default_source_dir().parts[-2:] == ("shared", "ngsim")
    assert default_cache_dir().parts[-2:] == ("data", "cache")


def test_cli_prepare_prints_summary(sources, tmp_path, capsys):
    argv = ["data", "prepare", "--source", str(sources), "--cache", str(tmp_path / "c")]
    assert main([*argv, "--episode-steps", "200", "--seed", "2"]) == 0
    first = capsys.readouterr().out
    assert "rebuilt: no cache yet" in first and "= 210 rows" in first
    assert "US-101" in first and "I-80" in first and "segments split: none" in first
    assert main([*argv, "--episode-steps", "200", "--seed", "2"]) == 0
    assert "cache hit" in capsys.readouterr().out
    assert main(["data", "prepare", "--source", str(tmp_path / "missing")]) == 2


@pytest.mark.skipif(not NGSIM.is_dir(), reason=f"NGSIM sources not found at {NGSIM}")
def test_real_prepare_summary_names_splice_and_short_raw_pairs(tmp_path):
    summary = format_summary(prepare([NGSIM], tmp_path / "cache"))
    assert "segments split: 1" in summary and "train28.csv" in summary
    assert "ngsim_raw: 1 files" in summary and "0 episodes  <- no episode" in summary
    assert "rejected files: none" in summary


def test_load_episodes_without_cache(sources, tmp_path):
    es = load_episodes([sources / "us101"])
    assert len(es) == 5 and set(es.site) == {"US-101"} and es.n_steps == 410
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no NGSIM file"):
        load_episodes([tmp_path / "empty"])
