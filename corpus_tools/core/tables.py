"""Arrow schemas of the processed tables (columns: docs/DATA_DICTIONARY.md) and atomic Parquet I/O."""

from __future__ import annotations

import csv
import io
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from corpus_tools.core.errors import InputError

SCHEMA_VERSION = "1"
SCHEMA_KEY = b"corpus_tools.schema_version"

_s = pa.string()
SCHEMAS: dict[str, pa.Schema] = {
    "sessions": pa.schema([
        ("session_id", _s), ("source_file", _s), ("source_sha256", _s),
        ("n_tasks", pa.int32()), ("duration_s", pa.float64()),
    ]),
    "tasks": pa.schema([
        ("session_id", _s), ("task_id", pa.int32()), ("start_s", pa.float64()), ("end_s", pa.float64()),
        ("target_object", _s), ("target_type", _s), ("target_attribute", _s), ("target_location", _s),
        ("success", pa.bool_()), ("n_moves", pa.int32()),
    ]),
    "moves": pa.schema([
        ("session_id", _s), ("task_id", pa.int32()), ("move_idx", pa.int32()), ("speaker", _s),
        ("start_s", pa.float64()), ("end_s", pa.float64()), ("text", _s), ("da", _s),
        ("point_target", _s), ("ho_action", _s), ("ho_target", _s),
        ("ref_type", _s), ("ref_attribute", _s), ("ref_location", _s), ("ref_object", _s),
    ]),
    "da_examples": pa.schema([
        ("text", _s), ("label", _s), ("session_id", _s), ("task_id", pa.int32()), ("speaker", _s),
        ("split", _s), ("augmented", pa.bool_()), ("source_row", pa.int64()),
    ]),
    "session_split": pa.schema([("session_id", _s), ("split", _s)]),
}


def to_table(df: pd.DataFrame, name: str) -> pa.Table:
    """Cast a DataFrame to the fixed schema of table `name`, with the schema-version metadata."""
    schema = SCHEMAS[name].with_metadata({SCHEMA_KEY: SCHEMA_VERSION.encode()})
    missing = [f.name for f in schema if f.name not in df.columns]
    if missing:
        raise ValueError(f"table {name} lacks columns {missing}")
    return pa.Table.from_pandas(df[[f.name for f in schema]], schema=schema, preserve_index=False)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def umask_mode() -> int:
    """The mode a plain `open()` would give a new file (mkstemp's files are 0600)."""
    return 0o666 & ~_umask()


def atomic_write_table(table: pa.Table, path: str | Path) -> None:
    """Write Parquet to a temporary file in the same folder, fsync, then os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        pq.write_table(table, tmp, compression="zstd")
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_df(df: pd.DataFrame, name: str, path: str | Path) -> None:
    atomic_write_table(to_table(df, name), path)


def read_df(path: str | Path, name: str | None = None) -> pd.DataFrame:
    """Read a processed table; with `name`, check its columns and schema version."""
    path = Path(path)
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise InputError(path, "table not found") from None
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(path, f"not a readable Parquet file ({exc.__class__.__name__})") from None
    if name is not None:
        meta = table.schema.metadata or {}
        if meta.get(SCHEMA_KEY) != SCHEMA_VERSION.encode():
            raise InputError(path, f"not a corpus-tools {name} table of schema version {SCHEMA_VERSION}")
        missing = [f.name for f in SCHEMAS[name] if f.name not in table.column_names]
        if missing:
            raise InputError(path, f"{name} table lacks columns {missing}")
    return table.to_pandas()


def atomic_write_bytes(data: bytes, path: str | Path) -> None:
    """Same temporary-file-then-rename discipline for JSON, PNG and other small outputs."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(text: str, path: str | Path) -> None:
    atomic_write_bytes(text.encode("utf-8"), path)


def check_output_dir(out: Path, allowed: frozenset[str] | set[str] | tuple[str, ...]) -> None:
    """An existing output folder may be replaced only if it holds nothing but this stage's files."""
    if out.exists():
        if not out.is_dir():
            raise InputError(out, "output path exists and is not a folder")
        other = sorted(p.name for p in out.iterdir() if p.name not in allowed)
        if other:
            raise InputError(out, f"output folder holds other files {other[:5]}; choose another --out")


def publish_dir(tmp: Path, out: Path) -> None:
    """Move a finished temporary folder (built next to `out`) into place, replacing an earlier
    output: the old folder is renamed aside first, so `out` is never a mix of old and new files;
    a kill between the two renames leaves `out` absent and the old one under `.NAME.old-*`."""
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp's folders are 0700
    if out.exists():
        old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
        os.replace(out, old / out.name)
        os.replace(tmp, out)
        shutil.rmtree(old)
    else:
        os.replace(tmp, out)


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    """Rows as CSV (header from the first row; None -> empty cell), written atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else [], lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(buf.getvalue(), path)


def read_tables(tables_dir: str | Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The moves and tasks tables of a `parse` output folder."""
    folder = Path(tables_dir)
    if not folder.is_dir():
        raise InputError(folder, "tables folder not found")
    return read_df(folder / "moves.parquet", "moves"), read_df(folder / "tasks.parquet", "tasks")
