"""Parse ELAN .eaf (and Anvil .anvil) Find-task annotations into the sessions/tasks/moves/da_examples tables.

Every `*.eaf` and `*.anvil` in RAW_DIR (sorted by name; a folder may mix both) is
read with the C XML parser, or defusedxml when it has a DOCTYPE (entity declarations and external
references are refused) and checked against the
annotation convention: tiers `{speaker}-utt`, `-da`, `-ref`, `-point`, `-ho`
for ELD and HEL plus `task` (names mappable with the `tiers:` section of
--config). Anything that cannot be trusted stops the run with one line naming
the file, the tier and the annotation id or time, and nothing is written. The
four tables (and `--report`, when it names a file inside DIR) are written to a
temporary folder beside DIR, which then replaces DIR in one rename
(`corpus_tools.core.tables.staged_dir`): DIR must be new, empty, or an earlier
`parse` output.

Input files: the regular files of RAW_DIR whose name ends in `.eaf` (any case),
at most MAX_EAF_BYTES each; hidden entries, subfolders and other files are
skipped and logged; a FIFO, device or other non-regular `.eaf` entry, and two
files with the same bytes (the same session under two names would leak across
the train/test split), are refused.

Anvil files are read by `corpus_tools.corpus.anvil` with the track and attribute names
of the `anvil:` section of --config; their layers then go through the same checks and
grouping as ELAN tiers (docs/ANNOTATION.md, "Anvil files").

Move grouping:
- A move is an utterance plus the pointing and H-O annotations of the same
  speaker that overlap it (positive overlap; touching is not overlap); its span
  is the union of its parts.
- A gesture or action overlapping several utterances of its speaker attaches to
  the one it overlaps most (ties: the earlier utterance). If several pointing
  (or several H-O) annotations attach to one utterance, the one with the
  largest overlap stays (ties: the earlier one); the others become moves of
  their own, as does any gesture or action that overlaps no utterance.
- Moves are ordered by start, then speaker, then end (then utterance before
  pointing before H-O), and belong to the task whose span [start, end) holds
  their start; moves outside every task are dropped from `moves` (counted in
  the summary), but their DA-labelled utterances still go to `da_examples`
  with a null task_id.
- A task succeeds iff a HEL `hand-over <target object>` starts inside its span.
- Referents: `ref_type`, `ref_attribute`, `ref_location` are the keys the
  annotation states explicitly (`key=value`); `ref_object` is `object=` or, with both
  type and color, `<color>-<type>`. An `object=` that contradicts `type=` or `color=` is
  an error. `intent_*` are the intent level: the explicit keys plus those resolved from
  the context (`key~value`, docs/ANNOTATION.md); a value without `~` is explicit, so a
  corpus annotated without the flag gives `intent_*` equal to `ref_*`.

Refused: malformed, truncated or unsafe XML; bytes not in the declared
encoding; an empty file or another root than ANNOTATION_DOCUMENT; TIME_UNITS
other than milliseconds; a missing required tier (utt and da of both speakers,
task); dangling references, references whose tier or parent tier is not the
speaker's utterance tier, two DA (or referent) annotations on one utterance, a
DA on an utterance without text; missing or unknown time slots, slots without
TIME_VALUE, end <= start, overlapping annotations on one tier (ELAN cannot
represent them; for `task` this is overlapping task spans); duplicate ids;
values outside the inventory or with malformed syntax.
"""

from __future__ import annotations

import argparse
import codecs
import dataclasses
import gc
import hashlib
import json
import logging
import os
import re
import stat
from bisect import bisect_left, bisect_right
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, NamedTuple
from xml.etree.ElementTree import Element, ParseError, fromstring

import defusedxml.ElementTree as defused_et
import pandas as pd
import pyarrow as pa
from defusedxml import (
    DefusedXmlException,
    EntitiesForbidden,
    ExternalReferenceForbidden,
)
from tqdm import tqdm

from corpus_tools.core.config import (
    SPEAKERS,
    CorpusConfig,
    Inventory,
    load_corpus_config,
)
from corpus_tools.core.errors import InputError
from corpus_tools.core.tables import (
    SCHEMAS,
    atomic_write_text,
    check_output_dir,
    check_output_file,
    staged_dir,
    write_df,
)
from corpus_tools.corpus.anvil import (
    AnvilLayers,
    AnvilMapping,
    load_anvil_mapping,
    read_anvil,
)

log = logging.getLogger(__name__)

TABLES = ("sessions", "tasks", "moves", "da_examples")
SUFFIXES = (".eaf", ".anvil")
#: Largest annotation file read (ELAN / Anvil files of hour-long sessions are a few MB).
MAX_EAF_BYTES = 256 * 1024 * 1024
REF_KEYS = ("type", "color", "location", "object")
#: `key=value`: stated explicitly in the move; `key~value`: meant, resolved from the context.
REF_EXPLICIT, REF_INFERRED = "=", "~"
HAND_OVER = "hand-over"
_ALIGNED_KINDS = ("utt", "point", "ho")
_REFERENCE_KINDS = ("da", "ref")
_RANK = {"utt": 0, "point": 1, "ho": 2}  # order of one speaker's moves with equal start and end
_DECLARATION = re.compile(rb"""^<\?xml[^>]*?encoding\s*=\s*["']([A-Za-z0-9._:-]+)["']""")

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


# --- reading the XML ------------------------------------------------------------------------------

def _encoding(data: bytes) -> str:
    """The encoding the bytes claim: a BOM, the XML declaration, else UTF-8 (the XML default)."""
    if data.startswith(codecs.BOM_UTF8):
        return "utf-8-sig"
    if data[:2] in (codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE):
        return "utf-16"
    if data.startswith(b"<\x00?\x00"):
        return "utf-16-le"
    if data.startswith(b"\x00<\x00?"):
        return "utf-16-be"
    match = _DECLARATION.match(data)
    return match.group(1).decode("ascii").lower() if match else "utf-8"


def _decode(path: Path, data: bytes, writes: str = "ELAN writes UTF-8") -> str:
    """Decode strictly with the declared encoding, so mislabelled bytes fail with a clear reason."""
    if not data.strip():
        raise InputError(path, "empty file")
    enc = _encoding(data)
    try:
        return data.decode(enc)
    except LookupError:
        raise InputError(path, f"unknown encoding {enc!r} in the XML declaration") from None
    except UnicodeDecodeError as exc:
        raise InputError(path, f"bytes are not valid {enc} text (byte {exc.start}: {exc.reason}); "
                               f"{writes}") from None
    except UnicodeError as exc:  # codecs such as punycode raise the base class
        raise InputError(path, f"bytes are not valid {enc} text ({exc}); {writes}") from None


@contextmanager
def _no_gc() -> Iterator[None]:
    """Pause the cyclic garbage collector while one file's element tree lives: its tens of
    thousands of Elements hold no cycles, yet each batch of allocations would start a collection
    walking them. Freed (by reference counting) before the collector runs again, they are never
    walked at all."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def _safe_xml(path: Path, text: str) -> Element:
    """Parse XML that declares no entities and references nothing outside itself.

    Entities can only be declared in a document type declaration, so a text without the
    string `<!DOCTYPE` (the usual annotation file) goes straight to the C parser of
    `xml.etree.ElementTree`: any entity reference other than the five predefined ones is then
    an "undefined entity" error, and nothing is fetched. A text containing it (even in a
    comment) is parsed by defusedxml, which refuses entity declarations and external
    references with their names.
    """
    try:
        if "<!DOCTYPE" not in text:
            return fromstring(text)
        return defused_et.fromstring(text, forbid_dtd=False, forbid_entities=True, forbid_external=True)
    except EntitiesForbidden as exc:
        if exc.sysid or exc.pubid:
            reason = f"external entity {exc.name!r} ({exc.sysid or exc.pubid}) refused"
        else:
            reason = f"entity declaration {exc.name!r} refused (entity expansion is not allowed)"
        raise InputError(path, reason) from None
    except ExternalReferenceForbidden as exc:
        raise InputError(path, f"external reference {exc.sysid or exc.pubid!r} refused") from None
    except DefusedXmlException as exc:
        raise InputError(path, f"refused XML construct ({exc})") from None
    except ParseError as exc:
        raise InputError(path, f"malformed XML ({exc})") from None


def _parse_xml(path: Path, text: str) -> Element:
    root = _safe_xml(path, text)
    if root.tag != "ANNOTATION_DOCUMENT":
        raise InputError(path, f"root element is <{root.tag}>, not an ELAN ANNOTATION_DOCUMENT")
    return root


@dataclass
class _Tier:
    """One TIER element, kept raw until the tier's role is known."""

    name: str
    parent: str | None
    aligned: list[tuple[str, str | None, str | None, str]] = field(default_factory=list)  # id, ts1, ts2, value
    refs: list[tuple[str, str | None, str]] = field(default_factory=list)  # id, parent id, value


@dataclass
class _Document:
    slots: dict[str, int | None]
    tiers: dict[str, _Tier]
    tier_of: dict[str, str]  # annotation id -> tier name


def _read_document(path: Path, root: Element) -> _Document:
    """One pass over the element tree: time slots, tiers and annotation ids (checked unique)."""
    slots: dict[str, int | None] = {}
    tiers: dict[str, _Tier] = {}
    tier_of: dict[str, str] = {}
    for child in root:
        tag = child.tag
        if tag == "TIER":
            tier = _read_tier(path, child, tier_of)
            if tier.name in tiers:
                raise InputError(path, f"tier {tier.name!r} appears twice")
            tiers[tier.name] = tier
        elif tag == "TIME_ORDER":
            _read_slots(path, child, slots)
        elif tag == "HEADER":
            units = child.get("TIME_UNITS")
            if units is not None and units != "milliseconds":
                raise InputError(path, f"HEADER TIME_UNITS is {units!r}; only milliseconds are supported")
    return _Document(slots, tiers, tier_of)


def _read_slots(path: Path, order: Element, slots: dict[str, int | None]) -> None:
    for ts in order:
        sid = ts.get("TIME_SLOT_ID")
        if sid is None:
            raise InputError(path, "a TIME_SLOT has no TIME_SLOT_ID")
        if sid in slots:
            raise InputError(path, f"time slot {sid!r} defined twice")
        value = ts.get("TIME_VALUE")
        if value is not None and not (value.isascii() and value.isdecimal() and len(value) <= 15):
            raise InputError(path, f"time slot {sid!r}: TIME_VALUE {value[:20]!r} is not a non-negative "
                                   "integer of at most 15 digits (milliseconds)")
        slots[sid] = None if value is None else int(value)


def _read_tier(path: Path, elem: Element, tier_of: dict[str, str]) -> _Tier:
    name = elem.get("TIER_ID")
    if name is None:
        raise InputError(path, "a TIER has no TIER_ID")
    tier = _Tier(name, elem.get("PARENT_REF"))
    aligned, refs = tier.aligned, tier.refs
    for ann in elem:
        if ann.tag != "ANNOTATION" or len(ann) != 1:
            raise InputError(path, f"tier {name}: expected ANNOTATION elements with one child, found <{ann.tag}>")
        a = ann[0]
        aid = a.get("ANNOTATION_ID")
        if aid is None:
            raise InputError(path, f"tier {name}: an annotation has no ANNOTATION_ID")
        if aid in tier_of:
            raise InputError(path, f"tier {name}, annotation {aid}: duplicate annotation id "
                                   f"(also on tier {tier_of[aid]})")
        tier_of[aid] = name
        if len(a) != 1 or a[0].tag != "ANNOTATION_VALUE":
            raise InputError(path, f"tier {name}, annotation {aid}: no ANNOTATION_VALUE")
        value = (a[0].text or "").strip()
        if a.tag == "ALIGNABLE_ANNOTATION":
            aligned.append((aid, a.get("TIME_SLOT_REF1"), a.get("TIME_SLOT_REF2"), value))
        elif a.tag == "REF_ANNOTATION":
            refs.append((aid, a.get("ANNOTATION_REF"), value))
        else:
            raise InputError(path, f"tier {name}, annotation {aid}: unknown annotation element <{a.tag}>")
    return tier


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
        given: dict[str, tuple[str, bool]] = {}   # key -> (value, stated explicitly)
        for token in value.split():
            cut = min((i for i in (token.find(REF_EXPLICIT), token.find(REF_INFERRED)) if i >= 0), default=-1)
            key, sep, val = (token[:cut], token[cut], token[cut + 1:]) if cut >= 0 else (token, "", "")
            if not sep or not key or not val or REF_EXPLICIT in val or REF_INFERRED in val:
                raise _Bad(f"malformed referent {token!r} in {value!r} (expected key=value or key~value)")
            if key not in REF_KEYS:
                raise _Bad(f"unknown referent key {key!r} (expected one of {', '.join(REF_KEYS)})")
            if key in given:
                raise _Bad(f"referent key {key!r} given twice")
            given[key] = (val, sep == REF_EXPLICIT)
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

    def __init__(self, path: Path, cfg: CorpusConfig, values: _Values, doc: _Document) -> None:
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


def _read_regular(path: Path) -> bytes:
    """The bytes of a regular file of at most MAX_EAF_BYTES; a FIFO or device is refused without
    blocking (opened non-blocking and checked with fstat)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise InputError(path, f"cannot read file ({exc.strerror or exc.__class__.__name__})") from None
    with os.fdopen(fd, "rb") as fh:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise InputError(path, "not a regular file (a FIFO, device or folder); refusing to read it")
        if info.st_size > MAX_EAF_BYTES:
            raise InputError(path, f"file of {info.st_size} bytes exceeds the limit of {MAX_EAF_BYTES}")
        try:
            data = fh.read(MAX_EAF_BYTES + 1)
        except OSError as exc:
            raise InputError(path, f"cannot read file ({exc.strerror or exc.__class__.__name__})") from None
    if len(data) > MAX_EAF_BYTES:
        raise InputError(path, f"file exceeds the limit of {MAX_EAF_BYTES} bytes")
    return data


_ANVIL_WRITES = "Anvil writes UTF-8 or ISO-8859-1"


def _load_anvil_xml(path: Path) -> Element:
    """An Anvil specification file, decoded and parsed like the annotation itself."""
    return _safe_xml(path, _decode(path, _read_regular(path), _ANVIL_WRITES))


def _anvil_document(layers: AnvilLayers) -> _Document:
    """The tiers `read_anvil` returns as a _Document: one time slot per element boundary."""
    slots: dict[str, int | None] = {f"t{i}": ms for i, ms in enumerate(layers.times_ms)}
    tiers: dict[str, _Tier] = {}
    tier_of: dict[str, str] = {}
    for layer in layers.tiers:
        tier = tiers[layer.name] = _Tier(layer.name, layer.parent, refs=list(layer.refs))
        for aid, start, end, value in layer.aligned:
            slots[f"{aid}<"], slots[f"{aid}>"] = start, end
            tier.aligned.append((aid, f"{aid}<", f"{aid}>", value))
            tier_of[aid] = layer.name
    return _Document(slots, tiers, tier_of)


def _parse_path(path: Path, cfg: CorpusConfig, values: _Values, anvil: AnvilMapping) -> ParsedSession:
    if not path.stem or path.stem.startswith("."):
        raise InputError(path, "file name gives an empty or hidden session id")
    data = _read_regular(path)
    if path.suffix.lower() == ".anvil":
        with _no_gc():
            layers = read_anvil(path, _safe_xml(path, _decode(path, data, _ANVIL_WRITES)), anvil, _load_anvil_xml)
        cfg = dataclasses.replace(cfg, tiers=layers.tier_names)
        return _FileParser(path, cfg, values, _anvil_document(layers)).session(data)
    with _no_gc():
        doc = _read_document(path, _parse_xml(path, _decode(path, data)))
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
                 raw_dir, len(skipped), ", ".join(skipped[:10]), " ..." if len(skipped) > 10 else "")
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



def write_tables(tables: dict[str, pd.DataFrame], out_dir: str | Path,
                 extra: dict[str, str] | None = None) -> None:
    """Publish the four tables (and `extra` name -> text files) as the folder out_dir, in one
    rename of a temporary folder built beside it (`staged_dir`: out_dir must be new, empty or an
    earlier parse output; a concurrent parse into it is refused)."""
    with staged_dir(out_dir, "parse") as tmp:
        for name in TABLES:
            write_df(tables[name], name, tmp / f"{name}.parquet")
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
        check_output_file(args.report)
    tables, summary = parse_corpus_summary(args.raw_dir, cfg, progress=True,
                                           anvil=load_anvil_mapping(args.config))
    write_tables(tables, args.out, {args.report.name: summary.to_json()} if inside else None)
    if args.report is not None and not inside:
        atomic_write_text(summary.to_json(), args.report)
    log.info("%s -> %s", summary.line(), args.out)
    return 0
