"""Reading annotation files safely: the bytes, their text, the XML, and an ELAN document's raw tiers.

`read_regular` reads a regular file of at most MAX_EAF_BYTES (a FIFO or device is refused without
blocking); `decode` decodes strictly with the encoding the bytes declare; `safe_xml` parses XML
that declares no entities and references nothing outside itself (the C parser, or defusedxml when
there is a DOCTYPE); `read_document` makes one pass over an ELAN element tree into time slots and
raw tiers (`RawDocument`), checking ids unique; `anvil_document` gives an Anvil file's layers the
same shape. Every error is an `InputError` naming the file. `parse` validates what these return.
"""

from __future__ import annotations

import codecs
import gc
import os
import re
import stat
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator
from xml.etree.ElementTree import Element, ParseError, fromstring

import defusedxml.ElementTree as defused_et
from defusedxml import (
    DefusedXmlException,
    EntitiesForbidden,
    ExternalReferenceForbidden,
)

from corpus_tools.core.errors import InputError
from corpus_tools.corpus.anvil import MAX_DIGITS, AnvilLayers, plain_text

#: Largest annotation file read (ELAN / Anvil files of hour-long sessions are a few MB).
MAX_EAF_BYTES = 256 * 1024 * 1024
_DECLARATION = re.compile(rb"""^<\?xml[^>]*?encoding\s*=\s*["']([A-Za-z0-9._:-]+)["']""")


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


def decode(path: Path, data: bytes, writes: str = "ELAN writes UTF-8") -> str:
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
def no_gc() -> Iterator[None]:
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


def safe_xml(path: Path, text: str) -> Element:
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


def parse_eaf_xml(path: Path, text: str) -> Element:
    """The root of an ELAN document (`safe_xml`), refused unless it is an ANNOTATION_DOCUMENT."""
    root = safe_xml(path, text)
    if root.tag != "ANNOTATION_DOCUMENT":
        raise InputError(path, f"root element is <{root.tag}>, not an ELAN ANNOTATION_DOCUMENT")
    return root


@dataclass
class RawTier:
    """One TIER element, kept raw until the tier's role is known."""

    name: str
    parent: str | None
    aligned: list[tuple[str, str | None, str | None, str]] = field(default_factory=list)  # id, ts1, ts2, value
    refs: list[tuple[str, str | None, str]] = field(default_factory=list)  # id, parent id, value


@dataclass
class RawDocument:
    """Time slots (ms, or None without a TIME_VALUE), tiers by name, and the tier of each annotation id."""

    slots: dict[str, int | None]
    tiers: dict[str, RawTier]
    tier_of: dict[str, str]  # annotation id -> tier name


def read_document(path: Path, root: Element) -> RawDocument:
    """One pass over the element tree: time slots, tiers and annotation ids (checked unique)."""
    slots: dict[str, int | None] = {}
    tiers: dict[str, RawTier] = {}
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
    return RawDocument(slots, tiers, tier_of)


def _read_slots(path: Path, order: Element, slots: dict[str, int | None]) -> None:
    for ts in order:
        sid = ts.get("TIME_SLOT_ID")
        if sid is None:
            raise InputError(path, "a TIME_SLOT has no TIME_SLOT_ID")
        if sid in slots:
            raise InputError(path, f"time slot {sid!r} defined twice")
        value = ts.get("TIME_VALUE")
        if value is not None and not (value.isascii() and value.isdecimal() and len(value) <= MAX_DIGITS):
            raise InputError(path, f"time slot {sid!r}: TIME_VALUE {value[:20]!r} is not a non-negative "
                                   f"integer of at most {MAX_DIGITS} digits (milliseconds)")
        slots[sid] = None if value is None else int(value)


def _read_tier(path: Path, elem: Element, tier_of: dict[str, str]) -> RawTier:
    name = elem.get("TIER_ID")
    if name is None:
        raise InputError(path, "a TIER has no TIER_ID")
    tier = RawTier(name, elem.get("PARENT_REF"))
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
        value = plain_text(path, a[0], f"tier {name}, annotation {aid}")
        if a.tag == "ALIGNABLE_ANNOTATION":
            aligned.append((aid, a.get("TIME_SLOT_REF1"), a.get("TIME_SLOT_REF2"), value))
        elif a.tag == "REF_ANNOTATION":
            refs.append((aid, a.get("ANNOTATION_REF"), value))
        else:
            raise InputError(path, f"tier {name}, annotation {aid}: unknown annotation element <{a.tag}>")
    return tier


def read_regular(path: Path) -> bytes:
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


ANVIL_WRITES = "Anvil writes UTF-8 or ISO-8859-1"


def load_anvil_xml(path: Path) -> Element:
    """An Anvil specification file, decoded and parsed like the annotation itself."""
    return safe_xml(path, decode(path, read_regular(path), ANVIL_WRITES))


def anvil_document(layers: AnvilLayers) -> RawDocument:
    """The tiers `read_anvil` returns as a RawDocument: one time slot per element boundary."""
    slots: dict[str, int | None] = {f"t{i}": ms for i, ms in enumerate(layers.times_ms)}
    tiers: dict[str, RawTier] = {}
    tier_of: dict[str, str] = {}
    for layer in layers.tiers:
        tier = tiers[layer.name] = RawTier(layer.name, layer.parent, refs=list(layer.refs))
        for aid, start, end, value in layer.aligned:
            slots[f"{aid}<"], slots[f"{aid}>"] = start, end
            tier.aligned.append((aid, f"{aid}<", f"{aid}>", value))
            tier_of[aid] = layer.name
    return RawDocument(slots, tiers, tier_of)
