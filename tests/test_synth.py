"""Synthetic Find-task corpus: EAF layout, determinism, coverage of phenomena and calibration."""

from __future__ import annotations

import json
import re
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from corpus_tools.cli import main
from corpus_tools.core.config import Inventory, TierNames
from corpus_tools.core.spec import ACTION_ID
from corpus_tools.corpus import reftier, synth
from corpus_tools.corpus.eaf_writer import (
    AlignedAnnotation,
    EafDocument,
    LinguisticType,
    RefAnnotation,
    Tier,
    render_eaf,
)
from corpus_tools.corpus.synth import cli as synth_cli

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / "data" / "raw" / "fixture"
XSD = Path(__file__).resolve().parents[2] / "shared" / "schemas" / "EAFv3.0.xsd"
INV = Inventory()
SPEAKERS = ("ELD", "HEL")


@pytest.fixture(scope="module")
def fixture_truth() -> list[synth.Session]:
    return synth.generate_corpus(synth.PRESETS["fixture"], INV, synth.DEFAULT_SEED)


@pytest.fixture(scope="module")
def paper_truth() -> list[synth.Session]:
    return synth.generate_corpus(synth.PRESETS["paper"], INV, synth.DEFAULT_SEED)


def _utterances(sessions: list[synth.Session]) -> list[synth.Move]:
    return [m for s in sessions for m in s.moves if m.text]


# ----------------------------------------------------------------------------- determinism


def test_regenerated_fixture_is_byte_identical(tmp_path: Path) -> None:
    committed = sorted(FIXTURE.glob("*.eaf"))
    assert len(committed) >= 4, "data/raw/fixture/*.eaf must be generated and committed"
    out = tmp_path / "fixture"
    assert main(["synth", "--preset", "fixture", "--out", str(out)]) == 0
    fresh = sorted(out.glob("*.eaf"))
    assert [p.name for p in fresh] == [p.name for p in committed]
    for new, old in zip(fresh, committed):
        assert new.read_bytes() == old.read_bytes(), new.name
    assert (out / "synth_report.json").read_bytes() == (FIXTURE / "synth_report.json").read_bytes()


def test_seed_determines_bytes_and_sessions_do_not_depend_on_corpus_size() -> None:
    cfg = synth.PRESETS["paper"]
    render = lambda ss: [render_eaf(synth.session_document(s)) for s in ss]  # noqa: E731
    a = render(synth.generate_corpus(replace(cfg, n_sessions=3), INV, 11))
    b = render(synth.generate_corpus(replace(cfg, n_sessions=3), INV, 11))
    c = render(synth.generate_corpus(replace(cfg, n_sessions=1), INV, 11))
    d = render(synth.generate_corpus(replace(cfg, n_sessions=1), INV, 12))
    assert a == b
    assert c[0] == a[0]
    assert d[0] != a[0]


# ----------------------------------------------------------------------------- the EAF files


@pytest.mark.skipif(not XSD.exists(), reason="EAF 3.0 schema not available beside the repository")
def test_written_files_validate_against_eaf_schema(tmp_path: Path) -> None:
    etree = pytest.importorskip("lxml.etree")
    schema = etree.XMLSchema(etree.parse(str(XSD)))
    config = tmp_path / "c.yaml"
    config.write_text("tiers:\n  utt: '{speaker}_speech'\n  da: '{speaker}_dialogue-act'\n  task: episodes\n")
    out = tmp_path / "custom"
    assert main(["synth", "--sessions", "2", "--seed", "5", "--config", str(config), "--out", str(out)]) == 0
    files = sorted(FIXTURE.glob("*.eaf")) + sorted(out.glob("*.eaf"))
    assert len(files) >= 6
    for path in files:
        doc = etree.parse(str(path))
        assert schema.validate(doc), f"{path.name}: {schema.error_log}"
    names = {t.get("TIER_ID") for t in etree.parse(str(out / "session_000.eaf")).iter("TIER")}
    assert {"ELD_speech", "HEL_dialogue-act", "episodes", "HEL-point"} <= names


def test_pympi_reads_fixture_with_ground_truth_values(fixture_truth: list[synth.Session]) -> None:
    pympi = pytest.importorskip("pympi")
    tiers = TierNames()
    assert len(fixture_truth) == len(list(FIXTURE.glob("*.eaf")))
    for session in fixture_truth:
        eaf = pympi.Elan.Eaf(str(FIXTURE / f"{session.session_id}.eaf"))
        expected_tiers = {tiers.name(k, s) for k in ("utt", "da", "ref", "point", "ho") for s in SPEAKERS}
        clean_tiers = {synth.clean_tier_name(tiers, s) for s in SPEAKERS}
        assert set(eaf.get_tier_names()) == expected_tiers | clean_tiers | {"task"}
        for spk in SPEAKERS:
            moves = [m for m in session.moves if m.speaker == spk]
            utts = [m for m in moves if m.text]
            got = lambda kind: sorted(eaf.get_annotation_data_for_tier(tiers.name(kind, spk)))  # noqa: E731
            assert got("utt") == sorted((*m.utt_span, m.text) for m in utts)
            assert got("da") == sorted((*m.utt_span, m.da, m.text) for m in utts)
            assert got("ref") == sorted((*m.utt_span, m.ref_value, m.text) for m in utts if m.ref_value)
            clean = sorted(eaf.get_annotation_data_for_tier(synth.clean_tier_name(tiers, spk)))
            assert clean == sorted((*m.utt_span, m.text_clean, m.text) for m in utts)
            assert got("point") == sorted((*m.point_span, m.point) for m in moves if m.point)
            assert got("ho") == sorted((*m.ho_span, m.ho_value) for m in moves if m.ho_action)
            assert eaf.get_parameters_for_tier(tiers.name("da", spk))["PARENT_REF"] == tiers.name("utt", spk)
        assert sorted(eaf.get_annotation_data_for_tier("task")) == [
            (t.start_ms, t.end_ms, f"find {t.target_object} at {t.target_location}") for t in session.tasks]
        lt = eaf.get_parameters_for_linguistic_type("dialogue-act")
        assert lt["CONSTRAINTS"] == "Symbolic_Association" and lt["TIME_ALIGNABLE"] == "false"


def test_ref_values_use_the_convention_keys(fixture_truth: list[synth.Session]) -> None:
    """`key=value` holds the explicit referents (`refs`), `key~value` the rest of the intent level."""
    moves = [m for m in _utterances(fixture_truth) if m.ref_value]
    assert moves
    n_inferred = 0
    for m in moves:
        tokens = [re.match(r"^([a-z]+)([=~])(\S+)$", p) for p in m.ref_value.split()]
        assert all(tokens), m.ref_value
        pairs = {t.group(1): t.group(3) for t in tokens}
        explicit = {t.group(1): t.group(3) for t in tokens if t.group(2) == "="}
        assert explicit == dict(m.refs) and m.refs.items() <= m.intent.items() and pairs == dict(m.intent)
        assert set(pairs) <= {"type", "color", "location", "object"}
        assert pairs.get("type", "cup") in INV.types and pairs.get("color", "red") in INV.attributes
        assert pairs.get("location", "shelf") in INV.locations
        assert "object" not in pairs or pairs["object"] == f"{pairs['color']}-{pairs['type']}"
        n_inferred += len(pairs) > len(explicit)
    assert n_inferred >= 20   # ellipsis, anaphora, "no, not there" after HEL opened a place


@pytest.mark.parametrize(("text", "meant", "anaphor", "explicit", "expected"), [
    # ellipsis: "the red one" / "the red" means the red cup
    ("the red one", {"type": "cup", "color": "red"}, {}, {"color": "red"}, {"type": "cup", "color": "red"}),
    ("the red", {"type": "cup", "color": "red"}, {}, {"color": "red"}, {"type": "cup", "color": "red"}),
    # anaphora: "yes that's it" refers to what HEL shows; "yes" alone refers to nothing
    ("yes that's it", {}, {"type": "ball", "color": "blue"}, {}, {"type": "ball", "color": "blue"}),
    ("yes", {}, {"type": "ball", "color": "blue"}, {}, {}),
    # a negated deictic still refers: "no, not there" about the place HEL opened
    ("no, not there", {}, {"location": "shelf"}, {}, {"location": "shelf"}),
    # a meant place needs "there"/"here"; "look again" leaves it out
    ("it should be there, the white plate", {"type": "plate", "color": "white", "location": "drawer"}, {},
     {"type": "plate", "color": "white"}, {"type": "plate", "color": "white", "location": "drawer"}),
    ("look again, my red flask", {"type": "bottle", "color": "red", "location": "shelf"}, {},
     {"type": "bottle", "color": "red"}, {"type": "bottle", "color": "red"}),
    # the words' value wins over the anaphor's; explicit values are always meant
    ("no, the blue one", {"type": "cup", "color": "blue"}, {"type": "cup", "color": "red"}, {"color": "blue"},
     {"type": "cup", "color": "blue"}),
])
def test_intent_level_examples(text: str, meant: dict[str, str], anaphor: dict[str, str],
                               explicit: dict[str, str], expected: dict[str, str]) -> None:
    got = reftier.intended_referents(text, meant, anaphor, explicit, INV)
    obj = {"object": f"{expected['color']}-{expected['type']}"} if {"type", "color"} <= set(expected) else {}
    assert got == {**expected, **obj}


def test_hel_confirms_a_confusable_word_after_a_failed_search(paper_truth: list[synth.Session]) -> None:
    """After a failed search for a misheard type or colour HEL asks about a confusable value (a check
    or query-yn) and ELD's next move answers it (reply-y when HEL asked about her word, else reply-n)."""
    n = 0
    for task in (t for s in paper_truth for t in s.tasks):
        moves = [m for m in task.moves if m.text]
        for i, m in enumerate(moves[:-1]):
            if "confirm" not in m.features:
                continue
            n += 1
            assert m.speaker == "HEL" and m.da_clean in ("check", "query-yn"), m
            answer = moves[i + 1]
            key = "color" if "color" in m.refs else "type"   # the slot HEL asks about
            said = m.refs[key] == {"type": task.target_type, "color": task.target_attribute}[key]
            assert answer.speaker == "ELD" and answer.da_clean == ("reply-y" if said else "reply-n"), (m, answer)
    assert n >= 20


@pytest.mark.parametrize(("text", "meant", "point", "ho", "expected"), [
    ("it should be there, the white plate", {"type": "plate", "color": "white", "location": "drawer"}, None, None,
     "type=plate color=white object=white-plate"),
    ("it should be there, the white plate", {"type": "plate", "color": "white", "location": "drawer"}, "drawer",
     None, "type=plate color=white location=drawer object=white-plate"),
    ("look again, my red flask", {"type": "bottle", "color": "red", "location": "shelf"}, None, None,
     "type=bottle color=red object=red-bottle"),
    ("yes in there", {}, None, None, ""),
    ("is it there?", {}, None, None, ""),
    ("the other one", {}, "red-cup", None, "type=cup color=red object=red-cup"),
    ("it's in here", {"location": "cabinet"}, None, "cabinet", "location=cabinet"),
    ("here you go", {}, None, "green-ball", "type=ball color=green object=green-ball"),
    ("let's see", {}, None, "green-ball", ""),
    ("the red- the blue mug", {"type": "cup", "color": "blue"}, None, None, "type=cup color=blue object=blue-cup"),
    ("look in the cupboard", {"type": "cup", "location": "cabinet"}, None, None, "location=cabinet"),
    ("the ball", {"type": "ball"}, "red-cup", None, "type=ball"),
    ("in the drawer", {"location": "drawer"}, "drawer", None, "location=drawer"),
])
def test_annotation_rule_examples(text: str, meant: dict[str, str], point: str | None, ho: str | None,
                                  expected: str) -> None:
    refs = reftier.annotate_referents(text, meant, point, ho, INV)
    assert " ".join(f"{k}={v}" for k, v in refs.items()) == expected


def _shown_by(target: str | None) -> dict[str, str]:
    if target is None:
        return {}
    if target in INV.locations:
        return {"location": target}
    color, type_ = INV.split_object(target)
    return {"type": type_, "color": color}


def test_every_gold_referent_is_named_or_shown_by_a_gesture(paper_truth: list[synth.Session]) -> None:
    """The module's annotation rule holds for every utterance (never a referent taken from the context).

    The rule reads the clean transcript: a recognition error ("read" for "red") does not change the gold.
    """
    n_bare_deixis = 0
    for m in _utterances(paper_truth):
        words = re.findall(r"[a-z]+", m.text_clean.lower())
        deictic = bool(reftier.DEICTIC_WORDS & set(words))
        shown = _shown_by(m.point) if m.point else _shown_by(m.ho_target) if deictic else {}
        if not shown.items() <= m.refs.items():   # only where the words name another value (imprecise pointing)
            assert any(m.refs.get(k) not in (None, v) for k, v in shown.items()), (m.text, m.point, m.refs)
            shown = {}
        for key, value in m.refs.items():
            if key == "object":
                assert value == f"{m.refs['color']}-{m.refs['type']}"
                continue
            named = any(w in words for w in (value, *INV.synonyms.get(value, ())))
            assert named or shown.get(key) == value, (m.text, m.point, m.ho_value, m.refs)
        assert ("object" in m.refs) == ({"type", "color"} <= set(m.refs))
        n_bare_deixis += deictic and not shown and not m.refs.get("location")
    assert n_bare_deixis > 100   # "is it there?", "yes in there", "it's there, the blue ball"


def test_eaf_writer_numbers_slots_in_time_order_and_refuses_bad_documents() -> None:
    lts = (LinguisticType("utterance"), LinguisticType("da", False, "Symbolic_Association"))
    utt = Tier("A-utt", "utterance", (AlignedAnnotation(500, 900, "b & <c>"), AlignedAnnotation(100, 300, "a")))
    doc = EafDocument("x", "2015-01-01T00:00:00+01:00", (utt, Tier("A-da", "da", (RefAnnotation(1, "ready"),),
                                                                      parent="A-utt")), lts)
    xml = render_eaf(doc).decode()
    assert '<TIME_SLOT TIME_SLOT_ID="ts1" TIME_VALUE="100"/>' in xml
    assert 'ANNOTATION_ID="a1" TIME_SLOT_REF1="ts3" TIME_SLOT_REF2="ts4"' in xml
    assert 'ANNOTATION_ID="a3" ANNOTATION_REF="a2"' in xml
    assert "b &amp; &lt;c&gt;" in xml and '<PROPERTY NAME="lastUsedAnnotationId">3</PROPERTY>' in xml
    bad_ref = EafDocument("x", doc.date, (utt, Tier("A-da", "da", (RefAnnotation(2, "x"),), parent="A-utt")), lts)
    bad_span = EafDocument("x", doc.date, (Tier("A-utt", "utterance", (AlignedAnnotation(5, 5, "x"),)),), lts)
    for bad in (bad_ref, bad_span):
        with pytest.raises(ValueError):
            render_eaf(bad)


# ----------------------------------------------------------------------------- the model


def test_fixture_covers_every_tier_and_phenomenon(fixture_truth: list[synth.Session]) -> None:
    assert 4 <= len(fixture_truth) <= 6
    n_utts = len(_utterances(fixture_truth))
    assert 150 <= n_utts <= 400
    report = synth.corpus_report(fixture_truth)
    assert all(count > 0 for count in report["tiers"].values()), report["tiers"]
    assert set(report["da_distribution"]) == set(INV.da_tags)
    seen = report["phenomena"]
    required = [
        "task_misunderstanding", "task_unsuccessful", "task_wrong_guess", "task_eld_knows_location",
        "task_eld_guesses_location", "opening_type_only", "opening_location_only", "opening_both",
        "opening_neither", "filler", "repetition", "false_start", "repair", "synonym", "deixis",
        "ELD_point_location", "ELD_point_object", "HEL_point_location", "ELD_ho_open", "annotation_noise",
        "context_dependent_texts", "speechless_move", "narrative", "reason", "off_task", "hearing_repair",
        "repeat", "landmark", "abandoned", "descriptor", "sublocation", "asr_changed",
    ] + [f"HEL_ho_{a}" for a in INV.ho_actions] + [f"hel_{a}" for a in ACTION_ID]
    missing = [k for k in required if seen.get(k, 0) == 0]
    assert not missing, missing
    texts = [m.text for m in _utterances(fixture_truth)]
    assert any("- " in t for t in texts)                      # cut-offs / repairs are transcribed
    assert any(w in t.split() for t in texts for w in ("mug", "cupboard", "rack", "dish", "flask"))


def test_timing_is_consistent(paper_truth: list[synth.Session]) -> None:
    cfg = synth.PRESETS["paper"]
    for session in paper_truth[:20]:
        prev_end = -1
        for task in session.tasks:
            assert task.start_ms > prev_end
            prev_end = task.end_ms
            starts = [m.start_ms for m in task.moves]
            assert starts == sorted(starts) and len(set(starts)) == len(starts)
            for m in task.moves:
                assert task.start_ms <= m.start_ms < m.end_ms <= task.end_ms
                if m.ho_span:
                    assert cfg.ho_duration_s[0] * 1000 - 1 <= m.ho_span[1] - m.ho_span[0] <= 3001
                if m.utt_span:
                    for span in (m.point_span, m.ho_span):
                        if span:  # gestures overlap their own utterance
                            assert span[0] < m.utt_span[1] and span[1] > m.utt_span[0]
        for spk in SPEAKERS:   # a gesture never reaches into another utterance of the same speaker
            own = [m for m in session.moves if m.speaker == spk]
            assert all(a.end_ms < b.start_ms for a, b in zip(own, own[1:]))


def _mapped_action(m: synth.Move) -> int:
    """The brief's corpus-to-action mapping, applied to the generator's clean labels."""
    ho = {"show": 5, "take-out": 5, "open": 4, "hand-over": 6, "put-back": 7}
    if m.ho_action in ho:
        return ho[m.ho_action]
    da = m.da_clean
    if m.point in INV.locations and da in ("check", "query-yn", "align"):
        return ACTION_ID["verify_location"]
    if da in ("check", "query-yn") and {"type", "color"} & set(m.refs) and not m.point:
        return ACTION_ID["verify_type"]
    if da == "query-w":
        return ACTION_ID["ask_location"] if "where" in m.text_clean.lower() else ACTION_ID["ask_object"]
    return ACTION_ID["acknowledge"]


def test_hel_moves_follow_the_action_mapping(paper_truth: list[synth.Session]) -> None:
    n = 0
    for task in (t for s in paper_truth for t in s.tasks):
        hel = [m for m in task.moves if m.speaker == "HEL"]
        for prev, m in zip([None] + hel, hel):
            n += 1
            if m.ho_action == "close" and prev is not None and prev.ho_action == "put-back" and m.text is None:
                assert m.hel_action == ACTION_ID["put_back"]   # a close right after put-back belongs to it
            else:
                assert _mapped_action(m) == m.hel_action, (m.text, m.da_clean, m.ho_value, m.point)
    assert n > 4000


def test_hel_acts_sensibly(paper_truth: list[synth.Session]) -> None:
    """Preconditions hold in the corpus: verify/show only once ELD gave a type, hand-over after a show."""
    obj_pointed = lambda m: m.point is not None and INV.split_object(m.point) is not None  # noqa: E731
    for task in (t for s in paper_truth for t in s.tasks):
        type_given = shown = False
        for m in task.moves:
            if m.speaker == "ELD" and ("type" in m.refs or obj_pointed(m)):
                type_given = True
            if m.hel_action in (ACTION_ID["verify_type"], ACTION_ID["verify_object"]):
                assert type_given
            shown = shown or m.ho_action == "show" or m.ho_action == "take-out"
            if m.ho_action == "hand-over":
                assert shown and m.ho_target == task.target_object
        assert task.success == any(m.ho_action == "hand-over" for m in task.moves)


def test_phrasing_variety_and_context_dependent_labels(paper_truth: list[synth.Session]) -> None:
    utts = _utterances(paper_truth)
    by_act: dict[tuple[str, str], set[str]] = {}
    labels: dict[str, Counter[str]] = {}
    for m in utts:
        by_act.setdefault((m.speaker, m.da_clean), set()).add(m.text_clean.lower())
        labels.setdefault(m.text_clean.lower(), Counter())[m.da_clean] += 1
    thin = {k: len(v) for k, v in by_act.items() if len(v) < 5}
    assert not thin, thin
    assert {"acknowledge", "ready", "reply-y"} <= set(labels["okay"])
    assert {"acknowledge", "ready", "reply-y"} <= set(labels["yes"])   # the context decides, not the words
    assert {"reply-w", "clarify"} <= set(labels["that one"])
    hel_where = [m.text_clean for m in utts if m.hel_action == ACTION_ID["ask_location"]]
    hel_what = [m.text_clean for m in utts if m.hel_action == ACTION_ID["ask_object"]]
    assert all("where" in t for t in hel_where) and not any("where" in t for t in hel_what)


def test_annotation_noise_rate_and_neighbours() -> None:
    base = replace(synth.PRESETS["paper"], n_sessions=20)
    clean = _utterances(synth.generate_corpus(replace(base, da_noise=0.0), INV, 3))
    assert all(m.da == m.da_clean for m in clean)
    noisy = _utterances(synth.generate_corpus(replace(base, da_noise=0.2), INV, 3))
    swapped = [m for m in noisy if m.da != m.da_clean]
    assert 0.15 < len(swapped) / len(noisy) < 0.25
    assert all(m.da in synth.DA_NEIGHBOURS[m.da_clean] for m in swapped)
    assert [m.text for m in clean] == [m.text for m in noisy]   # noise touches labels only


def test_paper_preset_calibration(paper_truth: list[synth.Session]) -> None:
    r = synth.corpus_report(paper_truth)
    assert abs(r["n_utterances"] - 7617) / 7617 < 0.08
    mpt = r["moves_per_task"]
    assert 10 <= mpt["mean"] <= 16 and mpt["max"] >= 2 * mpt["mean"] and mpt["p90"] > mpt["p50"]
    assert 0.15 <= r["misunderstanding_share"] <= 0.30
    assert 0.01 <= r["unsuccessful_share"] <= 0.07
    assert r["da_max_share"] <= 0.30
    op = r["opening_shares"]
    with_type, with_loc = op["type_only"] + op["both"], op["location_only"] + op["both"]
    assert with_type > 0.5 and with_loc < with_type and op["both"] > 0.1 and op["neither"] > 0.1
    assert r["hel_asks_object_when_type_missing"] > 0.8
    seen = r["phenomena"]   # the spoken-interaction phenomena of docs/ANNOTATION.md occur often enough to learn
    for key in ("narrative", "reason", "off_task", "hearing_repair", "landmark", "negated", "imprecise_point",
                "abandoned", "sublocation", "descriptor"):
        assert seen[key] >= 10, (key, seen[key])
    assert 0.04 <= seen["asr_changed"] / r["n_utterances"] <= 0.15   # serious errors plus dropped fillers
    lex = r["lexical"]   # docs/DATA_DICTIONARY.md, "Realism report": a long tail, not a phrasebook
    assert lex["word_types"] >= 600 and lex["distinct_strings_per_utterance"] >= 0.45
    assert lex["share_over_10_words"] >= 0.05 and lex["content_da_top10_share"] <= 0.15


def test_tfidf_text_classifier_is_good_but_not_perfect(paper_truth: list[synth.Session]) -> None:
    """A TF-IDF + logistic-regression classifier on the utterance alone lands between 65 % and 85 %
    (docs/DATA_DICTIONARY.md, "Realism report": the words alone must not give the act away)."""
    from sklearn.feature_extraction.text import TfidfVectorizer
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import train_test_split

    utts = _utterances(paper_truth)
    x, y = [m.text for m in utts], [m.da for m in utts]
    x_tr, x_te, y_tr, y_te = train_test_split(x, y, test_size=0.2, stratify=y, random_state=0)
    vec = TfidfVectorizer(ngram_range=(1, 2))
    clf = LogisticRegression(max_iter=2000).fit(vec.fit_transform(x_tr), y_tr)
    acc = float(np.mean(clf.predict(vec.transform(x_te)) == np.asarray(y_te)))
    majority = Counter(y_te).most_common(1)[0][1] / len(y_te)
    assert 0.65 <= acc <= 0.85, acc
    assert acc > majority + 0.4


def test_paper_generation_is_fast() -> None:
    t0 = time.perf_counter()
    sessions = synth.generate_corpus(synth.PRESETS["paper"], INV, 7)
    docs = [render_eaf(synth.session_document(s)) for s in sessions]
    assert time.perf_counter() - t0 < 10 and len(docs) == synth.PRESETS["paper"].n_sessions


# ----------------------------------------------------------------------------- CLI and outputs


def test_cli_writes_report_matching_ground_truth(tmp_path: Path) -> None:
    out = tmp_path / "corpus"
    assert main(["synth", "--sessions", "3", "--seed", "9", "--out", str(out)]) == 0
    report = json.loads((out / "synth_report.json").read_text())
    truth = synth.generate_corpus(replace(synth.PRESETS["paper"], n_sessions=3), INV, 9)
    assert report["n_utterances"] == len(_utterances(truth)) and report["seed"] == 9
    assert report["corpus"] == "synthetic" and report["n_sessions"] == 3
    assert sorted(p.name for p in out.glob("*.eaf")) == ["session_000.eaf", "session_001.eaf", "session_002.eaf"]


def test_existing_foreign_folder_is_refused_and_own_output_replaced(tmp_path: Path) -> None:
    """A folder synth did not write is never touched (exit 2); its own earlier output is replaced
    as a whole, so the sessions of an earlier, larger run disappear."""
    out = tmp_path / "corpus"
    out.mkdir()
    (out / "README.md").write_text("keep me")
    (out / "session_007.eaf").write_text("not ours")
    assert main(["synth", "--sessions", "2", "--out", str(out)]) == 2
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "session_007.eaf"]
    own = tmp_path / "own"
    assert main(["synth", "--sessions", "3", "--out", str(own)]) == 0
    assert main(["synth", "--sessions", "2", "--out", str(own)]) == 0
    assert sorted(p.name for p in own.glob("*.eaf")) == ["session_000.eaf", "session_001.eaf"]
    probe = tmp_path / "probe"
    probe.mkdir()
    assert oct(own.stat().st_mode) == oct(probe.stat().st_mode)  # the umask's mode, not mkdtemp's 0700


@pytest.mark.parametrize("yaml_text", ["synth:\n  bogus: 1\n", "synth:\n  p_mishear: 1.5\n",
                                       "inventory:\n  da_tags: [instruct, explain]\n"])
def test_bad_config_exits_2_and_writes_nothing(tmp_path: Path, yaml_text: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "bad.yaml"
    config.write_text(yaml_text)
    out = tmp_path / "out"
    assert main(["synth", "--config", str(config), "--out", str(out)]) == 2
    assert str(config) in capsys.readouterr().err
    assert not out.exists() and list(tmp_path.iterdir()) == [config]


def test_failure_while_rendering_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []

    def flaky(doc: EafDocument) -> bytes:
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("disk on fire")
        return render_eaf(doc)

    monkeypatch.setattr(synth_cli, "render_eaf", flaky)
    with pytest.raises(RuntimeError):
        main(["synth", "--sessions", "3", "--out", str(tmp_path / "out")])
    assert list(tmp_path.iterdir()) == []


def test_ood_style_speaks_other_phrase_families(paper_truth: list[synth.Session]) -> None:
    """The held-out style: same acts, other wording (docs/DATA_DICTIONARY.md, "Realism report")."""
    ood = synth.generate_corpus(synth.PRESETS["ood"], INV, 777)
    assert synth.corpus_report(ood)["n_utterances"] > 1000

    def asks(sessions: list[synth.Session], action: str) -> set[str]:
        return {m.text_clean.lower() for s in sessions for m in s.moves if m.hel_action == ACTION_ID[action]
                and m.text and "hearing_repair" not in m.features and "repeat" not in m.features}

    for action in ("ask_location", "ask_object"):
        home, other = asks(paper_truth, action), asks(ood, action)
        assert other and len(home & other) / len(other) < 0.05, (action, sorted(home & other)[:5])
    with pytest.raises(ValueError, match="style"):
        replace(synth.PRESETS["ood"], style="formal")
