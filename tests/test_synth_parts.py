"""The parts of the synthetic corpus generator one by one: the phrase-bank file, realisation, the
ref-tier syntax, and the ELD and HEL turn-takers on small seeded tasks."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from corpus_tools.core.config import Inventory
from corpus_tools.corpus import reftier, synth
from corpus_tools.corpus.synth import bank
from corpus_tools.corpus.synth.eld import EldTurns
from corpus_tools.corpus.synth.generate import play_task
from corpus_tools.corpus.synth.hel import HelTurns
from corpus_tools.corpus.synth.talk import Talk, expand, phrase
from corpus_tools.corpus.synth.task_state import TaskState

REPO = Path(__file__).resolve().parents[1]
INV = Inventory()
#: The paper preset with the chance moves that would change a scripted exchange switched off.
QUIET = replace(synth.PRESETS["paper"], p_hear_repair=0.0, p_eld_repair=0.0, p_mishear=0.0, p_give_up_repair=0.0,
                p_eld_point=0.0, p_eld_ho=0.0, p_landmark=0.0, p_narrative=0.0, p_synonym=0.0,
                p_sublocation=0.0, p_descriptor=0.0, p_repair=0.0, p_self_talk=0.0, p_backchannel=0.0)
SCENE = {"drawer": ["red-cup", "blue-cup"], "shelf": ["green-ball"], "cabinet": ["white-plate"]}


def _state(seed: int, cfg: synth.SynthConfig = QUIET, target: str = "red-cup") -> TaskState:
    scene = {loc: list(objs) for loc, objs in SCENE.items()}
    location = next(loc for loc, objs in scene.items() if target in objs)
    return TaskState(Talk(np.random.default_rng(seed), cfg, INV), INV, scene, target, location)


# ----------------------------------------------------------------------------- the phrase-bank file


def test_bank_file_gives_tuples_of_templates_or_phrases_with_known_acts() -> None:
    book = bank.load_phrase_book()
    for name, items in [*book.banks.items(), *(("ood." + k, v) for k, v in book.ood.items())]:
        assert isinstance(items, tuple) and items, name
        kinds = {isinstance(i, str) for i in items}
        assert len(kinds) == 1, name
        for item in items:
            if not isinstance(item, str):
                template, da = item
                acts = (da,) if isinstance(da, str) else da
                assert isinstance(template, str) and set(acts) <= set(INV.da_tags), (name, item)
    for name, family in book.ood.items():   # a family replaces a bank of the same kind of items
        assert isinstance(family[0], str) == isinstance(book.banks[name][0], str), name


def test_every_bank_is_named_in_the_bank_module_or_extended() -> None:
    book = bank.load_phrase_book()
    text = bank.PHRASES_FILE.read_text(encoding="utf-8")
    for name in book.banks:
        assert getattr(bank, name, None) == book.banks[name] or f"extends: {name}" in text, name
    assert bank.ELD_ACK == bank.SHORT_YES and bank.ELD_READY[:len(bank.SHORT_YES)] == bank.SHORT_YES
    assert bank.ADVERB_AFTER["i"][:len(book.banks["SUBJECT_ADVERBS"])] == book.banks["SUBJECT_ADVERBS"]
    assert bank.OOD_FAMILIES[bank.ELD_OPEN_OBJECT] == book.ood["ELD_OPEN_OBJECT"]


@pytest.mark.parametrize(("body", "reason"), [
    ("banks:\n  A: [yes, 'no']\nlexicons: {}\nood: {}\n", "banks.A"),              # an unquoted yes is a bool
    ("banks:\n  A: [['t', 'instruct', 'x']]\nlexicons: {}\nood: {}\n", "banks.A"),
    ("banks:\n  A: ['t', ['u', 'explain']]\nlexicons: {}\nood: {}\n", "mixes"),
    ("banks:\n  A: {extends: B}\nlexicons: {}\nood: {}\n", "earlier bank"),
    ("banks:\n  A: ['t']\nlexicons: {}\nood:\n  B: ['u']\n", "ood.B"),
    ("banks:\n  A: []\nlexicons: {}\nood: {}\n", "empty"),
    ("banks:\n  A: ['t']\n", "sections"),
])
def test_malformed_bank_file_is_refused_naming_the_bank(tmp_path: Path, body: str, reason: str) -> None:
    path = tmp_path / "phrases.yaml"
    path.write_text(body, encoding="utf-8")
    with pytest.raises(ValueError, match=reason):
        bank.load_phrase_book(path)


# ----------------------------------------------------------------------------- realisation


def test_expand_realises_nested_alternatives_and_optional_parts() -> None:
    out = {expand("[I|] want [a|the [red|blue]] cup [please|] ?", np.random.default_rng(s)) for s in range(300)}
    words = {f"{i}want {np} cup{p}?" for i in ("I ", "") for np in ("a", "the red", "the blue")
             for p in (" please", "")}
    assert out == words


def test_phrase_takes_the_act_the_context_decides() -> None:
    talk = Talk(np.random.default_rng(0), QUIET, INV)
    for answering, expected in ((False, "explain"), (True, "reply-w")):
        text, da = phrase(talk, bank.ELD_DONT_KNOW, answering=answering)
        assert da == expected and "[" not in text and text


def test_noun_phrase_and_ood_family_of_a_bank() -> None:
    talk = Talk(np.random.default_rng(1), QUIET, INV)
    assert talk.np("cup", "red", [], synth.HEL) in {"the red cup", "a red cup"}
    ood = Talk(np.random.default_rng(1), replace(QUIET, style="ood"), INV)
    assert {ood.pick(bank.ELD_OPEN_OBJECT) for _ in range(20)} <= set(bank.OOD_FAMILIES[bank.ELD_OPEN_OBJECT])


# ----------------------------------------------------------------------------- the ref tier


@given(st.dictionaries(st.sampled_from(reftier.REF_KEYS), st.sampled_from(("cup", "red", "drawer", "red-cup"))),
       st.dictionaries(st.sampled_from(reftier.REF_KEYS), st.sampled_from(("ball", "blue", "shelf"))))
def test_ref_value_round_trip(explicit: dict[str, str], inferred: dict[str, str]) -> None:
    value = reftier.format_ref(explicit, inferred)
    if not explicit and not inferred:
        assert value is None
        return
    keys = [k for k in reftier.REF_KEYS if k in explicit or k in inferred]
    assert value is not None and [t.split("=")[0].split("~")[0] for t in value.split()] == keys
    assert reftier.split_ref(value) == {k: (explicit[k], True) if k in explicit else (inferred[k], False)
                                        for k in keys}


@pytest.mark.parametrize(("value", "reason"), [("type", "malformed"), ("type=", "malformed"), ("=cup", "malformed"),
                                                ("type=a=b", "malformed"), ("size=big", "unknown referent key"),
                                                ("type=cup type~mug", "given twice")])
def test_split_ref_refuses_bad_syntax(value: str, reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        reftier.split_ref(value)


# ----------------------------------------------------------------------------- the turn-takers


def _shown(seed: int, colour: str) -> tuple[TaskState, HelTurns, EldTurns]:
    """HEL, taking the goal for the `colour` cup, has the drawer open: its step shows that cup."""
    s = _state(seed)
    s.h.type_hyp, s.h.attr_hyp, s.h.open_loc, s.h.loc_hyp, s.pending = "cup", colour, "drawer", "drawer", "opened"
    hel, eld = HelTurns(s), EldTurns(s)
    hel.step()
    assert s.pending == "showing" and s.h.obj == f"{colour}-cup"
    return s, hel, eld


@pytest.mark.parametrize("seed", range(4))
def test_hel_shows_the_matching_object_and_hands_it_over_when_eld_accepts(seed: int) -> None:
    s, hel, eld = _shown(seed, "red")
    assert all(a.speaker == "HEL" for a in s.acts)
    assert s.acts[-1].ho in (("show", "red-cup"), ("take-out", "red-cup"))
    eld.step()
    assert s.verdict == "yes" and s.pending == "answer" and not s.misunderstanding
    assert next(a for a in s.acts if a.speaker == "ELD").da in ("reply-y", "check")
    hel.step()
    assert s.done and s.success and s.h.obj is None
    assert [a.ho for a in s.acts if a.ho and a.ho[0] == "hand-over"] == [("hand-over", "red-cup")]


@pytest.mark.parametrize("seed", range(4))
def test_eld_rejects_a_wrong_colour_and_hel_puts_it_back(seed: int) -> None:
    s, hel, eld = _shown(seed, "blue")
    eld.step()
    assert s.verdict == "no" and s.misunderstanding and not s.done
    assert any(a.speaker == "ELD" and a.da in ("reply-n", "clarify") for a in s.acts)
    hel.step()
    assert s.h.obj is None and s.h.rejected == ["blue-cup"]
    assert ("put-back", "blue-cup") in [a.ho for a in s.acts]


@pytest.mark.parametrize("seed", range(4))
def test_eld_answers_where_and_hel_hears_the_place(seed: int) -> None:
    s = _state(seed, target="green-ball")
    s.knows, s.belief, s.pending = True, "shelf", "ask_location"
    before = len(s.acts)
    EldTurns(s).step()
    answer = s.acts[before]
    assert answer.speaker == "ELD" and answer.da == "reply-w" and answer.refs == {"location": "shelf"}
    assert s.stated_loc == "shelf" and s.h.loc_hyp == "shelf" and s.pending == "answer"


def test_hel_hears_exactly_or_mishears_one_slot() -> None:
    s = _state(0)
    s.hear({"type": "cup", "color": "red"})
    assert (s.h.type_hyp, s.h.attr_hyp, s.h.misheard) == ("cup", "red", None)
    for seed in range(10):
        s = _state(seed, replace(QUIET, p_mishear=1.0))
        s.hear({"type": "cup", "color": "red"})
        heard = {"type": s.h.type_hyp, "color": s.h.attr_hyp}
        wrong = [k for k, v in heard.items() if v != {"type": "cup", "color": "red"}[k]]
        assert len(wrong) == 1 and s.h.misheard == (wrong[0], heard[wrong[0]])
        assert heard["type"] in INV.types and heard["color"] in INV.attributes


@pytest.mark.parametrize("seed", range(6))
def test_a_played_task_ends_in_a_hand_over_or_a_give_up(seed: int) -> None:
    cfg = synth.PRESETS["paper"]
    talk = Talk(np.random.default_rng(seed), cfg, INV)
    state = play_task(talk, INV, {loc: list(objs) for loc, objs in SCENE.items()}, "red-cup", "drawer")
    hand_overs = [a.ho[1] for a in state.acts if a.ho and a.ho[0] == "hand-over"]
    assert state.done and hand_overs == (["red-cup"] if state.success else [])
    assert state.opening in ("type_only", "location_only", "both", "neither")
    assert any(a.speaker == "ELD" and a.text for a in state.acts) and any(a.speaker == "HEL" for a in state.acts)


# ----------------------------------------------------------------------------- the package


def test_config_imports_without_the_generator() -> None:
    """`corpus_tools.corpus.synth.config` is what a command line needs to know the parameters."""
    code = ("import sys, corpus_tools.corpus.synth.config as c; c.PRESETS['paper'];"
            "print(sorted(m for m in sys.modules if m.startswith('corpus_tools.corpus') or m == 'tqdm'))")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
    assert out.strip() == "['corpus_tools.corpus', 'corpus_tools.corpus.synth', 'corpus_tools.corpus.synth.config']"


def test_package_names_resolve_from_their_modules() -> None:
    for name in synth.__all__:
        value = getattr(synth, name)
        assert any(getattr(module, name, None) is value for key, module in list(sys.modules.items())
                   if key.startswith("corpus_tools.corpus.synth.")), name
    assert set(synth.__all__) <= set(dir(synth))
    with pytest.raises(AttributeError):
        synth.no_such_name  # noqa: B018
