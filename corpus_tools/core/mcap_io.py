"""MCAP trajectories: JSON messages with JSON-Schema schemas, zstd chunks, nanosecond log times.

One file holds one recorded run (many episodes) or one corpus session (topics: `TOPIC_SCHEMAS`,
docs/DATA_DICTIONARY.md). `TrajectoryWriter` and the `EpisodeLogger` built on it publish the file
by rename and leave a valid, indexed MCAP even when the recording is interrupted
(`complete=false`); `read_mcap`, `iter_messages_recover` and `read_metadata` read it back with
CRC checks. Writer and reader contracts: docs/ARCHITECTURE.md, "MCAP trajectories".
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import struct
import tempfile
import zlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any, NamedTuple

import pandas as pd
import zstandard
from mcap.decoder import DecoderFactory
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Schema
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, MCAP0_MAGIC, CompressionType, Writer

from corpus_tools import __version__
from corpus_tools.core.progress import progress_bar
from corpus_tools.core.errors import InputError, os_error
from corpus_tools.core.spec import HEL_ACTIONS, STATE_VARS, Intent, Var
from corpus_tools.core.tables import check_output_dir, fsync_dir, staged_dir, umask_mode

#: The stage name `corpus_sessions_to_mcap` marks its output folder with (`record --corpus`).
CORPUS_STAGE = "record"
NS_PER_S = 1_000_000_000
LOG_LEVEL_INFO = 2
METADATA_NAME = "corpus_tools"
STATUS_METADATA_NAME = "corpus_tools.status"
REQUIRED_METADATA = ("corpus", "config_hash", "seed")
INTENT_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(Intent))
DEFAULT_CHUNK_SIZE = 1024 * 1024

# --------------------------------------------------------------------------- schemas


def _nullable(type_: str) -> dict[str, Any]:
    return {"type": [type_, "null"]}


def _object(title: str, properties: dict[str, Any], required: tuple[str, ...] | None = None,
            description: str = "") -> dict[str, Any]:
    schema: dict[str, Any] = {"title": title, "type": "object", "properties": properties,
                              "required": list(properties if required is None else required)}
    if description:
        schema["description"] = description
    return schema


#: Foxglove's Log schema (https://docs.foxglove.dev/docs/visualization/message-schemas/log).
LOG_SCHEMA = _object("foxglove.Log", {
    "timestamp": {"type": "object", "title": "time", "description": "Timestamp of log message",
                  "properties": {"sec": {"type": "integer", "minimum": 0},
                                 "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
                  "required": ["sec", "nsec"]},
    "level": {"title": "foxglove.LogLevel", "description": "Log level",
              "oneOf": [{"title": t, "const": i} for i, t in
                        enumerate(("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))]},
    "message": {"type": "string", "description": "Log message"},
    "name": {"type": "string", "description": "Process or node name"},
    "file": {"type": "string", "description": "Filename"},
    "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
}, description="A log message")

_INTENT_PROPS = {name: _nullable("string") for name in INTENT_FIELDS}
_VAR_VALUE = {"type": "string", "enum": [v.name for v in Var]}
_STATE_PROPS = {name: _VAR_VALUE for name in STATE_VARS}
_GOAL = {"type": ["object", "null"],
         "properties": {k: _nullable("string") for k in ("object", "type", "attribute", "location")}}

INTENT_SCHEMA = _object("corpus_tools.Intent", _INTENT_PROPS,
                        description="ELD's multimodal act as meant (simulator) or annotated (corpus)")
PERCEIVED_SCHEMA = _object("corpus_tools.PerceivedIntent", {
    **_INTENT_PROPS,
    "corrupted": {"type": "object", "additionalProperties": {"type": "boolean"},
                  "description": "per intent field: perception changed the clean value"},
    "noise": {"type": "array", "items": {"type": "string"},
              "description": "noise kinds applied, e.g. ssre, wrong_da, wrong_pointing"},
}, description="ELD's act as the IM perceived it")
HEL_ACTION_SCHEMA = _object("corpus_tools.HelAction", {
    "id": _nullable("integer"), "name": _nullable("string"), "da": _nullable("string"),
    "physical": _nullable("string"), "target": _nullable("string"),
}, description="HEL's (dialogue act, physical action); id indexes spec.HEL_ACTIONS, null for corpus moves")
IM_STATE_SCHEMA = _object("corpus_tools.ImState", {
    **_STATE_PROPS,
    "clean": _object("clean", dict(_STATE_PROPS)),
    "injected": {"type": "array", "items": {"type": "string", "enum": list(STATE_VARS)},
                 "description": "variables whose value differs from the clean one (perception or error module)"},
    "true": _object("true", dict(_STATE_PROPS), description="the oracle comparison with the hidden goal "
                    "(for analysis only; the IM never sees it)"),
}, required=(*STATE_VARS, "clean", "injected"),
   description="IM state as the IM sees it (HEL's belief), the belief under clean perception, and the truth")
REWARD_SCHEMA = _object("corpus_tools.Reward", {"value": {"type": "number"}, "illegal": {"type": "boolean"}})
EPISODE_SCHEMA = _object("corpus_tools.Episode", {
    "event": {"type": "string", "enum": ["start", "end"]},
    "episode": {"type": "integer"},
    "seed": _nullable("integer"),
    "success": _nullable("boolean"),
    "turns": _nullable("integer"),
    "moves": _nullable("integer"),
    "total_reward": _nullable("number"),
    "goal": _GOAL,
    "session_id": _nullable("string"),
    "task_id": _nullable("integer"),
}, required=("event", "episode", "seed", "success", "turns", "moves", "total_reward", "goal"))

#: topic -> JSON Schema (its `title` is the MCAP schema name).
TOPIC_SCHEMAS: dict[str, dict[str, Any]] = {
    "/eld/utterance": LOG_SCHEMA,
    "/hel/utterance": LOG_SCHEMA,
    "/eld/intent": INTENT_SCHEMA,
    "/eld/perceived": PERCEIVED_SCHEMA,
    "/hel/action": HEL_ACTION_SCHEMA,
    "/im/state": IM_STATE_SCHEMA,
    "/reward": REWARD_SCHEMA,
    "/episode": EPISODE_SCHEMA,
}

# --------------------------------------------------------------------------- writing

_encode_json = json.JSONEncoder(separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode
_decode_json = json.JSONDecoder().decode


class TrajectoryWriter:
    """Context manager writing one MCAP file; channels and schemas are registered on first use.

    `metadata` must hold `corpus`, `config_hash` and `seed`; `package_version`
    is added. Values are stored as strings (MCAP metadata is str -> str).
    """

    def __init__(self, path: str | Path, metadata: Mapping[str, object], *,
                 chunk_size: int = DEFAULT_CHUNK_SIZE) -> None:
        missing = [k for k in REQUIRED_METADATA if k not in metadata]
        if missing:
            raise ValueError(f"MCAP metadata lacks {missing}")
        self.path = Path(path)
        self.metadata = {str(k): str(v) for k, v in metadata.items()}
        self.metadata["package_version"] = __version__
        self.chunk_size = chunk_size
        self.n_messages = 0
        self._tmp: Path | None = None
        self._fh: Any = None
        self._writer: Writer | None = None
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._add: Callable[..., None] | None = None

    def __enter__(self) -> TrajectoryWriter:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        if exc_type is None:
            self.close()
            return
        # If finishing fails too, close() has removed the temp file; the first error is the one to report.
        with contextlib.suppress(Exception):
            self.close(complete=False, end_reason=exc_type.__name__)

    def open(self) -> None:
        """Start the file under a temporary name next to `path` and write the metadata record.
        An OS error (full disk, read-only folder, a name too long) is one InputError naming `path`."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.", suffix=".tmp")
        except OSError as exc:
            raise os_error(self.path, exc) from None
        fcntl.flock(fd, fcntl.LOCK_EX)  # held until the file is renamed: tells later writers we are alive
        self._tmp = Path(tmp)
        self._fh = os.fdopen(fd, "wb")
        try:
            _remove_stale_temporaries(self.path, self._tmp)
            self._writer = Writer(self._fh, chunk_size=self.chunk_size, compression=CompressionType.ZSTD,
                                  enable_data_crcs=True)
            self._writer.start(library=f"corpus-tools/{__version__} {LIBRARY_IDENTIFIER}")
            self._writer.add_metadata(METADATA_NAME, self.metadata)
        except OSError as exc:
            self._discard()
            raise os_error(self.path, exc) from None
        self._add = self._writer.add_message

    def log(self, topic: str, obj: Mapping[str, Any], log_time_ns: int) -> None:
        """Append one message (a JSON-serialisable mapping) at `log_time_ns` (int nanoseconds)."""
        channel_id = self._channel_ids.get(topic)
        if channel_id is None:
            channel_id = self._register(topic)
        try:
            self._add(channel_id, log_time_ns, _encode_json(obj).encode(), log_time_ns)
        except OSError as exc:  # a chunk could not be written (full disk, file-size limit): nothing is kept
            self._discard()
            raise os_error(self.path, exc) from None
        except BaseException:  # interrupted inside the mcap Writer (e.g. mid-chunk): its state is unknown
            self._discard()
            raise
        self.n_messages += 1

    def close(self, complete: bool = True, end_reason: str = "closed") -> None:
        """Write the status metadata, summary and footer, fsync and rename into place."""
        if self._writer is None:
            return
        try:
            self._writer.add_metadata(STATUS_METADATA_NAME, {
                "complete": "true" if complete else "false", "end_reason": end_reason,
                "messages": str(self.n_messages)})
            self._writer.finish()
            self._fh.flush()
            os.fsync(self._fh.fileno())
            os.chmod(self._tmp, umask_mode())
            os.replace(self._tmp, self.path)  # before close: the lock covers the temporary until it is gone
            fsync_dir(self.path.parent)
            self._fh.close()
        except OSError as exc:
            self._discard()
            raise os_error(self.path, exc) from None
        except BaseException:
            self._discard()
            raise
        self._writer = self._fh = self._tmp = self._add = None

    def _register(self, topic: str) -> int:
        if self._writer is None:
            raise RuntimeError("TrajectoryWriter is not open; use it as a context manager")
        schema = TOPIC_SCHEMAS.get(topic)
        if schema is None:
            raise ValueError(f"unknown topic {topic!r}; known topics: {sorted(TOPIC_SCHEMAS)}")
        name = schema["title"]
        schema_id = self._schema_ids.get(name)
        if schema_id is None:
            schema_id = self._writer.register_schema(name, SchemaEncoding.JSONSchema,
                                                     json.dumps(schema, sort_keys=True).encode())
            self._schema_ids[name] = schema_id
        channel_id = self._writer.register_channel(topic, MessageEncoding.JSON, schema_id)
        self._channel_ids[topic] = channel_id
        return channel_id

    def _discard(self) -> None:
        if self._fh is not None:
            self._fh.close()
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)
        self._writer = self._fh = self._tmp = self._add = None


def _remove_stale_temporaries(path: Path, ours: Path) -> None:
    """Delete temporaries of `path` left by writers that were killed (their lock is free)."""
    pattern = re.compile(rf"^\.{re.escape(path.name)}\.[A-Za-z0-9_]{{8}}\.tmp$")
    for entry in path.parent.iterdir():
        if entry == ours or not pattern.match(entry.name):
            continue
        try:
            fd = os.open(entry, os.O_RDONLY | os.O_NONBLOCK)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            entry.unlink(missing_ok=True)
        except OSError:  # locked: a live writer
            pass
        finally:
            os.close(fd)


def log_message(t_ns: int, speaker: str, text: str, file: str, line: int) -> dict[str, Any]:
    """A `foxglove.Log` message: `name` is the speaker, `file:line` points at episode:turn or session:move."""
    return {"timestamp": {"sec": t_ns // NS_PER_S, "nsec": t_ns % NS_PER_S}, "level": LOG_LEVEL_INFO,
            "message": text, "name": speaker, "file": file, "line": line}


def _var_name(value: object) -> str:
    return value if isinstance(value, str) else Var(value).name


def state_message(state: Mapping[str, Any]) -> dict[str, Any]:
    """`/im/state` from {O_T, L, O[, clean: {O_T, L, O}][, true: {O_T, L, O}]} with Var, int or
    name values."""
    seen = {v: _var_name(state[v]) for v in STATE_VARS}
    clean_in = state.get("clean")
    clean = {v: _var_name(clean_in[v]) for v in STATE_VARS} if clean_in is not None else dict(seen)
    out = {**seen, "clean": clean, "injected": [v for v in STATE_VARS if seen[v] != clean[v]]}
    if state.get("true") is not None:
        out["true"] = {v: _var_name(state["true"][v]) for v in STATE_VARS}
    return out


def intent_message(intent: Mapping[str, Any]) -> dict[str, Any]:
    """`/eld/intent`: the intent fields of `intent`, missing ones as null."""
    return {k: intent.get(k) for k in INTENT_FIELDS}


def perceived_message(perceived: Mapping[str, Any], clean: Mapping[str, Any]) -> dict[str, Any]:
    """`/eld/perceived`: intent fields plus `corrupted` (derived from the clean intent unless given) and `noise`."""
    msg = intent_message(perceived)
    corrupted = perceived.get("corrupted")
    msg["corrupted"] = dict(corrupted) if corrupted is not None else {
        k: msg[k] != clean.get(k) for k in INTENT_FIELDS}
    msg["noise"] = list(perceived.get("noise") or ())
    return msg


def hel_action_message(action: Mapping[str, Any]) -> dict[str, Any]:
    """`/hel/action`; name, da and physical default to spec.HEL_ACTIONS[id] when an id is given."""
    action_id = action.get("id")
    spec_action = HEL_ACTIONS[action_id] if action_id is not None else None
    return {"id": action_id,
            "name": action.get("name", spec_action.name if spec_action else None),
            "da": action.get("da", spec_action.da if spec_action else None),
            "physical": action.get("physical", spec_action.physical if spec_action else None),
            "target": action.get("target")}


def episode_message(event: str, index: int, seed: int | None, goal: Mapping[str, Any] | None, *,
                    success: bool | None = None, turns: int | None = None, moves: int | None = None,
                    total_reward: float | None = None, **source: Any) -> dict[str, Any]:
    """`/episode` start or end event; `source` may add session_id / task_id for corpus episodes."""
    return {"event": event, "episode": index, "seed": seed, "success": success, "turns": turns,
            "moves": moves, "total_reward": total_reward, "goal": dict(goal) if goal is not None else None,
            **source}


class EpisodeLogger:
    """Logs simulated episodes turn by turn through a `TrajectoryWriter`.

    Each `step` is one turn: ELD's act at `t_ns`, HEL's response `move_ns`
    later. With `t_ns=None` an internal clock is used that advances by
    `move_ns` per move (simulated timing; 1.5 s per move by default).
    """

    def __init__(self, writer: TrajectoryWriter, move_ns: int = 1_500_000_000, start_ns: int = 0) -> None:
        self.writer = writer
        self.move_ns = move_ns
        self.now_ns = start_ns
        self.episode: int | None = None
        self._seed: int | None = None
        self._goal: Mapping[str, Any] | None = None
        self.turns = 0
        self.moves = 0
        self.total_reward = 0.0

    def _at(self, t_ns: int | None) -> int:
        return self.now_ns if t_ns is None else t_ns

    def begin_episode(self, index: int, seed: int | None, goal: Mapping[str, Any], t_ns: int | None = None) -> None:
        t = self._at(t_ns)
        self.episode, self.turns, self.moves, self.total_reward = index, 0, 0, 0.0
        self.writer.log("/episode", episode_message("start", index, seed, goal), t)
        self._seed, self._goal = seed, goal
        self.now_ns = t

    def step(self, t_ns: int | None, eld_text: str | None, clean: Mapping[str, Any], perceived: Mapping[str, Any],
             hel_action: Mapping[str, Any], hel_text: str | None, state: Mapping[str, Any], reward: float,
             illegal: bool) -> None:
        """Log one turn. `eld_text=None` is an ELD act without speech: no utterance message, the intent is
        still logged; with no DA either it is silence and only HEL's move counts towards `moves`."""
        if self.episode is None:
            raise RuntimeError("step() before begin_episode()")
        t_eld = self._at(t_ns)
        t_hel = t_eld + self.move_ns
        log = self.writer.log
        file = f"episode-{self.episode}"
        if eld_text is not None:
            log("/eld/utterance", log_message(t_eld, "ELD", eld_text, file, self.turns), t_eld)
        log("/eld/intent", intent_message(clean), t_eld)
        log("/eld/perceived", perceived_message(perceived, clean), t_eld)
        log("/hel/action", hel_action_message(hel_action), t_hel)
        if hel_text is not None:
            log("/hel/utterance", log_message(t_hel, "HEL", hel_text, file, self.turns), t_hel)
        log("/im/state", state_message(state), t_hel)
        log("/reward", {"value": float(reward), "illegal": bool(illegal)}, t_hel)
        self.turns += 1
        self.moves += 2 if clean.get("da") is not None or eld_text is not None else 1
        self.total_reward += float(reward)
        self.now_ns = t_hel + self.move_ns

    def end_episode(self, t_ns: int | None, success: bool, turns: int | None = None, moves: int | None = None,
                    total_reward: float | None = None) -> None:
        """Close the episode; turns/moves/total_reward default to what `step` counted."""
        if self.episode is None:
            raise RuntimeError("end_episode() before begin_episode()")
        t = self._at(t_ns)
        self.writer.log("/episode", episode_message(
            "end", self.episode, self._seed, self._goal, success=bool(success),
            turns=self.turns if turns is None else turns, moves=self.moves if moves is None else moves,
            total_reward=self.total_reward if total_reward is None else float(total_reward)), t)
        self.episode = None
        self.now_ns = t

# --------------------------------------------------------------------------- reading


class MessageDecodeError(Exception):
    """A message that is not JSON or lacks keys its schema requires."""


def _describe(exc: BaseException) -> str:
    """One line for a reading failure; the mcap reader signals a cut-off file with EndOfFile or struct.error."""
    if isinstance(exc, (EndOfFile, struct.error)):
        return f"the file ends inside a record ({type(exc).__name__}{': ' + str(exc) if str(exc) else ''})"
    return f"{type(exc).__name__}: {exc}"


class TruncatedMcapError(InputError):
    """A truncated (unfinished) MCAP file; `recovered` messages of complete chunks were readable."""

    def __init__(self, path: object, recovered: int, cause: BaseException) -> None:
        self.recovered = recovered
        super().__init__(path, f"truncated MCAP file: {recovered} messages of complete chunks recovered, "
                               f"then {_describe(cause)}")


class JsonDecoderFactory(DecoderFactory):
    """Decodes `json` messages; with a `jsonschema` schema, checks its required keys
    (or, with `validate=True`, the whole JSON Schema via the jsonschema package)."""

    def __init__(self, validate: bool = False) -> None:
        self.validate = validate

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        if message_encoding != MessageEncoding.JSON:
            return None
        if schema is None or schema.encoding != SchemaEncoding.JSONSchema:
            return _make_decoder("(no schema)", frozenset(), None)
        try:
            schema_obj = json.loads(schema.data)
        except ValueError:
            raise MessageDecodeError(f"schema {schema.name!r} is not valid JSON") from None
        validator = None
        if self.validate:
            import jsonschema  # only when asked for: slower, meant for tests and audits

            validator = jsonschema.validators.validator_for(schema_obj)(schema_obj)
        return _make_decoder(schema.name, frozenset(schema_obj.get("required", ())), validator)


def _make_decoder(name: str, required: frozenset[str], validator: Any) -> Callable[[bytes], Any]:
    def decode(data: bytes) -> Any:
        try:
            obj = _decode_json(data.decode("utf-8"))
        except ValueError as exc:  # includes UnicodeDecodeError
            raise MessageDecodeError(f"{name}: invalid JSON ({exc})") from None
        if required and not (isinstance(obj, dict) and required <= obj.keys()):
            missing = sorted(required - set(obj)) if isinstance(obj, dict) else "an object"
            raise MessageDecodeError(f"{name}: message lacks {missing}")
        if validator is not None:
            error = next(validator.iter_errors(obj), None)
            if error is not None:
                raise MessageDecodeError(f"{name}: {error.message}")
        return obj
    return decode


#: What the mcap reader raises on damaged or unfinished files.
_READ_ERRORS = (McapError, struct.error, zstandard.ZstdError, ValueError, EOFError, OSError)


class TrajectoryMessage(NamedTuple):
    log_time_ns: int
    topic: str
    schema: str
    message: Any


def _open(path: Path) -> Any:
    try:
        return open(path, "rb")
    except FileNotFoundError:
        raise InputError(path, "MCAP file not found") from None
    except OSError as exc:
        raise InputError(path, f"cannot open MCAP file ({exc.strerror})") from None


def _ends_with_magic(path: Path) -> bool:
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        if fh.tell() < len(MCAP0_MAGIC):
            return False
        fh.seek(-len(MCAP0_MAGIC), os.SEEK_END)
        return fh.read() == MCAP0_MAGIC


_FOOTER = struct.Struct("<BQQQI")   # opcode, length, summary_start, summary_offset_start, summary_crc
_DATA_END = struct.Struct("<BQI")   # opcode, length, data_section_crc
_OP_FOOTER, _OP_DATA_END = 0x02, 0x0F


def _crc(fh: Any, start: int, end: int, crc: int = 0) -> int:
    fh.seek(start)
    while start < end:
        block = fh.read(min(1 << 20, end - start))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        start += len(block)
    return crc


def verify_section_crcs(path: str | Path) -> None:
    """Check the data-section CRC (DataEnd record) and the summary CRC (footer) of a finished file;
    the mcap reader checks chunk CRCs only, so a flipped byte in metadata, schemas, channels or the
    summary would otherwise go unnoticed. A CRC of 0 means "not computed" (MCAP spec)."""
    path = Path(path)
    with _open(path) as fh:
        size = os.fstat(fh.fileno()).st_size
        footer_pos = size - len(MCAP0_MAGIC) - _FOOTER.size
        if footer_pos < len(MCAP0_MAGIC) + _DATA_END.size:
            raise InputError(path, "damaged or not an MCAP file (too short for a footer)")
        fh.seek(footer_pos)
        footer = fh.read(_FOOTER.size)
        opcode, length, summary_start, _, summary_crc = _FOOTER.unpack(footer)
        if opcode != _OP_FOOTER or length != _FOOTER.size - 9 or not 0 <= summary_start <= footer_pos:
            raise InputError(path, "damaged or not an MCAP file (no valid footer record)")
        data_end_pos = (summary_start or footer_pos) - _DATA_END.size
        fh.seek(data_end_pos)
        opcode, length, data_crc = _DATA_END.unpack(fh.read(_DATA_END.size))
        if opcode != _OP_DATA_END or length != 4:
            raise InputError(path, "damaged MCAP file (no data-end record before the summary)")
        if data_crc and _crc(fh, 0, data_end_pos) != data_crc:
            raise InputError(path, "damaged MCAP file: the data-section CRC does not match")
        if summary_crc:
            crc = zlib.crc32(footer[:-4], _crc(fh, summary_start or footer_pos, footer_pos))
            if crc != summary_crc:
                raise InputError(path, "damaged MCAP file: the summary CRC does not match")


def _verify_finished(path: Path) -> None:
    """`verify_section_crcs` for a file that ends with the closing magic (an unfinished file keeps
    the reader's own, more helpful "truncated" message)."""
    with _open(path):
        pass
    if _ends_with_magic(path):
        verify_section_crcs(path)


def _damaged(path: Path, exc: BaseException) -> InputError:
    if _ends_with_magic(path):
        return InputError(path, f"damaged or not an MCAP file ({_describe(exc)})")
    return InputError(path, f"truncated or unfinished MCAP file, no closing magic ({_describe(exc)}); "
                            "iter_messages_recover() reads its complete chunks")


def iter_trajectory(path: str | Path, *, validate_crcs: bool = True, validate_schema: bool = False,
                    topics: list[str] | None = None) -> Iterator[TrajectoryMessage]:
    """Decoded messages of a finished MCAP file in file order (`read_mcap` sorts them by log time)."""
    path = Path(path)
    if validate_crcs:
        _verify_finished(path)
    with _open(path) as fh:
        n = 0
        try:
            reader = make_reader(fh, validate_crcs=validate_crcs,
                                 decoder_factories=[JsonDecoderFactory(validate_schema)])
            for schema, channel, message, obj in reader.iter_decoded_messages(topics, log_time_order=False):
                n += 1
                yield TrajectoryMessage(message.log_time, channel.topic, schema.name if schema else "", obj)
        except MessageDecodeError as exc:
            raise InputError(path, f"message {n + 1}: {exc}") from None
        except _READ_ERRORS as exc:
            raise _damaged(path, exc) from None


def read_mcap(path: str | Path, validate_crcs: bool = True, validate_schema: bool = False) -> pd.DataFrame:
    """All messages as a DataFrame: log_time_ns, topic, schema, message (the decoded dict), and the
    flattened common fields episode (index of the latest /episode start), speaker, text, da.

    Rows are in log-time order, ties in file order (as mcap's time-ordered reader gives them):
    the file is read in file order and stably sorted, which is about twice as fast."""
    rows = sorted(iter_trajectory(path, validate_crcs=validate_crcs, validate_schema=validate_schema),
                  key=lambda r: r.log_time_ns)
    episodes: list[int | None] = []
    current: int | None = None
    for row in rows:
        if row.topic == "/episode" and row.message.get("event") == "start":
            current = row.message.get("episode")
        episodes.append(current)
    return pd.DataFrame({
        "log_time_ns": pd.array([r.log_time_ns for r in rows], dtype="int64"),
        "topic": [r.topic for r in rows],
        "schema": [r.schema for r in rows],
        "message": [r.message for r in rows],
        "episode": pd.array(episodes, dtype="Int64"),
        "speaker": [_speaker(r) for r in rows],
        "text": [r.message.get("message") if r.schema == "foxglove.Log" else None for r in rows],
        "da": [r.message.get("da") if isinstance(r.message, dict) else None for r in rows],
    })


def _speaker(row: TrajectoryMessage) -> str | None:
    if row.topic.startswith("/eld/"):
        return "ELD"
    if row.topic.startswith("/hel/"):
        return "HEL"
    return None


def iter_messages_recover(path: str | Path) -> Iterator[TrajectoryMessage]:
    """Every message of a possibly truncated file, in file order, read without the summary.

    Yields all messages of the complete chunks (CRCs checked); if the file
    ends early, raises `TruncatedMcapError` saying how many were recovered.
    A finished file is read to its end without error.
    """
    path = Path(path)
    with _open(path) as fh:
        n = 0
        reader = NonSeekingReader(fh, validate_crcs=True, decoder_factories=[JsonDecoderFactory()])
        try:
            for schema, channel, message, obj in reader.iter_decoded_messages(log_time_order=False):
                n += 1
                yield TrajectoryMessage(message.log_time, channel.topic, schema.name if schema else "", obj)
        except MessageDecodeError as exc:
            raise InputError(path, f"message {n + 1}: {exc}") from None
        except _READ_ERRORS as exc:
            raise TruncatedMcapError(path, n, exc) from None


def read_metadata(path: str | Path) -> dict[str, str]:
    """The file's metadata records merged into one dict (corpus, config_hash, seed, package_version,
    any given keys, and complete / end_reason / messages from the status record)."""
    path = Path(path)
    merged: dict[str, str] = {}
    _verify_finished(path)
    with _open(path) as fh:
        try:
            for record in make_reader(fh, validate_crcs=True).iter_metadata():
                merged.update(record.metadata)
        except _READ_ERRORS as exc:
            raise _damaged(path, exc) from None
    return merged

def is_recording(path: Path) -> bool:
    """Whether `path` is a finished MCAP that `record --policy` wrote (its metadata names the
    episodes; a corpus session's says `kind=corpus`): the one kind of file `record --out` replaces."""
    try:
        meta = read_metadata(path)
    except InputError:
        return False
    return "episodes" in meta and meta.get("kind") != "corpus"

# --------------------------------------------------------------------------- corpus sessions


def _value(v: Any) -> Any:
    """None for pandas/NumPy missing values, plain Python scalars otherwise."""
    if v is None or (not isinstance(v, str) and pd.isna(v)):
        return None
    return v.item() if hasattr(v, "item") else v


def _seconds_to_ns(seconds: float) -> int:
    return int(round(float(seconds) * NS_PER_S))


_NEEDED = {
    "moves": ("session_id", "task_id", "move_idx", "speaker", "start_s", "text", "da", "point_target",
              "ho_action", "ho_target", "ref_type", "ref_attribute", "ref_location", "ref_object"),
    "tasks": ("session_id", "task_id", "start_s", "end_s", "target_object", "target_type",
              "target_attribute", "target_location", "success", "n_moves"),
    "sessions": ("session_id", "source_file", "source_sha256", "duration_s"),
}


def _check_columns(df: pd.DataFrame, name: str) -> None:
    missing = [c for c in _NEEDED[name] if c not in df.columns]
    if missing:
        raise InputError(f"{name} table", f"lacks columns {missing}")


def _eld_turns(speakers: list[str]) -> int:
    """ELD acts in a task: runs of consecutive ELD moves."""
    return sum(1 for i, s in enumerate(speakers) if s == "ELD" and (i == 0 or speakers[i - 1] != "ELD"))


def _write_session(writer: TrajectoryWriter, session_id: str, tasks: pd.DataFrame, moves: pd.DataFrame) -> None:
    """One session: per task an /episode start, the moves' utterances/intents/actions, an /episode end."""
    moves_by_task = {int(k): g.sort_values("move_idx") for k, g in moves.groupby("task_id")}
    unknown = sorted(set(moves_by_task) - {int(t) for t in tasks["task_id"]})
    if unknown:
        raise InputError("moves table", f"session {session_id}: moves refer to missing tasks {unknown}")
    for task in tasks.sort_values("start_s").itertuples(index=False):
        task_id = int(task.task_id)
        goal = {"object": _value(task.target_object), "type": _value(task.target_type),
                "attribute": _value(task.target_attribute), "location": _value(task.target_location)}
        writer.log("/episode", episode_message("start", task_id, None, goal, session_id=session_id,
                                               task_id=task_id), _seconds_to_ns(task.start_s))
        task_moves = moves_by_task.get(task_id, moves.iloc[:0])
        for move in task_moves.itertuples(index=False):
            _write_move(writer, session_id, move)
        writer.log("/episode", episode_message(
            "end", task_id, None, goal, success=bool(task.success), turns=_eld_turns(list(task_moves["speaker"])),
            moves=int(task.n_moves), session_id=session_id, task_id=task_id), _seconds_to_ns(task.end_s))


def _write_move(writer: TrajectoryWriter, session_id: str, move: Any) -> None:
    t = _seconds_to_ns(move.start_s)
    speaker, text = move.speaker, _value(move.text)
    if speaker not in ("ELD", "HEL"):
        raise InputError("moves table", f"session {session_id}: unknown speaker {speaker!r}")
    prefix = "/eld" if speaker == "ELD" else "/hel"
    if text is not None:
        writer.log(f"{prefix}/utterance", log_message(t, speaker, text, session_id, int(move.move_idx)), t)
    if speaker == "ELD":
        writer.log("/eld/intent", {
            "da": _value(move.da), "type": _value(move.ref_type), "attribute": _value(move.ref_attribute),
            "location": _value(move.ref_location), "object": _value(move.ref_object),
            "point_target": _value(move.point_target), "ho_action": _value(move.ho_action)}, t)
        return
    ho_action, point = _value(move.ho_action), _value(move.point_target)
    writer.log("/hel/action", {
        "id": None, "name": None, "da": _value(move.da),
        "physical": ho_action if ho_action is not None else ("point" if point is not None else None),
        "target": _value(move.ho_target) if ho_action is not None else point}, t)



def corpus_sessions_to_mcap(moves_df: pd.DataFrame, tasks_df: pd.DataFrame, sessions_df: pd.DataFrame,
                            out_dir: str | Path, corpus_name: str, *, config_hash: str = "none",
                            progress: bool = False) -> list[Path]:
    """Write one MCAP per corpus session into `out_dir` (`<session_id>.mcap`), with the real timing.

    One file per session because each annotated recording has its own clock
    (log time = seconds since the recording started); a viewer then opens a
    real session exactly like one simulated run. ELD moves give /eld/utterance
    and /eld/intent (gold DA and referents), HEL moves /hel/utterance and
    /hel/action (H-O action and target, or pointing; `id` is null: mapping a
    corpus move to an action id is the replay's job), tasks /episode start/end.
    `turns` counts ELD acts (runs of ELD moves). The folder is built next to
    the target and swapped in; an existing `out_dir` holding anything but
    .mcap files is refused so that no other outputs are deleted.
    """
    for df, name in ((moves_df, "moves"), (tasks_df, "tasks"), (sessions_df, "sessions")):
        _check_columns(df, name)
    out_dir = check_output_dir(out_dir, CORPUS_STAGE)
    known = set(sessions_df["session_id"])
    stray = sorted((set(tasks_df["session_id"]) | set(moves_df["session_id"])) - known)
    if stray:
        raise InputError("sessions table", f"lacks sessions {stray} named by the tasks/moves tables")
    tasks_by = dict(list(tasks_df.groupby("session_id")))
    moves_by = dict(list(moves_df.groupby("session_id")))
    names: list[str] = []
    with staged_dir(out_dir, CORPUS_STAGE) as tmp:
        for session in progress_bar(sessions_df.itertuples(index=False), total=len(sessions_df), enabled=progress,
                            desc="sessions -> mcap", unit="session"):
            sid = str(session.session_id)
            if not sid or Path(sid).name != sid or sid.startswith("."):
                raise InputError("sessions table", f"session id {sid!r} cannot name a file")
            meta = {"corpus": corpus_name, "config_hash": config_hash, "seed": "none", "kind": "corpus",
                    "session_id": sid, "source_file": str(session.source_file),
                    "source_sha256": str(session.source_sha256), "duration_s": f"{float(session.duration_s):.3f}"}
            with TrajectoryWriter(tmp / f"{sid}.mcap", meta) as writer:
                _write_session(writer, sid, tasks_by.get(sid, tasks_df.iloc[:0]), moves_by.get(sid, moves_df.iloc[:0]))
            names.append(f"{sid}.mcap")
    return [out_dir / n for n in names]
