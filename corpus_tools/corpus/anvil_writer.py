"""Write an `EafDocument` as an Anvil annotation file, laid out by an `AnvilMapping`.

The inverse of `corpus_tools.corpus.anvil` for the corpus layers (the layout:
docs/ARCHITECTURE.md, "corpus"); the same document always gives the same bytes.
"""

from __future__ import annotations

from xml.sax.saxutils import escape, quoteattr

from corpus_tools.core.config import TierNames
from corpus_tools.corpus.anvil import ALIGNED_LAYERS, REFERENCE_LAYERS, AnvilMapping
from corpus_tools.corpus.eaf_writer import AlignedAnnotation, EafDocument, RefAnnotation

_INDENT = "  "


class _Out:
    """Tracks being assembled: name -> (type, ref, elements as (position attrs, {attribute: value}))."""

    def __init__(self) -> None:
        self.tracks: dict[str, tuple[str, str | None, dict[int, tuple[dict[str, str], dict[str, str]]]]] = {}

    def track(self, name: str, kind: str, ref: str | None = None) -> dict[int, tuple[dict[str, str], dict[str, str]]]:
        if name in self.tracks:
            if self.tracks[name][:2] != (kind, ref):
                raise ValueError(f"track {name!r} would be written both as {self.tracks[name][0]} and {kind}")
        else:
            self.tracks[name] = (kind, ref, {})
        return self.tracks[name][2]


def _seconds(ms: int) -> str:
    return f"{ms / 1000:.3f}"


def render_anvil(doc: EafDocument, tiers: TierNames, mapping: AnvilMapping) -> bytes:
    """Serialise the corpus layers of `doc` (tiers named by `tiers`) as Anvil XML (UTF-8)."""
    by_name = {t.tier_id: t for t in doc.tiers}
    out = _Out()
    for kind, sp in mapping.roles(ALIGNED_LAYERS + REFERENCE_LAYERS):
        track_name = mapping.track(kind, sp)
        tier = by_name.get(tiers.name(kind, sp))
        if track_name is None or tier is None:
            continue
        attribute = getattr(mapping, kind).attribute
        if kind in ALIGNED_LAYERS:
            els = out.track(track_name, "primary")
            for i, ann in enumerate(tier.annotations):
                if not isinstance(ann, AlignedAnnotation):
                    raise TypeError(f"tier {tier.tier_id}: expected time-aligned annotations")
                span = {"start": _seconds(ann.start_ms), "end": _seconds(ann.end_ms)}
                els.setdefault(i, (span, {}))[1][attribute] = ann.value
            continue
        utt_track = mapping.track("utt", sp)
        for ann in tier.annotations:
            if not isinstance(ann, RefAnnotation):
                raise TypeError(f"tier {tier.tier_id}: expected reference annotations")
            if track_name == utt_track:
                out.track(utt_track, "primary")[ann.parent][1][attribute] = ann.value
            else:
                els = out.track(track_name, "singleton", utt_track)
                els.setdefault(ann.parent, ({"ref": str(ann.parent)}, {}))[1][attribute] = ann.value
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<annotation>", f"{_INDENT}<head>",
             f"{_INDENT * 2}<info key=\"coder\" type=\"String\">{escape(doc.author)}</info>",
             f"{_INDENT * 2}<info key=\"date\" type=\"String\">{escape(doc.date)}</info>",
             f"{_INDENT}</head>", f"{_INDENT}<body>"]
    for name, (kind, ref, els) in out.tracks.items():
        head = f"{_INDENT * 2}<track name={quoteattr(name)} type=\"{kind}\"" + (f" ref={quoteattr(ref)}" if ref else "")
        if not els:
            lines.append(head + " />")
            continue
        lines.append(head + ">")
        for index, key in enumerate(sorted(els)):
            position, attrs = els[key]
            where = "".join(f" {k}=\"{v}\"" for k, v in position.items())
            lines.append(f"{_INDENT * 3}<el index=\"{index}\"{where}>")
            lines += [f"{_INDENT * 4}<attribute name={quoteattr(k)}>{escape(v)}</attribute>" for k, v in attrs.items()]
            lines.append(f"{_INDENT * 3}</el>")
        lines.append(f"{_INDENT * 2}</track>")
    lines += [f"{_INDENT}</body>", "</annotation>"]
    return ("\n".join(lines) + "\n").encode("utf-8")

