"""Split (stratified / by session) and nlpaug augmentation of the training split."""

from __future__ import annotations

import os
import random
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from corpus_tools.cli import main
from corpus_tools.core import tables
from corpus_tools.core.config import Inventory, section_from_dict
from corpus_tools.core.errors import InputError
from corpus_tools.corpus.split import (
    read_session_split,
    session_splits,
    sessions_of,
    split_by_protocol,
    split_examples,
    stratified_split,
)
from corpus_tools.perception.augment import (
    KINDS,
    AugmentConfig,
    TextAugmenter,
    asr_normalise,
    augment_examples,
    homophone_groups,
    insert_fillers,
    repeat_words,
    scene_words,
)
from corpus_tools.perception.settings import Noise
from corpus_tools.perception.wordnet_offline import wordnet_available, wordnet_pos_tag

LABELS = ("instruct", "query-w", "reply-y", "reply-n", "explain", "acknowledge")
TEMPLATES = {
    "instruct": "Could you open the {loc} and fetch the {obj}?",
    "query-w": "Where did you put the {obj}?",
    "reply-y": "Yes, that's the {obj}, right there.",
    "reply-n": "No, I don't think it's in the {loc}.",
    "explain": "I need the {obj} from the kitchen {loc}.",
    "acknowledge": "Okay, I know.",
}
OBJECTS = ("red cup", "blue ball", "green bottle", "white plate", "yellow spoon")
LOCATIONS = ("drawer", "shelf", "cabinet")


def make_examples(n_sessions: int = 12, per_session: int = 30, seed: int = 0) -> pd.DataFrame:
    """An unsplit da_examples table; label shares differ (instruct most frequent)."""
    rng = np.random.default_rng(seed)
    weights = np.array([6, 4, 3, 3, 2, 2], dtype=float)
    rows = []
    for s in range(n_sessions):
        for t in range(per_session):
            label = LABELS[rng.choice(len(LABELS), p=weights / weights.sum())]
            text = TEMPLATES[label].format(obj=OBJECTS[rng.integers(5)], loc=LOCATIONS[rng.integers(3)])
            rows.append({"text": text, "label": label, "session_id": f"s{s:02d}", "task_id": t // 10,
                         "speaker": "ELD" if t % 2 else "HEL", "split": None, "augmented": False,
                         "source_row": None})
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def split_df() -> pd.DataFrame:
    return split_examples(make_examples(), seed=0)


# ---------------------------------------------------------------- split

def test_stratified_split_fractions_and_label_shares() -> None:
    df = make_examples()
    splits = stratified_split(df["label"], 0.1, 0.1, seed=3)
    counts = Counter(splits)
    assert abs(counts["train"] / len(df) - 0.8) < 0.02
    assert abs(counts["val"] / len(df) - 0.1) < 0.02 and abs(counts["test"] / len(df) - 0.1) < 0.02
    overall = df["label"].value_counts(normalize=True)
    for name in ("train", "val", "test"):
        share = df.loc[splits == name, "label"].value_counts(normalize=True)
        assert (share.reindex(overall.index, fill_value=0) - overall).abs().max() < 0.05, name


def test_split_is_seeded() -> None:
    labels = make_examples()["label"]
    assert (stratified_split(labels, seed=1) == stratified_split(labels, seed=1)).all()
    assert (stratified_split(labels, seed=1) != stratified_split(labels, seed=2)).any()


def test_rare_labels_do_not_break_stratification() -> None:
    labels = ["a"] * 50 + ["b"] * 48 + ["c"] * 2  # "c" too rare for its own stratum
    splits = stratified_split(labels, seed=0)
    assert set(splits) == {"train", "val", "test"}


def test_split_cli_round_trip(tmp_path) -> None:
    tables.write_df(make_examples(), "da_examples", tmp_path / "da_examples.parquet")
    assert main(["split", "--data", str(tmp_path / "da_examples.parquet"), "--out", str(tmp_path / "out"),
                 "--protocol", "session", "--seed", "4"]) == 0
    out = tables.read_df(tmp_path / "out" / "split.parquet", "da_examples")
    assert set(out["split"]) == {"train", "val", "test"} and len(out) == 360
    sessions = read_session_split(tmp_path / "out" / "session_split.parquet")
    assert out.groupby("session_id")["split"].nunique().max() == 1
    assert dict(zip(sessions.session_id, sessions.split)) == dict(zip(out.session_id, out.split))


def test_split_cli_rejects_augmented_and_tiny_tables(tmp_path) -> None:
    aug = make_examples(n_sessions=1)
    aug.loc[0, "augmented"] = True
    tables.write_df(aug, "da_examples", tmp_path / "aug.parquet")
    tables.write_df(make_examples(n_sessions=1, per_session=2), "da_examples", tmp_path / "tiny.parquet")
    for name in ("aug", "tiny"):
        assert main(["split", "--data", str(tmp_path / f"{name}.parquet"), "--out", str(tmp_path / name)]) == 2
        assert not (tmp_path / name).exists()


# ---------------------------------------------------------------- augmentation

def only(kind: str, p: float, **extra: object) -> AugmentConfig:
    """A config in which only `kind` is active, with probability p."""
    off = {k: Noise(0.0, 0.3) for k in KINDS[:-1]}
    off["asr"] = 0.0
    if kind == "asr":
        off["asr"] = p
    else:
        off[kind] = Noise(p, 0.3)
    return AugmentConfig(**off, **extra)


def available_kinds() -> list[str]:
    return [k for k in KINDS if k != "synonym" or wordnet_available()]


@pytest.mark.parametrize("kind", available_kinds())
def test_every_augmenter_is_reachable(kind: str) -> None:
    text = "Please fetch the big cup from the kitchen drawer, no not there."
    aug = TextAugmenter(only(kind, 1.0), [text])
    outputs = {aug.augment(text, (0, i)) for i in range(5)}
    assert all(applied == (kind,) and new != text for new, applied in outputs)


@pytest.mark.parametrize("kind", available_kinds())
def test_augmenter_probability_is_respected(kind: str) -> None:
    text = "Please fetch the big cup from the kitchen drawer, no not there."
    aug = TextAugmenter(only(kind, 0.3), [text])
    rate = np.mean([bool(aug.augment(text, (7, i))[1]) for i in range(300)])
    assert 0.2 < rate < 0.4


def test_synonym_skipped_without_wordnet(monkeypatch, caplog) -> None:
    import corpus_tools.perception.augment as augment_mod

    monkeypatch.setattr(augment_mod, "wordnet_available", lambda: False)
    with caplog.at_level("INFO"):
        aug = TextAugmenter(only("synonym", 1.0), ["fetch the cup"])
    assert "synonym" not in aug.kinds and "WordNet is not installed" in caplog.text


@pytest.mark.skipif(not wordnet_available(), reason="WordNet not installed (scripts/install_wordnet.sh)")
def test_wordnet_pos_tagger() -> None:
    tags = dict(wordnet_pos_tag(["cup", "quickly", "fetch", "xyzzy", "red"]))
    assert tags == {"cup": "NN", "quickly": "RB", "fetch": "VB", "xyzzy": "DT", "red": "JJ"}


def test_homophones_and_asr_normalisation() -> None:
    groups = [set(g) for g in homophone_groups(["no", "there"])]
    assert any({"no", "know"} <= g for g in groups) and any({"there", "their"} <= g for g in groups)
    assert asr_normalise("That's it, THANKS!") == "thats it thanks"
    assert {"cup", "mug", "drawer", "cupboard", "red"} <= set(scene_words(Inventory()))


def test_fillers_and_restarts_keep_the_words_and_their_order() -> None:
    text = "Could you open the drawer, please?"
    rng = np.random.default_rng(0)
    for _ in range(20):
        filled = insert_fillers(text, 0.3, ("uh", "um"), rng)
        kept = [w for w in filled.split() if w not in ("uh", "um")]
        assert " ".join(kept) == text and len(filled.split()) > len(text.split())
        assert not {"uh,", "um,", "uh?", "um?"} & set(filled.split())
        restarted = repeat_words(text, 0.2, rng)
        assert len(restarted) > len(text) and restarted.endswith("please?")
        assert set(re.findall(r"\w+", restarted)) == set(re.findall(r"\w+", text))
    assert insert_fillers("?", 0.5, ("uh",), rng) == repeat_words("?", 0.5, rng) == "?"
    assert any(repeat_words("i need the cup", 0.3, np.random.default_rng(s)).startswith("i need i need")
               for s in range(20))


def test_speech_augmenters_need_filler_words() -> None:
    with pytest.raises(ValueError, match="filler_words"):
        AugmentConfig(filler=Noise(0.5, 0.1), filler_words=())
    assert AugmentConfig().filler.p == AugmentConfig().repeat.p == 0.0  # off unless asked for
    assert section_from_dict(AugmentConfig, {"filler_words": ["hmm"]}).filler_words == ("hmm",)


def test_augmentation_is_deterministic_and_seeded(split_df) -> None:
    config = AugmentConfig(copies=2)
    a, stats = augment_examples(split_df, config, seed=5)
    b, _ = augment_examples(split_df, config, seed=5)
    c, _ = augment_examples(split_df, config, seed=6)
    pd.testing.assert_frame_equal(a, b)
    assert not a["text"].equals(c["text"]) and stats.copies > 0


HASH_PROBE = """
import sys
from corpus_tools.perception.augment import AugmentConfig, TextAugmenter
from corpus_tools.perception.settings import Noise
cfg = AugmentConfig(synonym=Noise(0, 0), homophone=Noise(0, 0), spelling=Noise(1.0, 0.5), keyboard=Noise(0.5, 0.3))
texts = sys.argv[1:]
aug = TextAugmenter(cfg, texts)
print([aug.augment(t, (0, i, k)) for i, t in enumerate(texts) for k in range(3)])
"""


def test_augmentation_is_independent_of_the_hash_seed() -> None:
    """nlpaug builds its misspelling lists from sets: the output must not follow PYTHONHASHSEED."""
    texts = sorted(set(make_examples(n_sessions=2)["text"]))
    procs = [subprocess.Popen([sys.executable, "-c", HASH_PROBE, *texts], stdout=subprocess.PIPE, text=True,
                              stderr=subprocess.DEVNULL, cwd=Path(__file__).resolve().parents[1],
                              env={**os.environ, "PYTHONHASHSEED": str(h)})
             for h in (1, 2)]
    outs = [p.communicate(timeout=120)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0]
    assert "spelling" in outs[0] and outs[0] == outs[1]


def test_augmentation_leaves_global_random_state_alone(split_df) -> None:
    random.seed(11)
    np.random.seed(11)
    expected = (random.random(), np.random.random())
    random.seed(11)
    np.random.seed(11)
    augment_examples(split_df.head(40), AugmentConfig(), seed=0)
    assert (random.random(), np.random.random()) == expected


def test_augmentation_touches_training_rows_only(split_df) -> None:
    out, stats = augment_examples(split_df, AugmentConfig(copies=3), seed=0)
    original, added = out.iloc[:len(split_df)], out.iloc[len(split_df):]
    pd.testing.assert_frame_equal(original.reset_index(drop=True), split_df.reset_index(drop=True),
                                  check_dtype=False)
    assert len(added) == stats.copies > 0 and added["augmented"].all() and not original["augmented"].any()
    src = split_df.iloc[added["source_row"].to_numpy(dtype=int)]
    assert (src["split"] == "train").all() and (added["split"] == "train").all()
    for col in ("label", "session_id", "task_id", "speaker"):
        assert (src[col].to_numpy() == added[col].to_numpy()).all(), col
    held_out = set(split_df.loc[split_df["split"] != "train", "text"])
    assert not (set(added["text"]) & held_out)
    assert (added["text"].to_numpy() != src["text"].to_numpy()).all()


def test_augment_cli_with_config(tmp_path, split_df) -> None:
    tables.write_df(split_df, "da_examples", tmp_path / "split.parquet", provenance="synthetic: a test")
    (tmp_path / "cfg.yaml").write_text("augment:\n  copies: 2\n  swap: {p: 0.9}\n", encoding="utf-8")
    (tmp_path / "bad.yaml").write_text("augment:\n  copies: 2\n  shout: 1\n", encoding="utf-8")
    base = ["augment", "--data", str(tmp_path / "split.parquet"), "--seed", "1"]
    assert main(base + ["--out", str(tmp_path / "aug.parquet"), "--config", str(tmp_path / "cfg.yaml")]) == 0
    out = tables.read_df(tmp_path / "aug.parquet", "da_examples")
    assert out["augmented"].sum() > 0.8 * (split_df["split"] == "train").sum()
    assert tables.read_provenance(tmp_path / "aug.parquet") == "synthetic: a test"   # carried over
    assert main(base + ["--out", str(tmp_path / "bad.parquet"), "--config", str(tmp_path / "bad.yaml")]) == 2
    assert not (tmp_path / "bad.parquet").exists()
    assert main(["augment", "--data", str(tmp_path / "aug.parquet"), "--out", str(tmp_path / "again.parquet")]) == 2


def test_session_split_is_seeded_and_covers_every_session() -> None:
    ids = [f"s{i:02d}" for i in range(30)]
    a = session_splits(ids, val=0.1, test=0.2, seed=4)
    assert a.equals(session_splits(list(reversed(ids)) + ids[:3], val=0.1, test=0.2, seed=4))
    assert a["split"].value_counts().to_dict() == {"train": 21, "test": 6, "val": 3}
    assert sorted(a["session_id"]) == ids
    assert set(a.loc[a.split == "test", "session_id"]) != set(
        session_splits(ids, val=0.1, test=0.2, seed=5).query("split == 'test'")["session_id"])
    with pytest.raises(InputError):
        session_splits(["s1", "s2"])


def test_protocols_keep_held_out_sessions_out_of_training() -> None:
    df = make_examples(12)
    sessions = session_splits(df["session_id"], seed=1)
    test_sessions = sessions_of(sessions, "test")
    by_session = split_by_protocol(df, sessions, "session")
    assert (by_session["session_id"].isin(test_sessions) == (by_session["split"] == "test")).all()
    random_rows = split_by_protocol(df, sessions, "random", seed=1)
    assert not random_rows["session_id"].isin(test_sessions).any()
    assert set(random_rows["split"]) == {"train", "val", "test"}
    assert len(random_rows) == (~df["session_id"].isin(test_sessions)).sum()


def test_source_row_reads_back_as_one_dtype_in_every_table(tmp_path) -> None:
    """parse writes source_row all null, augment fills it: pandas reads both as Int64 (not float64)."""
    from corpus_tools.core.tables import write_df

    base = {"text": ["a", "b"], "label": ["ready", "check"], "session_id": ["s1", "s1"], "task_id": [0, 0],
            "speaker": ["ELD", "HEL"], "split": ["train", "test"], "augmented": [False, True]}
    dtypes = set()
    for i, rows in enumerate(([None, None], [None, 0])):
        write_df(pd.DataFrame({**base, "source_row": rows}), "da_examples", tmp_path / f"t{i}.parquet")
        dtypes.add(str(pd.read_parquet(tmp_path / f"t{i}.parquet")["source_row"].dtype))
    assert dtypes == {"Int64"}
