"""The annotation-file layout of a synthetic session (`session_document`): the tiers of the raw
convention (docs/ANNOTATION.md), their linguistic types and the document header.

Per speaker: the utterance tier (recogniser output) with its dialogue-act, referent and clean
transcript children, then pointing and H-O tiers; then the task tier. The same document renders
to ELAN (`eaf_writer`) or Anvil (`anvil_writer`).
"""

from __future__ import annotations

import uuid

import numpy as np

from corpus_tools.core.config import TierNames
from corpus_tools.corpus.eaf_writer import (
    AlignedAnnotation,
    EafDocument,
    LinguisticType,
    RefAnnotation,
    Tier,
)
from corpus_tools.corpus.synth.truth import ELD, HEL, Session

#: Linguistic type of each tier kind (utterances, gestures, actions and tasks are time-aligned;
#: dialogue acts and referents are 1-1 symbolic associations of an utterance).
LINGUISTIC_TYPES: dict[str, LinguisticType] = {
    "utt": LinguisticType("utterance"),
    "da": LinguisticType("dialogue-act", time_alignable=False, constraint="Symbolic_Association"),
    "ref": LinguisticType("referents", time_alignable=False, constraint="Symbolic_Association"),
    "clean": LinguisticType("clean-transcript", time_alignable=False, constraint="Symbolic_Association"),
    "point": LinguisticType("pointing"),
    "ho": LinguisticType("haptic-ostensive"),
    "task": LinguisticType("task"),
}
AUTHOR = "corpus-tools synth (synthetic corpus)"


def clean_tier_name(tiers: TierNames, speaker: str) -> str:
    """The tier of the clean transcript: a child of the utterance tier named `<utt tier>-clean`."""
    return f"{tiers.name('utt', speaker)}-clean"


def session_document(session: Session, tiers: TierNames | None = None) -> EafDocument:
    """The EAF layout of one session: per speaker utt (+ da, ref children), point, ho; then task."""
    tiers = tiers or TierNames()
    out: list[Tier] = []
    for speaker in (ELD, HEL):
        moves = [m for m in session.moves if m.speaker == speaker]
        utts = [m for m in moves if m.text]
        utt_tier = tiers.name("utt", speaker)
        lt = LINGUISTIC_TYPES
        out += [
            Tier(utt_tier, lt["utt"].type_id, tuple(AlignedAnnotation(*m.utt_span, m.text) for m in utts),
                 participant=speaker),
            Tier(tiers.name("da", speaker), lt["da"].type_id,
                 tuple(RefAnnotation(i, m.da) for i, m in enumerate(utts)), parent=utt_tier, participant=speaker),
            Tier(tiers.name("ref", speaker), lt["ref"].type_id,
                 tuple(RefAnnotation(i, m.ref_value) for i, m in enumerate(utts) if m.ref_value),
                 parent=utt_tier, participant=speaker),
            Tier(clean_tier_name(tiers, speaker), lt["clean"].type_id,
                 tuple(RefAnnotation(i, m.text_clean or m.text) for i, m in enumerate(utts)),
                 parent=utt_tier, participant=speaker),
            Tier(tiers.name("point", speaker), lt["point"].type_id,
                 tuple(AlignedAnnotation(*m.point_span, m.point) for m in moves if m.point), participant=speaker),
            Tier(tiers.name("ho", speaker), lt["ho"].type_id,
                 tuple(AlignedAnnotation(*m.ho_span, m.ho_value) for m in moves if m.ho_action),
                 participant=speaker),
        ]
    out.append(Tier(tiers.name("task"), LINGUISTIC_TYPES["task"].type_id,
                    tuple(AlignedAnnotation(t.start_ms, t.end_ms, t.value) for t in session.tasks)))
    urn_rng = np.random.default_rng([session.seed, int(session.session_id.rsplit("_", 1)[-1])])
    urn = "urn:nl-mpi-tools-elan-eaf:" + str(uuid.UUID(bytes=urn_rng.bytes(16), version=4))
    return EafDocument(author=AUTHOR, date=session.date, tiers=tuple(out),
                       linguistic_types=tuple(LINGUISTIC_TYPES.values()), urn=urn)
