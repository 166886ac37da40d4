"""Bad input, as a user meets it: every command run as a real process exits with code 2 and
one clear line naming the problem, never a traceback."""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pandas as pd
import pytest
import torch

from atd3_sumo.data.formats import sample_files
from atd3_sumo.sumo.scenario.description import NETWORKS_DIR

ROOT = Path(__file__).resolve().parents[2]
MAIN = "import sys; from atd3_sumo.cli import main; sys.exit(main())"
HIGHWAY = NETWORKS_DIR / "highway"

# (case id, argv with {tmp} for the fixture folder, text the error line must contain)
CASES = [
    # policy files
    ("policy_unknown_architecture", "evaluate {tmp}/arch_unknown.pt",
     "incompatible policy contents (unknown architecture 'transformer'"),
    ("policy_driver_vectors_of_another_length", "evaluate {tmp}/drivers_short.pt",
     "driver vectors of length 3 do not fit an actor that reads 32"),
    ("policy_weights_of_another_architecture", "run ring --policy {tmp}/arch_mlp.pt --out {tmp}/o",
     "the weights do not fit a 'mlp' actor of hidden size 32 (the file's architecture and "
     "weights disagree)"),
    ("policy_weights_of_another_size", "attention {tmp}/hidden48.pt --out {tmp}/o",
     "the weights do not fit a 'attention-driver' actor of hidden size 48: size mismatch "
     "for"),
    ("policy_format_version", "evaluate {tmp}/version99.pt",
     "has policy format version 99; this atd3-sumo"),
    ("policy_not_a_torch_pickle", "zones highway --policy {tmp}/text.pt --out {tmp}/o",
     "text.pt is not a readable policy file: torch.load failed"),
    ("policy_torch_file_of_something_else", "evaluate {tmp}/list.pt",
     "list.pt is not an atd3-sumo policy file"),
    ("policy_missing", "run ring --policy {tmp}/none.pt --out {tmp}/o",
     "none.pt does not exist: check the path"),
    # scenario.json
    ("scenario_missing_key", "run {tmp}/s_missing_network --out {tmp}/o",
     "scenario.json: missing key(s) ['network']"),
    ("scenario_zone_beyond_road_end", "run {tmp}/s_zone_beyond --out {tmp}/o",
     "zone 2900..3200 m ends beyond the end of the main line ("),
    ("overlay_negative_length", "zones highway --overlay {tmp}/zone_negative.overlay.json "
     "--out {tmp}/o", "length_m=-50"),
    ("scenario_unknown_route_edge", "run {tmp}/s_route_edge --out {tmp}/o",
     "route 'main' has edge 'X_Y', which is not in the network"),
    ("scenario_not_json", "run {tmp}/s_not_json --out {tmp}/o", "is not valid JSON"),
    ("scenario_text_for_a_number", "run {tmp}/s_share_text --out {tmp}/o",
     "learned_share must be a finite number, got 'lots'"),
    ("scenario_unknown_name", "run autobahn --out {tmp}/o", "no scenario 'autobahn'"),
    # option values out of range
    ("share_above_1", "run ring --share 1.5 --out {tmp}/o", "argument --share: 1.5 is outside"),
    ("duration_zero", "run ring --duration 0 --out {tmp}/o",
     "argument --duration: 0.0 must be positive"),
    ("duration_infinite", "run ring --duration inf --out {tmp}/o",
     "argument --duration: 'inf' is not a finite number"),
    ("seed_negative", "run ring --seed -1 --out {tmp}/o",
     "argument --seed: -1 is outside [0, 2147483647]"),
    ("seed_not_an_integer", "demo --seed x --out {tmp}/o",
     "argument --seed: 'x' is not an integer"),
    ("offset_negative", "zones highway --offsets 2 -5 --out {tmp}/o",
     "argument --offsets: -5.0 must not be negative"),
    ("epochs_zero", "train --epochs 0 --out {tmp}/o", "argument --epochs: 0 must be at least 1"),
    ("config_not_json", "train --config {tmp}/text.pt --out {tmp}/o", "not a configuration"),
    ("config_wrong_type", "train --config {tmp}/config_text_batch.json --out {tmp}/o",
     "not a closed-loop configuration"),
    ("config_section_not_an_object", "train --config {tmp}/config_loss_number.json --out {tmp}/o",
     "'loss' must be a JSON object"),
    ("episode_steps_zero", "data prepare --episode-steps 0",
     "argument --episode-steps: 0 must be at least 1"),
    ("warmup_steps_negative", "data prepare --warmup-steps -1",
     "argument --warmup-steps: -1 must be at least 1"),
    ("benchmark_seeds_zero", "benchmark --seeds 0 --out {tmp}/o",
     "argument --seeds: 0 must be at least 1"),
    ("benchmark_unknown_method", "benchmark --models ATD4 --out {tmp}/o",
     "unknown method(s) ['ATD4']; choose from ['IDM',"),
    # NGSIM data
    ("evaluate_text_in_numeric_cell", "evaluate policies/atd3_ngsim.pt --data {tmp}/text_cell",
     "train1.csv, row 4, column 'b': 'fast' is not a number"),
    ("prepare_text_in_numeric_cell", "data prepare --source {tmp}/text_cell --cache {tmp}/c",
     "train1.csv, row 4, column 'b': 'fast' is not a number"),
    ("evaluate_no_ngsim_file", "evaluate policies/atd3_ngsim.pt --data {tmp}/empty",
     "no NGSIM file of a known layout"),
    ("prepare_missing_source", "data prepare --source {tmp}/missing --cache {tmp}/c",
     "missing does not exist"),
    ("train_without_cache", "train --epochs 1 --cache {tmp}/empty --out {tmp}/o",
     "no NGSIM file of a known layout"),
]


def _scenario(tmp: Path, name: str, edit=None, text: str | None = None) -> None:
    """A copy of the highway scenario, its scenario.json changed by ``edit`` (in place) or
    replaced by ``text``."""
    folder = tmp / name
    folder.mkdir()
    shutil.copy(HIGHWAY / "highway.net.xml", folder)
    scenario = json.loads((HIGHWAY / "scenario.json").read_text())
    if edit is not None:
        edit(scenario)
    (folder / "scenario.json").write_text(json.dumps(scenario) if text is None else text)


def _inputs(tmp: Path, policy_path: Path) -> None:
    """Every broken file the cases name, written under ``tmp``."""
    payload = torch.load(policy_path, weights_only=True)
    for name, key, value in (("arch_unknown", "architecture", "transformer"),
                             ("arch_mlp", "architecture", "mlp"), ("hidden48", "hidden_size", 48)):
        broken = copy.deepcopy(payload)
        broken["spec"][key] = value
        if value == "mlp":  # an MLP reads no driver vector: only its weights are wrong
            broken["spec"]["driver_dim"], broken["drivers"] = 0, None
        torch.save(broken, tmp / f"{name}.pt")
    short = copy.deepcopy(payload)
    short["drivers"]["z"] = [row[:3] for row in short["drivers"]["z"]]
    torch.save(short, tmp / "drivers_short.pt")
    torch.save({**payload, "format_version": 99}, tmp / "version99.pt")
    torch.save([1, 2, 3], tmp / "list.pt")
    (tmp / "text.pt").write_text("hello, not a pickle\n")
    (tmp / "config_text_batch.json").write_text('{"batch_size": "ten"}')
    (tmp / "config_loss_number.json").write_text('{"loss": 5}')
    _scenario(tmp, "s_missing_network", lambda s: s.pop("network"))
    _scenario(tmp, "s_zone_beyond", lambda s: s["zones"][0].update(start_m=2900, length_m=300))
    overlay = json.loads((HIGHWAY / "highway.overlay.json").read_text())
    overlay["zones"][0]["length_m"] = -50
    (tmp / "zone_negative.overlay.json").write_text(json.dumps(overlay))
    _scenario(tmp, "s_route_edge", lambda s: s["routes"]["main"].update(edges=["A_B", "X_Y"]))
    _scenario(tmp, "s_not_json", text="{'name': 'highway',")
    _scenario(tmp, "s_share_text", lambda s: s.update(learned_share="lots"))
    (tmp / "text_cell").mkdir()
    path = sample_files.write_us101(tmp / "text_cell" / "train1.csv")
    frame = pd.read_csv(path).astype({"b": object})
    frame.loc[3, "b"] = "fast"
    frame.to_csv(path, index=False)
    (tmp / "empty").mkdir()


def _run(argv: str, tmp: Path) -> subprocess.CompletedProcess:
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": path, "ATD3_DATA_DIR": str(tmp / "empty"),
           "ATD3_NGSIM_DIR": str(tmp / "empty")}
    args = argv.format(tmp=tmp).split()
    return subprocess.run([sys.executable, "-c", MAIN, *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def results(tmp_path_factory, policy_path) -> dict:
    """Every case run once, three processes at a time: case id -> completed process, and
    'tmp': the folder of the inputs."""
    tmp = tmp_path_factory.mktemp("bad_input")
    _inputs(tmp, policy_path)
    with ThreadPoolExecutor(3) as pool:
        done = pool.map(lambda case: _run(case[1], tmp), CASES)
        return {case[0]: r for case, r in zip(CASES, done, strict=True)} | {"tmp": tmp}


@pytest.mark.parametrize(("case", "argv", "message"), CASES, ids=[c[0] for c in CASES])
def test_bad_input_exits_2_with_one_clear_line(results, case, argv, message):
    r = results[case]
    assert r.returncode == 2, (argv, r.stdout[-500:], r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1].split("\r")[-1]  # after any progress bar
    assert last.startswith("atd3-sumo ") and ": error: " in last, r.stderr
    assert message in last, last
    assert not (results["tmp"] / "o").exists()  # nothing written half-way
