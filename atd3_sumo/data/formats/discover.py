"""Find car-following source files in any directory tree and tell their layout.

Users bring their own extracts, so a directory may mix layouts and nest folders; every
``*.csv`` and ``*.txt`` below a source, gzipped (``*.csv.gz``, ``*.txt.gz``) or not, is
looked at, in sorted order. The layout comes from the first line (OpenACC's files: their
first lines, up to the ``Time`` header; pair-column files: also the ``dataset`` of their
manifest row). Files of no known layout are skipped (and reported), ``manifest.csv`` files
are read by the loader of the files next to them. docs/data_formats.md lists the layouts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from atd3_sumo.data.config import LoadConfig
from atd3_sumo.data.formats import openacc, plain, raw_ngsim, reconstructed, us101_reference
from atd3_sumo.data.table import DataValidationError, IngestReport, open_text

Loader = Callable[[Path, LoadConfig, IngestReport], pd.DataFrame]
LOADERS: dict[str, Loader] = {
    reconstructed.SOURCE: reconstructed.load_reconstructed,
    us101_reference.SOURCE: us101_reference.load_us101_reference,
    raw_ngsim.SOURCE: raw_ngsim.load_raw_ngsim,
    reconstructed.OPENACC_SOURCE: reconstructed.load_reconstructed,
    openacc.SOURCE: openacc.load_openacc,
    plain.SOURCE: plain.load_plain,
}
"""Loader of each layout: (path, config, report) -> validated canonical pair table."""
MANIFEST = "manifest"
SUFFIXES = (".csv", ".txt", ".csv.gz", ".txt.gz")


@dataclass(frozen=True)
class SourceFile:
    """One discovered file."""

    path: Path
    """Absolute path."""
    layout: str | None
    """A key of :data:`LOADERS`, 'manifest', or None for an unknown layout."""
    name: str
    """Path relative to the source directory it was found under, prefixed by that
    directory's name (stable when the tree moves)."""


def detect_layout(path: Path) -> str | None:
    """Layout of a file from its first line (or lines), or None."""
    if path.name == "manifest.csv":
        return MANIFEST
    try:
        with open_text(path) as f:
            first = f.readline().strip()
        if first.split(",", 1)[0].strip('"') == openacc.FIRST_KEY and openacc.metadata_rows(path):
            return openacc.SOURCE
    except (OSError, EOFError):  # unreadable, or a broken gzip stream
        return None
    if first[:1].isdigit():  # header-less: only the original NGSIM .txt layout has none
        return raw_ngsim.SOURCE if len(first.split()) == len(raw_ngsim.FULL_LAYOUT) else None
    header = {c.strip().strip('"').lower() for c in first.split(",")}
    if header == set(us101_reference.COLUMNS):
        return us101_reference.SOURCE
    if {c.lower() for c in reconstructed.COLUMNS} <= header:
        try:
            return reconstructed.pair_layout(path)
        except DataValidationError:  # a broken manifest: its loader rejects the file, saying why
            return reconstructed.SOURCE
    if {c.lower() for c in raw_ngsim.REQUIRED} <= header:
        return raw_ngsim.SOURCE
    if plain.is_plain_header(header):
        return plain.SOURCE
    return None


def discover(sources: list[Path]) -> list[SourceFile]:
    """Every candidate file under the given files or directories (recursively), sorted."""
    found: dict[Path, SourceFile] = {}
    for source in map(Path, sources):
        if not source.exists():
            raise FileNotFoundError(f"NGSIM source {source} does not exist")
        root = source.parent if source.is_file() else source
        paths = [source] if source.is_file() else sorted(source.rglob("*"))
        for p in paths:
            if p.is_file() and p.name.lower().endswith(SUFFIXES):
                resolved = p.resolve()
                name = f"{root.name}/{p.relative_to(root).as_posix()}"
                found.setdefault(resolved, SourceFile(resolved, detect_layout(p), name))
    return sorted(found.values(), key=lambda s: s.name)
