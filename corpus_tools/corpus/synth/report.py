"""The corpus statistics of a synthetic corpus (`synth_report.json`): what docs/ARCHITECTURE.md
("Calibration of the synthetic corpus") calibrates against, all measured on the ground truth and
the written tiers.
"""

from __future__ import annotations

from collections import Counter
from typing import Any, Sequence

import numpy as np

from corpus_tools.core.config import Inventory, TierNames
from corpus_tools.core.spec import ACTION_ID, ACTION_NAMES
from corpus_tools.corpus.realism import lexical_measures, utterance_frame
from corpus_tools.corpus.synth.layout import session_document
from corpus_tools.corpus.synth.truth import ELD, Session, Task


def _opening_of(task: Task) -> str:
    """Measured opening pattern: the referents of ELD's first utterance that is not a 'ready'."""
    first = next((m for m in task.moves if m.speaker == ELD and m.text and m.da_clean != "ready"), None)
    refs = first.refs if first else {}
    has_type, has_loc = "type" in refs, "location" in refs
    return {(True, False): "type_only", (False, True): "location_only", (True, True): "both",
            (False, False): "neither"}[(has_type, has_loc)]


def phenomena(sessions: Sequence[Session], inventory: Inventory | None = None) -> dict[str, int]:
    """How often each modelled phenomenon occurs (tasks, features of utterances, gestures, actions)."""
    inv = inventory or Inventory()
    c: Counter[str] = Counter()
    labels: dict[str, set[str]] = {}
    for s in sessions:
        for t in s.tasks:
            c["task_misunderstanding"] += t.misunderstanding
            c["task_unsuccessful"] += not t.success
            c["task_wrong_guess"] += t.wrong_guesses > 0
            c["task_eld_knows_location" if t.eld_knows_location else "task_eld_guesses_location"] += 1
            c[f"opening_{_opening_of(t)}"] += 1
            for m in t.moves:
                c.update(m.features)
                if m.point:
                    c[f"{m.speaker}_point_{'object' if inv.split_object(m.point) else 'location'}"] += 1
                if m.ho_action:
                    c[f"{m.speaker}_ho_{m.ho_action}"] += 1
                if m.text is None:
                    c["speechless_move"] += 1
                if m.hel_action is not None:
                    c[f"hel_{ACTION_NAMES[m.hel_action]}"] += 1
                if m.da:
                    c["annotation_noise"] += m.da != m.da_clean
                    c["asr_changed"] += m.text != m.text_clean
                    labels.setdefault((m.text_clean or m.text).lower(), set()).add(m.da_clean)
    c["context_dependent_texts"] = sum(len(v) > 1 for v in labels.values())
    return dict(sorted(c.items()))


def corpus_report(sessions: Sequence[Session], tiers: TierNames | None = None,
                  inventory: Inventory | None = None) -> dict[str, Any]:
    """The statistics docs/ARCHITECTURE.md calibrates the synthetic corpus against (all measured on the output)."""
    tiers = tiers or TierNames()
    tasks = [t for s in sessions for t in s.tasks]
    moves = [m for t in tasks for m in t.moves]
    utts = [m for m in moves if m.da]
    per_task = np.array([len(t.moves) for t in tasks], dtype=float)
    das = Counter(m.da for m in utts)
    openings = Counter(_opening_of(t) for t in tasks)
    n_tasks, n_utts = len(tasks), len(utts)
    tier_counts: Counter[str] = Counter()
    for s in sessions:
        for tier in session_document(s, tiers).tiers:
            tier_counts[tier.tier_id] += len(tier.annotations)
    lacking_type = [t for t in tasks if _opening_of(t) in ("location_only", "neither")]
    asked_type = [t for t in lacking_type if any(m.hel_action == ACTION_ID["ask_object"] for m in t.moves)]
    r = lambda x: round(float(x), 4)  # noqa: E731
    return {
        "corpus": "synthetic",
        "n_sessions": len(sessions),
        "n_tasks": n_tasks,
        "n_moves": len(moves),
        "n_utterances": n_utts,
        "moves_per_task": {"mean": r(per_task.mean()), "p50": r(np.percentile(per_task, 50)),
                           "p90": r(np.percentile(per_task, 90)), "max": int(per_task.max())},
        "misunderstanding_share": r(np.mean([t.misunderstanding for t in tasks])),
        "unsuccessful_share": r(1 - np.mean([t.success for t in tasks])),
        "wrong_guess_share": r(np.mean([t.wrong_guesses > 0 for t in tasks])),
        "eld_knows_location_share": r(np.mean([t.eld_knows_location for t in tasks])),
        "opening_shares": {k: r(openings[k] / n_tasks) for k in ("type_only", "location_only", "both", "neither")},
        "hel_asks_object_when_type_missing": r(len(asked_type) / len(lacking_type)) if lacking_type else None,
        "da_distribution": {k: r(das[k] / n_utts) for k in sorted(das)},
        "da_max_share": r(max(das.values()) / n_utts),
        "annotation_noise_share": r(np.mean([m.da != m.da_clean for m in utts])),
        "tiers": dict(sorted(tier_counts.items())),
        "phenomena": phenomena(sessions, inventory),
        "lexical": {k: ({a: r(x) for a, x in v.items()} if isinstance(v, dict) else r(v) if isinstance(v, float) else v)
                    for k, v in lexical_measures(utterance_frame([m.text for m in utts],
                                                                 [m.da for m in utts])).items()},
    }
