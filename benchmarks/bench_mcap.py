"""MCAP write/read throughput: TrajectoryWriter against the raw `mcap.writer.Writer` in the same run.

    python benchmarks/bench_mcap.py [--n 200000] [--repeats 3] [--json]

Both writers get the same small messages (a /reward and an /im/state message
alternately), JSON-encode them with the same compact encoder and write zstd
chunks of the same size, so the ratio is the cost of the wrapper (lazy
channel lookup, metadata, temp file + rename, and the data-section CRC that
the raw writer's defaults leave out). `EpisodeLogger.step` is timed on whole
turns (7 messages built from dicts). Reading is timed for `read_mcap` (CRC
validation, schema check, sorting, DataFrame) and for the raw reader (file
order, CRC checks) with `json.loads` per message. Functions take turns and
the best of `--repeats` runs is reported. Target: >= 100,000 messages/s written.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from corpus_tools.core.mcap_io import (  # noqa: E402
    DEFAULT_CHUNK_SIZE,
    TOPIC_SCHEMAS,
    EpisodeLogger,
    TrajectoryWriter,
    read_mcap,
    state_message,
)

TARGET_WRITE_PER_S = 100_000


def make_messages(n: int) -> list[tuple[str, dict, int]]:
    """n small messages, alternating /reward and /im/state, 0.75 s apart."""
    states = [state_message({"O_T": i % 3, "L": (i // 3) % 3, "O": (i // 9) % 3}) for i in range(27)]
    return [("/reward", {"value": -1.0, "illegal": i % 11 == 0}, i * 750_000_000) if i % 2 == 0
            else ("/im/state", states[i % 27], i * 750_000_000) for i in range(n)]


def write_trajectory(path: Path, messages: list[tuple[str, dict, int]]) -> None:
    with TrajectoryWriter(path, {"corpus": "bench", "config_hash": "none", "seed": "0"}) as writer:
        log = writer.log
        for topic, obj, t in messages:
            log(topic, obj, t)


def write_episodes(path: Path, n_messages: int) -> int:
    """Whole turns through EpisodeLogger.step (message building included); returns messages written."""
    clean = {"da": "instruct", "type": "cup", "attribute": "red"}
    perceived = {"da": "instruct", "type": "ball", "attribute": "red", "noise": ["ssre"]}
    state = {"O_T": 2, "L": 0, "O": 0, "clean": {"O_T": 1, "L": 0, "O": 0}}
    with TrajectoryWriter(path, {"corpus": "bench", "config_hash": "none", "seed": "0"}) as writer:
        logger = EpisodeLogger(writer)
        episode = 0
        while writer.n_messages < n_messages:
            logger.begin_episode(episode, episode, {"object": "red-cup", "type": "cup", "attribute": "red",
                                                    "location": "drawer"})
            for _ in range(10):
                logger.step(None, "the red cup please", clean, perceived, {"id": 2}, "a cup, right?", state,
                            -1.0, False)
            logger.end_episode(None, True)
            episode += 1
        return writer.n_messages


def write_raw(path: Path, messages: list[tuple[str, dict, int]]) -> None:
    """The peer: mcap's Writer used directly, channels registered up front."""
    with open(path, "wb") as fh:
        writer = Writer(fh, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.ZSTD)
        writer.start()
        channels = {}
        for topic in ("/reward", "/im/state"):
            schema = TOPIC_SCHEMAS[topic]
            schema_id = writer.register_schema(schema["title"], SchemaEncoding.JSONSchema, json.dumps(schema).encode())
            channels[topic] = writer.register_channel(topic, MessageEncoding.JSON, schema_id)
        encode = json.JSONEncoder(separators=(",", ":"), ensure_ascii=False).encode
        for topic, obj, t in messages:
            writer.add_message(channels[topic], t, encode(obj).encode(), t)
        writer.finish()


def read_raw(path: Path) -> int:
    """The peer for reading: mcap's reader in file order with CRC checks, json.loads per message."""
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        return sum(1 for _, _, m in reader.iter_messages(log_time_order=False) if json.loads(m.data))


def best_times(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Best wall time of each function; the functions take turns so that load on the machine hits all alike."""
    best = {name: float("inf") for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200_000, help="messages per file")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    messages = make_messages(args.n)
    with tempfile.TemporaryDirectory() as tmp:
        ours, raw = Path(tmp) / "ours.mcap", Path(tmp) / "raw.mcap"
        episodes = Path(tmp) / "episodes.mcap"
        t = best_times({"write": lambda: write_trajectory(ours, messages),
                        "write_raw": lambda: write_raw(raw, messages),
                        "episodes": lambda: write_episodes(episodes, args.n)}, args.repeats)
        n_episode_messages = write_episodes(episodes, args.n)
        t |= best_times({"read": lambda: read_mcap(ours), "read_raw": lambda: read_raw(raw)}, args.repeats)
        result = {
            "messages": args.n,
            "write_trajectory_per_s": args.n / t["write"],
            "write_raw_mcap_per_s": args.n / t["write_raw"],
            "write_ratio_ours_to_raw": t["write_raw"] / t["write"],
            "episode_logger_per_s": n_episode_messages / t["episodes"],
            "read_mcap_dataframe_per_s": args.n / t["read"],
            "read_raw_mcap_per_s": args.n / t["read_raw"],
            "file_bytes": ours.stat().st_size,
            "bytes_per_message": ours.stat().st_size / args.n,
        }
    result["write_target_met"] = result["write_trajectory_per_s"] >= TARGET_WRITE_PER_S
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{args.n:,} messages, best of {args.repeats}")
        print(f"write  TrajectoryWriter        {result['write_trajectory_per_s']:>12,.0f} msg/s")
        print(f"write  mcap Writer (raw)       {result['write_raw_mcap_per_s']:>12,.0f} msg/s")
        print(f"write  ratio ours / raw        {result['write_ratio_ours_to_raw']:>12.2f}")
        print(f"write  EpisodeLogger.step      {result['episode_logger_per_s']:>12,.0f} msg/s (whole turns)")
        print(f"read   read_mcap (DataFrame)   {result['read_mcap_dataframe_per_s']:>12,.0f} msg/s")
        print(f"read   raw reader + json.loads {result['read_raw_mcap_per_s']:>12,.0f} msg/s")
        print(f"file   {result['file_bytes']:,} bytes ({result['bytes_per_message']:.1f} B/message)")
        print(f"target >= {TARGET_WRITE_PER_S:,} msg/s written: {'met' if result['write_target_met'] else 'NOT met'}")
    return 0 if result["write_target_met"] else 1


if __name__ == "__main__":
    sys.exit(main())
