"""Write ELAN EAF 3.0 files, laid out the way ELAN itself saves them.

An `EafDocument` is a format-neutral description of one annotation file (time-aligned and
reference tiers); `render_eaf` turns it into bytes that ELAN, pympi and the project's own parser
read, and the same document always into the same bytes (conventions: docs/ARCHITECTURE.md, "corpus").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

from corpus_tools.core.tables import atomic_write_bytes

EAF_SCHEMA_URL = "http://www.mpi.nl/tools/elan/EAFv3.0.xsd"
XSI_NS = "http://www.w3.org/2001/XMLSchema-instance"

#: ELAN's four constraint stereotypes, in the order and wording ELAN writes them.
CONSTRAINTS: tuple[tuple[str, str], ...] = (
    ("Time_Subdivision",
     "Time subdivision of parent annotation's time interval, no time gaps allowed within this interval"),
    ("Symbolic_Subdivision",
     "Symbolic subdivision of a parent annotation. Annotations refering to the same parent are ordered"),
    ("Symbolic_Association", "1-1 association with a parent annotation"),
    ("Included_In", "Time alignable annotations within the parent annotation's time interval, gaps are allowed"),
)
_STEREOTYPES = {name for name, _ in CONSTRAINTS}
_INDENT = "    "


@dataclass(frozen=True)
class LinguisticType:
    """An ELAN linguistic type; reference types carry a constraint stereotype."""

    type_id: str
    time_alignable: bool = True
    constraint: str | None = None


@dataclass(frozen=True)
class AlignedAnnotation:
    """A time-aligned annotation (milliseconds)."""

    start_ms: int
    end_ms: int
    value: str


@dataclass(frozen=True)
class RefAnnotation:
    """A reference annotation on the `parent`-th annotation of the parent tier."""

    parent: int
    value: str


@dataclass(frozen=True)
class Tier:
    """One tier; `parent` names the parent tier for reference tiers."""

    tier_id: str
    linguistic_type: str
    annotations: tuple[AlignedAnnotation | RefAnnotation, ...] = ()
    parent: str | None = None
    participant: str | None = None


@dataclass(frozen=True)
class EafDocument:
    """Everything one .eaf file holds. `date` is an xsd:dateTime, e.g. 2015-03-02T10:04:11+01:00."""

    author: str
    date: str
    tiers: tuple[Tier, ...]
    linguistic_types: tuple[LinguisticType, ...]
    urn: str | None = None
    media_url: str | None = None
    media_mime_type: str = "video/mp4"
    locale: tuple[str, str] | None = ("en", "US")
    properties: tuple[tuple[str, str], ...] = field(default=())


def _attrs(pairs: dict[str, str | None]) -> str:
    """Attributes in ELAN's (alphabetical) order; None values are left out."""
    return "".join(f" {k}={quoteattr(v)}" for k, v in sorted(pairs.items()) if v is not None)


def _check(doc: EafDocument) -> None:
    """Refuse documents ELAN would not save: dangling references, empty or reversed spans."""
    types = {lt.type_id: lt for lt in doc.linguistic_types}
    for lt in doc.linguistic_types:
        if lt.constraint is not None and lt.constraint not in _STEREOTYPES:
            raise ValueError(f"linguistic type {lt.type_id}: unknown constraint {lt.constraint}")
    seen: dict[str, Tier] = {}
    for tier in doc.tiers:
        if tier.tier_id in seen:
            raise ValueError(f"duplicate tier id {tier.tier_id}")
        if tier.linguistic_type not in types:
            raise ValueError(f"tier {tier.tier_id}: unknown linguistic type {tier.linguistic_type}")
        is_ref = tier.parent is not None
        if is_ref and tier.parent not in seen:
            raise ValueError(f"tier {tier.tier_id}: parent {tier.parent} must be an earlier tier")
        for ann in tier.annotations:
            if is_ref != isinstance(ann, RefAnnotation):
                raise ValueError(f"tier {tier.tier_id}: mixes reference and aligned annotations")
            if isinstance(ann, AlignedAnnotation) and not 0 <= ann.start_ms < ann.end_ms:
                raise ValueError(f"tier {tier.tier_id}: bad span {ann.start_ms}..{ann.end_ms}")
            if isinstance(ann, RefAnnotation) and not 0 <= ann.parent < len(seen[tier.parent].annotations):
                raise ValueError(f"tier {tier.tier_id}: reference to missing parent annotation {ann.parent}")
        seen[tier.tier_id] = tier


def _time_slots(doc: EafDocument) -> tuple[list[int], dict[tuple[int, int, int], str]]:
    """One slot per annotation boundary, numbered in time order (ties in document order), as ELAN saves."""
    bounds: list[tuple[int, int, tuple[int, int, int]]] = []
    for t_idx, tier in enumerate(doc.tiers):
        for a_idx, ann in enumerate(tier.annotations):
            if isinstance(ann, AlignedAnnotation):
                bounds.append((ann.start_ms, len(bounds), (t_idx, a_idx, 0)))
                bounds.append((ann.end_ms, len(bounds), (t_idx, a_idx, 1)))
    bounds.sort()
    values = [b[0] for b in bounds]
    ids = {key: f"ts{i + 1}" for i, (_, _, key) in enumerate(bounds)}
    return values, ids


def render_eaf(doc: EafDocument) -> bytes:
    """Serialise `doc` as EAF 3.0 XML (UTF-8)."""
    _check(doc)
    slot_values, slot_ids = _time_slots(doc)
    ann_ids: dict[tuple[int, int], str] = {}
    for t_idx, tier in enumerate(doc.tiers):
        for a_idx in range(len(tier.annotations)):
            ann_ids[(t_idx, a_idx)] = f"a{len(ann_ids) + 1}"
    tier_index = {tier.tier_id: i for i, tier in enumerate(doc.tiers)}

    out = ['<?xml version="1.0" encoding="UTF-8"?>']
    out.append("<ANNOTATION_DOCUMENT" + _attrs({
        "AUTHOR": doc.author, "DATE": doc.date, "FORMAT": "3.0", "VERSION": "3.0",
        "xmlns:xsi": XSI_NS, "xsi:noNamespaceSchemaLocation": EAF_SCHEMA_URL}) + ">")
    out.append(f'{_INDENT}<HEADER MEDIA_FILE="" TIME_UNITS="milliseconds">')
    if doc.media_url is not None:
        out.append(f"{_INDENT * 2}<MEDIA_DESCRIPTOR"
                   + _attrs({"MEDIA_URL": doc.media_url, "MIME_TYPE": doc.media_mime_type}) + "/>")
    props = list(doc.properties)
    if doc.urn is not None:
        props.insert(0, ("URN", doc.urn))
    props.append(("lastUsedAnnotationId", str(len(ann_ids))))
    for name, value in props:
        out.append(f"{_INDENT * 2}<PROPERTY NAME={quoteattr(name)}>{escape(value)}</PROPERTY>")
    out.append(f"{_INDENT}</HEADER>")

    out.append(f"{_INDENT}<TIME_ORDER>")
    for i, value in enumerate(slot_values):
        out.append(f'{_INDENT * 2}<TIME_SLOT TIME_SLOT_ID="ts{i + 1}" TIME_VALUE="{value}"/>')
    out.append(f"{_INDENT}</TIME_ORDER>")

    for t_idx, tier in enumerate(doc.tiers):
        head = f"{_INDENT}<TIER" + _attrs({
            "LINGUISTIC_TYPE_REF": tier.linguistic_type, "PARENT_REF": tier.parent,
            "PARTICIPANT": tier.participant, "TIER_ID": tier.tier_id})
        if not tier.annotations:
            out.append(head + "/>")
            continue
        out.append(head + ">")
        for a_idx, ann in enumerate(tier.annotations):
            aid = ann_ids[(t_idx, a_idx)]
            out.append(f"{_INDENT * 2}<ANNOTATION>")
            if isinstance(ann, AlignedAnnotation):
                tag = "ALIGNABLE_ANNOTATION"
                attrs = {"ANNOTATION_ID": aid, "TIME_SLOT_REF1": slot_ids[(t_idx, a_idx, 0)],
                         "TIME_SLOT_REF2": slot_ids[(t_idx, a_idx, 1)]}
            else:
                tag = "REF_ANNOTATION"
                attrs = {"ANNOTATION_ID": aid, "ANNOTATION_REF": ann_ids[(tier_index[tier.parent], ann.parent)]}
            out.append(f"{_INDENT * 3}<{tag}{_attrs(attrs)}>")
            out.append(f"{_INDENT * 4}<ANNOTATION_VALUE>{escape(ann.value)}</ANNOTATION_VALUE>")
            out.append(f"{_INDENT * 3}</{tag}>")
            out.append(f"{_INDENT * 2}</ANNOTATION>")
        out.append(f"{_INDENT}</TIER>")

    for lt in doc.linguistic_types:
        out.append(f"{_INDENT}<LINGUISTIC_TYPE" + _attrs({
            "CONSTRAINTS": lt.constraint, "GRAPHIC_REFERENCES": "false",
            "LINGUISTIC_TYPE_ID": lt.type_id, "TIME_ALIGNABLE": "true" if lt.time_alignable else "false"}) + "/>")
    if doc.locale is not None:
        out.append(f"{_INDENT}<LOCALE" + _attrs({"COUNTRY_CODE": doc.locale[1], "LANGUAGE_CODE": doc.locale[0]})
                   + "/>")
    for stereotype, description in CONSTRAINTS:
        out.append(f"{_INDENT}<CONSTRAINT" + _attrs({"DESCRIPTION": description, "STEREOTYPE": stereotype}) + "/>")
    out.append("</ANNOTATION_DOCUMENT>")
    return ("\n".join(out) + "\n").encode("utf-8")


def write_eaf(doc: EafDocument, path: str | Path) -> None:
    """Render and write atomically (temporary file in the same folder, then rename)."""
    atomic_write_bytes(render_eaf(doc), path)
