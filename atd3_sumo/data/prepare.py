"""Prepare episodes once and cache them: sources -> validated pairs -> episodes -> splits.

The cache directory (default ``<repo>/data/cache``) holds ``train.npz``,
``validation.npz``, ``test.npz`` (:meth:`EpisodeSet.save`) and ``manifest.json`` (config,
every source file with its SHA-256, counts, the ingest report and the overall digest).
A run whose sources and config give the same digest reuses the cache ("cache hit"); any
changed byte in a source, or any changed setting, rebuilds it. A build is written to a
temporary sibling directory and renamed into place, so a failed prepare leaves the
previous cache as it was.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from atd3_sumo.data.config import LoadConfig, PrepareConfig
from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.data.episodes import SPLITS, cut_episodes, split_by_driver
from atd3_sumo.data.formats.discover import LOADERS, MANIFEST, SourceFile, discover
from atd3_sumo.data.paths import default_cache_dir, default_source_dir
from atd3_sumo.data.table import PAIR_COLUMNS, DataValidationError, IngestReport
from atd3_sumo.interrupt import replace_dir, staging_dir

MANIFEST_FILE = "manifest.json"
CACHE_FORMAT = 2
"""Bumped when the cache layout, the manifest or the meaning of its arrays changes."""


@dataclass(frozen=True)
class PreparedData:
    """The result of :func:`prepare`: where the episodes are and how they were made."""

    cache_dir: Path
    """Directory holding the split files and manifest.json."""
    manifest: dict
    """Contents of manifest.json."""
    cache_hit: bool
    """True when an existing cache matched and nothing was rebuilt."""
    reason: str
    """Why the cache was reused or rebuilt."""

    @property
    def report(self) -> IngestReport:
        """Repairs, rejections and notes of the build."""
        return IngestReport.from_dict(self.manifest["report"])

    def split(self, name: str) -> EpisodeSet:
        """Episodes of one split."""
        return load_split(name, self.cache_dir)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _fingerprint(files: list[SourceFile], config: PrepareConfig) -> tuple[list[dict], str]:
    """Per-file digests of every file that is read, and the overall cache key."""
    entries = [
        {"name": f.name, "path": str(f.path), "layout": f.layout, "sha256": _sha256(f.path)}
        for f in files
        if f.layout in LOADERS or f.layout == MANIFEST
    ]
    key = {
        "format": CACHE_FORMAT,
        "config": config.to_dict(),
        "files": [[e["name"], e["layout"], e["sha256"]] for e in entries],
    }
    return entries, hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()


def _read_manifest(cache_dir: Path) -> dict | None:
    try:
        manifest = json.loads((cache_dir / MANIFEST_FILE).read_text())
    except (OSError, ValueError):
        return None
    return manifest if all((cache_dir / f"{s}.npz").exists() for s in SPLITS) else None


def _cache_miss_reason(old: dict | None, entries: list[dict], config: PrepareConfig) -> str:
    if old is None:
        return "no cache yet"
    if old.get("format") != CACHE_FORMAT or old.get("config") != config.to_dict():
        return "config or cache format changed"
    before = {e["name"]: e["sha256"] for e in old.get("sources", [])}
    now = {e["name"]: e["sha256"] for e in entries}
    changed = sorted(n for n in now.keys() & before.keys() if now[n] != before[n])
    added, removed = sorted(now.keys() - before.keys()), sorted(before.keys() - now.keys())
    parts = [
        f"{len(v)} source file(s) {what} ({', '.join(v[:3])}{', ...' if len(v) > 3 else ''})"
        for what, v in (("changed", changed), ("added", added), ("removed", removed))
        if v
    ]
    return "; ".join(parts) or "cache differs"


def prepare(
    sources: list[Path] | None = None,
    out: Path | None = None,
    config: PrepareConfig | None = None,
    *,
    progress: bool = False,
    force: bool = False,
) -> PreparedData:
    """Build (or reuse) the train/validation/test episode cache.

    ``sources``: files or directories searched recursively (default
    :func:`default_source_dir`); ``out``: the cache directory (default
    :func:`default_cache_dir`). With ``config.load.on_invalid='reject'`` invalid pairs and
    files are left out and listed in the report; with 'raise' the first one stops the build.
    Raises FileNotFoundError when no NGSIM file is found, and DataValidationError (the
    cache left as it was) when not one episode could be cut.
    """
    config = config or PrepareConfig()
    sources = [Path(s) for s in (sources or [default_source_dir()])]
    out = Path(out or default_cache_dir())
    files = _discover(sources)
    entries, digest = _fingerprint(files, config)
    old = _read_manifest(out)
    if not force and old is not None and old.get("digest") == digest:
        return PreparedData(out, old, True, "cache hit: sources and config unchanged")
    reason = "forced rebuild" if force else _cache_miss_reason(old, entries, config)

    report = IngestReport()
    table = _load_files(files, config.load, report, progress,
                        {e["path"]: e["sha256"] for e in entries})
    episodes = _require_episodes(cut_episodes(table, config.episodes, report), table, report,
                                 sources, config)
    splits = split_by_driver(episodes, config.split)
    manifest = {
        "format": CACHE_FORMAT,
        "digest": digest,
        "config": config.to_dict(),
        "sources": entries,
        "by_source": _source_counts(table, episodes, config.episodes.rows),
        "counts": _split_counts(splits),
        "report": report.to_dict(),
    }
    _write_atomically(out, splits, manifest)
    return PreparedData(out, manifest, False, f"rebuilt: {reason}")


def _load_files(
    files: list[SourceFile],
    cfg: LoadConfig,
    report: IngestReport,
    progress: bool,
    sha256: dict[str, str],
) -> pd.DataFrame:
    """Canonical pair table of every loadable file; unknown layouts are skipped, invalid
    files rejected (or raised, with ``cfg.on_invalid='raise'``), a file whose SHA-256
    (``sha256``: path -> digest) repeats an earlier file's rejected, all of it reported."""
    tables = []
    for f in files:
        if f.layout is None:
            report.add("skipped_file", str(f.path), "unknown layout (first line not recognised)")
    loadable = [f for f in files if f.layout in LOADERS]
    owner: dict[str, Path] = {}  # pair id -> file: a copy of a file would count twice
    first_copy: dict[str, Path] = {}  # SHA-256 -> file: the same recording under two names
    for f in tqdm(loadable, desc="NGSIM files", unit="file", disable=not progress):
        digest = sha256[str(f.path)]
        if digest in first_copy:
            report.add("rejected_file", str(f.path), f"same contents (SHA-256 {digest[:12]}...) "
                       f"as {first_copy[digest]}: only the first copy is kept")
            continue
        first_copy[digest] = f.path
        try:
            table = LOADERS[f.layout](f.path, cfg, report)
            clash = next((p for p in table["pair_id"].unique() if p in owner), None)
            if clash is not None:
                raise DataValidationError(
                    f"{f.path}: pair {clash} was already loaded from {owner[clash]} "
                    "(the same recording twice?)"
                )
        except DataValidationError as exc:
            if cfg.on_invalid == "raise":
                raise
            report.add("rejected_file", str(f.path), str(exc))
            continue
        owner.update(dict.fromkeys(table["pair_id"].unique(), f.path))
        tables.append(table)
    return pd.concat(tables, ignore_index=True) if tables else pd.DataFrame(columns=[*PAIR_COLUMNS])


def load_episodes(
    sources: list[Path], config: PrepareConfig | None = None, report: IngestReport | None = None
) -> EpisodeSet:
    """All episodes of the given NGSIM files or directories, uncached and unsplit.

    For evaluating on a user's own extract; ``report`` (if given) collects the repairs and
    rejections. Raises FileNotFoundError when no file of a known layout is found, and
    DataValidationError (saying what was rejected) when not one episode could be cut.
    """
    config = config or PrepareConfig()
    report = report if report is not None else IngestReport()
    files = _discover([Path(s) for s in sources])
    entries, _ = _fingerprint(files, config)
    table = _load_files(files, config.load, report, False,
                        {e["path"]: e["sha256"] for e in entries})
    return _require_episodes(cut_episodes(table, config.episodes, report), table, report,
                             sources, config)


def _require_episodes(episodes: EpisodeSet, table: pd.DataFrame, report: IngestReport,
                      sources, config: PrepareConfig) -> EpisodeSet:
    """The episodes, or DataValidationError saying why there is not one."""
    if len(episodes):
        return episodes
    rejected = report.of_kind("rejected_file") + report.of_kind("rejected_pair")
    longest = int(table.groupby("pair_id").size().max()) if len(table) else 0
    why = "; ".join(i.describe() for i in rejected[:3]) + "; ..." * (len(rejected) > 3)
    raise DataValidationError(
        f"no {config.episodes.rows}-row episode in {[str(s) for s in sources]}: "
        + (f"rejected {why}" if rejected else f"the longest valid segment has {longest} rows")
    )


def _discover(sources: list[Path]) -> list[SourceFile]:
    """:func:`discover`, refusing a tree without a single file of a known layout."""
    files = discover(sources)
    if not any(f.layout in LOADERS for f in files):
        raise FileNotFoundError(
            f"no NGSIM file of a known layout under {[str(s) for s in sources]} "
            f"(known: {sorted(LOADERS)}); pass --source or set ATD3_NGSIM_DIR"
        )
    return files


def _source_counts(table: pd.DataFrame, episodes: EpisodeSet, rows: int) -> dict:
    """Drivers, segments, rows and episodes per source; segments too short for an episode."""
    sizes = table.groupby("pair_id", sort=False).size()
    source_of = table.groupby("pair_id", sort=False)["source"].first()
    made = Counter(episodes.source.tolist())
    return {
        src: {
            "segments": int(len(part)),
            "rows": int(part.sum()),
            "longest_segment_rows": int(part.max()),
            "short_segments": int((part < rows).sum()),
            "drivers": int(table.loc[table["source"] == src, "driver_id"].nunique()),
            "episodes": int(made.get(src, 0)),
        }
        for src, part in sizes.groupby(source_of)
    }


def _split_counts(splits: dict[str, EpisodeSet]) -> dict:
    """Drivers, episodes, rows and speed and gap ranges per split and site."""
    counts: dict = defaultdict(dict)
    for name, es in splits.items():
        for site in sorted(set(es.site)) + ["all"]:
            part = es if site == "all" else es.where_site(site)
            if not len(part):
                counts[name][site] = {"drivers": 0, "episodes": 0, "rows": 0}
                continue
            counts[name][site] = {
                "drivers": len(set(part.driver_id)),
                "episodes": len(part),
                "rows": int(part.speed_mps.size),
                "speed_mps": [float(part.speed_mps.min()), float(part.speed_mps.max())],
                "gap_m": [float(part.gap_m.min()), float(part.gap_m.max())],
            }
    return dict(counts)


def _write_atomically(out: Path, splits: dict[str, EpisodeSet], manifest: dict) -> None:
    """Write into a temporary sibling of ``out``, then swap it in with renames."""
    tmp = staging_dir(out)
    try:
        for name, es in splits.items():
            es.save(tmp / f"{name}.npz")
        (tmp / MANIFEST_FILE).write_text(json.dumps(manifest, indent=1))
        replace_dir(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def load_split(name: str, cache_dir: Path | None = None) -> EpisodeSet:
    """Episodes of split ``name`` ('train', 'validation' or 'test') from the cache."""
    if name not in SPLITS:
        raise ValueError(f"unknown split {name!r}; choose one of {SPLITS}")
    cache_dir = Path(cache_dir or default_cache_dir())
    path = cache_dir / f"{name}.npz"
    if not path.exists():
        raise FileNotFoundError(
            f"no prepared episodes at {path}: run `atd3-sumo data prepare` first "
            "(or set ATD3_DATA_DIR to the cache directory)"
        )
    return EpisodeSet.load(path)


def format_summary(prepared: PreparedData) -> str:
    """Human-readable summary: splits per site, sources, repairs and rejections."""
    m = prepared.manifest
    ep = m["config"]["episodes"]
    rows = ep["warmup_steps"] + ep["sim_steps"]
    w = max(8, *(len(site) + 2 for sites in m["counts"].values() for site in sites))
    lines = [
        f"NGSIM episodes in {prepared.cache_dir} ({prepared.reason})",
        f"episode = {ep['warmup_steps']} warm-up + {ep['sim_steps']} simulated rows = {rows} "
        f"rows ({rows * 0.1:.1f} s); non-overlapping windows, rows after the last full window "
        "dropped; split by driver, stratified by site, seed "
        f"{m['config']['split']['seed']}",
        "",
        f"{'split':<11}{'site':<{w}}{'drivers':>8}{'episodes':>9}{'rows':>9}"
        f"{'speed m/s':>16}{'gap m':>16}",
    ]
    for split, sites in m["counts"].items():
        for site, c in sites.items():
            rng = [
                f"{c[k][0]:6.2f}..{c[k][1]:<6.2f}" if c["episodes"] else "-"
                for k in ("speed_mps", "gap_m")
            ]
            lines.append(
                f"{split:<11}{site:<{w}}{c['drivers']:>8}{c['episodes']:>9}{c['rows']:>9}"
                f"{rng[0]:>16}{rng[1]:>16}"
            )
    lines += ["", "sources:"]
    layouts = Counter(e["layout"] for e in m["sources"])
    for src, c in m["by_source"].items():
        note = ""
        if c["episodes"] == 0:
            note = (
                f"  <- no episode: its longest segment has {c['longest_segment_rows']} rows, "
                f"an episode needs {rows}"
            )
        lines.append(
            f"  {src}: {layouts.get(src, 0)} files, {c['drivers']} drivers, {c['segments']} "
            f"segments, {c['rows']} rows, {c['episodes']} episodes{note}"
        )
    report = prepared.report
    lines += ["", "repairs and rejections:"]
    for kind, title in (
        ("split", "segments split"),
        ("rejected_file", "rejected files"),
        ("rejected_pair", "rejected pairs"),
        ("skipped_file", "skipped files"),
    ):
        issues = report.of_kind(kind)
        lines.append(f"  {title}: {len(issues) or 'none'}")
        lines += [
            f"    {i.file * (i.file not in i.message)}{f' [{i.pair_id}]' * bool(i.pair_id)}"
            f"{': ' * (i.file not in i.message)}{i.message}"
            for i in issues
        ]
    short = [f"{src} {c['short_segments']}" for src, c in m["by_source"].items()]
    lines.append(f"  segments too short for one {rows}-row episode: {', '.join(short) or 'none'}")
    notes: dict[str, list[str]] = defaultdict(list)
    for i in report.of_kind("note"):
        notes[i.message].append(i.file)
    lines += ["", "notes:"] + [
        f"  {where[0] if len(where) == 1 else f'{len(where)} files'}: {msg}"
        for msg, where in notes.items()
    ]
    return "\n".join(lines)
