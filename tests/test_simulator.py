"""Behaviour-cloned user simulator (fit-simulator, BCUser) and synthetic misunderstandings."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
import yaml
from gymnasium.utils.env_checker import check_env

from corpus_tools.cli import main
from corpus_tools.core.config import CorpusConfig, Inventory
from corpus_tools.core.errors import InputError
from corpus_tools.core.spec import ACTION_NAMES
from corpus_tools.core.tables import MARKER
from corpus_tools.corpus import synth
from corpus_tools.corpus.parse import parse_corpus, write_tables
from corpus_tools.corpus.split import session_splits
from corpus_tools.dialogue.belief import HAND_OVER, REF_MATCH, REF_MISMATCH
from corpus_tools.dialogue.features import FeatureLayout, user_heads
from corpus_tools.dialogue.replay import replay_corpus
from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig, FindTaskEnv
from corpus_tools.policy.policies import RandomPolicy, RulePolicy, evaluate_policy, evaluate_together
from corpus_tools.simulator.bc_user import (
    OUTPUT_FILES,
    BCUser,
    SimulatorConfig,
    fit_simulator,
    inventory_hash,
)
from corpus_tools.simulator.misunderstand import (
    REFERENT_VAR,
    STAND_IN,
    TARGET_COLUMNS,
    context_codes,
    synthesize,
)

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / "data" / "raw" / "fixture"
INV = Inventory()
LAYOUT = FeatureLayout(INV)
FAST = SimulatorConfig(epochs=8, patience=3)


@pytest.fixture(scope="module")
def fixture_tables(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fixture") / "tables"
    write_tables(parse_corpus(FIXTURE, CorpusConfig()), out)
    return out


@pytest.fixture(scope="module")
def small_corpus(tmp_path_factory) -> dict[str, pd.DataFrame]:
    """A freshly generated 25-session synthetic corpus (seed 3), parsed."""
    raw = tmp_path_factory.mktemp("synth25") / "raw"
    cfg = dataclasses.replace(synth.PRESETS["paper"], n_sessions=25)
    synth.write_corpus(synth.generate_corpus(cfg, INV, 3), raw)
    return parse_corpus(raw, CorpusConfig())


@pytest.fixture(scope="module")
def small_fit(small_corpus, tmp_path_factory):
    out = tmp_path_factory.mktemp("fit25") / "sim"
    splits = session_splits(small_corpus["moves"]["session_id"], val=0.1, test=0.2, seed=0)
    return out, fit_simulator(small_corpus["moves"], small_corpus["tasks"], out, SimulatorConfig(seed=0),
                              splits=splits)


# --------------------------------------------------------------------------- the stage

def test_fit_simulator_cli_on_fixture(fixture_tables, tmp_path):
    out = tmp_path / "models" / "sim"
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump({"simulator": {"hidden": [16, 16], "patience": 2}}), encoding="utf-8")
    assert main(["fit-simulator", "--tables", str(fixture_tables), "--out", str(out), "--config", str(cfg),
                 "--seed", "1", "--epochs", "6", "--misunderstanding-ratio", "0.5"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted([*OUTPUT_FILES, MARKER])
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temp folder left
    config = json.loads((out / "config.json").read_text())
    assert config["hidden"] == [16, 16] and config["config"]["seed"] == 1 and config["config"]["epochs"] == 6
    assert config["heads"] == {h: list(v) for h, v in user_heads(INV).items()}
    assert config["features"] == list(LAYOUT.names) and config["inventory_hash"] == inventory_hash(INV)
    split = config["split"]
    assert set(split["train"]).isdisjoint(split["heldout"]) and set(split["val"]).isdisjoint(split["heldout"])
    assert len(split["heldout"]) == 1 and len(split["train"]) + len(split["val"]) == 4
    metrics = json.loads((out / "metrics.json").read_text())
    rows = replay_corpus(pd.read_parquet(fixture_tables / "moves.parquet"),
                         pd.read_parquet(fixture_tables / "tasks.parquet"))
    c = metrics["counts"]
    assert c["train_turns"] + c["val_turns"] + c["heldout_turns"] == len(rows)
    assert c["training_rows"] == c["train_turns"] + c["synthetic_misunderstanding_rows"]
    assert metrics["misunderstanding"]["ratio"] == 0.5 and metrics["epochs"] <= 6
    for name in ("model", "majority", "bigram"):
        for head in ("da", "reference", "slots", "point", "ho"):
            assert 0.0 <= metrics["heldout"][name][head]["accuracy"] <= 1.0
            assert metrics["heldout"][name][head]["log_likelihood"] <= 0.0
    user = BCUser.load(out)
    assert user.head_sizes == {"da": 13, "reference": 13 * 8 * 4, "ho": 7}


def test_fit_is_deterministic(fixture_tables, tmp_path):
    moves, tasks = (pd.read_parquet(fixture_tables / f"{n}.parquet") for n in ("moves", "tasks"))
    a = fit_simulator(moves, tasks, tmp_path / "a", FAST)
    b = fit_simulator(moves, tasks, tmp_path / "b", FAST)
    assert (tmp_path / "a" / "model.safetensors").read_bytes() == (tmp_path / "b" / "model.safetensors").read_bytes()
    assert a.metrics["heldout"] == b.metrics["heldout"] and a.metrics["history"] == b.metrics["history"]
    c = fit_simulator(moves, tasks, tmp_path / "a", dataclasses.replace(FAST, seed=5))  # replaces the folder
    assert c.metrics["heldout"] != a.metrics["heldout"]


def test_bad_input_is_one_line_exit_2(tmp_path, fixture_tables, capsys):
    assert main(["fit-simulator", "--tables", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "missing" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert main(["fit-simulator", "--tables", str(fixture_tables), "--out", str(tmp_path / "file")]) == 2
    assert "not a folder" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"simulator": {"hiden": [8]}}), encoding="utf-8")
    assert main(["fit-simulator", "--tables", str(fixture_tables), "--out", str(tmp_path / "o"),
                 "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "hiden" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- learning

def test_model_beats_majority_and_bigram_baselines(small_fit):
    ho = small_fit[1].metrics["heldout"]
    model, majority, bigram = ho["model"], ho["majority"], ho["bigram"]
    assert model["da"]["accuracy"] >= majority["da"]["accuracy"] + 0.3
    assert model["da"]["accuracy"] >= bigram["da"]["accuracy"]
    assert model["log_likelihood"] > majority["log_likelihood"] + 1.0
    assert model["da"]["log_likelihood"] > bigram["da"]["log_likelihood"]
    assert small_fit[1].metrics["counts"]["heldout_sessions"] == 5


def test_numpy_inference_equals_torch(small_fit, small_corpus):
    out, result = small_fit
    user = BCUser.load(out)
    rows = replay_corpus(small_corpus["moves"], small_corpus["tasks"])
    x = np.stack(rows["features"].to_numpy()).astype(np.float32)
    with torch.no_grad():
        z = result.net(torch.from_numpy(x)).numpy()
    s = user._slices
    p = user.probs(x)
    for head in ("da", "ho"):
        np.testing.assert_allclose(p[head], torch.softmax(torch.from_numpy(z[:, s[head]]), 1).numpy(), atol=1e-5)
        np.testing.assert_allclose(p[head].sum(1), 1.0, atol=1e-9)
    reference_logits = torch.from_numpy(z[:, s["reference"]]).reshape(len(x), 13, 32)
    np.testing.assert_allclose(p["reference"], torch.softmax(reference_logits, 2).numpy(), atol=1e-5)
    np.testing.assert_allclose(p["reference"].sum(2), 1.0, atol=1e-9)
    assert p["da"].dtype == np.float64
    # the single environment's batch of one gives the batch's row
    np.testing.assert_allclose(user.probs(x[3:4])["da"], p["da"][3:4], atol=1e-6)


def test_load_asks_to_refit_a_simulator_of_an_older_format(small_fit, tmp_path):
    """A folder of format 1 (slots and pointing independent of the DA) is refused with a line that says what to do."""
    import shutil

    old = tmp_path / "old"
    shutil.copytree(small_fit[0], old)
    cfg = json.loads((old / "config.json").read_text())
    (old / "config.json").write_text(json.dumps({**cfg, "format": 1}))
    with pytest.raises(InputError, match="format 1 .*fit it again"):
        BCUser.load(old)


def test_load_refuses_another_inventory(small_fit):
    other = dataclasses.replace(INV, types=INV.types + ("fork",))
    with pytest.raises(InputError, match="inventory"):
        BCUser.load(small_fit[0], other)
    assert BCUser.load(small_fit[0], INV).inventory == INV


# --------------------------------------------------------------------------- environment

def test_env_runs_with_bc_user(small_fit):
    user = BCUser.load(small_fit[0])
    env = FindTaskEnv(EnvConfig(error_rate=0.25, ssre=0.064, wrong_da=0.151, wrong_point=0.136), user=user)
    check_env(env, skip_render_check=True)
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=1)
    ended = 0
    for _ in range(300):
        legal = np.flatnonzero(info["action_mask"])
        obs, r, term, trunc, info = env.step(int(legal[rng.integers(len(legal))]))
        if term or trunc:
            ended += 1
            obs, info = env.reset()
    assert ended > 5


def test_batched_env_with_bc_user_equals_single(small_fit):
    user = BCUser.load(small_fit[0])
    n, seed = 12, 40
    batched = BatchedFindTaskEnv(n, user=user)
    b_obs, b_info = batched.reset(seed=seed)
    singles = [FindTaskEnv(user=user) for _ in range(n)]
    for i, env in enumerate(singles):
        env.reset(seed=seed + i)
    rng = np.random.default_rng(0)
    for _ in range(25):
        actions = np.argmax(rng.random((n, 9)) * b_info["action_mask"], axis=1)
        b_obs, b_rew, b_term, b_trunc, b_info = batched.step(actions)
        for i, env in enumerate(singles):
            obs, r, term, trunc, info = env.step(int(actions[i]))
            assert info["clean_intent"] == batched.codec.decode(tuple(c[i] for c in b_info["clean"]))
            assert (r, term, trunc) == (b_rew[i], b_term[i], b_trunc[i])
            if term or trunc:
                obs, info = env.reset()
            assert np.array_equal(obs, b_obs[i])


def test_evaluate_together_with_bc_user_equals_separate_evaluations(small_fit):
    """The BC user's samples of a slot do not depend on which other slots share the batch."""
    user = BCUser.load(small_fit[0])
    policies = [RulePolicy(), RandomPolicy()]
    alone = [evaluate_policy(p, BatchedFindTaskEnv(40, user=user, autoreset=False), seed=9) for p in policies]
    assert evaluate_together(policies, BatchedFindTaskEnv(80, user=user, autoreset=False), seed=9) == alone


# --------------------------------------------------------------------------- misunderstandings

@pytest.fixture(scope="module")
def small_rows(small_corpus) -> pd.DataFrame:
    return replay_corpus(small_corpus["moves"], small_corpus["tasks"])


def test_augmentation_adds_the_ratio_of_mismatch_rows(small_rows):
    aug = synthesize(small_rows, LAYOUT, 0.3, np.random.default_rng(0))
    counts = aug.counts
    assert counts["eligible_contexts"] > 20
    assert counts["added"] == len(aug.rows) == round(0.3 * counts["eligible_contexts"])
    assert sum(a["added"] for a in counts["per_act"].values()) == counts["added"]
    eligible = sum(a["matching"] for a in counts["per_act"].values() if a["mismatch_reactions"] > 0)
    assert eligible == counts["eligible_contexts"]
    x = np.stack(aug.rows["features"].to_numpy())
    hel, ref = context_codes(x, LAYOUT)
    assert (ref == REF_MISMATCH).all()
    src_x = np.stack(small_rows["features"].to_numpy())
    src_hel, src_ref = context_codes(src_x, LAYOUT)
    src = aug.rows["source_row"].to_numpy()
    react = aug.rows["reaction_row"].to_numpy()
    # the act a row's source and reaction show: its own, or its stand-in where the corpus has none
    borrowed = {a for a, c in counts["per_act"].items() if "stand_in" in c}
    shown = np.array([STAND_IN[h] if ACTION_NAMES[h] in borrowed else h for h in hel.tolist()])
    assert (src_ref[src] == REF_MATCH).all() and (shown == src_hel[src]).all()
    assert (src_ref[react] == REF_MISMATCH).all() and (src_hel[react] == shown).all()
    assert set(hel.tolist()) <= set(REFERENT_VAR)
    # the corpus's helpers never hand over a rejected object: refused hand-overs come from rejected shows
    assert borrowed == {"hand_over"} and (hel == HAND_OVER).any()
    keep = np.ones(LAYOUT.size, bool)  # everything but HEL's act and the referent block is the source's
    keep[LAYOUT.slices["ref"]] = False
    keep[LAYOUT.slices["hel_last"]] = False
    assert np.array_equal(x[:, keep], src_x[src][:, keep])
    for col in TARGET_COLUMNS:  # the reaction is a real mismatch reaction, copied whole
        assert (aug.rows[col].to_numpy() == small_rows[col].to_numpy()[react]).all()


def test_augmentation_ratio_zero_and_determinism(small_rows):
    assert synthesize(small_rows, LAYOUT, 0.0, np.random.default_rng(0)).rows.empty
    a = synthesize(small_rows, LAYOUT, 0.5, np.random.default_rng(1)).rows
    b = synthesize(small_rows, LAYOUT, 0.5, np.random.default_rng(1)).rows
    assert a.drop(columns="features").equals(b.drop(columns="features"))
    with pytest.raises(ValueError):
        synthesize(small_rows, LAYOUT, -0.1, np.random.default_rng(0))
    big = synthesize(small_rows, LAYOUT, 1.5, np.random.default_rng(0))
    assert len(big.rows) == round(1.5 * big.counts["eligible_contexts"])


def test_fit_reports_the_augmentation(small_fit):
    m = small_fit[1].metrics
    assert m["counts"]["synthetic_misunderstanding_rows"] == m["misunderstanding"]["added"] > 0
    assert m["misunderstanding"]["ratio"] == SimulatorConfig().misunderstanding_ratio


def test_no_eld_answer_opens_a_dialogue() -> None:
    """Before HEL's first action nothing was asked: the head table gives the answer tags no mass in
    the opening contexts (the rest renormalised), and leaves every other context as the user gave it."""
    from corpus_tools.dialogue.features import ANSWER_DAS, HEL_NONE
    from corpus_tools.simulator.usermodel import HeadTable

    class Uniform:
        def probs(self, features):
            return {h: np.full((len(features), n), 1.0 / n) for h, n in (("da", 13), ("ho", 7))} | {
                "reference": np.full((len(features), 13, 32), 1 / 32)}

    table = HeadTable(Uniform(), LAYOUT, np.ones((2, 7), bool))
    da = np.diff(table.cum[0, :, :13], axis=1, prepend=0.0)
    opening = LAYOUT.contexts()[0] == HEL_NONE
    answers = [INV.da_tags.index(t) for t in ANSWER_DAS]
    assert opening.any() and (da[opening][:, answers] == 0).all()
    assert np.allclose(da[opening].sum(1), 1.0) and np.allclose(da[~opening], 1 / 13)
