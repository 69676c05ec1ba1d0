"""End-to-end perception: utterance pool, realisation, and the perceive hook in the environment."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from corpus_tools.core.config import CorpusConfig, Inventory
from corpus_tools.core.spec import CONFIDENCE_EDGES, Intent, IntentCodes
from corpus_tools.corpus.parse import parse_corpus
from corpus_tools.dialogue.features import OBSERVATION_LAYOUT
from corpus_tools.env.find_task import BatchedFindTaskEnv, FindTaskEnv
from corpus_tools.perception.end_to_end import EndToEndPerception
from corpus_tools.perception.utterances import UtterancePool, make_template
from corpus_tools.perception.extractor import Lexicon
from corpus_tools.perception.train_da import DATrainConfig, prepare_table, train_da

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / "data" / "raw" / "fixture"
INV = Inventory()
TINY = DATrainConfig(epochs=2, embedding_size=32, hidden_size=32, num_layers=1, num_heads=2,
                     intermediate_size=64, vocab_size=400, patience=0, batch_size=32)


@pytest.fixture(scope="module")
def tables() -> dict[str, pd.DataFrame]:
    return parse_corpus(FIXTURE, CorpusConfig())


@pytest.fixture(scope="module")
def pool(tables) -> UtterancePool:
    return UtterancePool.from_moves(tables["moves"], INV)


@pytest.fixture(scope="module")
def perception(tables, pool, tmp_path_factory) -> EndToEndPerception:
    """A tiny DA classifier trained on the fixture and the inventory lexicon."""
    tmp = tmp_path_factory.mktemp("e2e")
    data = prepare_table(tables["da_examples"], "fixture da_examples")
    train_da(data, tmp / "da", TINY, source="fixture")
    Lexicon.from_inventory(INV).save(tmp / "extractor" / "lexicon.json")
    return EndToEndPerception(pool, tmp / "da", tmp / "extractor")


def test_templates_replace_gold_slot_words():
    t = make_template("could you get me the blue mug from the cupboard", "instruct",
                      {"type": "cup", "attribute": "blue", "location": "cabinet"}, None, INV, 0)
    assert t.text == "could you get me the {attribute} {type:syn} from the {location:syn}"
    assert t.slots == (True, True, True) and not t.deictic
    plural = make_template("the red balls", "reply-w", {"type": "ball", "attribute": "red", "location": None},
                           None, INV, 1)
    assert plural.text == "the {attribute} {type:pl}"
    deictic = make_template("that one there", "clarify", {"type": "plate", "attribute": "green", "location": None},
                            "green-plate", INV, 2)
    assert deictic.text == "that one there" and deictic.deictic == {"object"}
    # a gold slot neither said nor pointed at: unusable
    assert make_template("that one", "clarify", {"type": "cup", "attribute": None, "location": None},
                         None, INV, 3) is None


def test_pool_from_fixture_moves(pool, tables):
    moves = tables["moves"]
    eld = moves[(moves["speaker"] == "ELD") & moves["text"].notna() & moves["da"].notna()]
    assert len(pool) + pool.n_dropped == len(eld) and len(pool) > 0.9 * len(eld)
    assert all(t.da in INV.da_tags for t in pool.templates)
    for t in pool.templates:
        said = {s for s in ("type", "attribute", "location") if "{" + s in t.text}
        pattern = {s for s, on in zip(("type", "attribute", "location"), t.slots) if on}
        assert said <= pattern  # placeholders only for gold slots


def test_realise_text_substitutes_slot_values(pool):
    rng = np.random.default_rng(0)
    intent = Intent(da="reply-w", type="ball", attribute="blue", object="blue-ball")   # 2+ fixture templates
    texts = {pool.realise_text(intent, rng) for _ in range(30)}
    assert len(texts) > 1
    assert all("ball" in t and "blue" in t for t in texts)
    cup = Intent(da="instruct", type="cup", location="cabinet")
    for _ in range(30):
        text = pool.realise_text(cup, rng)
        assert ("cup" in text or "mug" in text) and ("cabinet" in text or "cupboard" in text)
        assert "{" not in text
    assert pool.realise_text(Intent(), rng) == ""
    a = [pool.realise_text(intent, np.random.default_rng(5)) for _ in range(3)]
    assert len(set(a)) == 1  # seeded


def test_realise_text_backs_off_to_a_slot_subset(pool, tables):
    rng = np.random.default_rng(1)
    intent = Intent(da="reply-y", location="drawer")
    found = pool.candidates(intent)
    assert found and all(pool.templates[i].da == "reply-y" for i in found)
    assert all(not t.slots[0] and not t.slots[1] for t in (pool.templates[i] for i in found))  # nothing invented
    text = pool.realise_text(intent, rng)
    assert text and "{" not in text and not any(loc in text for loc in INV.locations if loc != "drawer")
    # a DA the speaker never used in the corpus: the slot values alone
    moves = tables["moves"]
    no_checks = UtterancePool.from_moves(moves[moves["da"] != "check"], INV)
    assert not any(t.da == "check" for t in no_checks.templates)
    before = no_checks.n_fallbacks
    assert no_checks.realise_text(Intent(da="check", type="cup", location="shelf"), rng) == "cup shelf"
    assert no_checks.n_fallbacks == before + 1


def test_perceive_hook_returns_an_intent(perception):
    rng = np.random.default_rng(0)
    clean = Intent(da="instruct", type="ball", attribute="blue", object="blue-ball")
    seen = perception.perceive(clean, rng)
    assert isinstance(seen, Intent) and seen.da in INV.da_tags
    assert (seen.type, seen.attribute, seen.object) == ("ball", "blue", "blue-ball")  # the lexicon reads them
    assert "ball" in perception.last_text
    n = perception.n_classified
    perception.perceive(clean, np.random.default_rng(0))  # same string: cached
    assert perception.n_classified == n
    silent = perception.perceive(Intent(point_target="drawer"), rng)
    assert silent == Intent(point_target="drawer")


def test_env_with_end_to_end_perception(perception):
    env = FindTaskEnv(perceive=perception)
    obs, info = env.reset(seed=2)
    rng = np.random.default_rng(0)
    wrong = total = 0
    for _ in range(60):
        legal = np.flatnonzero(info["action_mask"])
        obs, r, term, trunc, info = env.step(int(legal[rng.integers(len(legal))]))
        clean, seen = info["clean_intent"], info["perceived_intent"]
        assert isinstance(seen, Intent) and seen.point_target == clean.point_target
        if clean.da is not None:
            total += 1
            wrong += seen.da != clean.da
        if term or trunc:
            obs, info = env.reset()
    assert total > 20 and perception.n_classified > 5


def test_batched_hook(perception):
    env = BatchedFindTaskEnv(8, perceive=perception.perceive_batch)
    obs, info = env.reset(seed=0)
    for _ in range(5):
        obs, r, term, trunc, info = env.step(np.argmax(info["action_mask"], axis=1))
    assert isinstance(info["perceived"], IntentCodes) and len(perception.last_texts) <= 8
    assert np.array_equal(info["perceived"].point, info["clean"].point)


def test_end_to_end_confidence_is_the_classifiers_own(perception):
    """The batched hook hands the env the classifier's calibrated probability of each DA, and the
    observation's confidence bucket is that probability's bucket (not one drawn from the table)."""
    env = BatchedFindTaskEnv(16, perceive=perception.perceive_batch, autoreset=False)
    obs, info = env.reset(seed=4)
    checked = 0
    for _ in range(4):
        texts = perception.last_texts
        probs = perception.classifier.predict_proba([t for t in texts if t]) if any(texts) else None
        heard = info["perceived"].da >= 0
        want = np.full(len(texts), -1)
        if probs is not None:
            want[[i for i, t in enumerate(texts) if t]] = np.searchsorted(CONFIDENCE_EDGES, probs.max(1), side="right")
        rows = np.flatnonzero(heard)
        assert np.array_equal(OBSERVATION_LAYOUT.confidence_bucket(obs)[rows], want[rows])
        checked += len(rows)
        obs, r, term, trunc, info = env.step(np.argmax(info["action_mask"], axis=1))
        if not info["active"].all():
            break
    assert checked > 16
