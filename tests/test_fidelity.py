"""Fidelity of simulated dialogues against held-out corpus dialogues."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from corpus_tools.cli import main
from corpus_tools.core.config import CorpusConfig, Inventory
from corpus_tools.core.tables import MARKER
from corpus_tools.corpus.parse import parse_corpus, write_tables
from corpus_tools.env.find_task import EnvConfig
from corpus_tools.evaluation.fidelity import (
    coherence,
    da_labels,
    dialogue_stats,
    js_distance,
    simulate,
    words_intent_mismatch,
)
from corpus_tools.core.spec import Intent
from corpus_tools.perception.utterances import Template, UtterancePool
from corpus_tools.policy.policies import RulePolicy
from corpus_tools.simulator.usermodel import RuleUser

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / "data" / "raw" / "fixture"
INV = Inventory()
LABELS = da_labels(INV)


@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("fidelity")
    write_tables(parse_corpus(FIXTURE, CorpusConfig()), tmp / "tables")
    assert main(["fit-simulator", "--tables", str(tmp / "tables"), "--out", str(tmp / "sim"), "--epochs", "5"]) == 0
    return tmp / "tables", tmp / "sim"


def test_fidelity_on_the_fixture_writes_json_and_png(fitted, tmp_path):
    tables, sim = fitted
    out = tmp_path / "fid"
    assert main(["fidelity", "--tables", str(tables), "--simulator", str(sim), "--out", str(out),
                 "--episodes", "60", "--seed", "3"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "dialogues.txt", "fidelity.json", "fidelity.png"]
    assert (out / "dialogues.txt").read_text().count("== simulated user") == 6 and "HEL: " in (
        out / "dialogues.txt").read_text()
    assert (out / "fidelity.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = json.loads((out / "fidelity.json").read_text())
    held = json.loads((sim / "config.json").read_text())["split"]["heldout"]
    assert res["heldout_sessions"] == sorted(held) and res["episodes"] == 60  # one split for both stages
    assert res["corpus"]["n_dialogues"] > 0
    for name in ("bc", "rule"):
        s = res["simulated"][name]
        assert s["n_dialogues"] == 60 and 0.0 <= s["success_rate"] <= 1.0
        for key in ("js_da_unigram", "js_da_bigram", "js_length"):
            assert math.isfinite(s[key]) and 0.0 <= s[key] <= 1.0
        assert sum(s["length_histogram"]) == 60 and len(s["length_histogram"]) == res["max_turns"] + 2
        assert sum(s["da_unigram"].values()) == s["n_acts"]
        assert sum(s["da_bigram"].values()) == s["n_acts"]  # one bigram per act ("<s>" starts a dialogue)
        assert s["coherence"]["physical_needs_object"] == 0 and s["coherence"]["physical_nothing_open"] == 0
    assert set(res["corpus"]["coherence"]) == set(res["coherence_kinds"])
    corpus_words = res["corpus"]["words"]
    assert corpus_words["acts"] > 0 and 0 <= corpus_words["words_intent_mismatch"] <= 1000
    for name in ("bc", "rule"):
        words = res["simulated"][name]["words"]
        assert 0 < words["acts"] <= res["simulated"][name]["n_acts"]
        assert 0 <= words["words_intent_mismatch"] <= 1000 and 0 <= words["fallback"] <= 1000
    # same seed, same numbers
    again = tmp_path / "fid2"
    assert main(["fidelity", "--tables", str(tables), "--simulator", str(sim), "--out", str(again),
                 "--episodes", "60", "--seed", "3"]) == 0
    assert json.loads((again / "fidelity.json").read_text())["simulated"] == res["simulated"]


def test_fidelity_bad_simulator_folder(fitted, tmp_path, capsys):
    tables, _ = fitted
    assert main(["fidelity", "--tables", str(tables), "--simulator", str(tmp_path), "--out",
                 str(tmp_path / "o")]) == 2
    assert "config.json" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_dialogue_stats_and_js_distance():
    n = len(LABELS) - 1  # the "none" code
    instruct, reply_y = LABELS.index("instruct"), LABELS.index("reply-y")
    stats = dialogue_stats([[instruct, n, reply_y], [instruct]], [2, 25], [True, False], LABELS, max_turns=20)
    assert stats["da_unigram"]["instruct"] == 2 and stats["da_unigram"]["none"] == 1
    assert stats["da_bigram"] == {"<s>->instruct": 2, "instruct->none": 1, "none->reply-y": 1}
    assert stats["length_histogram"][2] == 1 and stats["length_histogram"][21] == 1  # 25 > M: overflow bin
    assert stats["length_mean"] == 13.5 and stats["success_rate"] == 0.5
    assert js_distance({"a": 3, "b": 1}, {"a": 6, "b": 2}) == pytest.approx(0.0, abs=1e-12)
    assert js_distance({"a": 1}, {"b": 5}) == pytest.approx(1.0)
    assert 0.0 < js_distance([1, 2, 3], [3, 2, 1]) < 1.0
    with pytest.raises(ValueError):
        js_distance({"a": 0}, {"a": 1})


def test_simulate_records_every_user_act():
    sim = simulate(RuleUser(INV), RulePolicy(), 40, 0, INV, EnvConfig())
    acts, turns, success = sim.dialogues, sim.lengths, sim.successes
    assert len(acts) == len(turns) == 40 and np.mean(success) > 0.8
    assert len(sim.transcripts) == 3 and sim.transcripts[0][0].startswith("ELD: ")
    for a, t, ok in zip(acts, turns, success):
        # the opening act plus one act per turn, except after the successful hand-over
        assert len(a) == t + 1 - int(ok)


def test_words_intent_mismatch_counts_words_that_say_less_than_the_intent():
    """A pool with "the {attribute} one" as its only clarification cannot say a type: a clarification
    that carries a type mismatches unless it points at the object; one without a type is said."""
    pool = UtterancePool([Template("the {attribute} one", "clarify", (False, True, False), frozenset(), 0),
                          Template("Okay.", "acknowledge", (False, False, False), frozenset(), 1)], INV)
    intents = [Intent(da="clarify", type="cup", attribute="red"),  # says no type: mismatch
               Intent(da="clarify", attribute="red"),
               Intent(da="clarify", type="cup", attribute="red", point_target="red-cup"),  # the pointing gives it
               Intent(da="acknowledge")]
    got = words_intent_mismatch(pool, intents, seed=0)
    assert got == {"words_intent_mismatch": 250.0, "fallback": 0.0, "acts": 4}
    assert words_intent_mismatch(pool, [Intent(da="query-w", type="cup")], 0)["fallback"] == 1000.0


def test_coherence_counts_each_kind_per_thousand_acts():
    tags, hos = INV.da_tags, INV.ho_actions
    reply_y, instruct = tags.index("reply-y"), tags.index("instruct")
    none_hel, ack = 9, 8
    hel = np.array([none_hel, ack, 0, 0, 5])
    da = np.array([reply_y, reply_y, reply_y, instruct, -1])
    ho = np.array([-1, -1, hos.index("put-back"), hos.index("take-out"), -1])
    c = coherence(hel, da, ho, np.array([False, False, False, False, True]), INV)
    assert c == {"answer_without_question": 400.0, "opening_answer": 200.0, "physical_needs_object": 200.0,
                 "physical_nothing_open": 200.0}
    assert math.isnan(coherence(hel, da, ho, None, INV)["physical_nothing_open"])
