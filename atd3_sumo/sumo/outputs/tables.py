"""Output tables written as a run goes, so that memory stays flat in run length: one table
with a fixed schema written block by block (:class:`StreamedTable`: Parquet row groups, or
CSV blocks), and a CSV file that SUMO is still writing turned into Parquet as it grows
(:class:`CsvToParquet`)."""

from __future__ import annotations

import io
from pathlib import Path


def read_csv(source, **options):
    """``pyarrow.csv.read_csv`` with pyarrow's own signal handling off, so that SIGINT and
    SIGTERM reach the process's handler whole. With it on, pyarrow catches a signal during
    the read to cancel it; a run's handler records a request to stop and still wants the
    rows, and pyarrow lost some of those signals altogether (6 to 38 of 300 threaded reads
    here, the machine busy). pyarrow has no getter for the setting, so it is set back to
    pyarrow's default (on) after the read."""
    import pyarrow as pa
    import pyarrow.csv as pc

    pa.enable_signal_handlers(False)
    try:
        return pc.read_csv(source, **options)
    finally:
        pa.enable_signal_handlers(True)


class StreamedTable:
    """One output table written block by block with a fixed schema: a Parquet file (one
    row group per block) or a CSV file (header once). The file exists, with its schema,
    once :meth:`close` has run, even when no row was written. :meth:`snapshot` reads every
    row so far while writing goes on (the rows so far are finished as a part file, which
    :meth:`close` merges back)."""

    def __init__(self, path: Path, schema, csv: bool = False):
        self.path = Path(path)
        self.schema = schema
        self.csv = csv
        self.rows = 0
        self._writer = None
        self._parts: list[Path] = []

    def _open(self):
        if self.csv:
            import pyarrow.csv as pc

            return pc.CSVWriter(str(self.path), self.schema)
        import pyarrow as pa
        import pyarrow.parquet as pq

        # dictionary encoding pays for the repetitive strings only; tried on the float
        # columns it costs more than half of the write time
        strings = [f.name for f in self.schema
                   if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]
        return pq.ParquetWriter(str(self.path), self.schema, use_dictionary=strings)

    def write(self, table) -> None:
        """Append a pyarrow Table (cast to the schema; column order is the schema's)."""
        if self._writer is None:
            self._writer = self._open()
        if table.num_rows:
            self._writer.write_table(table.select(self.schema.names).cast(self.schema))
            self.rows += table.num_rows

    def _read(self, path: Path):
        import pyarrow.csv as pc
        import pyarrow.parquet as pq

        if self.csv:
            types = {f.name: f.type for f in self.schema}
            return read_csv(str(path), convert_options=pc.ConvertOptions(
                column_types=types, strings_can_be_null=True)).cast(self.schema)
        return pq.read_table(str(path))

    def _end_part(self) -> None:
        """Finish the open file as the next part."""
        if self._writer not in (None, False):
            self._writer.close()
            part = self.path.with_name(f".{self.path.name}.part{len(self._parts)}")
            self.path.rename(part)
            self._parts.append(part)
            self._writer = None

    def snapshot(self):
        """Every row written so far, as a pyarrow Table; writing may go on."""
        import pyarrow as pa

        if self._writer is False:
            return self._read(self.path)
        self._end_part()
        return pa.concat_tables([self.schema.empty_table()]
                                + [self._read(p) for p in self._parts])

    def close(self) -> None:
        """Finish the file (idempotent)."""
        if self._parts:
            self._end_part()
            parts, self._parts = self._parts, []
            self._writer = self._open()
            for part in parts:
                if self.csv:
                    self._writer.write_table(self._read(part))
                else:
                    import pyarrow.parquet as pq

                    f = pq.ParquetFile(str(part))
                    for g in range(f.num_row_groups):
                        self._writer.write_table(f.read_row_group(g))
                part.unlink()
        if self._writer is None:
            self._writer = self._open()
        if self._writer is not False:
            self._writer.close()
            self._writer = False


class CsvToParquet:
    """Converts a CSV file that SUMO is still writing (``--fcd-output x.csv``) into a
    Parquet file as it grows: each :meth:`pump` reads the complete lines added since the
    last one and writes them as one row group. SUMO's own Parquet writer keeps the whole
    file in memory until the run ends; this keeps memory flat."""

    def __init__(self, source: Path, target: Path, schema, delimiter: str = ";",
                 transform=None):
        self.source = Path(source)
        self.table = StreamedTable(target, schema)
        self.delimiter = delimiter
        self.transform = transform or (lambda table: table)
        """pyarrow Table -> Table, applied to every block before it is written."""
        self._offset = 0
        self._header = b""

    def pump(self, final: bool = False) -> None:
        """Convert the complete lines written so far (``final``: everything, then close)."""
        import pyarrow.csv as pc

        if self.source.is_file():
            with self.source.open("rb") as f:
                f.seek(self._offset)
                chunk = f.read()
            if not final:
                chunk = chunk[: chunk.rfind(b"\n") + 1]
            self._offset += len(chunk)
            if not self._header:
                cut = chunk.find(b"\n") + 1
                self._header, chunk = chunk[:cut], chunk[cut:]
            if chunk.strip():
                types = {f.name: f.type for f in self.table.schema}
                self.table.write(self.transform(read_csv(
                    io.BytesIO(self._header + chunk),
                    parse_options=pc.ParseOptions(delimiter=self.delimiter),
                    convert_options=pc.ConvertOptions(column_types=types,
                                                      strings_can_be_null=True))))
        if final:
            self.table.close()
