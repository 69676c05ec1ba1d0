"""HEL's turns in a simulated Find task: a sensible helper acting on what it heard.

`HelTurns.step` chooses HEL's next move from its hypotheses (`TaskState.h`) and the act ELD last
made: ask again what it did not catch, ask for the object, colour or place, check them, open a
place, look inside and show a candidate, confirm a confusable word after a failed search, say it
is not here, put back a rejected object, hand over an accepted one. ELD's immediate reactions to
a hand-over (thanks) and to a hearing repair (the repeated words) are played here too.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from corpus_tools.corpus.reftier import slots, target_slots
import corpus_tools.corpus.synth.bank as bank
from corpus_tools.corpus.synth.talk import expand, phrase
from corpus_tools.corpus.synth.task_state import TurnTaker, confusability
from corpus_tools.corpus.synth.truth import ELD, HEL, Act

class HelTurns(TurnTaker):
    """HEL's side of one task; `step` plays HEL's next move (and what it sets off)."""

    def step(self) -> None:
        """HEL's next move: repair what it missed, else act on the shown object, the open place, or
        what it still lacks (object, place), checking unverified hypotheses first."""
        h, t = self.h, self.t
        last = self.s.last()
        if (self.s.pending in ("request", "answer") and last is not None and last.speaker == ELD and last.refs
                and t.chance(self.cfg.p_hear_repair * (2.0 if len(last.text.split()) > 8 else 1.0))):
            return self._hear_repair(last)
        if h.obj is not None:
            return self._hand_over() if self.s.verdict == "yes" else self._put_back()
        if h.open_loc is not None:
            return self._look_inside()
        if h.type_hyp is None and (h.loc_hyp is None or t.chance(0.5)):
            return self._ask_object()
        if h.loc_hyp is None:
            if not self.s.dont_know and t.chance(self.cfg.p_hel_ask_location):
                return self._ask_location()
            unsearched = [loc for loc in self.inv.locations if loc not in h.searched] or list(self.inv.locations)
            return self._open(t.uniform(unsearched))
        if not h.verified_loc and (h.loc_hyp in h.searched or t.chance(self.cfg.p_verify_location)):
            return self._verify_location()   # a place searched before is never reopened without asking
        if h.type_hyp and not h.verified_type and t.chance(self.cfg.p_verify_type):
            return self._verify_type()
        if self.s.pending in ("request", "answer") and t.chance(self.cfg.p_hel_ack * 0.5):
            self._acknowledge()
        self._open(h.loc_hyp)

    def _hear_repair(self, last: Act) -> None:
        """Other-initiated repair: HEL asks again ("sorry, where?"), ELD repeats the key words, HEL hears them."""
        t = self.t
        refs = {k: v for k, v in last.refs.items() if k != "object"}
        loc_only = "location" in refs and not {"type", "color"} & set(refs)
        asks, action = (bank.HEL_REPAIR_LOC, "ask_location") if loc_only else (bank.HEL_REPAIR_OBJ, "ask_object")
        self.s.say(HEL, t.pick(asks), "query-w", {}, ["hearing_repair"], action=action)
        feats: list[str] = ["repeat"]
        parts = []
        if not loc_only:
            parts.append(t.np(refs.get("type"), refs.get("color"), feats, ELD, det="the"))
        if "location" in refs:
            parts.append(t.loc(refs["location"], feats))
        act = self.s.say(ELD, t.pick(bank.ELD_REPEAT), "reply-w", refs, feats, x=" ".join(parts))
        self.s.hear(act.refs, exact=True)
        self.s.pending = "answer"

    def _acknowledge(self) -> None:
        feats: list[str] = []
        h = self.h
        template = self.t.pick(bank.HEL_ACK)
        if "{np}" in template and h.type_hyp is None:
            template = "okay"
        refs = slots(h.type_hyp, h.attr_hyp) if "{np}" in template else {}
        self.s.say(HEL, template, "acknowledge", refs, feats, action="acknowledge",
                   np=lambda: self.t.np(h.type_hyp, h.attr_hyp, feats, HEL))

    def _ask_object(self) -> None:
        template, da = phrase(self.t, bank.HEL_ASK_OBJECT)
        self.s.say(HEL, template, da, action="ask_object")
        self.s.pending = "ask_object"

    def _ask_attr(self) -> None:
        feats: list[str] = []
        template = self.t.pick(bank.HEL_ASK_ATTR)
        refs = slots(self.h.type_hyp) if "{type}" in template else {}
        self.s.say(HEL, template, "query-w", refs, feats, action="ask_object", type=self._word(self.h.type_hyp, feats))
        self.s.pending = "ask_attr"

    def _ask_location(self) -> None:
        feats: list[str] = []
        template = self.t.pick(bank.HEL_ASK_LOC_AGAIN if self.h.searched else bank.HEL_ASK_LOC)
        if "{type}" in template and self.h.type_hyp is None:
            template = "where is it?"
        refs = slots(self.h.type_hyp) if "{type}" in template else {}
        self.s.say(HEL, template, "query-w", refs, feats, action="ask_location",
                   type=lambda: self.t.word(self.h.type_hyp, feats))
        self.s.pending = "ask_location"

    def _verify_type(self) -> None:
        feats: list[str] = []
        h = self.h
        template, da = phrase(self.t, bank.HEL_VERIFY_TYPE)
        self.s.say(HEL, template, da, slots(h.type_hyp, h.attr_hyp), feats, action="verify_type",
                   np=lambda: self.t.np(h.type_hyp, h.attr_hyp, feats, HEL, det=self.t.pick(("the", "a"))))
        h.verified_type = True
        self.s.pending = "verify_type"

    def _verify_location(self) -> None:
        """verify_location: point at the place while checking ('in here?')."""
        feats: list[str] = []
        loc = self.h.loc_hyp
        eld = self.s.last(ELD)
        template, da = phrase(self.t, bank.HEL_VERIFY_LOC, answering=eld is not None and eld.point is not None)
        if not any(k in template for k in ("{loc}", "{locn}", "{locw}")):
            feats.append("deixis")
        self.s.say(HEL, template, da, slots(loc=loc), feats, point=loc, action="verify_location",
                   loc=lambda: self.t.loc(loc, feats), locn=lambda: self.t.locn(loc, feats),
                   locw=self._word(loc, feats))
        self.h.verified_loc = True
        self.s.pending = "verify_location"

    def _open(self, loc: str) -> None:
        """search_location: open the believed (or a not yet searched) place, talking or not."""
        t = self.t
        if t.chance(0.45):
            feats: list[str] = []
            last = self.s.last()
            template, da = phrase(t, bank.HEL_OPEN_TALK, answering=last is not None and last.speaker == ELD)
            refs = slots(loc=loc) if "{loc" in template else {}
            self.s.say(HEL, template, da, refs, feats, ho=("open", loc), action="search_location",
                       loc=lambda: t.loc(loc, feats), locn=lambda: t.locn(loc, feats))
        else:
            self.s.silent(HEL, "search_location", ho=("open", loc))
        self.h.open_loc = self.h.loc_hyp = loc
        self.s.pending = "opened"

    def _look_inside(self) -> None:
        h, t = self.h, self.t
        if h.type_hyp is None:
            return self._ask_object()
        cands = self.s.candidates()
        if not cands and h.misheard is not None and self.cfg.p_confirm > 0 and t.chance(self.cfg.p_confirm):
            return self._confirm()
        if not cands:
            return self._not_here()
        if h.attr_hyp is None and len(cands) > 1 and not t.chance(self.cfg.p_hel_guess_colour):
            return self._ask_attr()
        self._show(t.uniform(cands))

    def _show(self, obj: str) -> None:
        """verify_object: take the object out and show it ('this one?'), at most one H-O per utterance."""
        t, h = self.t, self.h
        attr, type_ = self.inv.split_object(obj)  # type: ignore[misc]
        feats: list[str] = []
        named = t.chance(0.3)
        template, da_options = t.pick(bank.HEL_SHOW_NAMED if named else bank.HEL_SHOW_PLAIN)
        template = expand(template, t.rng)
        if isinstance(da_options, str):
            da = da_options
        else:  # the same "this one?" is a check when HEL is confident about the object, a query-yn when not
            da = "check" if h.attr_hyp is not None else "query-yn"
        q_refs: dict[str, str] = {}
        if named:
            has_type = "{np}" in template or "{type}" in template
            has_attr = any(k in template for k in ("{np}", "{attr}", "{one}"))
            q_refs = slots(type_ if has_type else None, attr if has_attr else None)
        fill = dict(np=lambda: t.np(type_, attr, feats, HEL), one=lambda: t.np(None, attr, feats, HEL),
                    type=self._word(type_, feats), attr=attr)
        style = int(t.rng.choice(4, p=[0.45, 0.25, 0.15, 0.15]))
        if style == 0:     # take out silently, then show with the question
            self.s.silent(HEL, "verify_object", ho=("take-out", obj))
            self.s.say(HEL, template, da, q_refs, feats, ho=("show", obj), action="verify_object", **fill)
        elif style == 1:   # ask while taking it out
            self.s.say(HEL, template, da, q_refs, feats, ho=("take-out", obj), action="verify_object", **fill)
        elif style == 2:   # comment while taking it out, then show and ask
            c_feats: list[str] = []
            c_template, c_da = phrase(t, bank.HEL_TAKEOUT_TALK)
            c_refs = slots(type_) if "{a_np}" in c_template else {}
            self.s.say(HEL, c_template, c_da, c_refs, c_feats, ho=("take-out", obj), action="verify_object",
                       a_np=lambda: t.np(type_, None, c_feats, HEL, det="a"))
            self.s.say(HEL, template, da, q_refs, feats, ho=("show", obj), action="verify_object", **fill)
        else:              # take it out and hold it up without a word
            self.s.silent(HEL, "verify_object", ho=("take-out", obj))
            self.s.silent(HEL, "verify_object", ho=("show", obj))
        h.obj = obj
        self.s.verdict = None
        self.s.pending = "showing"

    def _confirm(self) -> None:
        """After a failed search for a misheard value, HEL asks about the value most easily taken for
        the one it heard (drawn by `confusability`, as the mishearing was), instead of giving up on the place."""
        t, h = self.t, self.h
        key, heard = h.misheard  # type: ignore[misc]
        pool = self.inv.types if key == "type" else self.inv.attributes
        others = [v for v in pool if v != heard]
        w = np.array([confusability(heard, v) for v in others])
        alt = others[int(t.rng.choice(len(others), p=w / w.sum()))]
        type_, attr = (alt, None) if key == "type" else (h.type_hyp, alt)
        heard_type, heard_attr = (heard, None) if key == "type" else (h.type_hyp, heard)
        feats: list[str] = ["confirm"]
        template, da = phrase(t, bank.HEL_CONFIRM)
        self.s.say(HEL, template, da, slots(type_, attr), feats, action="verify_type",
                   alt=lambda: t.np(type_, attr, feats, HEL, det="the"),
                   heard=lambda: t.np(heard_type, heard_attr, feats, HEL, det="the"))
        h.misheard = None
        self.s.pending = "confirm"
        self.s.confirming = (key, alt)

    def _not_here(self) -> None:
        t, h = self.t, self.h
        loc = h.open_loc
        feats: list[str] = []
        template, da = phrase(t, bank.HEL_NOT_HERE, answering=self._answering(("query-yn",)))
        refs = slots(h.type_hyp if "{type}" in template else None, loc=loc if "{loc}" in template else None)
        fill = dict(type=self._word(h.type_hyp, feats), loc=lambda: t.loc(loc, feats))
        sought = slots(h.type_hyp, h.attr_hyp, loc)   # "it's not in here": the thing HEL looks for, the place
        after_put_back = bool(self.s.acts) and self.s.acts[-1].ho is not None and self.s.acts[-1].ho[0] == "put-back"
        if t.chance(0.4) and not after_put_back:   # (a close right after a put-back would belong to it)
            self.s.say(HEL, template, da, refs, feats, ho=("close", loc), action="acknowledge", anaphor=sought, **fill)
        else:
            self.s.say(HEL, template, da, refs, feats, action="acknowledge", anaphor=sought, **fill)
            if t.chance(0.7):
                self.s.close(loc)
        h.searched.append(loc)
        h.open_loc = h.loc_hyp = None
        self.s.pending = "not_here"

    def _put_back(self) -> None:
        """put_back after ELD said no; a close right after it belongs to the put-back."""
        t, h = self.t, self.h
        obj = h.obj
        if t.chance(0.4):
            template, da = phrase(t, bank.HEL_PUTBACK)
            self.s.say(HEL, template, da, ho=("put-back", obj), action="put_back")
        else:
            self.s.silent(HEL, "put_back", ho=("put-back", obj))
        h.rejected.append(obj)
        h.obj = None
        if h.type_hyp is not None and not self.s.candidates() and t.chance(0.3):
            self.s.close(h.open_loc)
            h.searched.append(h.open_loc)
            h.open_loc = h.loc_hyp = None
        self.s.pending = "put_back"

    def _hand_over(self) -> None:
        t, h = self.t, self.h
        feats: list[str] = []
        last = self.s.last(ELD)
        template, da = phrase(t, bank.HEL_HANDOVER, answering=last is not None and last.da == "reply-y")
        type_ = self.inv.split_object(h.obj)[1]  # type: ignore[index]
        refs = slots(type_) if "{type}" in template else {}
        self.s.say(HEL, template, da, refs, feats, ho=("hand-over", h.obj), action="hand_over",
                   type=self._word(type_, feats))
        self.s.success = h.obj == self.s.target
        handed = target_slots(h.obj, self.inv)   # "thanks, that's the one"
        h.obj = None
        if t.chance(0.85):
            self.s.say(ELD, t.pick(bank.ELD_THANKS), "acknowledge", anaphor=handed)
            if t.chance(0.4):
                self.s.say(HEL, t.pick(bank.HEL_WELCOME), "acknowledge", action="acknowledge")
        if h.open_loc is not None and t.chance(0.5):
            self.s.close(h.open_loc)
        self.s.done = True

    def _answering(self, kinds: tuple[str, ...]) -> bool:
        """Whether the latest utterance is the other speaker's question (of one of `kinds`)."""
        last = self.s.last()
        return last is not None and last.da in kinds

    def _word(self, canonical: str, feats: list[str]) -> Callable[[], str]:
        """A fill value: the word (or a synonym), drawn only if the template uses it."""
        return lambda: self.t.word(canonical, feats)
