"""Timing: lays the acts of a task out in time as moves.

Speech lasts by word count (`words_per_second`, lognormal jitter), pauses follow a beta
distribution over `pause_s`, pointing and H-O actions overlap the utterance they go with (or stand
alone), ELD may start while HEL is still handling something, and a backchannel falls inside the
other speaker's utterance. All draws come from the session's timing generator.
"""

from __future__ import annotations

import numpy as np

from corpus_tools.corpus.synth.config import SynthConfig
from corpus_tools.corpus.synth.truth import ELD, HEL, Act, Move


def ms(seconds: float) -> int:
    """Seconds as whole milliseconds."""
    return int(round(seconds * 1000))


class Clock:
    """Lays moves out in time: speech from word count, pauses, gestures overlapping speech, long H-O actions."""

    def __init__(self, rng: np.random.Generator, cfg: SynthConfig, t0_ms: int) -> None:
        self.rng, self.cfg = rng, cfg
        self.cursor = t0_ms
        self.last_start = t0_ms - 1000
        self.last_end = {ELD: 0, HEL: 0}
        self.prev_speaker: str | None = None
        self.prev_tail = False

    def uniform(self, lo: float, hi: float) -> float:
        """A uniform draw in [lo, hi)."""
        return lo + (hi - lo) * float(self.rng.random())

    def _overlapping(self, utt_ms: int, dur_range: tuple[float, float]) -> tuple[int, int]:
        """A gesture span (relative to the utterance start) that overlaps the utterance."""
        dur = ms(self.uniform(*dur_range))
        start = ms(self.uniform(-0.3, 0.5 * utt_ms / 1000))
        start = min(start, utt_ms - 50)
        return start, max(start + dur, 100)

    def place(self, act: Act) -> Move:
        """The act as a move after the previous one (the cursor moves to its end)."""
        cfg = self.cfg
        comps: dict[str, tuple[int, int]] = {}
        if act.text:
            words = len(act.text.split())
            dur = max(0.3, words / cfg.words_per_second * float(self.rng.lognormal(0.0, 0.2)))
            comps["utt"] = (0, ms(dur))
        for kind, present, dur_range in (("point", act.point, cfg.point_duration_s),
                                         ("ho", act.ho, cfg.ho_duration_s)):
            if present is None:
                continue
            if "utt" in comps:
                comps[kind] = self._overlapping(comps["utt"][1], dur_range)
            else:
                comps[kind] = (0, ms(self.uniform(*dur_range)))
        shift = -min(s for s, _ in comps.values())
        span = max(e for _, e in comps.values()) + shift
        lo, hi = cfg.pause_s
        begin = self.cursor + ms(lo + (hi - lo) * float(self.rng.beta(1.3, 3.0)))
        if act.speaker != self.prev_speaker and self.prev_tail and self.rng.random() < 0.3:
            begin = self.cursor - ms(self.uniform(0.1, 0.6))   # ELD speaks while HEL is still handling
        if act.overlap:   # a backchannel inside the other speaker's ongoing utterance
            begin = self.last_start + ms(self.uniform(0.3, 0.7) * (self.cursor - self.last_start) / 1000)
        begin = max(begin, self.last_end[act.speaker] + 150, self.last_start + 150)
        spans = {k: (begin + s + shift, begin + e + shift) for k, (s, e) in comps.items()}
        end = begin + span
        self.prev_tail = "utt" not in spans or end > spans["utt"][1]
        self.prev_speaker, self.last_start = act.speaker, begin
        self.last_end[act.speaker] = end
        self.cursor = max(self.cursor, end)
        return Move(speaker=act.speaker, start_ms=begin, end_ms=end, text=act.text, da=act.da, da_clean=act.da,
                    refs=act.refs, intent=act.intent, point=act.point, ho_action=act.ho[0] if act.ho else None,
                    ho_target=act.ho[1] if act.ho else None, utt_span=spans.get("utt"),
                    point_span=spans.get("point"), ho_span=spans.get("ho"), hel_action=act.hel_action,
                    features=act.features)
