"""time_space.png: the binning against hand calculations, batch reading, a real run that
writes the diagram, the command that draws it again, and its bad input."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from atd3_sumo.cli import main
from atd3_sumo.shipped import NETWORKS_DIR
from atd3_sumo.sumo.outputs import time_space as ts
from atd3_sumo.sumo.outputs.fcd import fcd_schema
from atd3_sumo.sumo.outputs.time_space import CellMeans, Grid, chainage_of, time_space_of
from atd3_sumo.sumo.scenario.overlay import bare_scenario

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
HIGHWAY_CFG = NETWORKS_DIR / "highway" / "highway.sumocfg"


def test_grid_cells_by_hand():
    g = Grid.covering(0.0, 10.0, 100.0)
    assert (g.t0_s, g.dt_s, g.nt, g.dx_m, g.nx) == (0.0, 1.0, 10, 10.0, 10)
    # (t, x) -> i * nx + j; the upper ends belong to the last cells; outside or NaN: -1
    cells = g.cells([0.0, 0.99, 1.0, 9.5, 10.0, 10.01, -0.1, 5.0, 5.0],
                    [0.0, 9.99, 10.0, 55.0, 100.0, 5.0, 5.0, np.nan, 100.5])
    assert cells.tolist() == [0, 0, 11, 95, 99, -1, -1, -1, -1]
    # a start that is not a whole second: cells still begin on whole seconds
    assert Grid.covering(12.3, 14.0, 5.0).t0_s == 12.0


def test_grid_is_capped_by_longer_cells():
    hour = Grid.covering(0.0, 3600.0, 1800.0)  # 1 h on the highway's 1.8 km
    assert (hour.dt_s, hour.nt, hour.dx_m, hour.nx) == (2.0, 1800, 10.0, 180)
    long = Grid.covering(0.0, 10 * 3600.0, 5000.0)
    assert (long.dt_s, long.nt, long.dx_m, long.nx) == (20.0, 1800, 20.0, 250)
    assert long.nt * long.nx <= ts.MAX_TIME_BINS * ts.MAX_CHAINAGE_BINS
    with pytest.raises(ValueError):
        Grid.covering(5.0, 1.0, 100.0)


def test_cell_means_by_hand():
    g = Grid(t0_s=0.0, dt_s=1.0, nt=2, dx_m=10.0, nx=3)
    m = CellMeans(g)
    # cell (0, 0): 10 and 20 -> 15; cell (1, 2): 30 and 6 (t and x at the upper ends) -> 18
    m.add([0.5, 0.2], [5.0, 9.0], [10.0, 20.0])
    m.add([1.5, 2.0, 0.5, -1.0, 0.5], [25.0, 30.0, np.nan, 5.0, 5.0],
          [30.0, 6.0, 99.0, 99.0, np.nan])
    expected = np.array([[15.0, np.nan, np.nan], [np.nan, np.nan, 18.0]])
    np.testing.assert_array_equal(m.mean(), expected)
    assert m.count.tolist() == [2, 0, 0, 0, 0, 2]


def test_chainage_of_edges():
    starts = {"A": 0.0, ":n_0": 95.0, "B": 100.0}
    x = chainage_of(["A", "B", None, "ramp", ":n_0", "B"], [1.0, 2.0, 3.0, 4.0, 1.0, 0.0],
                    starts)
    np.testing.assert_array_equal(x, [1.0, 102.0, np.nan, np.nan, 96.0, 100.0])
    dictionary = pa.array(["B", "A", "B"]).dictionary_encode()
    np.testing.assert_array_equal(chainage_of(dictionary, [1.0, 2.0, 3.0], starts),
                                  [101.0, 2.0, 103.0])


def _write_fcd(path, time_s, edges, pos, speed, row_group):
    n = len(time_s)
    cols = {"timestep_time": time_s, "vehicle_id": [f"v{k}" for k in range(n)],
            "vehicle_x": [0.0] * n, "vehicle_y": [0.0] * n, "vehicle_angle": [0.0] * n,
            "vehicle_type": ["sumo"] * n, "vehicle_speed": speed, "vehicle_pos": pos,
            "vehicle_lane": [f"{e}_0" for e in edges], "vehicle_edge": edges,
            "vehicle_slope": [0.0] * n}
    schema = fcd_schema()
    pq.write_table(pa.table({f.name: pa.array(cols[f.name], f.type) for f in schema}),
                   path, row_group_size=row_group)


def _write_traces(path, time_s, chainage, entropy):
    n = len(time_s)
    table = pa.table({"vehicle": ["v0"] * n, "time_s": time_s, "chainage_m": chainage,
                      **{f"beta_{j}": [0.1] * n for j in range(1, 11)},
                      "attention_entropy": entropy})
    pq.write_table(table, path, row_group_size=2)


def test_files_read_in_batches_give_the_hand_calculation(tmp_path, monkeypatch):
    monkeypatch.setattr(ts, "BATCH_ROWS", 2)  # every batch holds at most 2 rows
    _write_fcd(tmp_path / "fcd.parquet", [0.0, 0.5, 1.2, 1.9, 3.0],
               ["A", "A", "B", "ramp", "B"], [5.0, 8.0, 3.0, 1.0, 9.0],
               [10.0, 14.0, 20.0, 99.0, 7.0], row_group=2)
    _write_traces(tmp_path / "traces.parquet", [0.0, 0.5, 3.0], [5.0, np.nan, 19.0],
                  [1.0, 2.0, 0.5])
    out = time_space_of(tmp_path / "fcd.parquet", tmp_path / "traces.parquet",
                        {"A": 0.0, "B": 10.0}, 20.0)
    assert (out.grid.nt, out.grid.nx, out.history_steps) == (3, 2, 10)
    # speeds: (0 s, A 5 m) and (0.5 s, A 8 m) -> cell (0, 0) 12; (1.2 s, B -> 13 m) -> (1, 1)
    # 20; the ramp is off the corridor; (3.0 s, 19 m) -> the last cell, (2, 1) 7
    np.testing.assert_array_equal(out.speed_mps, [[12.0, np.nan], [np.nan, 20.0],
                                                  [np.nan, 7.0]])
    np.testing.assert_array_equal(out.entropy_nats, [[1.0, np.nan], [np.nan, np.nan],
                                                     [np.nan, 0.5]])


def test_no_corridor_no_diagram(tmp_path):
    scenario = bare_scenario("x", NETWORKS_DIR / "highway" / "highway.net.xml", 10.0, "bare")
    (tmp_path / "fcd.parquet").write_bytes(b"")
    (tmp_path / "traces.parquet").write_bytes(b"")
    assert ts.write_run_time_space(tmp_path, scenario) is None
    with pytest.raises(ValueError, match="names no corridor"):
        ts.draw_time_space(tmp_path, scenario)
    assert not (tmp_path / "time_space.png").exists()


def _is_png(path) -> bool:
    return path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 20_000


@pytest.fixture(scope="module")
def highway_run(policy_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("ts") / "hw"
    assert main(["run", "highway", "--policy", str(policy_path), "--duration", "20",
                 "--no-progress", "--out", str(out)]) == 0
    return out


@pytest.mark.sumo
def test_a_run_writes_its_diagram_and_the_command_draws_it_again(highway_run, tmp_path,
                                                                 capsys):
    assert _is_png(highway_run / "time_space.png")
    assert not list(highway_run.parent.glob(".hw.partial-*"))
    capsys.readouterr()
    again = tmp_path / "again.png"
    assert main(["time-space", str(highway_run), "--out", str(again)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {again}"
    assert _is_png(again)
    copy = tmp_path / "copy"
    shutil.copytree(highway_run, copy)
    (copy / "time_space.png").unlink()
    assert main(["time-space", str(copy)]) == 0
    assert _is_png(copy / "time_space.png")


@pytest.mark.sumo
@pytest.mark.parametrize("missing", ["fcd.parquet", "traces.parquet", "summary.json"])
def test_a_run_folder_without_its_files_is_an_error(highway_run, tmp_path, capsys, missing):
    bad = tmp_path / "bad"
    shutil.copytree(highway_run, bad)
    (bad / "time_space.png").unlink()
    (bad / missing).unlink()
    capsys.readouterr()
    assert main(["time-space", str(bad), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("atd3-sumo time-space: error: ")
    assert missing in err[0]
    assert not (tmp_path / "x.png").exists() and not (bad / "time_space.png").exists()


@pytest.mark.sumo
def test_a_configuration_without_overlay_has_no_corridor(policy_path, tmp_path, capsys):
    out = tmp_path / "cfg"
    assert main(["run", str(HIGHWAY_CFG), "--learned-vtype", "learned", "--policy",
                 str(policy_path), "--duration", "5", "--no-progress", "--out",
                 str(out)]) == 0
    assert (out / "fcd.parquet").is_file() and not (out / "time_space.png").exists()
    capsys.readouterr()
    assert main(["time-space", str(out)]) == 2
    assert "give the overlay it ran with (--overlay FILE)" in capsys.readouterr().err
    assert not (out / "time_space.png").exists()
    # with the overlay it ran with, the command finds the corridor
    overlay = HIGHWAY_CFG.with_name("highway.overlay.json")
    assert main(["time-space", str(out), "--overlay", str(overlay)]) == 0
    assert _is_png(out / "time_space.png")
    assert json.loads((out / "summary.json").read_text())["scenario"] == str(HIGHWAY_CFG)
    # a configuration run with its overlay writes its own
    with_overlay = tmp_path / "cfg_overlay"
    assert main(["run", str(HIGHWAY_CFG), "--learned-vtype", "learned", "--overlay",
                 str(overlay), "--policy", str(policy_path), "--duration", "5",
                 "--no-progress", "--out", str(with_overlay)]) == 0
    assert _is_png(with_overlay / "time_space.png")
    # --no-time-space: the same run, no diagram
    without = tmp_path / "cfg_no_diagram"
    assert main(["run", str(HIGHWAY_CFG), "--learned-vtype", "learned", "--overlay",
                 str(overlay), "--policy", str(policy_path), "--duration", "5",
                 "--no-progress", "--no-time-space", "--out", str(without)]) == 0
    assert (without / "fcd.parquet").is_file() and not (without / "time_space.png").exists()
