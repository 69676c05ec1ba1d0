"""Arrow schemas of the processed tables (docs/DATA_DICTIONARY.md), verified Parquet I/O and the
one way a stage publishes its outputs: single files by temporary-file-then-rename, folders by
`staged_dir` (built beside the target, published by one rename, under a lock, marked as ours)."""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import hashlib
import io
import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from corpus_tools.core.errors import InputError, os_error

SCHEMA_VERSION = "1"
SCHEMA_KEY = b"corpus_tools.schema_version"
#: sha256 of the table's values (`content_sha256`), stored in the Parquet schema metadata and
#: checked on read: page checksums do not cover page headers or the footer.
CONTENT_KEY = b"corpus_tools.content_sha256"
#: Where a table's rows come from, in its Parquet schema metadata (e.g. "synthetic: corpus-tools
#: 0.1.0 synth, preset paper, seed 0"): parse records it when it knows, split and augment carry it
#: over, train-da's model card names it. Absent: unknown provenance.
PROVENANCE_KEY = b"corpus_tools.provenance"
#: The file `staged_dir` writes into every folder it publishes: the stage's name and the sha256
#: of every file, so a stage replaces only its own folders and loaders can verify what they read.
MARKER = ".corpus-tools.json"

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
        ("intent_type", _s), ("intent_attribute", _s), ("intent_location", _s), ("intent_object", _s),
    ]),
    "da_examples": pa.schema([
        ("text", _s), ("label", _s), ("session_id", _s), ("task_id", pa.int32()), ("speaker", _s),
        ("split", _s), ("augmented", pa.bool_()), ("source_row", pa.int64()),
    ]),
    "session_split": pa.schema([("session_id", _s), ("split", _s)]),
}
#: integer columns that may hold nulls: pandas' nullable dtype in every table, so they read back alike
NULLABLE_INTS = {"source_row": "Int64"}


def to_table(df: pd.DataFrame, name: str) -> pa.Table:
    """Cast a DataFrame to the fixed schema of table `name`, with the schema-version metadata."""
    schema = SCHEMAS[name].with_metadata({SCHEMA_KEY: SCHEMA_VERSION.encode()})
    missing = [f.name for f in schema if f.name not in df.columns]
    if missing:
        raise ValueError(f"table {name} lacks columns {missing}")
    df = df[[f.name for f in schema]].astype({c: t for c, t in NULLABLE_INTS.items() if c in df.columns})
    return pa.Table.from_pandas(df, schema=schema, preserve_index=False)


def versioned_table(df: pd.DataFrame) -> pa.Table:
    """A table of columns the caller's input decides (e.g. the extractor's moves plus predictions),
    with the schema-version metadata every table carries."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    return table.replace_schema_metadata({**(table.schema.metadata or {}), SCHEMA_KEY: SCHEMA_VERSION.encode()})


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def umask_mode() -> int:
    """The mode a plain `open()` would give a new file (mkstemp's files are 0600)."""
    return 0o666 & ~_umask()


def content_sha256(table: pa.Table) -> str:
    """sha256 of a table's schema metadata (but this hash), column names, types, null masks and
    values (nulls filled), independent of chunking and of what a writer leaves under null slots,
    so a table read back from Parquet hashes like the one written."""
    h = hashlib.sha256()
    meta = {k: v for k, v in (table.schema.metadata or {}).items() if k != CONTENT_KEY}
    for key in sorted(meta):
        h.update(len(key).to_bytes(8, "little") + key + len(meta[key]).to_bytes(8, "little") + meta[key])
    for name in table.column_names:
        col = table.column(name).combine_chunks()
        h.update(f"{name}\0{col.type}\0{len(col)}\0".encode())
        h.update(np.packbits(col.is_null().to_numpy(zero_copy_only=False)).tobytes())
        if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
            filled = col.fill_null("")
            _, offset_buf, data = filled.buffers()
            width = np.int64 if pa.types.is_large_string(col.type) else np.int32
            offsets = np.frombuffer(offset_buf, dtype=width)[filled.offset:filled.offset + len(filled) + 1]
            h.update((offsets - offsets[0]).astype(np.int64).tobytes())
            h.update(b"" if data is None else memoryview(data)[offsets[0]:offsets[-1]])
        elif pa.types.is_boolean(col.type) or pa.types.is_integer(col.type) or pa.types.is_floating(col.type):
            filled = col.fill_null(False if pa.types.is_boolean(col.type) else 0)
            h.update(filled.to_numpy(zero_copy_only=False).tobytes())
        else:  # nested or temporal columns: their Python values
            h.update(json.dumps(col.to_pylist(), default=str).encode())
    return h.hexdigest()


def _fsync_file(path: str | Path) -> None:
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


def fsync_dir(path: str | Path) -> None:
    """fsync a folder, so that a rename inside it survives a power cut once it is reported done."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _atomic_file(path: Path, write: Callable[[str], None]) -> None:
    """`write(tmp)` fills a temporary file beside `path`; it is fsynced, given the umask's mode and
    renamed onto `path`. An OS error is an InputError and nothing is left behind."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise os_error(path, exc) from None
    os.close(fd)
    try:
        write(tmp)
        _fsync_file(tmp)
        os.chmod(tmp, umask_mode())
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise os_error(path, exc) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_table(table: pa.Table, path: str | Path) -> None:
    """Write Parquet (zstd, page checksums, the content hash in the schema metadata) atomically."""
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           CONTENT_KEY: content_sha256(table).encode()})
    _atomic_file(Path(path), lambda tmp: pq.write_table(table, tmp, compression="zstd", write_page_checksum=True))


def write_df(df: pd.DataFrame, name: str, path: str | Path, provenance: str | None = None) -> None:
    """`to_table` then `atomic_write_table`, with `provenance` (when known) under PROVENANCE_KEY."""
    table = to_table(df, name)
    if provenance:
        table = table.replace_schema_metadata({**table.schema.metadata, PROVENANCE_KEY: provenance.encode()})
    atomic_write_table(table, path)


def read_provenance(path: str | Path) -> str | None:
    """The provenance a Parquet table records (PROVENANCE_KEY); None when it records none or is no Parquet file."""
    try:
        value = (pq.read_schema(path).metadata or {}).get(PROVENANCE_KEY)
    except (pa.ArrowException, OSError, ValueError):
        return None
    return value.decode("utf-8", errors="replace") if value else None


def read_table(path: str | Path, require_hash: bool = False) -> pa.Table:
    """A Parquet file with its page checksums and (when present, or `require_hash`) its content
    hash verified: a damaged file is an InputError, never silently changed values."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "table not found" if not path.exists() else "not a regular file")
    try:
        table = pq.read_table(path, page_checksum_verification=True)
        table.schema.names  # noqa: B018 -- decoded lazily: a damaged name is UnicodeDecodeError here, not later
    except (pa.ArrowException, OSError, ValueError) as exc:  # ValueError: e.g. undecodable metadata or names
        raise InputError(path, f"not a readable Parquet file ({exc.__class__.__name__})") from None
    stored = (table.schema.metadata or {}).get(CONTENT_KEY)
    if stored is None and require_hash:
        raise InputError(path, "table has no content checksum: not written by corpus-tools (rerun the stage)")
    if stored is not None and stored.decode(errors="replace") != content_sha256(table):
        raise InputError(path, "table content does not match its checksum: the file is damaged")
    return table


def read_df(path: str | Path, name: str | None = None) -> pd.DataFrame:
    """Read a table (verified by `read_table`); with `name`, also check its columns, schema version
    and that it carries the content hash every corpus-tools table is written with."""
    path = Path(path)
    table = read_table(path, require_hash=name is not None)
    if name is not None:
        meta = table.schema.metadata or {}
        if meta.get(SCHEMA_KEY) != SCHEMA_VERSION.encode():
            raise InputError(path, f"not a corpus-tools {name} table of schema version {SCHEMA_VERSION}")
        missing = [f.name for f in SCHEMAS[name] if f.name not in table.column_names]
        if missing:
            raise InputError(path, f"{name} table lacks columns {missing}")
    try:
        return table.to_pandas()
    except (ValueError, KeyError, TypeError, pa.ArrowException) as exc:  # e.g. damaged pandas metadata
        raise InputError(path, f"table cannot be converted ({exc.__class__.__name__})") from None


def atomic_write_bytes(data: bytes, path: str | Path) -> None:
    """Same temporary-file-then-rename discipline for JSON, PNG and other small outputs."""
    _atomic_file(Path(path), lambda tmp: Path(tmp).write_bytes(data))


def atomic_write_text(text: str, path: str | Path) -> None:
    """`atomic_write_bytes` of UTF-8 text."""
    atomic_write_bytes(text.encode("utf-8"), path)


def published_folder(path: str | Path) -> Path | None:
    """The nearest folder above `path` that a stage published (it holds the `staged_dir` marker)."""
    for parent in Path(path).absolute().parents:
        if (parent / MARKER).is_file():
            return parent
    return None


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def check_output_file(path: str | Path, stage: str | None = None, *, inputs: Iterable[str | Path | None] = (),
                      mine: Callable[[Path], bool] | None = None) -> Path:
    """An output file path that can be written: not a folder, its parent not a file and writable.
    Checked before a stage does its work, so a bad `--report` or `--out` costs nothing.

    With `stage`, also what a single-file output may replace (docs/ARCHITECTURE.md, "core"): never
    one of the run's `inputs` nor a file inside an input folder, never a file inside a folder
    another stage published (it holds a `staged_dir` marker), and an existing file only if
    `mine(path)` recognises it as this stage's own output (its kind and corpus-tools' marks)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "output file path is a folder")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(path, f"{parent} is not a folder")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise InputError(path, f"folder {parent} is not writable")
            break
    if stage is None:
        return path
    for given in inputs:
        if given is None:
            continue
        given = Path(given)
        if _same(path, given) or (given.is_dir() and given.resolve() in path.resolve().parents):
            raise InputError(path, f"output is {'an input' if _same(path, given) else 'inside the input folder'} "
                                   f"{given} of this run; refusing to overwrite it: choose another --out")
    folder = published_folder(path)
    if folder is not None:
        owner = (read_marker(folder) or {}).get("stage", "another stage")
        raise InputError(path, f"output lies inside {folder}, a folder published by {owner}; refusing to write "
                               "into another stage's output: choose another path")
    if (path.exists() or path.is_symlink()) and not (path.is_file() and not path.is_symlink()
                                                     and mine is not None and mine(path)):
        raise InputError(path, f"output file exists and is not one corpus-tools {stage} wrote; refusing to "
                               "overwrite it: choose another path or remove it")
    return path


def is_table_file(path: Path, name: str) -> bool:
    """Whether `path` is a corpus-tools `name` table: its schema (footer only) carries the schema
    version and content hash every table is written with, and the table's columns."""
    try:
        schema = pq.read_schema(path)
    except (pa.ArrowException, OSError, ValueError):
        return False
    meta = schema.metadata or {}
    return (meta.get(SCHEMA_KEY) == SCHEMA_VERSION.encode() and CONTENT_KEY in meta
            and all(f.name in schema.names for f in SCHEMAS[name]))


def is_json_file(path: Path, keys: Iterable[str], limit: int = 1 << 20) -> bool:
    """Whether `path` is a small JSON object holding exactly `keys` (a report a stage wrote)."""
    try:
        if path.stat().st_size > limit:
            return False
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(data, dict) and set(data) == set(keys)


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


#: Files a workflow manager puts into a stage's output folder: Snakemake marks `directory()`
#: outputs with this empty file after the job. They are not the stage's content.
WORKFLOW_FILES = frozenset({".snakemake_timestamp"})


def _files(folder: Path) -> Iterator[Path]:
    for path in sorted(folder.rglob("*")):
        if path.is_file() and path.name != MARKER and path.name not in WORKFLOW_FILES:
            yield path


def read_marker(folder: str | Path) -> dict[str, Any] | None:
    """The marker `staged_dir` wrote into `folder` (None if there is none or it is unreadable)."""
    try:
        data = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("sha256"), dict) else None


def verify_dir(folder: str | Path, stage: str, required: Iterable[str] = ()) -> dict[str, Any]:
    """Check a folder published by `stage`: its marker, the `required` files, and every file's
    sha256 as recorded at publication. Returns the marker; InputError naming what is wrong."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "folder not found" if not folder.exists() else "not a folder")
    missing = [name for name in required if not (folder / name).is_file()]
    if missing:
        raise InputError(folder, f"missing {missing}: not a complete {stage} output folder")
    marker = read_marker(folder)
    if marker is None or marker.get("stage") != stage:
        raise InputError(folder, f"not a folder written by corpus-tools {stage} (no or another {MARKER})")
    for name, digest in marker["sha256"].items():
        path = folder / name
        if not path.is_file():
            raise InputError(path, f"listed in {MARKER} but missing")
        if sha256_file(path) != digest:
            raise InputError(path, "checksum differs from the one recorded when it was written: damaged file")
    unlisted = [p.relative_to(folder).as_posix() for p in _files(folder)
                if p.relative_to(folder).as_posix() not in marker["sha256"]]
    if unlisted:
        raise InputError(folder, f"files not written by {stage}: {unlisted[:5]}")
    return marker


def check_state_dict(path: str | Path, state: Mapping[str, Any], expected: Mapping[str, Any]) -> None:
    """Saved tensors (`state`) must be exactly a model's (`expected`, its state_dict): same keys,
    same shapes, finite values; else an InputError (a library would fill gaps with random init)."""
    missing, unexpected = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or unexpected:
        raise InputError(path, f"weights do not fit the model: {len(missing)} missing {missing[:3]}, "
                               f"{len(unexpected)} unexpected {unexpected[:3]}")
    wrong = [k for k, v in state.items() if tuple(v.shape) != tuple(expected[k].shape)]
    if wrong:
        raise InputError(path, f"weights of the wrong shape for the model config: {wrong[:3]}")
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(v.isfinite().all())]
    if bad:
        raise InputError(path, f"weights hold NaN or infinite values: {bad[:3]}")


def check_output_dir(out: str | Path, stage: str) -> Path:
    """`out` may be created, or replaced if it is empty or a folder this stage published itself
    that holds nothing else (a file added since, such as another stage's output, is never deleted)."""
    out = Path(out)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise InputError(out, "output path exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        marker = read_marker(out)
        if marker is None or marker.get("stage") != stage:
            owner = "another stage" if marker else "corpus-tools"
            raise InputError(out, f"output folder exists and was not written by {stage} ({owner} did not "
                                  "mark it as its own); refusing to replace it: choose another --out or remove it")
        added = [p.relative_to(out).as_posix() for p in _files(out)
                 if p.relative_to(out).as_posix() not in marker["sha256"]]
        if added:
            raise InputError(out, f"output folder holds files {stage} did not write {added[:5]}; refusing to "
                                  "replace it: move them or choose another --out")
    return out


def _stale(parent: Path, name: str) -> list[Path]:
    pattern = re.compile(rf"^\.{re.escape(name)}\.(?:stage|old)-[A-Za-z0-9_]{{8}}(?:\.tmp)?$")
    return [p for p in parent.iterdir() if pattern.match(p.name)]


@contextlib.contextmanager
def _lock(out: Path) -> Iterator[None]:
    """Exclusive, non-blocking lock `.NAME.lock` beside `out`, removed on release."""
    path = out.parent / f".{out.name}.lock"
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, umask_mode())
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise InputError(out, "another corpus-tools run is writing this output now; wait for it "
                                      "to finish or choose another --out") from None
            raise
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)  # the holder removed the file between our open and our lock: retry
    try:
        yield
    finally:
        Path(path).unlink(missing_ok=True)
        os.close(fd)


def _finish(tmp: Path, stage: str) -> None:
    """Write the marker, fix modes (mkdtemp's 0700) to the umask's, fsync every file and folder."""
    digests = {p.relative_to(tmp).as_posix(): sha256_file(p) for p in _files(tmp)}
    (tmp / MARKER).write_text(json.dumps({"stage": stage, "sha256": digests}, indent=1, sort_keys=True) + "\n",
                              encoding="utf-8")
    dir_mode, file_mode = 0o777 & ~_umask(), umask_mode()
    for path in [tmp, *tmp.rglob("*")]:
        if path.is_dir():
            os.chmod(path, dir_mode)
        else:
            os.chmod(path, file_mode)
            _fsync_file(path)
    for path in [*(p for p in tmp.rglob("*") if p.is_dir()), tmp]:
        fsync_dir(path)


@contextlib.contextmanager
def staged_dir(out: str | Path, stage: str) -> Iterator[Path]:
    """Build an output folder: `with staged_dir(out, "train-da") as tmp:` write into `tmp`.

    `out` must be absent, empty, or a folder `stage` published before (see `check_output_dir`).
    Under a lock beside `out` (a second writer gets an InputError), stale temporaries of earlier
    killed runs for the same target are removed, a temporary folder is made beside `out`, and on
    success it gets the marker, umask modes and fsync, and replaces `out` in one rename (an old
    folder is renamed aside first and then deleted). On any failure the temporary folder is
    removed; an OS error (read-only folder, full disk) becomes one InputError line."""
    out = check_output_dir(out, stage)
    with contextlib.ExitStack() as cleanup:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            cleanup.enter_context(_lock(out))
            for stale in _stale(out.parent, out.name):
                shutil.rmtree(stale, ignore_errors=True)
            tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.stage-", suffix=".tmp"))
            cleanup.callback(shutil.rmtree, tmp, ignore_errors=True)
            yield tmp
            _finish(tmp, stage)
            check_output_dir(out, stage)
            if out.exists():
                old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
                os.replace(out, old / out.name)
                try:
                    os.replace(tmp, out)
                except OSError:
                    os.replace(old / out.name, out)  # the previous output back where it was
                    old.rmdir()
                    raise
                fsync_dir(out.parent)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, out)
                fsync_dir(out.parent)
        except OSError as exc:
            raise os_error(out, exc) from None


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
