"""Summarise a Parquet table or an MCAP trajectory file.

Parquet: rows, column types and null counts, the schema metadata, which processed table it
matches, value counts of small string columns. MCAP: metadata, topics and message counts, time
span, episodes and their success rate. The format is recognised by the file's magic bytes.
`--realism` reports how much a parsed corpus reads like people (`corpus_tools.evaluation.realism`).
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any, NoReturn

import pyarrow as pa
import pyarrow.compute as pc
from mcap.reader import make_reader

from corpus_tools.core.errors import InputError, terminal_safe, terminal_safe_tree
from corpus_tools.core.mcap_io import (
    NS_PER_S,
    JsonDecoderFactory,
    iter_messages_recover,
    iter_trajectory,
    read_metadata,
)
from corpus_tools.core.tables import SCHEMA_KEY, SCHEMAS, read_table

log = logging.getLogger(__name__)

PARQUET_MAGIC = b"PAR1"
MCAP_MAGIC = b"\x89MCAP0\r\n"
MAX_CATEGORIES = 30


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", type=Path, help="a Parquet table or an MCAP file (with --realism: a tables folder)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--realism", action="store_true",
                        help="PATH is a `corpus-tools parse` output folder: report how much the corpus reads "
                             "like people (lexical variety, train/test overlap, context dependence of the "
                             "acts, referents a bag-of-words rule reproduces; corpus_tools/evaluation/realism.py)")


def run(args: argparse.Namespace) -> int:
    if args.realism:
        return _run_realism(args)
    summary = summarize(args.path)
    # JSON escapes every control and non-ASCII character itself; the text form escapes what a terminal interprets
    print(json.dumps(summary, indent=2) if args.json else format_summary(terminal_safe_tree(summary)))
    size = f"{summary['rows']} rows" if summary["format"] == "parquet" else f"{summary['messages']} messages"
    log.info("info: summarised %s (%s, %s)", terminal_safe(str(args.path)), summary["format"], size)
    return 0


def _run_realism(args: argparse.Namespace) -> int:
    """`--realism`: the realism report of a tables folder (imported here: it needs scikit-learn and torch)."""
    from corpus_tools.core.config import load_corpus_config
    from corpus_tools.evaluation.realism import format_realism, realism_report

    if not args.path.is_dir():
        raise InputError(args.path, "--realism needs a folder of parsed tables")
    report = realism_report(args.path, load_corpus_config(args.config).inventory)
    print(json.dumps(report, indent=2) if args.json else format_realism(terminal_safe_tree(report)))
    log.info("info: realism report of %s (%d utterances)", terminal_safe(str(args.path)), report["n_utterances"])
    return 0


def detect_format(path: Path) -> str:
    """`parquet` or `mcap` from the magic bytes; InputError otherwise."""
    if not path.exists():
        raise InputError(path, "file not found")
    if not path.is_file():
        raise InputError(path, "not a file")
    with open(path, "rb") as fh:
        head = fh.read(len(MCAP_MAGIC))
    if head.startswith(PARQUET_MAGIC):
        return "parquet"
    if head == MCAP_MAGIC:
        return "mcap"
    raise InputError(path, "unknown format: neither a Parquet table nor an MCAP file")


def summarize(path: str | Path) -> dict[str, Any]:
    """The summary as a JSON-ready dict (what `--json` prints)."""
    path = Path(path)
    fmt = detect_format(path)
    summary = parquet_summary(path) if fmt == "parquet" else mcap_summary(path)
    return {"path": str(path), "format": fmt, "file_bytes": path.stat().st_size, **summary}

# --------------------------------------------------------------------------- Parquet


def _is_string(type_: pa.DataType) -> bool:
    return pa.types.is_string(type_) or pa.types.is_large_string(type_) or pa.types.is_string_view(type_)


def _value_counts(column: pa.ChunkedArray) -> dict[str, int] | None:
    """Counts per distinct non-null value, most frequent first; None above MAX_CATEGORIES values."""
    counts = pc.value_counts(column.drop_null())
    if len(counts) > MAX_CATEGORIES:
        return None
    pairs = zip(counts.field("values").to_pylist(), counts.field("counts").to_pylist())
    return dict(sorted(pairs, key=lambda kv: (-kv[1], kv[0])))


def parquet_summary(path: Path) -> dict[str, Any]:
    table = read_table(path)  # page checksums and the content hash verified
    meta = table.schema.metadata or {}
    version = meta.get(SCHEMA_KEY)
    names = set(table.column_names)
    matches = [name for name, schema in SCHEMAS.items() if names == {f.name for f in schema}]
    value_counts = {}
    for field, column in zip(table.schema, table.columns):
        if _is_string(field.type):
            counts = _value_counts(column)
            if counts:  # None above the limit, empty for an all-null column
                value_counts[field.name] = counts
    return {
        "rows": table.num_rows,
        "schema_version": version.decode() if version is not None else None,
        "table": matches[0] if matches else None,
        "columns": [{"name": f.name, "type": str(f.type), "nulls": c.null_count}
                    for f, c in zip(table.schema, table.columns)],
        "value_counts": value_counts,
    }

# --------------------------------------------------------------------------- MCAP


def _raise_unreadable(path: Path, error: InputError) -> NoReturn:
    """Re-raise a reading failure, as TruncatedMcapError when the file's complete chunks are readable."""
    for _ in iter_messages_recover(path):  # raises TruncatedMcapError for a truncated file
        pass
    raise error


def mcap_summary(path: Path) -> dict[str, Any]:
    try:
        metadata = read_metadata(path)
        with open(path, "rb") as fh:
            reader = make_reader(fh, validate_crcs=True, decoder_factories=[JsonDecoderFactory()])
            header = reader.get_header()
            summary = reader.get_summary()
        episodes = [m.message for m in iter_trajectory(path, topics=["/episode"])]
    except InputError as exc:
        _raise_unreadable(path, exc)
    except Exception as exc:  # the mcap reader's own errors on a damaged file
        _raise_unreadable(path, InputError(path, f"not a readable MCAP file ({type(exc).__name__}: {exc})"))
    stats = summary.statistics if summary is not None else None
    if stats is None:
        raise InputError(path, "MCAP file has no statistics record in its summary")
    channels = sorted(summary.channels.values(), key=lambda c: c.topic)
    topics = [{"topic": c.topic, "schema": summary.schemas[c.schema_id].name if c.schema_id else "",
               "encoding": c.message_encoding, "messages": stats.channel_message_counts.get(c.id, 0)}
              for c in channels]
    ends = [e for e in episodes if e.get("event") == "end"]
    successes = [bool(e["success"]) for e in ends if e.get("success") is not None]
    return {
        "library": header.library,
        "metadata": metadata,
        "messages": stats.message_count,
        "chunks": stats.chunk_count,
        "compression": sorted({c.compression or "none" for c in summary.chunk_indexes}),
        "topics": topics,
        "start_ns": stats.message_start_time if stats.message_count else None,
        "end_ns": stats.message_end_time if stats.message_count else None,
        "duration_s": (stats.message_end_time - stats.message_start_time) / NS_PER_S if stats.message_count else 0.0,
        "episodes": sum(1 for e in episodes if e.get("event") == "start"),
        "episodes_ended": len(ends),
        "success_rate": sum(successes) / len(successes) if successes else None,
        "mean_turns": _mean([e.get("turns") for e in ends]),
        "mean_moves": _mean([e.get("moves") for e in ends]),
    }


def _mean(values: list[Any]) -> float | None:
    known = [v for v in values if v is not None]
    return sum(known) / len(known) if known else None

# --------------------------------------------------------------------------- text


def _size(n: int) -> str:
    if n < 1024:
        return f"{n} B"
    value = n / 1024
    for unit in ("KiB", "MiB"):
        if value < 1024:
            return f"{value:.1f} {unit}"
        value /= 1024
    return f"{value:.1f} GiB"


def _table(rows: list[tuple[str, ...]], indent: str = "  ") -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return [indent + "  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]


def format_summary(s: dict[str, Any]) -> str:
    """Readable text for a summary from `summarize`."""
    lines = [f"{s['path']}: {s['format']}, {_size(s['file_bytes'])}"]
    lines += _format_parquet(s) if s["format"] == "parquet" else _format_mcap(s)
    return "\n".join(lines)


def _format_parquet(s: dict[str, Any]) -> list[str]:
    table = f"matches the {s['table']} table" if s["table"] else "matches no corpus-tools table"
    version = s["schema_version"] if s["schema_version"] is not None else "none"
    lines = [f"rows: {s['rows']:,}   schema version: {version}   {table}", "columns:"]
    lines += _table([("name", "type", "nulls")] + [(c["name"], c["type"], f"{c['nulls']:,}") for c in s["columns"]])
    if s["value_counts"]:
        lines.append(f"value counts (string columns with <= {MAX_CATEGORIES} distinct values):")
        for col, counts in s["value_counts"].items():
            lines.append(f"  {col}: " + ", ".join(f"{v} ({n:,})" for v, n in counts.items()))
    return lines


def _format_mcap(s: dict[str, Any]) -> list[str]:
    lines = [f"library: {s['library']}",
             f"messages: {s['messages']:,} in {s['chunks']} chunks ({', '.join(s['compression']) or 'none'})",
             "metadata:"]
    lines += [f"  {k}: {v}" for k, v in s["metadata"].items()] or ["  (none)"]
    lines.append("topics:")
    if s["topics"]:
        lines += _table([("topic", "schema", "messages")] + [(t["topic"], t["schema"], f"{t['messages']:,}")
                                                            for t in s["topics"]])
    if s["start_ns"] is not None:
        lines.append(f"time span: {s['start_ns'] / NS_PER_S:.3f} s .. {s['end_ns'] / NS_PER_S:.3f} s "
                     f"({s['duration_s']:.3f} s)")
    episodes = f"episodes: {s['episodes']:,} started, {s['episodes_ended']:,} ended"
    if s["success_rate"] is not None:
        episodes += f", success rate {100 * s['success_rate']:.1f} %"
    for key, label in (("mean_turns", "mean turns"), ("mean_moves", "mean moves")):
        if s[key] is not None:
            episodes += f", {label} {s[key]:.2f}"
    lines.append(episodes)
    return lines
