"""Parse ELAN .eaf (and Anvil .anvil) Find-task annotations into the sessions/tasks/moves/da_examples tables.

Every `*.eaf` and `*.anvil` in RAW_DIR is checked against the annotation convention
(docs/ANNOTATION.md; tier and track names mappable with the `tiers:` and `anvil:` sections of
--config). Anything that cannot be trusted stops the run with one line naming the file, the tier
and the annotation id or time, and nothing is written; the tables are published as one folder
(DIR must be new, empty, or an earlier `parse` output). How moves are grouped and referents read:
docs/ARCHITECTURE.md, "Parsing".
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
from bisect import bisect_left, bisect_right
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, NamedTuple

import pandas as pd
import pyarrow as pa
from tqdm import tqdm

from corpus_tools.core.config import (
    SPEAKERS,
    CorpusConfig,
    Inventory,
    load_corpus_config,
)
from corpus_tools.core.errors import InputError, terminal_safe
from corpus_tools.core.tables import (
    SCHEMAS,
    atomic_write_text,
    check_output_dir,
    check_output_file,
    is_json_file,
    staged_dir,
    write_df,
)
from corpus_tools.corpus.anvil import (
    AnvilMapping,
    load_anvil_mapping,
    read_anvil,
)
from corpus_tools.corpus.eaf_reader import (
    ANVIL_WRITES,
    RawDocument,
    anvil_document,
    decode,
    load_anvil_xml,
    no_gc,
    parse_eaf_xml,
    read_document,
    read_regular,
    safe_xml,
)
from corpus_tools.corpus.reftier import REF_KEYS, split_ref

log = logging.getLogger(__name__)

#: The report `corpus-tools synth` writes beside the files it generates.
SYNTH_REPORT = "synth_report.json"

TABLES = ("sessions", "tasks", "moves", "da_examples")
SUFFIXES = (".eaf", ".anvil")
HAND_OVER = "hand-over"
_ALIGNED_KINDS = ("utt", "point", "ho")
_REFERENCE_KINDS = ("da", "ref")
_RANK = {"utt": 0, "point": 1, "ho": 2}  # order of one speaker's moves with equal start and end

# --- parsed annotation shapes (times in integer milliseconds) ---------------------------------------

class Aligned(NamedTuple):
    """A time-aligned annotation; `value` is the text, or the parsed value of a pointing / H-O / task."""

    start: int
    end: int
    id: str
    value: Any


class Referent(NamedTuple):
    """Gold referents of an utterance (`{speaker}-ref`): the explicit (move-level) values, then
    the intent-level ones (explicit plus resolved from the context)."""

    type: str | None
    attribute: str | None
    location: str | None
    object: str | None
    intent_type: str | None = None
    intent_attribute: str | None = None
    intent_location: str | None = None
    intent_object: str | None = None


class HoAct(NamedTuple):
    """An H-O value `<action> <target>`."""

    action: str
    target: str


class TaskTarget(NamedTuple):
    """A task value `find <object> at <location>`, with the object's parts."""

    object: str
    type: str
    attribute: str
    location: str


class Move(NamedTuple):
    """One move; sorted by (start, speaker, end, rank, id), the order of the moves table."""

    start: int
    speaker: str
    end: int
    rank: int
    id: str
    text: str | None
    da: str | None
    point: str | None
    ho_action: str | None
    ho_target: str | None
    ref: Referent


class _Bad(Exception):
    """A value outside the convention; the caller adds the file, tier and annotation id."""


# --- value syntax -------------------------------------------------------------------------------

class _Values:
    """Checks annotation values against the inventory; parses are cached per distinct value."""

    def __init__(self, inv: Inventory) -> None:
        self.inv = inv
        self.da_tags = frozenset(inv.da_tags)
        self.ho_actions = frozenset(inv.ho_actions)
        self.types = frozenset(inv.types)
        self.attributes = frozenset(inv.attributes)
        self.locations = frozenset(inv.locations)
        self.objects = {inv.object_id(a, t): (a, t) for t in inv.types for a in inv.attributes}
        self._ref: dict[str, Referent] = {}
        self._ho: dict[str, HoAct] = {}
        self._task: dict[str, TaskTarget] = {}

    def da(self, value: str) -> str:
        if value not in self.da_tags:
            raise _Bad(f"unknown DA tag {value!r}")
        return value

    def target(self, value: str) -> str:
        """A pointing or H-O target: a location id or an object id of the inventory."""
        if value not in self.locations and value not in self.objects:
            raise _Bad(f"target {value!r} is neither an inventory location nor an object id")
        return value

    def ho(self, value: str) -> HoAct:
        hit = self._ho.get(value)
        if hit is None:
            parts = value.split()
            if len(parts) != 2:
                raise _Bad(f"malformed H-O value {value!r} (expected '<action> <target>')")
            if parts[0] not in self.ho_actions:
                raise _Bad(f"unknown H-O action {parts[0]!r}")
            hit = self._ho[value] = HoAct(parts[0], self.target(parts[1]))
        return hit

    def task(self, value: str) -> TaskTarget:
        """`find <object-id> at <location-id>` -> TaskTarget."""
        hit = self._task.get(value)
        if hit is None:
            parts = value.split()
            if len(parts) != 4 or parts[0] != "find" or parts[2] != "at":
                raise _Bad(f"malformed task value {value!r} (expected 'find <object-id> at <location-id>')")
            obj, loc = parts[1], parts[3]
            if obj not in self.objects:
                raise _Bad(f"unknown task object {obj!r}")
            if loc not in self.locations:
                raise _Bad(f"unknown task location {loc!r}")
            attr, typ = self.objects[obj]
            hit = self._task[value] = TaskTarget(obj, typ, attr, loc)
        return hit

    def ref(self, value: str) -> Referent:
        """`type=cup color=red location=drawer object=red-cup` (any subset) -> Referent."""
        hit = self._ref.get(value)
        if hit is None:
            hit = self._ref[value] = self._parse_ref(value)
        return hit

    def _parse_ref(self, value: str) -> Referent:
        try:
            given = split_ref(value)   # key -> (value, stated explicitly)
        except ValueError as exc:
            raise _Bad(str(exc)) from None
        explicit = self._referent({k: v for k, (v, stated) in given.items() if stated}, value)
        intent = self._referent({k: v for k, (v, _) in given.items()}, value)
        stated = {k for k, (_, explicitly) in given.items() if explicitly}
        if "object" in stated and {"type", "color"} & set(given) - stated:
            raise _Bad(f"explicit object= with an inferred type or color in {value!r} (write object~)")
        return Referent(*explicit, *intent)

    def _referent(self, given: dict[str, str], value: str) -> tuple[str | None, ...]:
        """(type, color, location, object) of one level, checked against the inventory."""
        typ, attr, loc, obj = (given.get(k) for k in REF_KEYS)
        if typ is not None and typ not in self.types:
            raise _Bad(f"unknown object type {typ!r}")
        if attr is not None and attr not in self.attributes:
            raise _Bad(f"unknown color {attr!r}")
        if loc is not None and loc not in self.locations:
            raise _Bad(f"unknown location {loc!r}")
        if obj is not None:
            if obj not in self.objects:
                raise _Bad(f"unknown object {obj!r}")
            obj_attr, obj_type = self.objects[obj]
            if (attr is not None and attr != obj_attr) or (typ is not None and typ != obj_type):
                raise _Bad(f"object {obj!r} contradicts the type/color given in {value!r}")
        elif typ is not None and attr is not None:
            obj = self.inv.object_id(attr, typ)
        return typ, attr, loc, obj


# --- one file -----------------------------------------------------------------------------------

def _check_tier_names(cfg: CorpusConfig) -> None:
    """The config's tier patterns must give a distinct name to every (kind, speaker)."""
    roles: dict[str, tuple[str, str | None]] = {}
    wanted = [(k, sp) for sp in SPEAKERS for k in _ALIGNED_KINDS + _REFERENCE_KINDS] + [("task", None)]
    for kind, sp in wanted:
        name = cfg.tiers.name(kind, sp)
        if name in roles:
            raise InputError("tiers config", f"tier name {name!r} is used for both {roles[name]} and {(kind, sp)}")
        roles[name] = (kind, sp)


@dataclass
class _Speaker:
    utts: list[Aligned]
    da: dict[str, str]
    ref: dict[str, Referent]
    points: list[Aligned]
    hos: list[Aligned]  # value: HoAct


@dataclass
class SessionStats:
    """Counts of one parsed session (summed by `parse_corpus_summary`)."""

    utterances: int = 0
    moves: Counter = field(default_factory=Counter)        # speaker -> moves kept (inside a task)
    dropped_moves: int = 0                                 # moves outside every task span
    da_counts: Counter = field(default_factory=Counter)    # DA tag -> utterances
    da_outside_tasks: int = 0
    successful_tasks: int = 0


@dataclass
class ParsedSession:
    """One file's rows, as column lists per table (cheap to concatenate across files)."""

    session_id: str
    columns: dict[str, dict[str, list[Any]]]
    stats: SessionStats


class _FileParser:
    """Validates one document and groups its annotations into tasks and moves."""

    def __init__(self, path: Path, cfg: CorpusConfig, values: _Values, doc: RawDocument) -> None:
        self.path = path
        self.cfg = cfg
        self.values = values
        self.doc = doc

    def fail(self, tier: str, aid: str | None, reason: str) -> InputError:
        where = f"tier {tier}, annotation {aid}" if aid else f"tier {tier}"
        return InputError(self.path, f"{where}: {reason}")

    def session(self, data: bytes) -> ParsedSession:
        """Validate the document and build its rows (`data`: the file's bytes, for the checksum)."""
        doc = self.doc
        names = self.cfg.tiers
        for required in [names.name(k, sp) for sp in SPEAKERS for k in ("utt", "da")] + [names.name("task")]:
            if required not in doc.tiers:
                raise InputError(self.path, f"missing required tier {required!r}")
        speakers = {sp: self._speaker(sp) for sp in SPEAKERS}
        task_tier = names.name("task")
        tasks = []
        for start, end, aid, value in self._aligned(task_tier):
            try:
                tasks.append(Aligned(start, end, aid, self.values.task(value)))
            except _Bad as exc:
                raise self.fail(task_tier, aid, str(exc)) from None
        timed = [v for v in doc.slots.values() if v is not None]
        duration = (max(timed) - min(timed)) / 1000.0 if timed else 0.0
        return _assemble(self.path, speakers, tasks, data, duration)

    def _aligned(self, tier: str) -> list[Aligned]:
        """Time-aligned annotations of a tier, resolved to ms, sorted, checked non-overlapping."""
        t = self.doc.tiers.get(tier)
        if t is None:
            return []
        if t.refs:
            raise self.fail(tier, t.refs[0][0], "REF_ANNOTATION on a tier that must be time-aligned")
        slots = self.doc.slots
        out: list[Aligned] = []
        for aid, ts1, ts2, value in t.aligned:
            start, end = slots.get(ts1), slots.get(ts2)
            if start is None or end is None:
                for ref in (ts1, ts2):
                    if ref is None:
                        raise self.fail(tier, aid, "missing TIME_SLOT_REF1/TIME_SLOT_REF2")
                    if ref not in slots:
                        raise self.fail(tier, aid, f"unknown TIME_SLOT {ref!r}")
                    if slots[ref] is None:
                        raise self.fail(tier, aid, f"time slot {ref!r} has no TIME_VALUE")
            if end <= start:
                raise self.fail(tier, aid, f"end {end / 1000:.3f} s is not after start {start / 1000:.3f} s")
            out.append(Aligned(start, end, aid, value))
        out.sort()
        for prev, cur in zip(out, out[1:]):
            if cur.start < prev.end:
                raise self.fail(tier, None, f"annotations {prev.id} ({prev.start / 1000:.3f}-{prev.end / 1000:.3f} s) "
                                            f"and {cur.id} ({cur.start / 1000:.3f}-{cur.end / 1000:.3f} s) overlap")
        return out

    def _references(self, tier: str, utt_tier: str, check: Callable[[str], Any]) -> dict[str, Any]:
        """Reference annotations of a tier: utterance id -> checked value."""
        t = self.doc.tiers.get(tier)
        if t is None:
            return {}
        if t.parent != utt_tier:
            raise self.fail(tier, None, f"parent tier is {t.parent!r}, expected {utt_tier!r}")
        if t.aligned:
            raise self.fail(tier, t.aligned[0][0], "ALIGNABLE_ANNOTATION on a tier that must be a reference tier")
        tier_of = self.doc.tier_of
        out: dict[str, Any] = {}
        for aid, parent, value in t.refs:
            if parent is None:
                raise self.fail(tier, aid, "missing ANNOTATION_REF")
            parent_tier = tier_of.get(parent)
            if parent_tier is None:
                raise self.fail(tier, aid, f"ANNOTATION_REF {parent!r} points to no annotation (dangling reference)")
            if parent_tier != utt_tier:
                raise self.fail(tier, aid, f"refers to {parent} on tier {parent_tier!r}, not to an utterance "
                                           f"on {utt_tier!r}")
            if parent in out:
                raise self.fail(tier, aid, f"utterance {parent} already has an annotation on this tier")
            try:
                out[parent] = check(value)
            except _Bad as exc:
                raise self.fail(tier, aid, str(exc)) from None
        return out

    def _speaker(self, sp: str) -> _Speaker:
        names, values = self.cfg.tiers, self.values
        utt_tier = names.name("utt", sp)
        utts = self._aligned(utt_tier)
        da = self._references(names.name("da", sp), utt_tier, values.da)
        ref = self._references(names.name("ref", sp), utt_tier, values.ref)
        if da:
            for _, _, aid, text in utts:
                if not text and aid in da:
                    raise self.fail(utt_tier, aid, "utterance has a DA but no text")
        point_tier, ho_tier = names.name("point", sp), names.name("ho", sp)
        points = []
        for start, end, aid, value in self._aligned(point_tier):
            try:
                points.append(Aligned(start, end, aid, values.target(value)))
            except _Bad as exc:
                raise self.fail(point_tier, aid, str(exc)) from None
        hos = []
        for start, end, aid, value in self._aligned(ho_tier):
            try:
                hos.append(Aligned(start, end, aid, values.ho(value)))
            except _Bad as exc:
                raise self.fail(ho_tier, aid, str(exc)) from None
        return _Speaker(utts, da, ref, points, hos)


def _attach(gestures: list[Aligned], utts: list[Aligned], starts: list[int]
            ) -> tuple[dict[int, Aligned], list[Aligned]]:
    """Give each gesture to the utterance it overlaps most; one gesture per utterance (largest overlap).

    Returns (utterance index -> gesture, gestures left as moves of their own). Utterances of one
    tier never overlap, so their ends are sorted too and the backward scan stops early.
    """
    kept: dict[int, tuple[int, Aligned]] = {}
    alone: list[Aligned] = []
    for g in gestures:
        gs, ge = g.start, g.end
        best, best_overlap = -1, 0
        j = bisect_left(starts, ge) - 1
        while j >= 0 and utts[j].end > gs:
            overlap = min(ge, utts[j].end) - max(gs, utts[j].start)
            if overlap >= best_overlap:  # scanning backwards: >= prefers the earlier utterance on ties
                best, best_overlap = j, overlap
            j -= 1
        if best < 0:
            alone.append(g)
            continue
        current = kept.get(best)
        if current is None:
            kept[best] = (best_overlap, g)
        elif best_overlap > current[0]:
            alone.append(current[1])
            kept[best] = (best_overlap, g)
        else:
            alone.append(g)
    return {i: g for i, (_, g) in kept.items()}, alone


_NO_REF = Referent(None, None, None, None)


def _speaker_moves(sp: str, s: _Speaker) -> list[Move]:
    """Moves of one speaker: each utterance with the gestures attached to it, then lone gestures."""
    starts = [u.start for u in s.utts]
    point_of, lone_points = _attach(s.points, s.utts, starts)
    ho_of, lone_hos = _attach(s.hos, s.utts, starts)
    moves = []
    for i, (start, end, aid, text) in enumerate(s.utts):
        point, ho = point_of.get(i), ho_of.get(i)
        for part in (point, ho):
            if part is not None:
                start, end = min(start, part.start), max(end, part.end)
        action, target = ho.value if ho else (None, None)
        moves.append(Move(start, sp, end, _RANK["utt"], aid, text or None, s.da.get(aid),
                          point.value if point else None, action, target, s.ref.get(aid, _NO_REF)))
    for start, end, aid, target in lone_points:
        moves.append(Move(start, sp, end, _RANK["point"], aid, None, None, target, None, None, _NO_REF))
    for start, end, aid, (action, target) in lone_hos:
        moves.append(Move(start, sp, end, _RANK["ho"], aid, None, None, None, action, target, _NO_REF))
    return moves


class _TaskIndex:
    """Which task's span [start, end) holds a time (tasks sorted and non-overlapping)."""

    def __init__(self, tasks: list[Aligned]) -> None:
        self.starts = [t.start for t in tasks]
        self.ends = [t.end for t in tasks]

    def of(self, ms: int) -> int | None:
        i = bisect_right(self.starts, ms) - 1
        return i if i >= 0 and ms < self.ends[i] else None


def _success(tasks: list[Aligned], hel_hos: list[Aligned], index: _TaskIndex) -> list[bool]:
    """A task succeeds iff a HEL hand-over of its target object starts inside its span."""
    success = [False] * len(tasks)
    for start, _, _, (action, target) in hel_hos:
        i = index.of(start)
        if action == HAND_OVER and i is not None and target == tasks[i].value.object:
            success[i] = True
    return success


def _move_rows(sid: str, moves: list[Move], index: _TaskIndex, n_tasks: int,
               stats: SessionStats) -> tuple[dict[str, list], dict[str, list], list[int]]:
    """Columns of `moves` (moves inside a task) and `da_examples` (every DA), and moves per task."""
    mv: dict[str, list] = {name: [] for name in SCHEMAS["moves"].names}
    da: dict[str, list] = {name: [] for name in SCHEMAS["da_examples"].names}
    n_moves = [0] * n_tasks
    for m in moves:
        start, sp, text, tag, ref = m.start, m.speaker, m.text, m.da, m.ref
        t = index.of(start)
        if tag is not None:
            da["text"].append(text)
            da["label"].append(tag)
            da["task_id"].append(t)
            da["speaker"].append(sp)
            stats.da_counts[tag] += 1
            stats.da_outside_tasks += t is None
        if t is None:
            stats.dropped_moves += 1
            continue
        stats.moves[sp] += 1
        for key, value in (("task_id", t), ("move_idx", n_moves[t]), ("speaker", sp),
                           ("start_s", start / 1000.0), ("end_s", m.end / 1000.0), ("text", text), ("da", tag),
                           ("point_target", m.point), ("ho_action", m.ho_action), ("ho_target", m.ho_target),
                           ("ref_type", ref.type), ("ref_attribute", ref.attribute), ("ref_location", ref.location),
                           ("ref_object", ref.object), ("intent_type", ref.intent_type),
                           ("intent_attribute", ref.intent_attribute), ("intent_location", ref.intent_location),
                           ("intent_object", ref.intent_object)):
            mv[key].append(value)
        n_moves[t] += 1
    mv["session_id"] = [sid] * len(mv["task_id"])
    n_da = len(da["label"])
    da.update(session_id=[sid] * n_da, split=[None] * n_da, augmented=[False] * n_da, source_row=[None] * n_da)
    return mv, da, n_moves


def _assemble(path: Path, speakers: dict[str, _Speaker], tasks: list[Aligned], data: bytes,
              duration: float) -> ParsedSession:
    """Rows of the four tables for one session."""
    sid = path.stem
    stats = SessionStats(utterances=sum(len(s.utts) for s in speakers.values()))
    index = _TaskIndex(tasks)
    success = _success(tasks, speakers["HEL"].hos, index)
    stats.successful_tasks = sum(success)
    moves = sorted(m for sp in SPEAKERS for m in _speaker_moves(sp, speakers[sp]))
    mv, da, n_moves = _move_rows(sid, moves, index, len(tasks), stats)
    tk = {"session_id": [sid] * len(tasks), "task_id": list(range(len(tasks))),
          "start_s": [t.start / 1000.0 for t in tasks], "end_s": [t.end / 1000.0 for t in tasks],
          "target_object": [t.value.object for t in tasks], "target_type": [t.value.type for t in tasks],
          "target_attribute": [t.value.attribute for t in tasks], "target_location": [t.value.location for t in tasks],
          "success": success, "n_moves": n_moves}
    se = {"session_id": [sid], "source_file": [path.name], "source_sha256": [hashlib.sha256(data).hexdigest()],
          "n_tasks": [len(tasks)], "duration_s": [duration]}
    return ParsedSession(sid, {"sessions": se, "tasks": tk, "moves": mv, "da_examples": da}, stats)


def _parse_path(path: Path, cfg: CorpusConfig, values: _Values, anvil: AnvilMapping) -> ParsedSession:
    if not path.stem or path.stem.startswith("."):
        raise InputError(path, "file name gives an empty or hidden session id")
    data = read_regular(path)
    if path.suffix.lower() == ".anvil":
        with no_gc():
            layers = read_anvil(path, safe_xml(path, decode(path, data, ANVIL_WRITES)), anvil, load_anvil_xml)
        cfg = dataclasses.replace(cfg, tiers=layers.tier_names)
        return _FileParser(path, cfg, values, anvil_document(layers)).session(data)
    with no_gc():
        doc = read_document(path, parse_eaf_xml(path, decode(path, data)))
    return _FileParser(path, cfg, values, doc).session(data)


def parse_file(path: str | Path, cfg: CorpusConfig, anvil: AnvilMapping | None = None) -> ParsedSession:
    """Parse and validate one .eaf or .anvil file (raises InputError naming file, tier and annotation)."""
    path = Path(path)
    _check_tier_names(cfg)
    return _parse_path(path, cfg, _Values(cfg.inventory), anvil or AnvilMapping())


# --- the corpus -----------------------------------------------------------------------------------

@dataclass
class CorpusSummary:
    """What `parse` did: logged as one line and written by --report as JSON."""

    files: int
    sessions: int
    tasks: int
    successful_tasks: int
    utterances: int
    moves: dict[str, int]
    moves_outside_tasks: int
    da_examples: int
    da_outside_tasks: int
    da_counts: dict[str, int]

    def line(self) -> str:
        per_speaker = " ".join(f"{sp}={n}" for sp, n in self.moves.items())
        das = ", ".join(f"{tag}={n}" for tag, n in self.da_counts.items())
        return (f"parsed {self.sessions} sessions: {self.tasks} tasks ({self.successful_tasks} successful), "
                f"{self.utterances} utterances, moves {per_speaker} ({self.moves_outside_tasks} outside tasks "
                f"dropped), {self.da_examples} DA examples ({self.da_outside_tasks} outside tasks): {das}")

    def to_json(self) -> str:
        return json.dumps(self.__dict__, indent=2, sort_keys=True) + "\n"


def _annotation_files(raw_dir: Path) -> list[Path]:
    """The .eaf and .anvil files of raw_dir; one session id (file stem) may come from one file only."""
    if not raw_dir.exists():
        raise InputError(raw_dir, "raw folder not found")
    if not raw_dir.is_dir():
        raise InputError(raw_dir, "not a folder")
    files, skipped = [], []
    for entry in sorted(raw_dir.iterdir()):
        if entry.name.startswith(".") or entry.suffix.lower() not in SUFFIXES or entry.is_dir():
            skipped.append(entry.name + ("/" if entry.is_dir() else ""))
        else:
            files.append(entry)
    if skipped:
        log.info("%s: skipped %d entries that are not .eaf / .anvil files (hidden, folders or other names): %s%s",
                 terminal_safe(str(raw_dir)), len(skipped), terminal_safe(", ".join(skipped[:10])),
                 " ..." if len(skipped) > 10 else "")
    if not files:
        raise InputError(raw_dir, "no .eaf or .anvil files in folder")
    stems = Counter(p.stem for p in files)
    twice = sorted(s for s, n in stems.items() if n > 1)
    if twice:
        raise InputError(raw_dir, f"session {twice[0]!r} comes from both {twice[0]}.eaf and {twice[0]}.anvil")
    return files


def _check_distinct(sessions: list[ParsedSession]) -> None:
    """Refuse two files with the same bytes or the same session id."""
    by_hash: dict[str, str] = {}
    by_id: dict[str, str] = {}
    for s in sessions:
        name, digest = s.columns["sessions"]["source_file"][0], s.columns["sessions"]["source_sha256"][0]
        if digest in by_hash:
            raise InputError(name, f"same content as {by_hash[digest]}: one session under two names "
                                   "(it would leak across the train/test split)")
        if s.session_id.lower() in by_id:
            raise InputError(name, f"session id {s.session_id!r} already given by {by_id[s.session_id.lower()]}")
        by_hash[digest] = by_id[s.session_id.lower()] = name


def _frames(sessions: list[ParsedSession]) -> dict[str, pd.DataFrame]:
    """Concatenate column lists and build each table once through its Arrow schema."""
    frames = {}
    for name in TABLES:
        schema = SCHEMAS[name]
        cols = {f: [v for s in sessions for v in s.columns[name][f]] for f in schema.names}
        frames[name] = pa.Table.from_pydict(cols, schema=schema).to_pandas()
    return frames


def _summary(n_files: int, sessions: list[ParsedSession]) -> CorpusSummary:
    moves: Counter = Counter()
    das: Counter = Counter()
    for s in sessions:
        moves.update(s.stats.moves)
        das.update(s.stats.da_counts)
    return CorpusSummary(
        files=n_files, sessions=len(sessions),
        tasks=sum(len(s.columns["tasks"]["task_id"]) for s in sessions),
        successful_tasks=sum(s.stats.successful_tasks for s in sessions),
        utterances=sum(s.stats.utterances for s in sessions),
        moves={sp: moves[sp] for sp in SPEAKERS},
        moves_outside_tasks=sum(s.stats.dropped_moves for s in sessions),
        da_examples=sum(das.values()),
        da_outside_tasks=sum(s.stats.da_outside_tasks for s in sessions),
        da_counts=dict(sorted(das.items())))


def parse_corpus_summary(raw_dir: str | Path, cfg: CorpusConfig, progress: bool = False,
                         anvil: AnvilMapping | None = None) -> tuple[dict[str, pd.DataFrame], CorpusSummary]:
    """Parse every .eaf and .anvil file of raw_dir; all files are validated before any table exists.

    `progress` shows a tqdm bar on a terminal (never on a pipe, so an error stays one line).
    `anvil` maps Anvil tracks onto the layers (default: `AnvilMapping()`).
    """
    files = _annotation_files(Path(raw_dir))
    _check_tier_names(cfg)
    values = _Values(cfg.inventory)
    anvil = anvil or AnvilMapping()
    sessions = [_parse_path(p, cfg, values, anvil)
                for p in tqdm(files, desc="parse", unit="file", disable=None if progress else True)]
    _check_distinct(sessions)
    return _frames(sessions), _summary(len(files), sessions)


def parse_corpus(raw_dir: str | Path, cfg: CorpusConfig,
                 anvil: AnvilMapping | None = None) -> dict[str, pd.DataFrame]:
    """The sessions/tasks/moves/da_examples tables of every .eaf and .anvil file in raw_dir."""
    return parse_corpus_summary(raw_dir, cfg, anvil=anvil)[0]



def corpus_provenance(raw_dir: str | Path) -> str | None:
    """"synthetic: <generator>, preset P, seed S" when raw_dir holds the SYNTH_REPORT of a corpus that
    `corpus-tools synth` generated; None (unknown provenance) otherwise."""
    try:
        report = json.loads((Path(raw_dir) / SYNTH_REPORT).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(report, dict) or report.get("corpus") != "synthetic":
        return None
    details = [str(report.get("generator", "corpus-tools synth"))]
    details += [f"{key} {report[key]}" for key in ("preset", "seed") if key in report]
    return "synthetic: " + ", ".join(details)


def write_tables(tables: dict[str, pd.DataFrame], out_dir: str | Path,
                 extra: dict[str, str] | None = None, provenance: str | None = None) -> None:
    """Publish the four tables (and `extra` name -> text files) as the folder out_dir, in one
    rename of a temporary folder built beside it (`staged_dir`: out_dir must be new, empty or an
    earlier parse output; a concurrent parse into it is refused); `provenance` (`corpus_provenance`)
    goes into every table's metadata."""
    with staged_dir(out_dir, "parse") as tmp:
        for name in TABLES:
            write_df(tables[name], name, tmp / f"{name}.parquet", provenance)
        for name, text in (extra or {}).items():
            atomic_write_text(text, tmp / name)


# --- CLI ------------------------------------------------------------------------------------------

def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("raw_dir", type=Path, metavar="RAW_DIR", help="folder of .eaf and/or .anvil files")
    parser.add_argument("--report", type=Path, default=None, metavar="FILE",
                        help="write the summary as JSON (inside the --out folder: published with the tables)")


def run(args: argparse.Namespace) -> int:
    cfg = load_corpus_config(args.config)
    check_output_dir(args.out, "parse")
    inside = args.report is not None and args.report.parent.resolve() == args.out.resolve()
    if args.report is not None and not inside:
        check_output_file(args.report, "parse", inputs=[args.raw_dir, args.config],
                          mine=lambda path: is_json_file(path, (f.name for f in dataclasses.fields(CorpusSummary))))
    tables, summary = parse_corpus_summary(args.raw_dir, cfg, progress=True,
                                           anvil=load_anvil_mapping(args.config))
    write_tables(tables, args.out, {args.report.name: summary.to_json()} if inside else None,
                 corpus_provenance(args.raw_dir))
    if args.report is not None and not inside:
        atomic_write_text(summary.to_json(), args.report)
    log.info("%s -> %s", summary.line(), args.out)
    return 0
