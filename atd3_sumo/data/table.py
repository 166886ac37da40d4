"""The canonical SI pair table and the one validation routine that every loader ends with.

A pair table has one row per 0.1 s step of a follower behind one leader (columns in
:data:`PAIR_COLUMNS`). Loaders convert their source's units to SI exactly once, fill the
table and hand it to :func:`validate_pairs`, which either returns a table that is safe to
cut into episodes or names the file and row of the problem. Nothing is repaired silently:
every split or rejection is recorded in an :class:`IngestReport`.
"""

from __future__ import annotations

import gzip
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.data.config import LoadConfig

PAIR_COLUMNS = {
    "driver_id": "follower identity 'site:period:vehicle', the unit of the split",
    "source": "source layout, e.g. 'i80_reconstructed'",
    "site": "road or track, e.g. 'I-80', 'OpenACC motorway'",
    "pair_id": "one continuous follower-leader segment (unique over all sources)",
    "leader_id": "leader vehicle id as the source names it ('' when the source has none)",
    "t_s": "time in the source's clock, s",
    "speed_mps": "follower speed, m/s",
    "leader_speed_mps": "leader speed, m/s",
    "gap_m": "bumper-to-bumper gap = leader_position - position - leader_length, m",
    "dv_mps": "V_L - V_F (the paper's sign), m/s",
    "position_m": "follower front bumper along the road, m",
    "leader_position_m": "leader front bumper along the road, m",
    "leader_length_m": "leader length used for the gap (recorded or the stated default), m",
    "accel_mps2": "follower acceleration, m/s² (see accel_source)",
    "accel_source": "'recorded' (the source's value) or 'forward_difference' ((V(t+1)-V(t))/dt)",
    "file": "source file the row came from",
    "row": "1-based data row in that file (the header is not counted)",
}
"""Columns of the canonical pair table, with their meaning and units."""

NUMERIC_COLUMNS = (
    "t_s",
    "speed_mps",
    "leader_speed_mps",
    "gap_m",
    "position_m",
    "leader_position_m",
    "leader_length_m",
)
FORWARD_DIFFERENCE = "forward_difference"
RECORDED = "recorded"
GAP_TOLERANCE_M = 0.05
"""Allowed |gap - (leader_position - position - leader_length)|, m (rounding of sources)."""
MAX_PLAUSIBLE_SPEED_MPS = 70.0
"""A file whose 99th-percentile speed exceeds this, m/s (252 km/h), is not car following in
the units assumed (feet read as metres, km/h under an m/s name); one glitch row cannot move
the percentile, a unit slip moves all of it."""

# Known unit slips: ratio of speed to Δposition/Δt they produce, and what it means.
_UNIT_SLIPS = (
    (1.0 / 0.44704, "speeds look like mph (positions in m)"),
    (1.0 / 0.3048, "speeds look like ft/s while positions are in m"),
    (3.6, "speeds look like km/h"),
    (0.3048, "positions look like feet while speeds are in m/s"),
    (0.44704, "speeds look converted from mph twice"),
    (0.3048 / 0.44704, "speeds look like mph while positions are in feet"),
)


class DataValidationError(ValueError):
    """A source that cannot become a correct episode; the message names file and row."""


@dataclass
class Issue:
    """One repair, rejection or note made while ingesting."""

    kind: str
    """'split', 'rejected_pair', 'rejected_file', 'skipped_file', 'short_pair' or 'note'."""
    file: str
    """File concerned."""
    message: str
    """What happened and why."""
    pair_id: str = ""
    """Pair concerned, '' for a whole file."""
    row: int | None = None
    """1-based data row, where one row is to blame."""

    def describe(self) -> str:
        """One line: file, row, what happened, pair (a message may name its file already)."""
        where = "" if self.file in self.message else self.file
        where += f", row {self.row}" * (self.row is not None and "row" not in self.message)
        return f"{where}: {self.message}".lstrip(": ") + f" (pair {self.pair_id})" * bool(
            self.pair_id)


@dataclass
class IngestReport:
    """Everything ingestion did besides the happy path, in order."""

    issues: list[Issue] = field(default_factory=list)
    """Repairs, rejections and notes."""

    def add(self, kind: str, file: str, message: str, pair_id: str = "", row=None) -> None:
        """Record one issue."""
        self.issues.append(Issue(kind, file, message, pair_id, None if row is None else int(row)))

    def of_kind(self, kind: str) -> list[Issue]:
        """Issues of one kind."""
        return [i for i in self.issues if i.kind == kind]

    def to_dict(self) -> dict:
        """JSON-able form."""
        return {"issues": [asdict(i) for i in self.issues]}

    @classmethod
    def from_dict(cls, d: dict) -> IngestReport:
        """Inverse of :meth:`to_dict`."""
        return cls([Issue(**i) for i in d.get("issues", [])])


def open_text(path: Path):
    """A source file opened as text, gunzipped on the fly when its name ends in '.gz'
    (undecodable bytes replaced: the CSV reader names a binary file)."""
    path = Path(path)
    if path.suffix.lower() == ".gz":
        return gzip.open(path, "rt", errors="replace")
    return open(path, errors="replace")


def file_stem(path: Path) -> str:
    """File name without '.gz' and its format suffix: 'a.csv.gz' and 'a.csv' are both 'a'."""
    name = Path(path).name
    name = name[:-3] if name.lower().endswith(".gz") else name
    return Path(name).stem


def require_columns(columns, required, file: str) -> None:
    """Raise naming the file and every missing column."""
    missing = [c for c in required if c not in set(columns)]
    if missing:
        raise DataValidationError(f"{file}: missing column(s) {missing}; found {list(columns)}")


def read_source_csv(
    path: Path, required: Sequence[str], numeric: Sequence[str], keys: Sequence[str] = (), **kw
) -> pd.DataFrame:
    """:func:`read_csv_table`, then :func:`check_numeric_columns`."""
    return check_numeric_columns(read_csv_table(path, **kw), path, required, numeric, keys)


def read_csv_table(path: Path, **kw) -> pd.DataFrame:
    """:func:`pandas.read_csv` (``kw`` passed on); an empty, binary or unparsable file raises
    DataValidationError naming the file (and the row where the parser names a line)."""
    try:
        raw = pd.read_csv(path, **kw)
    except pd.errors.EmptyDataError as exc:
        raise DataValidationError(f"{path}: empty file, no header or data") from exc
    except UnicodeDecodeError as exc:
        raise DataValidationError(f"{path}: not a text file ({exc.reason} at byte {exc.start})") \
            from exc
    except (gzip.BadGzipFile, EOFError) as exc:
        raise DataValidationError(f"{path}: not a readable gzip file ({exc})") from exc
    except (pd.errors.ParserError, ValueError) as exc:
        line = re.search(r"line (\d+)", str(exc))
        header_lines = 0 if kw.get("header", "infer") is None else 1
        where = f", row {int(line.group(1)) - header_lines}" if line else ""
        reason = str(exc).strip().replace("\n", " ")
        raise DataValidationError(f"{path}{where}: not a readable CSV table ({reason})") from exc
    if not isinstance(raw.index, pd.RangeIndex):  # pandas takes extra leading fields as index
        raise DataValidationError(f"{path}, row 1: more fields than the header's {raw.shape[1]}")
    return raw


def check_numeric_columns(
    raw: pd.DataFrame,
    path: Path,
    required: Sequence[str],
    numeric: Sequence[str],
    keys: Sequence[str] = (),
) -> pd.DataFrame:
    """Require columns and numbers; raise DataValidationError naming file, row and column.

    Every cell of the ``numeric`` columns present must be a number ('' and 'nan' read as
    NaN, 'inf' as inf: :func:`validate_pairs` rejects those pairs with their row); ``keys``
    (identities, frame numbers: no later check could name them) must also be finite. Rows
    are 1-based data rows, as in the pair table. Returns ``raw`` with those columns as float.
    """
    require_columns(raw.columns, required, str(path))
    for col in [c for c in numeric if c in raw]:
        values = raw[col]
        if pd.api.types.is_bool_dtype(values):  # 'True'/'False' cells: not numbers either
            values = values.astype("string")
        if not pd.api.types.is_numeric_dtype(values):
            as_number = pd.to_numeric(values, errors="coerce")
            bad = as_number.isna() & values.notna()
            if bad.any():
                i = int(np.argmax(bad.to_numpy()))
                raise DataValidationError(
                    f"{path}, row {i + 1}, column {col!r}: {values.iloc[i]!r} is not a number"
                )
            raw[col] = as_number.astype(float)
    for col in keys:
        bad = ~np.isfinite(raw[col].to_numpy(dtype=float))
        if bad.any():
            i = int(np.argmax(bad))
            raise DataValidationError(
                f"{path}, row {i + 1}, column {col!r}: {raw[col].iloc[i]} is not a finite number"
            )
    return raw


def check_sampling(table: pd.DataFrame, cfg: LoadConfig, file: str) -> None:
    """Raise unless the file's typical time step (median within pairs) is ``cfg.dt_s``.

    A few irregular steps are left to :func:`validate_pairs` (it rejects or splits those
    pairs); a file sampled at another rate would lose every pair, so it is refused whole,
    saying what to do.
    """
    same = table["pair_id"].to_numpy()[1:] == table["pair_id"].to_numpy()[:-1]
    dt = np.diff(table["t_s"].to_numpy(dtype=float))[same]
    dt = dt[np.isfinite(dt) & (dt > 0)]
    if not len(dt):
        return
    step = float(np.median(dt))
    if abs(step - cfg.dt_s) > 1e-3:
        raise DataValidationError(
            f"{file}: rows are {step:.4g} s apart ({1 / step:.3g} Hz), but episodes, the replay "
            f"and the policy all step at {cfg.dt_s} s ({1 / cfg.dt_s:.3g} Hz): resample the file "
            f"to one row every {cfg.dt_s} s (e.g. interpolate speeds, gaps and positions at "
            f"t0 + k × {cfg.dt_s} s) and load it again"
        )


def check_speed_range(table: pd.DataFrame, file: str) -> None:
    """Raise when speeds are beyond car following (:data:`MAX_PLAUSIBLE_SPEED_MPS`), naming
    the likely unit slip. Metres read as feet stay plausible and cannot be caught here."""
    for who, col in (("follower", "speed_mps"), ("leader", "leader_speed_mps")):
        v = table[col].to_numpy(dtype=float)
        v = v[np.isfinite(v)]
        high = float(np.percentile(v, 99)) if len(v) else 0.0
        if high > MAX_PLAUSIBLE_SPEED_MPS:
            raise DataValidationError(
                f"{file}: {who} speeds reach {high:.1f} m/s (99th percentile), above any car "
                f"following ({MAX_PLAUSIBLE_SPEED_MPS:.0f} m/s): lengths look like feet read as "
                "metres (pair files: declare units ft in manifest.csv or pass --units ft) or "
                "speeds like km/h or mph under an m/s name"
            )


def check_speed_units(table: pd.DataFrame, cfg: LoadConfig, file: str) -> None:
    """Compare speeds with Δposition/Δt over moving steps; raise naming the likely unit slip.

    The median of (V(t) + V(t+1))/2 / (Δx/Δt) is 1 when speeds and positions agree; a few
    splices do not move the median, a unit slip moves all of it.
    """
    same = table["pair_id"].to_numpy()[1:] == table["pair_id"].to_numpy()[:-1]
    dt = np.diff(table["t_s"].to_numpy(dtype=float))
    for who, pos, spd in (
        ("follower", "position_m", "speed_mps"),
        ("leader", "leader_position_m", "leader_speed_mps"),
    ):
        v = table[spd].to_numpy(dtype=float)
        rate = np.diff(table[pos].to_numpy(dtype=float)) / np.where(dt > 0, dt, np.nan)
        v_mid = 0.5 * (v[1:] + v[:-1])
        with np.errstate(invalid="ignore"):  # non-finite rows are rejected per pair later
            ok = same & (np.abs(dt - cfg.dt_s) < 1e-3) & (rate > 1.0) & (v_mid > 0.1)
        ok &= np.isfinite(v_mid) & np.isfinite(rate)
        if not ok.any():
            continue  # nothing moves: units cannot be checked, and nothing depends on them
        ratio = float(np.median(v_mid[ok] / rate[ok]))
        if abs(ratio - 1.0) > cfg.speed_ratio_tolerance:
            factor, meaning = min(_UNIT_SLIPS, key=lambda s: abs(np.log(ratio / s[0])))
            hint = meaning if abs(np.log(ratio / factor)) < 0.05 else "units do not match"
            raise DataValidationError(
                f"{file}: {who} speed / (Δposition/Δt) is {ratio:.3f} (median of "
                f"{int(ok.sum())} moving steps), want 1 ± {cfg.speed_ratio_tolerance}: "
                f"{hint} (ratio {factor:.3f})"
            )


def _first_problem(seg: pd.DataFrame, cfg: LoadConfig) -> tuple[int, str] | None:
    """The first (row, reason) that makes a pair unusable, or None."""
    rows = seg["row"].to_numpy()
    numeric = seg[list(NUMERIC_COLUMNS)].to_numpy(dtype=float)
    if (seg["accel_source"] == RECORDED).any():
        numeric = np.column_stack([numeric, seg["accel_mps2"].to_numpy(dtype=float)])
    bad = ~np.isfinite(numeric)
    if bad.any():
        i = int(np.argmax(bad.any(axis=1)))
        names = [*NUMERIC_COLUMNS, "accel_mps2"]
        nan = [names[j] for j in np.flatnonzero(np.isnan(numeric[i]))]
        inf = [names[j] for j in np.flatnonzero(np.isinf(numeric[i]))]
        what = [f"missing value (NaN) in {nan}"] * bool(nan)
        what += [f"infinite value in {inf}"] * bool(inf)
        return rows[i], " and ".join(what)
    t = seg["t_s"].to_numpy()
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.argmax(dt <= 0))
        what = "duplicated" if dt[i] == 0 else "non-increasing"
        return rows[i + 1], f"{what} time stamp t={t[i + 1]:.3f} s after t={t[i]:.3f} s"
    steps = dt / cfg.dt_s
    off = np.abs(steps - np.round(steps)) > 1e-3
    if off.any():
        i = int(np.argmax(off))
        return rows[i + 1], f"time step {dt[i]:.4f} s is not a multiple of {cfg.dt_s} s"
    for col, what in (("leader_id", "leader"), ("leader_length_m", "leader length")):
        values = seg[col].to_numpy()
        changed = values != values[0]
        if changed.any():
            i = int(np.argmax(changed))
            return rows[i], f"leader change within one pair: {what} {values[0]!r} -> {values[i]!r}"
    for col, what in (("speed_mps", "follower speed"), ("leader_speed_mps", "leader speed")):
        v = seg[col].to_numpy()
        if (v < 0).any():
            i = int(np.argmax(v < 0))
            return rows[i], f"negative {what} {v[i]:.3f} m/s"
    gap = seg["gap_m"].to_numpy()
    if (gap < 0).any():
        i = int(np.argmax(gap < 0))
        return rows[i], f"negative gap {gap[i]:.3f} m (vehicles overlap)"
    implied = seg["leader_position_m"] - seg["position_m"] - seg["leader_length_m"]
    wrong = np.abs(gap - implied.to_numpy()) > GAP_TOLERANCE_M
    if wrong.any():
        i = int(np.argmax(wrong))
        return rows[i], (
            f"gap {gap[i]:.3f} m differs from leader position - position - leader length "
            f"= {implied.iloc[i]:.3f} m (front-to-front spacing given as gap?)"
        )
    return None


def _split_points(seg: pd.DataFrame, cfg: LoadConfig) -> list[tuple[int, str]]:
    """Indices i where a new segment starts at row i, with the reason (time gap or splice)."""
    t = seg["t_s"].to_numpy()
    dt = np.diff(t)
    cuts: dict[int, list[str]] = {}
    rows = seg["row"].to_numpy()
    for i in np.flatnonzero(dt > 1.5 * cfg.dt_s):
        cuts.setdefault(i + 1, []).append(f"time gap of {dt[i]:.1f} s")
    for who, pos, spd in (
        ("follower", "position_m", "speed_mps"),
        ("leader", "leader_position_m", "leader_speed_mps"),
    ):
        x = seg[pos].to_numpy()
        v = seg[spd].to_numpy()
        moved = np.diff(x)
        expected = 0.5 * (v[1:] + v[:-1]) * dt
        for i in np.flatnonzero(np.abs(moved - expected) > cfg.max_position_residual_m):
            direction = "back" if moved[i] < 0 else "forward"
            cuts.setdefault(i + 1, []).append(
                f"{who} position jumps {direction} by {abs(moved[i]):.1f} m "
                f"(its speed implies {expected[i]:+.2f} m)"
            )
    return [
        (i, f"{' and '.join(r)} between rows {rows[i - 1]} and {rows[i]}")
        for i, r in sorted(cuts.items())
    ]


def validate_pairs(table: pd.DataFrame, cfg: LoadConfig, report: IngestReport) -> pd.DataFrame:
    """Check a loader's pair table; return it split at splices, with dv and accel filled.

    The table must hold every column of :data:`PAIR_COLUMNS` except ``dv_mps``, rows of a
    pair in time order; ``accel_mps2`` may be NaN where ``accel_source`` is
    'forward_difference'. File-wide problems (missing columns, a sampling interval other
    than ``cfg.dt_s``, speed units, implausible speeds) always raise
    :class:`DataValidationError`. A pair with NaN, non-increasing or irregular time stamps,
    a leader change, a negative speed or gap, or a gap that is not
    leader_position - position - leader_length is rejected and reported
    (``cfg.on_invalid='reject'``) or raises (``'raise'``). Time gaps and position jumps
    (splices) split a pair into segments ``<pair_id>/1``, ``/2``, ... and are reported.
    """
    file = str(table["file"].iloc[0]) if len(table) else "<empty table>"
    require_columns(table.columns, [c for c in PAIR_COLUMNS if c != "dv_mps"], file)
    check_sampling(table, cfg, file)
    check_speed_units(table, cfg, file)  # names a slip between two columns
    check_speed_range(table, file)  # a slip of every length column alike
    kept = []
    for pair_id, seg in table.groupby("pair_id", sort=False):
        problem = _first_problem(seg, cfg)
        if problem is not None:
            row, reason = problem
            if cfg.on_invalid == "raise":
                raise DataValidationError(f"{file}, row {row}: {reason} (pair {pair_id})")
            report.add("rejected_pair", file, reason, pair_id, row)
            continue
        cuts = _split_points(seg, cfg)
        seg = seg.copy()
        if cuts:
            starts = np.zeros(len(seg), dtype=int)
            starts[[i for i, _ in cuts]] = 1
            seg["pair_id"] = [f"{pair_id}/{k + 1}" for k in np.cumsum(starts)]
            for i, reason in cuts:
                report.add(
                    "split", file, f"{reason}: pair split there", pair_id, seg["row"].iloc[i]
                )
        kept.append(seg)
    # Every pair rejected: an empty table that keeps the column types.
    out = pd.concat(kept, ignore_index=True) if kept else table.iloc[:0].copy()
    out["dv_mps"] = out["leader_speed_mps"] - out["speed_mps"]
    _fill_forward_accel(out)
    return out[list(PAIR_COLUMNS)]


def _fill_forward_accel(table: pd.DataFrame) -> None:
    """Forward-difference accelerations per final segment; a segment's last row repeats the
    one before it (a one-row segment gets 0)."""
    fd = table["accel_source"].to_numpy() == FORWARD_DIFFERENCE
    if not fd.any():
        return
    g = table.groupby("pair_id", sort=False)
    nxt_v = g["speed_mps"].shift(-1)
    nxt_t = g["t_s"].shift(-1)
    a = (nxt_v - table["speed_mps"]) / (nxt_t - table["t_s"])
    a = a.groupby(table["pair_id"], sort=False).ffill().fillna(0.0)
    table.loc[fd, "accel_mps2"] = a[fd].to_numpy()
