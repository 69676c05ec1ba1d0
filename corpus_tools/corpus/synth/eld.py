"""ELD's turns in a simulated Find task: she knows the goal, and the place or only a guess.

`EldTurns.opening` is her request (what it names follows `SynthConfig.opening_mix`), `step` her
reaction to the HEL act she faces (`TaskState.pending`): answer a question, confirm or correct a
check, react to an opened place, a shown object or "it's not here" (reject, re-guess, point,
give up), or stay quiet. After each move of hers HEL hears it (`TaskState.hear`); short HEL
replies her move sets off (a backchannel, an answer to her query) are played here too.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from corpus_tools.core.spec import ACTION_NAMES
from corpus_tools.corpus.reftier import slots, target_slots
import corpus_tools.corpus.synth.bank as bank
from corpus_tools.corpus.synth.bank import Phrase
from corpus_tools.corpus.synth.talk import CORRECTION, RETRIEVAL, ROUTINE, phrase
from corpus_tools.corpus.synth.task_state import TurnTaker
from corpus_tools.corpus.synth.truth import ELD, HEL, Act


class EldTurns(TurnTaker):
    """ELD's side of one task: `opening`, then `step` after each HEL move; `give_up` ends the task."""

    def opening(self) -> None:
        """ELD's request (after an optional "okay"): the goal, the place, both or neither, with the
        hedges, reasons, narrative and false start of her idiolect; HEL hears it."""
        t, cfg = self.t, self.cfg
        if t.chance(cfg.p_eld_ready):
            self.s.say(ELD, t.pick(bank.ELD_READY), "ready")
        elif t.chance(0.2):
            self.s.say(HEL, t.pick(bank.HEL_READY), "ready", action="acknowledge")
        w = np.asarray(cfg.opening_mix, dtype=float)
        pattern = ("type_only", "location_only", "both", "neither")[int(t.rng.choice(4, p=w / w.sum()))]
        self.s.opening = pattern
        feats: list[str] = []
        refs: dict[str, str] = {}
        point = None
        if pattern in ("type_only", "both"):
            np_text, refs = self._goal_np(feats)
            if t.chance(cfg.p_landmark):
                np_text += t.landmark(self.s.type, feats)
            template, da = phrase(t, bank.ELD_OPEN_OBJECT)
            text = template.format(np=np_text)
        else:
            template, da = phrase(t, bank.ELD_OPEN_LOC_ONLY if pattern == "location_only" else bank.ELD_OPEN_NEITHER)
            text = template
        if pattern in ("both", "location_only"):
            loc = self.s.location if self.s.knows else self._guess()
            self._tell_location(loc)
            refs["location"] = loc
            if pattern == "both" and t.chance(cfg.p_eld_point * 0.5):
                text, point = text + " " + t.pick(("from over there", "over there", "in there")), loc
                feats.append("deixis")
            elif pattern == "both":
                text = text + " " + t.pick(bank.ELD_LOC_SUFFIX if self.s.knows else bank.ELD_LOC_SUFFIX_GUESS)
            text = text.format(loc=t.loc(loc, feats), locn=t.locn(loc, feats))
        if t.chance(t.style[ELD].polite * 0.5):
            text += " " + t.pick(bank.ELD_POLITE)
        text, effort = self._elaborate(text, feats, refs.get("location"))
        if t.chance(cfg.p_abandon):
            feats.append("abandoned")
            text = f"{t.pick(bank.ELD_ABANDON)}- {t.pick(bank.ELD_ABANDON_LINK)}, {text}"
        act = self.s.say(ELD, "{x}", da, refs, feats, point=point, effort=effort, x=text)
        self.s.hear(act.refs, point)
        self._backchannel(act)

    def _elaborate(self, text: str, feats: list[str], loc: str | None) -> tuple[str, float]:
        """ELD's multi-clause turn: a reason and/or a narrative clause (by her verbosity), and its effort.

        A narrative names `loc` (the place ELD already states) or no place at all.
        """
        t = self.t
        verbose = 2 * self.cfg.p_narrative * t.style[ELD].verbosity
        effort = RETRIEVAL if not self.s.knows else ROUTINE
        if t.chance(verbose):
            feats.append("reason")
            text += t.uniform((", ", " because ", ", you see, ", " since ", ". ")) + t.fill(t.pick(bank.REASONS))
        if t.chance(verbose):
            feats.append("narrative")
            if loc is None:
                clause = t.fill(t.pick(bank.NARRATIVE_NO_LOC))
            else:
                clause = t.fill(t.pick(bank.NARRATIVE)).format(loc=t.loc(loc, feats))
            text += t.uniform((", ", " and ", ", I think ", ". ", ", well, ")) + clause
            effort = RETRIEVAL
        return text, effort

    def step(self) -> None:
        """ELD's reaction to the HEL act she faces (`pending`), after a "pardon?" if she missed its question."""
        handler = {
            "ask_object": self._answer_object, "ask_attr": self._answer_attr,
            "ask_location": self._answer_location, "verify_type": self._answer_verify_type,
            "confirm": self._answer_confirm,
            "verify_location": self._answer_verify_location, "opened": self._react_opened,
            "not_here": self._react_not_here, "showing": self._react_shown,
        }.get(self.s.pending, self._react_quiet)
        last = self.s.last(HEL)
        if (self.s.pending in ("ask_object", "ask_attr", "ask_location", "verify_type", "verify_location")
                and last is not None and last is self.s.last() and self.t.chance(self.cfg.p_eld_repair)):
            self._eld_repair(last)
        handler()

    def _eld_repair(self, question: Act) -> None:
        """ELD did not catch HEL's question ("pardon?", a query-w); HEL says it again, with its gesture."""
        t = self.t
        self.s.say(ELD, t.pick(bank.REPAIR_OPEN), "query-w", {}, ["hearing_repair"])
        text = t.uniform(("{x}", "I said {x}", "{x}", "sorry, {x}")).format(x=question.text)
        self.s.say(HEL, "{x}", question.da, question.refs, ["repeat"], point=question.point,
                   action=ACTION_NAMES[question.hel_action] if question.hel_action is not None else None, x=text)

    def _answer(self, text: str, da: str, refs: dict[str, str], feats: list[str], point: str | None = None,
                effort: float = ROUTINE) -> None:
        act = self.s.say(ELD, "{x}", da, refs, feats, point=point, effort=effort, x=text)
        self.s.hear(act.refs, point)
        self.s.pending = "answer"
        self._backchannel(act)

    def _point_at_goal(self, da: str) -> None:
        """Deixis: 'that one' while pointing at the goal object; or the colour in words while the
        pointing lands on a neighbour of another colour (imprecise pointing: the words win)."""
        self.s.told_type = self.s.told_attr = True
        neighbours = [o for o in self.s.scene[self.s.location]
                      if o != self.s.target and self.inv.split_object(o)[0] != self.s.attr]  # type: ignore[index]
        if neighbours and self.t.chance(self.cfg.p_point_slip):
            feats = ["deixis", "imprecise_point"]
            text = self.t.pick(bank.ELD_NAMED_DEIXIS).format(one=self._one(feats))
            return self._answer(text, da, slots(self.s.type, self.s.attr), feats, point=self.t.uniform(neighbours))
        self._answer(self.t.pick(bank.ELD_DEICTIC_OBJ), da, slots(self.s.type, self.s.attr), ["deixis"],
                     point=self.s.target)

    def _answer_object(self) -> None:
        t = self.t
        if self._visible_goal() and t.chance(self.cfg.p_eld_point):
            return self._point_at_goal("reply-w")
        feats: list[str] = []
        np_text, refs = self._goal_np(feats)
        if t.chance(self.cfg.p_landmark):
            np_text += t.landmark(self.s.type, feats)
        text = t.pick(bank.ELD_GIVE_OBJECT).format(np=np_text)
        if self.h.loc_hyp is None and self.h.open_loc is None and t.chance(0.2):
            loc = self.s.location if self.s.knows else self._guess()
            self._tell_location(loc)
            refs["location"] = loc
            text += " " + t.pick(bank.ELD_LOC_SUFFIX if self.s.knows else bank.ELD_LOC_SUFFIX_GUESS).format(
                loc=t.loc(loc, feats), locn=t.locn(loc, feats))
        self._answer(text, "reply-w", refs, feats)

    def _answer_attr(self) -> None:
        t = self.t
        if self._visible_goal() and t.chance(self.cfg.p_eld_point):
            return self._point_at_goal("reply-w")
        feats: list[str] = []
        text = t.pick(bank.ELD_GIVE_ATTR).format(one=self._one(feats), attr=self.s.attr)
        others = [a for a, ty in (self.inv.split_object(o) for o in self.s.scene[self.s.location])  # type: ignore[misc]
                  if ty == self.s.type and a != self.s.attr]
        if others and t.chance(0.3):   # ruling out the distractor: "the red one, not the blue one"
            feats.append("negated")
            text += f", not the {t.uniform(others)} one"
        self._answer(text, "reply-w", slots(self.s.type, self.s.attr), feats)

    def _answer_location(self) -> None:
        t = self.t
        if not self.s.knows and self.s.stated_loc is None and not self.s.dont_know and t.chance(self.cfg.p_dont_know):
            template, da = phrase(t, bank.ELD_DONT_KNOW, answering=True)
            self.s.say(ELD, self._self_talk(template), da, effort=RETRIEVAL)
            self.s.dont_know = True
            self.s.pending = "answer"
            return
        loc = self.s.location if self.s.knows else self._guess()
        self._tell_location(loc)
        feats: list[str] = []
        if self.s.knows and t.chance(self.cfg.p_eld_ho):
            act = self.s.say(ELD, t.pick(bank.ELD_OPEN_SELF), "explain", slots(loc=loc), ["deixis"], ho=("open", loc))
            self.s.hear(act.refs)
            self.h.open_loc = self.h.loc_hyp = loc
            self.s.pending = "answer"
            return
        if t.chance(self.cfg.p_eld_point):
            self._answer(t.pick(bank.ELD_DEICTIC_LOC), "reply-w", slots(loc=loc), ["deixis"], point=loc)
            if t.chance(0.15):   # making sure HEL follows the gesture
                self.s.say(ELD, t.pick(bank.ELD_ALIGN), "align")
            return
        text = t.pick(bank.ELD_GIVE_LOC if self.s.knows else bank.ELD_GIVE_LOC_GUESS).format(
            loc=t.loc(loc, feats), locn=t.locn(loc, feats))
        effort = ROUTINE
        if t.chance(self.cfg.p_landmark):   # "in the drawer, under the blue plate"
            text += "," + t.landmark(self.s.type, feats)
        if not self.s.knows:
            text, effort = self._self_talk(text), RETRIEVAL
        if t.chance(self.cfg.p_narrative * t.style[ELD].verbosity):
            feats.append("narrative")
            text += t.uniform((", ", " and ", ", I think ", ". ")) + t.fill(t.pick(bank.NARRATIVE)).format(
                loc=t.loc(loc, feats))
            effort = RETRIEVAL
        self._answer(text, "reply-w", slots(loc=loc), feats, point=loc if t.chance(0.15) else None, effort=effort)

    def _self_talk(self, text: str) -> str:
        """A guessing ELD thinks aloud first ("now where did I put it, maybe in the drawer")."""
        if self.t.chance(self.cfg.p_self_talk * 2 * self.t.style[ELD].verbosity):
            return f"{self.t.pick(bank.ELD_SELF_TALK)}, {text}"
        return text

    def _correct(self, x_text: str, refs: dict[str, str], feats: list[str],
                 anaphor: Mapping[str, str] | None = None) -> None:
        """ELD rejects and corrects: 'no, the red one' in one go, or 'no' then a clarification;
        `anaphor` is what HEL offered ("not that one" refers to it)."""
        t = self.t
        if t.chance(0.4):
            self.s.say(ELD, t.pick(bank.ELD_NO), "reply-n", anaphor=anaphor)
            act = self.s.say(ELD, t.pick(bank.ELD_CLARIFY_X), "clarify", refs, feats, effort=CORRECTION, x=x_text)
        else:   # a multifunctional "no, the blue one" answers first: reply-n (docs/ANNOTATION.md)
            act = self.s.say(ELD, t.pick(bank.ELD_NO_CORRECT), "reply-n", refs, feats, effort=CORRECTION,
                             anaphor=anaphor, x=x_text)
        self.s.hear(act.refs)

    def _answer_verify_type(self) -> None:
        t, h = self.t, self.h
        offered = slots(h.type_hyp, h.attr_hyp)   # "a cup?": what "yes, that's it" refers to
        if h.type_hyp == self.s.type and h.attr_hyp in (None, self.s.attr):
            self.s.say(ELD, t.pick(bank.ELD_YES), "reply-y", anaphor=offered)
        else:
            self.s.misunderstanding = True
            feats: list[str] = []
            np_text, refs = self._goal_np(feats, with_attr=h.attr_hyp is not None or t.chance(0.5))
            h.type_hyp = h.attr_hyp = None
            self._correct(np_text, refs, feats, anaphor=offered)
        self.s.pending = "answer"

    def _answer_confirm(self) -> None:
        """ELD answers HEL's confirmation: "yes" when it asked about what she said, else "no, the red
        one"; HEL hears the answer exactly (a confirmation does not chain another mishearing)."""
        t, h = self.t, self.h
        key, alt = self.s.confirming
        said = self.s.type if key == "type" else self.s.attr
        feats: list[str] = []
        x = t.np(self.s.type if key == "type" else None, said if key == "color" else None, feats, ELD, det="the")
        refs = slots(self.s.type, said if key == "color" else None)
        if alt == said:
            act = self.s.say(ELD, t.pick(bank.ELD_CONFIRM_YES), "reply-y", refs, feats, anaphor=refs, x=x)
        else:
            act = self.s.say(ELD, t.pick(bank.ELD_CONFIRM_NO), "reply-n", refs, feats, effort=CORRECTION, x=x)
        if key == "type":
            h.type_hyp = said
        else:
            h.attr_hyp = said
        self.s.hear(act.refs, exact=True)
        self.s.pending = "answer"

    def _answer_verify_location(self) -> None:
        t, h = self.t, self.h
        if self.s.belief is None:
            self.s.belief = self._guess()
        offered = slots(loc=h.loc_hyp)   # the place HEL points at: "yes, in there" / "no, not there"
        if h.loc_hyp == self.s.belief:
            self._tell_location(self.s.belief)
            self.s.say(ELD, t.pick(bank.ELD_YES_LOC), "reply-y", anaphor=offered)
        else:
            self.s.misunderstanding = self.s.misunderstanding or self.s.stated_loc is not None
            self._tell_location(self.s.belief)
            h.loc_hyp = None
            if t.chance(0.3):
                self.s.say(ELD, t.pick(bank.ELD_NO_LOC), "reply-n", anaphor=offered)
            else:
                feats: list[str] = []
                self._correct(t.loc(self.s.belief, feats), slots(loc=self.s.belief), feats, anaphor=offered)
        self.s.pending = "answer"

    def _react_opened(self) -> None:
        t, h = self.t, self.h
        opened = h.open_loc
        if self.s.stated_loc is not None and opened != self.s.stated_loc:
            self._reject_opened(opened)
        elif self.s.stated_loc is None and self.s.knows and opened != self.s.location and t.chance(0.7):
            self._tell(bank.ELD_TELL_LOC, self.s.location)
        elif self._visible_goal() and t.chance(self.cfg.p_eld_point):
            if t.chance(0.2):   # a silent pointing gesture is a move of its own
                self.s.silent(ELD, point=self.s.target)
                self.s.hear({}, self.s.target)
                self.s.told_type = self.s.told_attr = True
                self.s.pending = "answer"
            else:
                self._point_at_goal("clarify" if self.s.told_type else "instruct")   # given vs new information
        elif t.chance(self.cfg.p_eld_query):
            self._eld_query()
        elif self.s.told_type and not self.s.told_attr and t.chance(0.3):
            feats: list[str] = []
            self._answer(t.pick(bank.ELD_CLARIFY_ATTR).format(one=self._one(feats), attr=self.s.attr), "clarify",
                         slots(self.s.type, self.s.attr), feats)
        elif t.chance(self.cfg.p_off_task * 2 * t.style[ELD].verbosity):
            self._off_task()
        else:
            if t.chance(0.25):
                self.s.say(ELD, t.pick(bank.ELD_ACK), "acknowledge")
            self.s.pending = "quiet"

    def _off_task(self) -> None:
        """A short off-task remark while HEL searches (an explain), and HEL's receipt (an acknowledge)."""
        t = self.t
        self.s.say(ELD, t.fill(t.pick(bank.OFF_TASK)), "explain", {}, ["off_task"])
        if t.chance(0.8):
            self.s.say(HEL, t.pick(bank.HEL_OFF_TASK_REPLY), "acknowledge", action="acknowledge")
        self.s.pending = "quiet"

    def _reject_opened(self, opened: str) -> None:
        """HEL opened another place than ELD said: 'no, not there' + the place; HEL closes it again."""
        t, h = self.t, self.h
        self.s.misunderstanding = True
        self.s.say(ELD, t.pick(bank.ELD_NO_LOC), "reply-n", anaphor=slots(loc=opened))
        if t.chance(0.4):   # a negated constraint: "it's in the drawer, not in the cabinet"
            loc, feats = self.s.stated_loc, ["negated"]
            self._tell_location(loc)
            act = self.s.say(ELD, t.pick(bank.ELD_NOT_THERE), "clarify", slots(loc=loc), feats, effort=CORRECTION,
                             loc=lambda: t.loc(loc, feats), wrong=lambda: t.loc(opened, feats))
            self.s.hear(act.refs)
            self.s.pending = "answer"
        else:
            self._tell(bank.ELD_TELL_LOC, self.s.stated_loc, clarify=True)
        self.s.close(opened)
        h.open_loc = None
        if h.loc_hyp == opened:
            h.loc_hyp = None

    def _tell(self, bank: Sequence[Phrase], loc: str, clarify: bool = False, point: str | None = None) -> None:
        t = self.t
        feats: list[str] = ["deixis"] if point else []
        template, da = phrase(t, bank)
        if clarify and da == "explain":   # restating the place after a rejection clarifies it
            da = "clarify"
        self._tell_location(loc)
        act = self.s.say(ELD, template, da, slots(loc=loc), feats, point=point, loc=lambda: t.loc(loc, feats),
                         locn=lambda: t.locn(loc, feats))
        self.s.hear(act.refs, point)
        self.s.pending = "answer"

    def _eld_query(self) -> None:
        """ELD asks while HEL searches; HEL answers without acting."""
        t, h = self.t, self.h
        here = slots(loc=h.open_loc)   # "is it in there?", "do you see it?": the place HEL searches
        if t.chance(0.7):
            self.s.say(ELD, t.pick(bank.ELD_QUERY_YN), "query-yn", anaphor=here)
            found = h.type_hyp is not None and bool(self.s.candidates())
            self.s.say(HEL, t.pick(bank.HEL_YES if found else bank.HEL_NOT_YET), "reply-y" if found else "reply-n",
                       action="acknowledge")
        else:
            self.s.say(ELD, t.pick(bank.ELD_QUERY_W), "query-w", anaphor=here)
            inside = self.s.scene[h.open_loc]
            if not inside:
                self.s.say(HEL, t.pick(("nothing", "it's empty", "nothing at all")), "reply-w", action="acknowledge")
            else:
                attr, type_ = self.inv.split_object(t.uniform(inside))  # type: ignore[misc]
                feats: list[str] = []
                where = t.landmark(type_, feats) if t.chance(self.cfg.p_landmark) else ""
                self.s.say(HEL, t.pick(bank.HEL_DESCRIBE), "reply-w", slots(type_, attr), feats,
                           action="acknowledge", a_np=lambda: t.np(type_, attr, feats, HEL, det="a") + where)
        self.s.pending = "quiet"

    def _react_not_here(self) -> None:
        t = self.t
        loc = self.h.searched[-1]
        if loc == self.s.location:     # it is there: HEL got the object wrong
            self.s.misunderstanding = True
            feats: list[str] = []
            given = self.s.told_type and self.s.told_attr
            np_text, refs = self._goal_np(feats, with_attr=True)
            point = loc if t.chance(self.cfg.p_eld_point) else None
            if point:
                feats.append("deixis")
            template = t.pick(("but it's there, {np}", "it is in there, {np}", "it should be there, {np}",
                               "look again, {np}", "it's there, {np}"))
            da = "clarify" if given else "explain"   # restating the goal clarifies; naming it anew explains
            act = self.s.say(ELD, template, da, {**refs, "location": loc}, feats, point=point, effort=CORRECTION,
                             np=np_text)
            self.s.hear(act.refs, point)
            if self.h.loc_hyp != loc:   # "there" is the place HEL just searched: understood, not annotated
                self.h.loc_hyp, self.h.verified_loc = loc, False
            self.s.pending = "answer"
            return
        if loc not in self.s.excluded:
            self.s.excluded.append(loc)
        if self.s.stated_loc == loc:
            self.s.wrong_guesses += 1
            if t.chance(self.cfg.p_give_up):
                return self.give_up()
        if self.s.knows:
            return self._tell(bank.ELD_TELL_LOC, self.s.location)
        if t.chance(0.2):   # not an answer to a question here, so an explain
            template, da = phrase(t, bank.ELD_DONT_KNOW)
            self.s.say(ELD, self._self_talk(template), da, effort=RETRIEVAL)
            self.s.stated_loc = self.s.belief = None
            self.s.dont_know = True
            self.s.pending = "answer"
            return
        new = self._guess()
        self._tell(bank.ELD_REGUESS, new, point=new if t.chance(self.cfg.p_eld_point * 0.5) else None)

    def _react_shown(self) -> None:
        t, h = self.t, self.h
        shown = target_slots(h.obj, self.inv)   # what "that (one)" / "it" refers to
        if h.obj == self.s.target:
            self.s.verdict = "yes"
            self.s.pending = "answer"
            if not t.chance(0.07):
                self.s.say(ELD, t.pick(bank.ELD_YES), "reply-y", anaphor=shown)
                return
            feats: list[str] = []   # ELD double-checks before accepting
            template = t.pick(bank.ELD_CHECK)
            self.s.say(ELD, template, "check", slots(self.s.type, self.s.attr), feats, anaphor=shown,
                       np=lambda: t.np(self.s.type, self.s.attr, feats, ELD, "the"),
                       one=lambda: t.np(None, self.s.attr, feats, ELD, "the"), attr=self.s.attr)
            self.s.say(HEL, t.pick(bank.HEL_YES), "reply-y", action="acknowledge")
            self.s.say(ELD, t.pick(bank.SHORT_YES), "acknowledge")   # receipt of HEL's answer
            return
        self.s.misunderstanding = True
        self.s.verdict = "no"
        if t.chance(self.cfg.p_give_up_repair):
            return self.give_up()
        shown_type = self.inv.split_object(h.obj)[1]  # type: ignore[index]
        feats = []
        self.s.pending = "answer"
        if self._visible_goal() and t.chance(self.cfg.p_eld_point):
            self.s.say(ELD, t.pick(bank.ELD_NO), "reply-n", anaphor=shown)
            if t.chance(0.3):
                self.s.say(ELD, t.pick(bank.ELD_CLARIFY_OTHER), "clarify", {}, ["deixis"], point=self.s.target)
                self.s.hear({}, self.s.target)
            else:
                self._point_at_goal("clarify")
        elif shown_type != self.s.type:
            np_text, refs = self._goal_np(feats, with_attr=t.chance(0.5))
            h.type_hyp = h.attr_hyp = None
            self._correct(np_text, refs, feats, anaphor=shown)
        elif t.chance(0.2):
            self.s.say(ELD, t.pick(bank.ELD_NO), "reply-n", anaphor=shown)
            h.attr_hyp = None
        else:
            one = self._one(feats)
            if t.chance(0.6):   # a negated constraint: "the blue one, not the red one"
                feats.append("negated")
                one += f", not the {self.inv.split_object(h.obj)[0]} one"  # type: ignore[index]
            self._correct(one, slots(self.s.type, self.s.attr), feats, anaphor=shown)

    def _react_quiet(self) -> None:
        """After an acknowledgement, a put-back or an answer: mostly silence, sometimes more detail."""
        t = self.t
        self.s.pending = "quiet"
        if not self.s.told_type and self.h.type_hyp is None and t.chance(0.3):
            feats: list[str] = []
            np_text, refs = self._goal_np(feats)
            return self._answer(np_text, "clarify", refs, feats)
        if self.s.told_type and not self.s.told_attr and t.chance(0.2):
            feats = []
            return self._answer(t.pick(bank.ELD_CLARIFY_ATTR).format(one=self._one(feats), attr=self.s.attr), "clarify",
                                slots(self.s.type, self.s.attr), feats)
        if t.chance(0.08):
            self.s.say(ELD, t.pick(bank.ELD_ALIGN), "align")
            self.s.say(HEL, t.pick(bank.HEL_YES), "reply-y", action="acknowledge")

    def give_up(self) -> None:
        """ELD gives up ('never mind'); HEL tidies up; the target is not handed over."""
        t, h = self.t, self.h
        template, da = phrase(t, bank.ELD_GIVE_UP)
        self.s.say(ELD, template, da)
        self.s.say(HEL, t.pick(bank.HEL_SORRY), "acknowledge", action="acknowledge")
        if h.obj is not None:
            self.s.silent(HEL, "put_back", ho=("put-back", h.obj))
            h.obj = None
        if h.open_loc is not None and t.chance(0.7):
            self.s.close(h.open_loc)
        self.s.done = True

    def _backchannel(self, act: Act) -> None:
        """HEL's "mhm" during a long ELD turn, overlapping it (an acknowledge)."""
        if act.text and len(act.text.split()) > 10 and self.t.chance(self.cfg.p_backchannel):
            self.s.say(HEL, self.t.pick(bank.HEL_BACKCHANNEL), "acknowledge", action="acknowledge", overlap=True)

    def _guess(self) -> str:
        """A guessing ELD names a place not yet excluded: the true one with p_guess_right."""
        options = [loc for loc in self.inv.locations if loc not in self.s.excluded]
        wrong = [loc for loc in options if loc != self.s.location]
        if not wrong or self.t.chance(self.cfg.p_guess_right):
            return self.s.location
        return self.t.uniform(wrong)

    def _tell_location(self, loc: str) -> None:
        self.s.stated_loc = self.s.belief = loc
        self.s.dont_know = False

    def _visible_goal(self) -> bool:
        return self.h.open_loc == self.s.location and self.s.target in self.s.scene[self.s.location]

    def _goal_np(self, feats: list[str], with_attr: bool | None = None) -> tuple[str, dict[str, str]]:
        """ELD names the goal: type, and the colour with p_attr_with_type (or as asked)."""
        if with_attr is None:
            with_attr = self.t.chance(self.cfg.p_attr_with_type)
        attr = self.s.attr if with_attr else None
        self.s.told_type = True
        self.s.told_attr = self.s.told_attr or with_attr
        return self.t.np(self.s.type, attr, feats, ELD), slots(self.s.type, attr)

    def _one(self, feats: list[str]) -> str:
        self.s.told_attr = True
        return self.t.np(None, self.s.attr, feats, ELD, det="the")
