"""Build small ELAN EAF 3.0 documents as strings, for parser tests and benchmarks.

The output follows the corpus convention (docs/ANNOTATION.md) and validates against the
EAF 3.0 schema: every annotation boundary gets its own TIME_SLOT (ids in
creation order, TIME_ORDER sorted by time), reference tiers hang under their
speaker's utterance tier with a Symbolic_Association type. Tests that need a
malformed file build a valid one and then edit the string or call the
low-level `aligned` / `reference` methods with odd arguments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

from corpus_tools.core.config import SPEAKERS, TierNames

_CONSTRAINTS = (
    ("Time_Subdivision", "Time subdivision of parent annotation's time interval, no time gaps allowed "
                         "within this interval"),
    ("Symbolic_Subdivision", "Symbolic subdivision of a parent annotation. Annotations refering to the same "
                             "parent are ordered"),
    ("Symbolic_Association", "1-1 association with a parent annotation"),
    ("Included_In", "Time alignable annotations within the parent annotation's time interval, gaps are "
                    "allowed"),
)
#: tier kind -> linguistic type id; the reference kinds are symbolic associations.
_LTYPES = {"utt": "utterance", "da": "dialogue-act", "ref": "referents", "point": "pointing",
           "ho": "haptic-ostensive", "task": "task"}
_REFERENCE_KINDS = ("da", "ref")


@dataclass
class _Tier:
    ltype: str
    parent: str | None
    annotations: list[str] = field(default_factory=list)


class EafBuilder:
    """Accumulate annotations, then render them with `xml()` or `write(path)`."""

    def __init__(self, tiers: TierNames | None = None, *, time_units: str | None = "milliseconds") -> None:
        self.names = tiers or TierNames()
        self.time_units = time_units
        self._slots: list[tuple[str, int | None]] = []
        self._tiers: dict[str, _Tier] = {}
        self._n_ids = 0
        self.slot_refs: dict[str, tuple[str, str]] = {}  # annotation id -> (TIME_SLOT_REF1, TIME_SLOT_REF2)
        for sp in SPEAKERS:  # required tiers always exist, even when empty
            self.tier("utt", sp)
            self.tier("da", sp)
        self.tier("task")

    # --- tiers -------------------------------------------------------------------------------
    def tier(self, kind: str, speaker: str | None = None) -> str:
        """Create (once) the tier of `kind` for `speaker` and return its name."""
        name = self.names.name(kind, speaker)
        if name not in self._tiers:
            parent = self.names.name("utt", speaker) if kind in _REFERENCE_KINDS else None
            self._tiers[name] = _Tier(_LTYPES[kind], parent)
        return name

    def raw_tier(self, name: str, ltype: str = "utterance", parent: str | None = None) -> str:
        """Add a tier outside the convention (or with a wrong parent)."""
        self._tiers.setdefault(name, _Tier(ltype, parent))
        return name

    def drop_tier(self, name: str) -> None:
        del self._tiers[name]

    # --- low level ---------------------------------------------------------------------------
    def new_id(self) -> str:
        self._n_ids += 1
        return f"a{self._n_ids}"

    def set_slot(self, slot_id: str, ms: int | None) -> None:
        """Change a time slot's value (None: a slot without TIME_VALUE)."""
        self._slots = [(sid, ms if sid == slot_id else v) for sid, v in self._slots]

    def drop_slot(self, slot_id: str) -> None:
        """Remove a time slot, leaving its annotation's reference dangling."""
        self._slots = [(sid, v) for sid, v in self._slots if sid != slot_id]

    def _slot(self, ms: int | None) -> str:
        sid = f"ts{len(self._slots) + 1}"
        self._slots.append((sid, ms))
        return sid

    def aligned(self, tier: str, start_ms: int, end_ms: int, value: str, ann_id: str | None = None) -> str:
        """Append an ALIGNABLE_ANNOTATION to `tier`; returns its id."""
        aid = ann_id or self.new_id()
        ts1, ts2 = self._slot(start_ms), self._slot(end_ms)
        self.slot_refs[aid] = (ts1, ts2)
        self._tiers[tier].annotations.append(
            f'        <ANNOTATION>\n'
            f'            <ALIGNABLE_ANNOTATION ANNOTATION_ID="{aid}" TIME_SLOT_REF1="{ts1}" '
            f'TIME_SLOT_REF2="{ts2}">\n'
            f'                <ANNOTATION_VALUE>{escape(value)}</ANNOTATION_VALUE>\n'
            f'            </ALIGNABLE_ANNOTATION>\n'
            f'        </ANNOTATION>\n')
        return aid

    def reference(self, tier: str, parent_id: str, value: str, ann_id: str | None = None) -> str:
        """Append a REF_ANNOTATION pointing at `parent_id` to `tier`; returns its id."""
        aid = ann_id or self.new_id()
        self._tiers[tier].annotations.append(
            f'        <ANNOTATION>\n'
            f'            <REF_ANNOTATION ANNOTATION_ID="{aid}" ANNOTATION_REF="{parent_id}">\n'
            f'                <ANNOTATION_VALUE>{escape(value)}</ANNOTATION_VALUE>\n'
            f'            </REF_ANNOTATION>\n'
            f'        </ANNOTATION>\n')
        return aid

    # --- convention-level helpers --------------------------------------------------------------
    def utt(self, speaker: str, start_ms: int, end_ms: int, text: str,
            da: str | None = None, ref: str | None = None) -> str:
        """An utterance with an optional DA tag and referent annotation; returns the utterance id."""
        uid = self.aligned(self.tier("utt", speaker), start_ms, end_ms, text)
        if da is not None:
            self.reference(self.tier("da", speaker), uid, da)
        if ref is not None:
            self.reference(self.tier("ref", speaker), uid, ref)
        return uid

    def point(self, speaker: str, start_ms: int, end_ms: int, target: str) -> str:
        return self.aligned(self.tier("point", speaker), start_ms, end_ms, target)

    def ho(self, speaker: str, start_ms: int, end_ms: int, value: str) -> str:
        return self.aligned(self.tier("ho", speaker), start_ms, end_ms, value)

    def task(self, start_ms: int, end_ms: int, value: str) -> str:
        return self.aligned(self.tier("task"), start_ms, end_ms, value)

    # --- rendering ---------------------------------------------------------------------------
    def xml(self) -> str:
        units = f' TIME_UNITS="{self.time_units}"' if self.time_units else ""
        order = sorted(self._slots, key=lambda s: (s[1] is None, s[1] or 0, int(s[0][2:])))
        slots = "".join(
            f'        <TIME_SLOT TIME_SLOT_ID="{sid}"' + (f' TIME_VALUE="{ms}"' if ms is not None else "") + "/>\n"
            for sid, ms in order)
        tiers = []
        for name, t in self._tiers.items():
            parent = f" PARENT_REF={quoteattr(t.parent)}" if t.parent else ""
            body = "".join(t.annotations)
            tiers.append(f"    <TIER LINGUISTIC_TYPE_REF={quoteattr(t.ltype)}{parent} TIER_ID={quoteattr(name)}"
                         + (f">\n{body}    </TIER>\n" if body else "/>\n"))
        ltypes = "".join(
            f'    <LINGUISTIC_TYPE GRAPHIC_REFERENCES="false" LINGUISTIC_TYPE_ID="{lt}" '
            + ('CONSTRAINTS="Symbolic_Association" TIME_ALIGNABLE="false"/>\n' if kind in _REFERENCE_KINDS
               else 'TIME_ALIGNABLE="true"/>\n')
            for kind, lt in _LTYPES.items())
        constraints = "".join(f"    <CONSTRAINT DESCRIPTION={quoteattr(d)} STEREOTYPE=\"{s}\"/>\n"
                              for s, d in _CONSTRAINTS)
        return (
            '<?xml version="1.0" encoding="UTF-8"?>\n'
            '<ANNOTATION_DOCUMENT AUTHOR="" DATE="2024-01-01T00:00:00+00:00" FORMAT="3.0" VERSION="3.0" '
            'xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
            'xsi:noNamespaceSchemaLocation="http://www.mpi.nl/tools/elan/EAFv3.0.xsd">\n'
            f'    <HEADER MEDIA_FILE=""{units}>\n'
            f'        <PROPERTY NAME="lastUsedAnnotationId">{self._n_ids}</PROPERTY>\n'
            '    </HEADER>\n'
            f'    <TIME_ORDER>\n{slots}    </TIME_ORDER>\n'
            + "".join(tiers) + ltypes + constraints
            + '</ANNOTATION_DOCUMENT>\n')

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.xml(), encoding="utf-8")
        return path


def sample_session(builder: EafBuilder | None = None, offset_ms: int = 0) -> EafBuilder:
    """A small but complete Find task: ELD asks, HEL searches a wrong place, repairs, hands over."""
    b = builder or EafBuilder()
    t = offset_ms
    b.task(t + 0, t + 20_000, "find red-cup at drawer")
    b.utt("ELD", t + 500, t + 2_000, "can you bring me the red cup", "instruct", "type=cup color=red")
    b.utt("HEL", t + 2_500, t + 3_500, "where is it", "query-w")
    b.utt("ELD", t + 4_000, t + 5_000, "over there", "instruct", "location=shelf")
    b.point("ELD", t + 4_200, t + 4_800, "shelf")
    b.ho("HEL", t + 6_000, t + 7_000, "open shelf")
    b.utt("ELD", t + 8_000, t + 9_000, "no sorry in the drawer", "clarify", "location=drawer")
    b.ho("HEL", t + 10_000, t + 11_000, "open drawer")
    b.utt("HEL", t + 12_000, t + 13_000, "this one", "query-yn")
    b.ho("HEL", t + 12_100, t + 12_900, "show red-cup")
    b.utt("ELD", t + 13_500, t + 14_000, "yes", "reply-y")
    b.ho("HEL", t + 15_000, t + 16_000, "hand-over red-cup")
    return b
