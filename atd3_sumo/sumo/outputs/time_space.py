"""``time_space.png``: the corridor's time-space diagram of a run.

Position along the corridor (chainage, m, :mod:`atd3_sumo.sumo.scenario.geometry`) against
time, coloured by the mean speed of every vehicle in each cell (from ``fcd.parquet``), and
below it the learned vehicles' mean attention entropy on the same axes (from
``traces.parquet``), with the deceleration zones, the ad segments and the hotspot marked.
Only a scenario or an overlay that names a corridor has one.

Memory stays flat in run length: the files are read in batches of a few columns, each
batch is mapped to chainage (vehicles off the corridor are left out) and summed into a
fixed grid of time x chainage cells (:class:`Grid`, :class:`CellMeans`), at most
:data:`MAX_TIME_BINS` x :data:`MAX_CHAINAGE_BINS` of them: cells are
:data:`TIME_BIN_S` x :data:`CHAINAGE_BIN_M` unless the run is longer, or the corridor
longer, than that many fit.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atd3_sumo.sumo.scenario.description import Scenario

TIME_SPACE_PNG = "time_space.png"
"""The diagram's file name in a run folder."""
TIME_BIN_S = 1.0
"""Default cell duration, s."""
CHAINAGE_BIN_M = 10.0
"""Default cell length, m."""
MAX_TIME_BINS = 1800
"""At most this many cells along time (a longer run gets longer cells)."""
MAX_CHAINAGE_BINS = 400
"""At most this many cells along the corridor (a longer one gets longer cells)."""
BATCH_ROWS = 1 << 16
"""Rows read at a time."""
NO_VEHICLE_RGBA = (0.93, 0.93, 0.93, 1.0)
"""Colour of a cell where no vehicle was."""
_FCD_COLUMNS = ["timestep_time", "vehicle_edge", "vehicle_pos", "vehicle_speed"]
_TRACE_COLUMNS = ["time_s", "chainage_m", "attention_entropy"]


@dataclass(frozen=True)
class Grid:
    """Time x chainage cells: cell (i, j) holds times [t0 + i dt, t0 + (i+1) dt) and
    chainages [j dx, (j+1) dx); the last cell of each axis also holds its upper end."""

    t0_s: float
    dt_s: float
    nt: int
    dx_m: float
    nx: int

    @classmethod
    def covering(cls, t_lo_s: float, t_hi_s: float, length_m: float,
                 time_bin_s: float = TIME_BIN_S, chainage_bin_m: float = CHAINAGE_BIN_M,
                 max_time_bins: int = MAX_TIME_BINS,
                 max_chainage_bins: int = MAX_CHAINAGE_BINS) -> Grid:
        """The grid over times [t_lo_s, t_hi_s] and chainages [0, length_m]: cells of
        ``time_bin_s`` x ``chainage_bin_m``, made a whole multiple longer where more than
        the maximum would be needed."""
        if not (t_hi_s >= t_lo_s and length_m > 0):
            raise ValueError(f"no time-space grid over {t_lo_s}..{t_hi_s} s and "
                             f"{length_m} m")
        t0 = math.floor(t_lo_s / time_bin_s) * time_bin_s
        dt = _fit(t_hi_s - t0, time_bin_s, max_time_bins)
        dx = _fit(length_m, chainage_bin_m, max_chainage_bins)
        nt = min(max(1, math.ceil((t_hi_s - t0) / dt - 1e-9)), max_time_bins)
        nx = min(max(1, math.ceil(length_m / dx - 1e-9)), max_chainage_bins)
        return cls(t0, dt, nt, dx, nx)

    @property
    def time_edges_s(self) -> np.ndarray:
        """The cells' bounds along time, s (nt + 1)."""
        return self.t0_s + self.dt_s * np.arange(self.nt + 1)

    @property
    def chainage_edges_m(self) -> np.ndarray:
        """The cells' bounds along the corridor, m (nx + 1)."""
        return self.dx_m * np.arange(self.nx + 1)

    def cells(self, time_s, chainage_m) -> np.ndarray:
        """Flat cell index (i * nx + j) of every point; -1 outside the grid or NaN."""
        t = np.asarray(time_s, dtype=float)
        x = np.asarray(chainage_m, dtype=float)
        with np.errstate(invalid="ignore"):
            i = np.floor((t - self.t0_s) / self.dt_s)
            j = np.floor(x / self.dx_m)
            # the upper end of each axis belongs to its last cell
            i = np.where((i == self.nt) & (t <= self.t0_s + self.nt * self.dt_s),
                         self.nt - 1, i)
            j = np.where((j == self.nx) & (x <= self.nx * self.dx_m), self.nx - 1, j)
            inside = (i >= 0) & (i < self.nt) & (j >= 0) & (j < self.nx)
        out = np.full(t.shape, -1, dtype=np.int64)
        out[inside] = i[inside].astype(np.int64) * self.nx + j[inside].astype(np.int64)
        return out


def _fit(span: float, step: float, max_bins: int) -> float:
    """``step``, or the least whole multiple of it that covers ``span`` in max_bins."""
    return step * max(1, math.ceil(span / (step * max_bins) - 1e-9))


class CellMeans:
    """Running sum and count per cell of a :class:`Grid`: the mean of a quantity per cell,
    whatever number of points is added."""

    def __init__(self, grid: Grid):
        self.grid = grid
        self.sum = np.zeros(grid.nt * grid.nx)
        self.count = np.zeros(grid.nt * grid.nx, dtype=np.int64)

    def add(self, time_s, chainage_m, values) -> None:
        """Add points (NaN values and points outside the grid are left out)."""
        v = np.asarray(values, dtype=float)
        idx = self.grid.cells(time_s, chainage_m)
        ok = (idx >= 0) & np.isfinite(v)
        n = self.sum.size
        self.sum += np.bincount(idx[ok], weights=v[ok], minlength=n)
        self.count += np.bincount(idx[ok], minlength=n)

    def mean(self) -> np.ndarray:
        """(nt, nx) mean per cell, NaN where no point fell."""
        with np.errstate(invalid="ignore", divide="ignore"):
            m = np.where(self.count > 0, self.sum / np.maximum(self.count, 1), np.nan)
        return m.reshape(self.grid.nt, self.grid.nx)


def chainage_of(edges, lane_pos_m, edge_start_m: dict) -> np.ndarray:
    """Chainage of FCD rows: the start of their edge on the corridor plus the position on
    it; NaN off the corridor. ``edges``: a pyarrow (dictionary) string array or a sequence
    of edge ids."""
    import pyarrow as pa
    import pyarrow.compute as pc

    arr = edges if isinstance(edges, (pa.Array, pa.ChunkedArray)) else pa.array(edges)
    if isinstance(arr, pa.ChunkedArray):
        arr = arr.combine_chunks()
    if not pa.types.is_dictionary(arr.type):
        arr = pc.dictionary_encode(arr)
    starts = np.array([np.nan if e is None else edge_start_m.get(e, np.nan)
                       for e in arr.dictionary.to_pylist()] + [np.nan])
    codes = arr.indices.to_numpy(zero_copy_only=False)
    codes = np.where(arr.indices.is_null().to_numpy(zero_copy_only=False), len(starts) - 1,
                     codes).astype(np.int64)
    return starts[codes] + np.asarray(lane_pos_m, dtype=float)


def _batches(path: Path, columns: list[str]):
    """The columns of a Parquet (or a CSV trace) file, batch by batch (pyarrow)."""
    import pyarrow as pa

    if path.suffix == ".csv":
        import pyarrow.csv as pcsv

        reader = pcsv.open_csv(str(path), convert_options=pcsv.ConvertOptions(
            include_columns=columns, column_types={c: pa.float64() for c in columns}))
        yield from reader
        return
    import pyarrow.parquet as pq

    f = pq.ParquetFile(str(path), read_dictionary=[c for c in columns if c == "vehicle_edge"])
    yield from f.iter_batches(batch_size=BATCH_ROWS, columns=columns)


def _time_range(path: Path, column: str) -> tuple[float, float] | None:
    """Least and greatest time in the file (from the Parquet statistics where they are
    kept, else read); None where it holds no row."""
    if path.suffix != ".csv":
        import pyarrow.parquet as pq

        meta = pq.ParquetFile(str(path)).metadata
        k = meta.schema.names.index(column)
        stats = [meta.row_group(g).column(k).statistics for g in range(meta.num_row_groups)
                 if meta.row_group(g).num_rows]
        if not stats:
            return None
        if all(s is not None and s.has_min_max for s in stats):
            return float(min(s.min for s in stats)), float(max(s.max for s in stats))
    lo, hi = math.inf, -math.inf
    for b in _batches(path, [column]):
        t = b.column(0).to_numpy(zero_copy_only=False)
        t = t[np.isfinite(t)]
        if t.size:
            lo, hi = min(lo, float(t.min())), max(hi, float(t.max()))
    return None if lo > hi else (lo, hi)


def _history_steps(path: Path) -> int | None:
    """T of a trace file: its number of beta_j columns."""
    if path.suffix == ".csv":
        with open(path) as f:
            names = f.readline().strip().split(",")
    else:
        import pyarrow.parquet as pq

        names = pq.read_schema(str(path)).names
    return sum(n.startswith("beta_") for n in names) or None


@dataclass
class TimeSpace:
    """What the diagram shows: mean speed and mean attention entropy per cell."""

    grid: Grid
    speed_mps: np.ndarray
    """(nt, nx) mean speed of every vehicle, m/s (NaN: no vehicle)."""
    entropy_nats: np.ndarray
    """(nt, nx) mean attention entropy of the learned vehicles, nats (NaN: none)."""
    history_steps: int | None
    """T of the traces (the entropy of a uniform β is ln T)."""
    length_m: float
    """Length of the corridor, m (the last cells may reach beyond it)."""


def time_space_of(fcd_path: Path, traces_path: Path, edge_start_m: dict, length_m: float,
                  **grid_options) -> TimeSpace:
    """Both grids, read batch by batch (``grid_options``: those of :meth:`Grid.covering`)."""
    fcd_path, traces_path = Path(fcd_path), Path(traces_path)
    ranges = [r for r in (_time_range(fcd_path, "timestep_time"),
                          _time_range(traces_path, "time_s")) if r is not None]
    if not ranges:
        raise ValueError(f"{fcd_path} and {traces_path} hold no row: nothing to draw")
    grid = Grid.covering(min(r[0] for r in ranges), max(r[1] for r in ranges), length_m,
                         **grid_options)
    speed, entropy = CellMeans(grid), CellMeans(grid)
    for b in _batches(fcd_path, _FCD_COLUMNS):
        x = chainage_of(b.column("vehicle_edge"),
                        b.column("vehicle_pos").to_numpy(zero_copy_only=False), edge_start_m)
        speed.add(b.column("timestep_time").to_numpy(zero_copy_only=False), x,
                  b.column("vehicle_speed").to_numpy(zero_copy_only=False))
    for b in _batches(traces_path, _TRACE_COLUMNS):
        entropy.add(*(b.column(c).to_numpy(zero_copy_only=False) for c in _TRACE_COLUMNS))
    return TimeSpace(grid, speed.mean(), entropy.mean(), _history_steps(traces_path),
                     float(length_m))


def plot_time_space(ts: TimeSpace, scenario: Scenario, path: Path, title: str) -> Path:
    """Draw the two panels with the zones, ad segments and hotspot marked."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D

    from atd3_sumo.figures import new_figure, save_png

    g = ts.grid
    fig, axes = new_figure(2, 1, figsize=(11, 8.5), sharex=True, sharey=True,
                           layout="constrained")
    extent = (g.t0_s, g.t0_s + g.nt * g.dt_s, 0.0, g.nx * g.dx_m)
    kmh = ts.speed_mps * 3.6
    top = float(np.nanmax(kmh)) if np.isfinite(kmh).any() else 50.0
    panels = [
        (axes[0], kmh, "RdYlGn", (0.0, 10.0 * math.ceil(max(top, 1.0) / 10.0)),
         "mean speed, km/h", "every vehicle's speed (SUMO's FCD)"),
        (axes[1], ts.entropy_nats, "viridis",
         (0.0, math.log(ts.history_steps) if ts.history_steps else None),
         "mean attention entropy, nats"
         + (f" (uniform β: ln {ts.history_steps} = {math.log(ts.history_steps):.2f})"
            if ts.history_steps else ""),
         "learned vehicles' attention entropy (traces)")]
    for ax, values, cmap_name, (lo, hi), label, what in panels:
        if hi is None:
            hi = float(np.nanmax(values)) if np.isfinite(values).any() else 1.0
        norm = Normalize(lo, max(hi, lo + 1e-9))
        cmap = colormaps[cmap_name].with_extremes(bad=NO_VEHICLE_RGBA)
        # colours of 8 bits: matplotlib resamples them as they are, where a grid of floats
        # costs it four float64 planes of the whole figure (~70 MB)
        rgba = cmap(norm(np.ma.masked_invalid(values.T)), bytes=True)
        ax.imshow(rgba, origin="lower", aspect="auto", extent=extent,
                  interpolation="nearest")
        fig.colorbar(ScalarMappable(norm, cmap), ax=ax, label=label, pad=0.01)
        ax.set_ylabel("chainage along the corridor, m")
        ax.set_title(what, fontsize=10, loc="left")
        if not np.isfinite(values).any():
            ax.text(0.5, 0.5, "no vehicle on the corridor", transform=ax.transAxes,
                    ha="center", va="center", color="0.3")
    axes[1].set_xlabel("time, s")
    axes[1].set_ylim(0.0, ts.length_m)
    handles = _mark_layout(axes, scenario)
    handles.append(Line2D([], [], color=NO_VEHICLE_RGBA, lw=6, label="grey: no vehicle"))
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9)
    fig.suptitle(title)
    return save_png(fig, path)


def _mark_layout(axes, scenario: Scenario) -> list:
    """Horizontal lines at the bounds of every zone, ad segment and the hotspot; the
    legend's handles."""
    from matplotlib.lines import Line2D

    marks = [(z.start_m, z.end_m, "tab:blue", "-", f"deceleration zone ({z.speed_mps * 3.6:.0f}"
              " km/h)") for z in scenario.zones]
    marks += [(a.start_m, a.end_m, "magenta", "--", "ad segment") for a in scenario.ad_segments]
    if scenario.hotspot is not None:
        h = scenario.hotspot
        marks.append((h.position_m, h.position_m + h.length_m, "black", ":",
                      f"hotspot ({h.kind})"))
    handles = {}
    for lo, hi, colour, style, label in marks:
        for ax in axes:
            for y in (lo, hi):
                ax.axhline(y, color=colour, ls=style, lw=1.4)
            ax.axhspan(lo, hi, xmin=0.0, xmax=0.008, color=colour)  # a tab on the left
        handles.setdefault(label, Line2D([], [], color=colour, ls=style, lw=1.4, label=label))
    return list(handles.values())


def trace_file(run_dir: Path) -> Path | None:
    """The run's trace file (Parquet, or CSV with ``--csv``), or None."""
    for name in ("traces.parquet", "traces.csv"):
        if (Path(run_dir) / name).is_file():
            return Path(run_dir) / name
    return None


def draw_time_space(run_dir: str | Path, scenario: Scenario, out: str | Path | None = None,
                    title: str | None = None, **grid_options) -> Path:
    """Draw ``run_dir``'s time-space diagram over ``scenario``'s corridor into ``out``
    (default ``run_dir/time_space.png``); raises ValueError or FileNotFoundError saying
    what is missing (nothing is written then)."""
    from atd3_sumo.sumo.scenario.geometry import Corridor

    run_dir = Path(run_dir)
    if not scenario.mainline:
        raise ValueError(f"scenario {scenario.name} names no corridor (a scenario.json's "
                         "'mainline', an overlay's 'corridor'): there is no time-space "
                         "diagram to draw")
    fcd = run_dir / "fcd.parquet"
    if not fcd.is_file():
        raise FileNotFoundError(f"{run_dir} holds no fcd.parquet (SUMO's FCD, which the "
                                "diagram is drawn from)")
    traces = trace_file(run_dir)
    if traces is None:
        raise FileNotFoundError(f"{run_dir} holds no traces.parquet (the learned drivers' "
                                "traces, which the diagram is drawn from)")
    corridor = Corridor.of(scenario)
    ts = time_space_of(fcd, traces, corridor.edge_start_m, corridor.total_m, **grid_options)
    title = title or (f"{scenario.name}: time-space diagram of the corridor "
                      f"({corridor.total_m:.0f} m, {' → '.join(scenario.mainline)})")
    return plot_time_space(ts, scenario, Path(out) if out else run_dir / TIME_SPACE_PNG,
                           title)


def write_run_time_space(run_dir: Path, scenario: Scenario) -> Path | None:
    """A run's diagram, where its scenario names a corridor and it wrote FCD and traces
    (a configuration that keeps its own FCD output has none here); else None."""
    if not scenario.mainline or not (Path(run_dir) / "fcd.parquet").is_file() \
            or trace_file(run_dir) is None:
        return None
    return draw_time_space(run_dir, scenario)


def run_layout(run_dir: str | Path, overlay: str | Path | None = None) -> Scenario:
    """The layout (corridor, zones, ads, hotspot) a finished run ran over, from its
    ``summary.json``: a shipped scenario by name, a SUMO configuration with ``overlay``
    (the one it ran with: a run folder does not keep it)."""
    from atd3_sumo.sumo.scenario.description import load_scenario
    from atd3_sumo.sumo.scenario.scenario_files import ScenarioFiles
    from atd3_sumo.sumo.scenario.sumocfg import is_sumo_config

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run folder {run_dir} does not exist")
    summary_path = run_dir / "summary.json"
    if not summary_path.is_file():
        raise FileNotFoundError(f"{run_dir} holds no summary.json: not the folder of an "
                                "`atd3-sumo run`")
    try:
        name = json.loads(summary_path.read_text())["scenario"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{summary_path} does not name the scenario it ran") from exc
    if is_sumo_config(name):
        if overlay is None:
            raise ValueError(f"{run_dir} is a run of the SUMO configuration {name}: give "
                             "the overlay it ran with (--overlay FILE), which names the "
                             "corridor")
        return ScenarioFiles.resolve(name, overlay).read().layout
    if overlay is not None:
        raise ValueError(f"{run_dir} is a run of scenario {name!r}, which places its own "
                         "zones: --overlay applies to a run of a SUMO configuration")
    return load_scenario(name)
