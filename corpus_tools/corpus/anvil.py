"""Read Anvil annotation files (`.anvil`) into the layers `parse` validates.

`read_anvil` resolves every element's time over the five track types and returns the layers in
the shape `parse` builds from EAF, so both formats go through the same checks and give the same
tables; `AnvilMapping` (config section `anvil:`) names each layer's track and attribute, the way
`tiers:` names ELAN tiers. Track types, specification files and what is refused:
docs/ANNOTATION.md, "Anvil files"; design: docs/ARCHITECTURE.md, "Parsing".
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree.ElementTree import Element

from corpus_tools.core.config import SPEAKERS, TierNames, load_yaml, section_from_dict
from corpus_tools.core.errors import InputError

log = logging.getLogger(__name__)

TRACK_TYPES = ("primary", "primarypoint", "singleton", "span", "subdivision")
ALIGNED_LAYERS = ("utt", "point", "ho", "task")
REFERENCE_LAYERS = ("da", "ref")
REQUIRED_LAYERS = ("utt", "da", "task")
#: layers whose track a speaker may lack (only the helper handles objects, only the elder points)
OPTIONAL_LAYERS = ("ref", "point", "ho")
BASIC_VALUE_TYPES = ("String", "Number", "Boolean")
BOOLEANS = ("true", "false")


_FIELD = re.compile(r"\{([^{}]+)\}")


@dataclass(frozen=True)
class LayerTrack:
    """Where one layer lives: the track (`{speaker}` is replaced; None: not read) and the attribute.

    `attribute` is one attribute name, or a template naming several attributes of one element in
    braces, e.g. `"{Action} {Target}"` for an H-O value split over two attributes.
    """

    track: str | None
    attribute: str

    def __post_init__(self) -> None:
        rest = _FIELD.sub("", self.attribute)
        if "{" in rest or "}" in rest:
            raise ValueError(f"attribute template {self.attribute!r} must name each attribute as {{Name}}")

    @property
    def fields(self) -> tuple[str, ...]:
        """The attribute names the value is made of (one for a plain name)."""
        names = tuple(_FIELD.findall(self.attribute))
        return names if names else (self.attribute,)

    def value(self, attrs: dict[str, str]) -> str | None:
        """The element's value of this layer; None where the element has none of the attributes.
        A template with only some of its attributes present is an error (ValueError names them)."""
        names = self.fields
        present = [n for n in names if n in attrs]
        if not present:
            return None
        if len(present) < len(names):
            missing = ", ".join(repr(n) for n in names if n not in attrs)
            raise ValueError(f"attribute {missing} of the template {self.attribute!r} is missing")
        if names == (self.attribute,):
            return attrs[self.attribute]
        return _FIELD.sub(lambda m: attrs[m.group(1)], self.attribute)


@dataclass(frozen=True)
class AnvilMapping:
    """Anvil track and attribute names per layer (config section `anvil:`)."""

    utt: LayerTrack = LayerTrack("{speaker}.speech", "text")
    da: LayerTrack = LayerTrack("{speaker}.speech", "da")
    ref: LayerTrack = LayerTrack("{speaker}.speech", "referent")
    point: LayerTrack = LayerTrack("{speaker}.pointing", "target")
    ho: LayerTrack = LayerTrack("{speaker}.handling", "action")
    task: LayerTrack = LayerTrack("task", "task")
    #: how each role is written in track names, e.g. {"ELD": "Elder", "HEL": "Helper"}
    speaker_labels: dict[str, str] = field(default_factory=lambda: {"ELD": "ELD", "HEL": "HEL"})

    def __post_init__(self) -> None:
        for kind in REQUIRED_LAYERS:
            if getattr(self, kind).track is None:
                raise ValueError(f"the {kind} layer needs a track")
        if set(self.speaker_labels) != set(SPEAKERS):
            raise ValueError(f"speaker_labels must name exactly {', '.join(SPEAKERS)}")
        seen: dict[str, str] = {}
        for kind, sp in self.roles(ALIGNED_LAYERS):
            name = self.track(kind, sp)
            if name is not None and name in seen:
                raise ValueError(f"track {name!r} is used for both {seen[name]} and {kind}/{sp}; "
                                 "each time-aligned layer needs a track of its own")
            if name is not None:
                seen[name] = f"{kind}/{sp}" if sp else kind
        where: dict[tuple[str, str], str] = {}
        for kind, sp in self.roles(ALIGNED_LAYERS + REFERENCE_LAYERS):
            name = self.track(kind, sp)
            for attribute in getattr(self, kind).fields:
                key = (name, attribute)
                if name is not None and key in where:
                    raise ValueError(f"{kind}/{sp} and {where[key]} both read attribute {attribute!r} of track "
                                     f"{name!r}")
                where[key] = f"{kind}/{sp}"

    @staticmethod
    def roles(kinds: tuple[str, ...]) -> list[tuple[str, str | None]]:
        """(layer, speaker) pairs; the task layer has no speaker."""
        out: list[tuple[str, str | None]] = []
        for kind in kinds:
            out += [(kind, None)] if kind == "task" else [(kind, sp) for sp in SPEAKERS]
        return out

    def track(self, kind: str, speaker: str | None) -> str | None:
        pattern = getattr(self, kind).track
        if pattern is None:
            return None
        return pattern.format(speaker=self.speaker_labels[speaker]) if speaker else pattern

    def tier_names(self) -> TierNames:
        """Names `parse` gives the layers of an Anvil file: `track:attribute` (used in messages)."""
        names = {}
        for kind in ALIGNED_LAYERS + REFERENCE_LAYERS:
            layer = getattr(self, kind)
            attribute = layer.attribute.replace("{", "{{").replace("}", "}}")  # TierNames formats {speaker}
            names[kind] = (f"{layer.track}:{attribute}" if layer.track is not None
                           else f"{{speaker}}:no-{kind}-track")
        return TierNames(**names, speaker_labels=dict(self.speaker_labels))


@dataclass
class LayerTier:
    """One layer as parse's tiers: time-aligned (id, start ms, end ms, value) or reference
    (id, parent id, value) annotations; `parent` names the utterance tier of a reference tier."""

    name: str
    parent: str | None = None
    aligned: list[tuple[str, int, int, str]] = field(default_factory=list)
    refs: list[tuple[str, str, str]] = field(default_factory=list)


@dataclass
class AnvilLayers:
    """What `read_anvil` returns: the mapped layers as tiers and every element time (ms)."""

    tier_names: TierNames
    tiers: list[LayerTier]
    times_ms: list[int]


def load_anvil_mapping(path: str | Path | None) -> AnvilMapping:
    """The `anvil:` section of a YAML config (the defaults without a file or section)."""
    section = load_yaml(path).get("anvil") if path is not None else None
    return section_from_dict(AnvilMapping, section, path or "<defaults>", section="anvil")


# --- the specification ------------------------------------------------------------------------------

@dataclass
class TrackSpec:
    """A `track-spec`: its type, referenced track and attribute value types (a type name or a value set)."""

    type: str
    ref: str | None
    attributes: dict[str, str | frozenset[str]]


def _value_sets(path: Path, head: Element | None) -> dict[str, frozenset[str]]:
    out: dict[str, frozenset[str]] = {}
    for vs in head.iter("valueset") if head is not None else ():
        name = vs.get("name")
        if not name:
            raise InputError(path, "a valueset has no name")
        out[name] = frozenset((v.text or "").strip() for v in vs.iter("value-el"))
    return out


def read_spec(path: Path, root: Element) -> dict[str, TrackSpec]:
    """Track specs by full name (`group.track`) from an `<annotation-spec>` element tree."""
    if root.tag != "annotation-spec":
        raise InputError(path, f"root element is <{root.tag}>, not an Anvil <annotation-spec>")
    sets = _value_sets(path, root.find("head"))
    specs: dict[str, TrackSpec] = {}

    def walk(elem: Element, prefix: str) -> None:
        for child in elem:
            name = child.get("name")
            if child.tag == "group":
                walk(child, f"{prefix}{name}.")
            elif child.tag == "track-spec":
                full = f"{prefix}{name}"
                kind = child.get("type")
                if kind not in TRACK_TYPES:
                    raise InputError(path, f"track-spec {full}: unknown type {kind!r}")
                attrs: dict[str, str | frozenset[str]] = {}
                for a in child.iter("attribute"):
                    vtype = a.get("valuetype") or "String"
                    inline = frozenset((v.text or "").strip() for v in a.iter("value-el"))
                    if vtype == "ValueSet" or inline:
                        attrs[a.get("name", "")] = inline
                    elif vtype in BASIC_VALUE_TYPES:
                        attrs[a.get("name", "")] = vtype
                    elif vtype in sets:
                        attrs[a.get("name", "")] = sets[vtype]
                    else:
                        raise InputError(path, f"track-spec {full}, attribute {a.get('name')}: "
                                               f"unknown valuetype {vtype!r}")
                specs[full] = TrackSpec(kind, child.get("ref"), attrs)

    body = root.find("body")
    walk(body if body is not None else root, "")
    return specs


def _check_value(vtype: str | frozenset[str], value: str) -> str | None:
    """Why `value` is not of `vtype`, or None."""
    if isinstance(vtype, frozenset):
        return None if value in vtype else f"value {value!r} is not in the ValueSet {sorted(vtype)}"
    if vtype == "Boolean" and value not in BOOLEANS:
        return f"value {value!r} is not a Boolean (true/false)"
    if vtype == "Number" and _number(value) is None:
        return f"value {value!r} is not a Number"
    return None


# --- the annotation -----------------------------------------------------------------------------------

#: The digit cap both annotation formats share: an EAF TIME_VALUE (milliseconds) and an Anvil time
#: (seconds, as milliseconds) or element index have at most this many digits.
MAX_DIGITS = 15
MAX_MS = 10**MAX_DIGITS - 1
#: a plain decimal number: digits, an optional fraction and exponent; no `_`, `inf` or `nan`
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]{1,3})?")


def _number(text: str | None) -> float | None:
    """A plain, finite decimal number of at most 32 characters, or None."""
    if text is None or len(text.strip()) > 32 or not _DECIMAL.fullmatch(text.strip()):
        return None
    value = float(text)
    return value if math.isfinite(value) else None


def _index(text: str | None) -> int | None:
    """A non-negative integer of at most MAX_DIGITS digits (an element index), or None."""
    ok = text is not None and text.isascii() and text.isdecimal() and len(text) <= MAX_DIGITS
    return int(text) if ok else None


def plain_text(path: Path, elem: Element, where: str) -> str:
    """The stripped text of an element that must hold text only: markup inside a value (mixed
    content such as `is it <b>the</b> red cup`) is refused, never cut at the first tag."""
    if len(elem):
        raise InputError(path, f"{where}: <{elem.tag}> holds markup <{elem[0].tag}>, not plain text")
    return (elem.text or "").strip()


@dataclass
class _El:
    index: int
    attrs: dict[str, str]
    raw: Element
    start: int | None = None  # ms
    end: int | None = None
    parent: int | None = None  # singleton / subdivision: index in the referenced track


@dataclass
class _Track:
    name: str
    type: str
    ref: str | None
    els: dict[int, _El]
    resolved: bool = False


class _Reader:
    def __init__(self, path: Path, tracks: dict[str, _Track]) -> None:
        self.path = path
        self.tracks = tracks

    def fail(self, track: str, index: int | None, reason: str) -> InputError:
        where = f"track {track}, element {index}" if index is not None else f"track {track}"
        return InputError(self.path, f"{where}: {reason}")

    def seconds(self, track: _Track, el: _El, key: str) -> int:
        text = el.raw.get(key)
        value = _number(text)
        if value is None or value < 0 or value * 1000 > MAX_MS:
            raise self.fail(track.name, el.index, f"{key} {text!r} is not a non-negative number of seconds "
                                                  f"of at most {MAX_DIGITS} digits in milliseconds")
        return round(value * 1000)

    def target(self, track: _Track, el: _El, key: str) -> _El:
        """The referenced element whose index is in attribute `key`."""
        text = el.raw.get(key)
        index = _index(text)
        if index is None:
            raise self.fail(track.name, el.index, f"{key} {text!r} is not an element index of track {track.ref}")
        hit = self.tracks[track.ref].els.get(index)
        if hit is None:
            raise self.fail(track.name, el.index, f"{key}={text} points to no element of track {track.ref} "
                                                  "(dangling reference)")
        return hit

    def resolve(self, track: _Track, chain: tuple[str, ...] = ()) -> None:
        """Times of every element of `track` (referenced tracks first)."""
        if track.resolved:
            return
        if track.type != "primary" and track.type != "primarypoint":
            if track.ref is None:
                raise self.fail(track.name, None, f"a {track.type} track needs a ref attribute")
            if track.ref not in self.tracks:
                raise self.fail(track.name, None, f"ref {track.ref!r} names no track of the file")
            if track.ref in chain:
                raise self.fail(track.name, None, f"tracks reference each other in a cycle ({' -> '.join(chain)})")
            self.resolve(self.tracks[track.ref], (*chain, track.name))
        for el in track.els.values():
            if track.type == "primary":
                el.start, el.end = self.seconds(track, el, "start"), self.seconds(track, el, "end")
                if el.end < el.start:
                    raise self.fail(track.name, el.index, "end is before start")
            elif track.type == "primarypoint":
                el.start = el.end = self.seconds(track, el, "time")
            elif track.type == "singleton":
                parent = self.target(track, el, "ref")
                el.start, el.end, el.parent = parent.start, parent.end, parent.index
            elif track.type == "span":
                first, last = self.target(track, el, "start"), self.target(track, el, "end")
                if last.index < first.index or last.end < first.start:
                    raise self.fail(track.name, el.index, f"span end (element {last.index} of {track.ref}) is "
                                                          f"before its start (element {first.index})")
                el.start, el.end = first.start, last.end
            else:  # subdivision
                parent = self.target(track, el, "ref")
                el.parent = parent.index
                el.start, el.end = self.seconds(track, el, "start"), self.seconds(track, el, "end")
                if el.end < el.start:
                    raise self.fail(track.name, el.index, "end is before start")
                if el.start < parent.start or el.end > parent.end:
                    raise self.fail(track.name, el.index, f"lies outside its parent element {parent.index} "
                                                          f"of {track.ref}")
        track.resolved = True


def _read_track(path: Path, elem: Element) -> _Track:
    name = elem.get("name")
    if not name:
        raise InputError(path, "a track has no name")
    kind = elem.get("type")
    if kind not in TRACK_TYPES:
        raise InputError(path, f"track {name}: unknown track type {kind!r} (expected one of {', '.join(TRACK_TYPES)})")
    els: dict[int, _El] = {}
    for position, el in enumerate(elem):
        if el.tag != "el":
            raise InputError(path, f"track {name}: expected <el> elements, found <{el.tag}>")
        text = el.get("index", str(position))
        index = _index(text)
        if index is None:
            raise InputError(path, f"track {name}, element {position}: index {text[:20]!r} is not a non-negative "
                                   f"integer of at most {MAX_DIGITS} digits")
        if index in els:
            raise InputError(path, f"track {name}, element {index}: index used twice")
        attrs: dict[str, str] = {}
        for a in el:
            if a.tag == "comment":  # an annotator's note on the element: not a value of any layer
                continue
            if a.tag != "attribute" or not a.get("name"):
                raise InputError(path, f"track {name}, element {index}: expected <attribute name=...>, "
                                       f"found <{a.tag}>")
            if a.get("name") in attrs:
                raise InputError(path, f"track {name}, element {index}: attribute {a.get('name')!r} given twice")
            attrs[a.get("name")] = plain_text(path, a, f"track {name}, element {index}")
        els[index] = _El(index, attrs, el)
    return _Track(name, kind, elem.get("ref"), els)


def _check_against_spec(path: Path, tracks: dict[str, _Track], specs: dict[str, TrackSpec], spec_path: Path) -> None:
    for track in tracks.values():
        spec = specs.get(track.name)
        if spec is None:
            raise InputError(path, f"track {track.name}: not declared in the specification {spec_path.name}")
        if spec.type != track.type:
            raise InputError(path, f"track {track.name}: type {track.type!r}, but the specification declares "
                                   f"{spec.type!r}")
        for el in track.els.values():
            for name, value in el.attrs.items():
                if name not in spec.attributes:
                    raise InputError(path, f"track {track.name}, element {el.index}: attribute {name!r} is not "
                                           f"declared in the specification")
                reason = _check_value(spec.attributes[name], value)
                if reason:
                    raise InputError(path, f"track {track.name}, element {el.index}: attribute {name!r}: {reason}")


def _spec_path(path: Path, root: Element) -> Path | None:
    """The specification file the head names, if it names one that exists."""
    spec = root.find("head/specification")
    src = spec.get("src") if spec is not None else None
    if not src:
        return None
    candidate = Path(src.removeprefix("file:"))
    candidate = candidate if candidate.is_absolute() else path.parent / candidate
    return candidate if candidate.is_file() else None


def read_anvil(path: Path, root: Element, mapping: AnvilMapping,
               load_xml: Callable[[Path], Element]) -> AnvilLayers:
    """The mapped layers of one Anvil document (`root`, parsed safely by the caller).

    `load_xml` reads and safely parses the specification file, when the head names one that exists.
    """
    if root.tag != "annotation":
        raise InputError(path, f"root element is <{root.tag}>, not an Anvil <annotation>")
    body = root.find("body")
    if body is None:
        raise InputError(path, "no <body> element")
    tracks: dict[str, _Track] = {}
    for elem in body:
        if elem.tag != "track":
            raise InputError(path, f"<body> holds <{elem.tag}>; expected <track> elements")
        track = _read_track(path, elem)
        if track.name in tracks:
            raise InputError(path, f"track {track.name}: appears twice")
        tracks[track.name] = track
    spec_path = _spec_path(path, root)
    if spec_path is not None:
        _check_against_spec(path, tracks, read_spec(spec_path, load_xml(spec_path)), spec_path)
    reader = _Reader(path, tracks)
    for track in tracks.values():
        reader.resolve(track)
    names = mapping.tier_names()
    layers: list[LayerTier] = []
    for kind, sp in mapping.roles(ALIGNED_LAYERS + REFERENCE_LAYERS):
        name = mapping.track(kind, sp)
        if name is None:
            continue
        track = tracks.get(name)
        if track is None and kind in OPTIONAL_LAYERS:
            log.debug("%s: no track %r, so %s has no %s layer (as an absent ELAN tier)", path.name, name, sp, kind)
            continue
        if track is None:
            raise InputError(path, f"missing mapped track {name!r} (layer {kind}{f' of {sp}' if sp else ''})")
        layers.append(_layer(reader, mapping, names, kind, sp, track))
    times = sorted({t for track in tracks.values() for el in track.els.values() for t in (el.start, el.end)})
    return AnvilLayers(names, layers, times)


def _element_id(track: str, index: int) -> str:
    return f"{track}[{index}]"


def _layer(reader: _Reader, mapping: AnvilMapping, names: TierNames, kind: str, sp: str | None,
           track: _Track) -> LayerTier:
    """One layer's annotations from its track (docs/ANNOTATION.md, "Anvil files")."""
    layer = getattr(mapping, kind)
    tier = LayerTier(names.name(kind, sp))

    def value(el: _El) -> str | None:
        try:
            return layer.value(el.attrs)
        except ValueError as exc:
            raise reader.fail(track.name, el.index, str(exc)) from None

    if kind in ALIGNED_LAYERS:
        if track.type == "primarypoint" or (track.type == "singleton"
                                            and reader.tracks[track.ref].type == "primarypoint"):
            raise reader.fail(track.name, None, f"a {track.type} track has no duration; the {kind} layer "
                                                "needs start and end (use a span track over it)")
        with_da = kind == "utt" and mapping.track("da", sp) == track.name
        for el in sorted(track.els.values(), key=lambda e: e.index):
            text = value(el)
            if text is None and with_da and mapping.da.value(el.attrs) is not None:
                text = ""  # a DA on an utterance without text: parse names it
            if text is not None:
                tier.aligned.append((_element_id(track.name, el.index), el.start, el.end, text))
        return tier
    utt_track = mapping.track("utt", sp)
    tier.parent = names.name("utt", sp)
    if track.name == utt_track or (track.type == "singleton" and track.ref == utt_track):
        for el in sorted(track.els.values(), key=lambda e: e.index):
            text = value(el)
            parent = el.index if track.name == utt_track else el.parent
            if text is not None:
                tier.refs.append((_element_id(track.name, el.index), _element_id(utt_track, parent), text))
    else:
        raise reader.fail(track.name, None, f"the {kind} layer must be an attribute of the utterance track "
                                            f"{utt_track!r} or of a singleton track referencing it")
    return tier

