"""Property-based bad-input tests of `parse` and `train-da` (Hypothesis, derandomised).

The contract under test (docs/ARCHITECTURE.md, "CLI contract"): a stage either succeeds (exit 0, every output present and
readable) or refuses its input cleanly (exit 2, one stderr line naming the file, no output, no
temporary left behind). Never an uncaught exception, never a partial file.

parse gets the committed fixture session mutated the ways real files break: flipped bytes,
truncation, deleted / duplicated / moved XML elements, changed or removed attributes, time
values and annotation values, tier names swapped. A successfully parsed mutant must still give
tables that keep the parser's own invariants.

train-da gets tables broken the ways user tables are: missing or renamed columns, empty and NaN
labels, one label, huge and empty texts, wrong column types, bad split / augmented columns,
garbage bytes. The full CLI runs on a few tiny tables (`--epochs 1`); the validation step alone
(`read_text_table` + `prepare_table`) on many more.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pytest
from conftest import FIXTURE_RAW, TABLE_NAMES, hidden_entries
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from corpus_tools.cli import main
from corpus_tools.core.config import Inventory
from corpus_tools.core.errors import InputError
from corpus_tools.core.tables import MARKER, read_df
from corpus_tools.corpus.split import SPLITS
from corpus_tools.perception.classifier import DAClassifier, read_text_table
from corpus_tools.perception.train_da import prepare_table

SOURCE = FIXTURE_RAW / "session_000.eaf"
INTACT = FIXTURE_RAW / "session_001.eaf"
ROOT = ET.fromstring(SOURCE.read_bytes())
N_ELEMENTS = sum(1 for _ in ROOT.iter())
INV = Inventory()

#: Fast, reproducible runs: the same examples every time, nothing stored between runs.
PROPERTY = settings(derandomize=True, database=None, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def run_stage(argv: list[str]) -> tuple[int, list[str]]:
    """Run a stage in-process; (exit status, stderr lines). Any exception propagates: a failure."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, err.getvalue().splitlines()


# --------------------------------------------------------------------------- EAF mutations

ATTRIBUTE_VALUES = st.one_of(
    st.sampled_from(["", "x", "-1", "0", "ts1", "ts2", "a1", "a2", "ELD-utt", "HEL-utt", "ELD-da", "task",
                     "99999999999999999999", "9" * 400, "1.5", " 5", "\u0663", "milliseconds", "seconds"]),
    st.text(max_size=12))
ANNOTATION_VALUES = st.one_of(
    st.sampled_from(["", " ", "find red-cup at drawer", "find red-cup at moon", "find at drawer",
                     "open drawer", "open", "take-out red-cup", "fly red-cup", "hand-over blue-ball",
                     "type=cup", "type=cup color=red object=blue-cup", "type=", "=cup", "color=red color=red",
                     "check", "CHECK", "reply-y", "drawer", "red-cup", "moon", "x=y"]),
    st.text(max_size=20))
TIME_VALUES = st.one_of(st.integers(min_value=-10, max_value=400_000).map(str),
                        st.sampled_from(["", "1e3", "12.5", "0x10", "9" * 16, "9" * 5000, " 100"]))
ENCODINGS = st.sampled_from(["UTF-8", "utf-16", "latin-1", "ascii", "punycode", "undefined", "rot13", "bogus",
                             "utf-7", "cp037"])


@dataclass(frozen=True)
class Mutation:
    op: str
    index: int        # element (document order), modulo what the operation applies to
    other: int        # a second element index (move target, swap partner)
    value: str


MUTATIONS = st.builds(
    Mutation,
    op=st.sampled_from(["delete", "duplicate", "move", "attribute", "drop_attribute", "time", "value",
                        "swap_tiers", "rename_tier"]),
    index=st.integers(0, N_ELEMENTS - 1), other=st.integers(0, N_ELEMENTS - 1),
    value=st.one_of(ATTRIBUTE_VALUES, ANNOTATION_VALUES, TIME_VALUES))


def _pick(items: list, i: int):
    return items[i % len(items)] if items else None


def apply(root: ET.Element, m: Mutation) -> None:
    """Apply one structural mutation in place."""
    elems = list(root.iter())
    parent = {c: p for p in elems for c in p}
    e = elems[m.index % len(elems)]
    tiers = [x for x in elems if x.tag == "TIER"]
    if m.op == "delete" and e in parent:
        parent[e].remove(e)
    elif m.op == "duplicate" and e in parent:
        siblings = list(parent[e])
        parent[e].insert(siblings.index(e), copy.deepcopy(e))
    elif m.op == "move":
        ann = _pick([x for x in elems if x.tag == "ANNOTATION"], m.index)
        if ann is not None:
            parent[ann].remove(ann)
            _pick(tiers, m.other).append(ann)
    elif m.op == "attribute" and e.attrib:
        e.set(sorted(e.attrib)[m.other % len(e.attrib)], m.value)
    elif m.op == "drop_attribute" and e.attrib:
        del e.attrib[sorted(e.attrib)[m.other % len(e.attrib)]]
    elif m.op == "time":
        _pick([x for x in elems if x.tag == "TIME_SLOT"], m.index).set("TIME_VALUE", m.value)
    elif m.op == "value":
        _pick([x for x in elems if x.tag == "ANNOTATION_VALUE"], m.index).text = m.value
    elif m.op == "swap_tiers":
        a, b = _pick(tiers, m.index), _pick(tiers, m.other)
        a_id, b_id = a.get("TIER_ID"), b.get("TIER_ID")
        a.set("TIER_ID", b_id)
        b.set("TIER_ID", a_id)
    elif m.op == "rename_tier":
        _pick(tiers, m.index).set("TIER_ID", m.value)


@dataclass(frozen=True)
class Mutant:
    """A mutated file; its repr lists the edits, not the 60 kB of bytes."""

    data: bytes
    edits: tuple

    def __repr__(self) -> str:
        return f"Mutant({len(self.data)} bytes, edits={self.edits!r})"


@st.composite
def mutated_eaf(draw: st.DrawFn) -> Mutant:
    """The fixture session with 1-4 structural mutations, then maybe byte flips, a foreign
    encoding declaration or truncation."""
    root = copy.deepcopy(ROOT)
    mutations = draw(st.lists(MUTATIONS, min_size=1, max_size=4))
    for m in mutations:
        apply(root, m)
    encoding = draw(st.one_of(st.none(), ENCODINGS))
    data = f'<?xml version="1.0" encoding="{encoding or "UTF-8"}"?>\n'.encode() + ET.tostring(root)
    flips = draw(st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), max_size=3))
    if flips:
        buf = bytearray(data)
        for where, byte in flips:
            buf[int(where * len(buf))] = byte
        data = bytes(buf)
    cut = draw(st.one_of(st.none(), st.floats(0, 1, exclude_max=True)))
    if cut is not None:
        data = data[:int(cut * len(data))]
    return Mutant(data, (tuple(mutations), encoding, tuple(flips), cut))


#: values a plausible edit may write, per tier kind (all inside the default inventory)
PLAUSIBLE_VALUES = {
    "da": list(INV.da_tags),
    "point": [*INV.locations, *INV.objects[:6]],
    "ho": [f"{a} {t}" for a in INV.ho_actions for t in (*INV.locations, INV.objects[0], INV.objects[7])],
    "ref": ["type=cup", "color=red type=cup", "location=drawer", "object=blue-ball", "type=plate location=shelf"],
}


@st.composite
def plausible_eaf(draw: st.DrawFn) -> Mutant:
    """The fixture session with edits an annotator makes: times moved by up to a second, values
    replaced by other inventory values, annotations of optional tiers deleted. Many stay valid,
    so the table invariants get exercised on varied, successfully parsed files."""
    root = copy.deepcopy(ROOT)
    slots = [x for x in root.iter() if x.tag == "TIME_SLOT"]
    tiers = {t.get("TIER_ID"): t for t in root.iter() if t.tag == "TIER"}
    edits = []
    for _ in range(draw(st.integers(1, 6))):
        kind = draw(st.sampled_from(["retime", "value", "delete"]))
        if kind == "retime":
            slot = draw(st.sampled_from(slots))
            shift = draw(st.integers(-1000, 1000))
            slot.set("TIME_VALUE", str(max(0, int(slot.get("TIME_VALUE")) + shift)))
            edits.append((kind, slot.get("TIME_SLOT_ID"), shift))
            continue
        name = draw(st.sampled_from([n for n in sorted(tiers) if n.split("-")[-1] in PLAUSIBLE_VALUES]))
        annotations = list(tiers[name])
        if not annotations:
            continue
        ann = draw(st.sampled_from(annotations))
        if kind == "delete":
            tiers[name].remove(ann)
            edits.append((kind, name))
        else:
            value = draw(st.sampled_from(PLAUSIBLE_VALUES[name.split("-")[-1]]))
            ann.find(".//ANNOTATION_VALUE").text = value
            edits.append((kind, name, value))
    return Mutant(b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root), tuple(edits))


def check_parsed_tables(out: Path, report: dict) -> None:
    """Invariants every parse output keeps, whatever file it came from."""
    t = {name: read_df(out / f"{name}.parquet", name) for name in TABLE_NAMES}
    sessions, tasks, moves, das = t["sessions"], t["tasks"], t["moves"], t["da_examples"]
    keys = ["session_id", "task_id"]
    assert list(sessions["n_tasks"]) == [int((tasks["session_id"] == s).sum()) for s in sessions["session_id"]]
    assert (tasks["end_s"] > tasks["start_s"]).all()
    counts = moves.groupby(keys).size().rename("counted")
    per_task = tasks.join(counts, on=keys)["counted"].fillna(0)
    assert (per_task == tasks["n_moves"]).all() and per_task.sum() == len(moves)
    assert (moves.groupby(keys).cumcount() == moves["move_idx"]).all()
    assert (moves.groupby(keys)["start_s"].diff().fillna(0) >= 0).all()
    spans = moves.merge(tasks[[*keys, "start_s", "end_s"]], on=keys, how="left", suffixes=("", "_task"))
    assert ((spans["start_s"] >= spans["start_s_task"]) & (spans["start_s"] < spans["end_s_task"])).all()
    assert (moves["end_s"] > moves["start_s"]).all()
    assert set(moves["speaker"]) <= {"ELD", "HEL"}
    assert set(moves["da"].dropna()) <= set(INV.da_tags)
    both = moves["ref_type"].notna() & moves["ref_attribute"].notna()
    assert (moves.loc[both, "ref_object"] == moves.loc[both, "ref_attribute"] + "-" + moves.loc[both, "ref_type"]).all()
    assert das["label"].notna().all() and das["text"].notna().all()
    assert len(das) == report["da_examples"] == sum(report["da_counts"].values())
    assert das["label"].value_counts().to_dict() == report["da_counts"]


@settings(PROPERTY, max_examples=200)
@given(mutant=mutated_eaf())
@example(mutant=Mutant(SOURCE.read_bytes().replace(b'TIME_VALUE="4160"', b'TIME_VALUE="' + b"9" * 400 + b'"', 1),
                       ("400-digit time value",)))
@example(mutant=Mutant(SOURCE.read_bytes().replace(b'encoding="UTF-8"', b'encoding="punycode"', 1),
                       ("punycode declared",)))
@example(mutant=Mutant(SOURCE.read_bytes()[:30_000], ("truncated",)))
@example(mutant=Mutant(b"", ("empty",)))
def test_parse_mutated_eaf_succeeds_or_fails_cleanly(mutant: Mutant) -> None:
    check_parse(mutant.data)


@settings(PROPERTY, max_examples=60)
@given(mutant=plausible_eaf())
def test_parse_plausible_edits_keep_table_invariants(mutant: Mutant) -> None:
    check_parse(mutant.data)


def check_parse(data: bytes) -> None:
    """parse of a raw folder holding `data` as one session and an intact session beside it."""
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        raw = base / "raw"
        raw.mkdir()
        bad = raw / "session_000.eaf"
        bad.write_bytes(data)
        (raw / INTACT.name).write_bytes(INTACT.read_bytes())
        out, report = base / "proc", base / "report.json"
        rc, err = run_stage(["parse", str(raw), "--out", str(out), "--report", str(report)])
        assert rc in (0, 2)
        if rc == 0:
            assert sorted(p.name for p in out.iterdir()) == sorted([MARKER] + [f"{t}.parquet" for t in TABLE_NAMES])
            check_parsed_tables(out, json.loads(report.read_text(encoding="utf-8")))
        else:
            assert len(err) == 1 and err[0].startswith("corpus-tools parse: error: "), err
            assert str(bad) in err[0]  # the mutated file, never the intact one
            assert not out.exists() and not report.exists()
        assert hidden_entries(base) == []


# --------------------------------------------------------------------------- train-da tables

GOOD_TEXTS = ["okay", "where is it", "is it the red one", "yes", "no", "the blue cup please", "in the drawer",
              "thanks", "which one", "that one there"]
TAGS = list(INV.da_tags[:4])
TEXTS = st.one_of(st.sampled_from(GOOD_TEXTS), st.text(max_size=30),
                  st.sampled_from(["", " ", "\t", "nan", "None", "?", "!!!", "uh", "um er", "😀😀", "\x00",
                                   "\u200b", "x", "a" * 5000]))
LABELS = st.one_of(st.sampled_from(TAGS), st.none(), st.sampled_from(["", " ", "nan", "reply-y "]),
                   st.text(min_size=1, max_size=6))
SPLIT_VALUES = st.one_of(st.sampled_from(list(SPLITS)), st.sampled_from(["", "TRAIN", "dev", None]))


@st.composite
def da_table(draw: st.DrawFn, max_rows: int = 40) -> pd.DataFrame:
    """A (text, label[, split, augmented]) table, possibly broken."""
    n = draw(st.integers(0, max_rows))
    clean = draw(st.booleans())
    texts = st.sampled_from(GOOD_TEXTS) if clean else TEXTS
    labels = st.sampled_from(TAGS[:draw(st.integers(1, len(TAGS)))]) if clean else LABELS
    df = pd.DataFrame({"text": draw(st.lists(texts, min_size=n, max_size=n)),
                       "label": draw(st.lists(labels, min_size=n, max_size=n))}, dtype=object)
    if draw(st.booleans()):
        df["split"] = draw(st.lists(SPLIT_VALUES if not clean else st.sampled_from(list(SPLITS)),
                                    min_size=n, max_size=n))
    if draw(st.booleans()):
        df["augmented"] = draw(st.lists(st.sampled_from([False, False, True, "true", None]), min_size=n, max_size=n))
    edit = draw(st.sampled_from(["none", "none", "drop", "rename", "int_labels", "float_texts", "nan_labels",
                                 "huge_row"]))
    if edit == "drop" and len(df.columns):
        df = df.drop(columns=[draw(st.sampled_from(sorted(df.columns)))])
    elif edit == "rename":
        column = draw(st.sampled_from(sorted(df.columns)))
        df = df.rename(columns={column: draw(st.sampled_from(["Text", "", "label "]))})
    elif edit == "int_labels":
        df["label"] = [i % 3 for i in range(n)]
    elif edit == "float_texts":
        df["text"] = [float(i) if i % 4 else math.nan for i in range(n)]
    elif edit == "nan_labels":
        df["label"] = [math.nan if i % 2 else TAGS[i % 4] for i in range(n)]
    elif edit == "huge_row" and n:
        df.loc[0, "text"] = "word " * 50_000
    return df


def _one_type(column: pd.Series) -> pd.Series:
    """Parquet columns hold one type: a column mixing types gets its non-null values as text."""
    present = column.dropna()
    if present.map(type).nunique() <= 1:
        return column.astype(object)
    return column.map(lambda v: v if v is None or (isinstance(v, float) and math.isnan(v)) else str(v))


def write_table(df: pd.DataFrame, folder: Path, fmt: str, garbage: bytes) -> Path:
    """The table as CSV or Parquet, or garbage bytes under a table suffix."""
    if fmt == "garbage-csv":
        (path := folder / "table.csv").write_bytes(garbage)
    elif fmt == "garbage-parquet":
        (path := folder / "table.parquet").write_bytes(b"PAR1" + garbage)
    elif fmt == "parquet":
        path = folder / "table.parquet"
        df.apply(_one_type).to_parquet(path)
    else:
        path = folder / "table.csv"
        df.to_csv(path, index=False)
    return path


FORMATS = st.sampled_from(["csv", "csv", "parquet", "parquet", "garbage-csv", "garbage-parquet"])


def _table_frame(rows: list[tuple[object, object]]) -> pd.DataFrame:
    return pd.DataFrame({"text": [r[0] for r in rows], "label": [r[1] for r in rows]}, dtype=object)


def check_train_da(df: pd.DataFrame, fmt: str, garbage: bytes) -> None:
    """train-da on the table: a complete model folder (exit 0) or one error line naming the table (exit 2)."""
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        path = write_table(df, base, fmt, garbage)
        out = base / "model"
        rc, err = run_stage(["train-da", "--data", str(path), "--out", str(out), "--epochs", "1"])
        assert rc in (0, 2)
        if rc == 0:
            names = {p.name for p in out.iterdir()}
            assert {"model.safetensors", "config.json", "metrics.json", "baseline.json",
                    "confusion_matrix.png"} <= names
            assert not any(n.startswith(".") for n in names - {MARKER})
            metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
            assert min(metrics["n_train"], metrics["n_val"], metrics["n_test"]) > 0
            assert len(metrics["labels"]) >= 2
            classifier = DAClassifier.load(out)
            assert set(classifier.labels) == set(metrics["labels"])
        else:  # progress bars may precede it on stderr; the error is the one last line
            errors = [line for line in err if "error" in line]
            assert "Traceback" not in "\n".join(err)
            assert len(errors) == 1 and errors[0] == err[-1], err[-5:]
            assert errors[0].startswith("corpus-tools train-da: error: ") and str(path) in errors[0]
            assert not out.exists()
        assert hidden_entries(base) == []


@pytest.mark.filterwarnings("ignore:Glyph .* missing from font:UserWarning")  # odd labels in the plot
@settings(PROPERTY, max_examples=20)
@given(df=da_table(max_rows=30), fmt=FORMATS, garbage=st.binary(max_size=200))
@example(df=_table_frame([("ok", "a")] * 20), fmt="csv", garbage=b"")
def test_train_da_cli_succeeds_or_fails_cleanly(df: pd.DataFrame, fmt: str, garbage: bytes) -> None:
    check_train_da(df, fmt, garbage)


@pytest.mark.parametrize("df", [_table_frame([("😀😀", TAGS[i % 2]) for i in range(20)]),
                                _table_frame([("?!" if i % 2 else "...", TAGS[i % 2]) for i in range(20)]),
                                _table_frame([("uh" if i % 2 else "um", TAGS[i % 2]) for i in range(20)]),
                                _table_frame([("x" if i % 2 else "y", TAGS[i % 2]) for i in range(20)])],
                         ids=["emoji-only", "punctuation-only", "fillers-only", "one-letter"])
def test_train_da_texts_with_nothing_to_learn_from(df: pd.DataFrame) -> None:
    """Texts that pass the blank check but leave nothing to tokenise once normalised (no word
    characters, only fillers) or no word of two letters for the TF-IDF baseline."""
    check_train_da(df, "csv", b"")


@settings(PROPERTY, max_examples=300)
@given(df=da_table(), fmt=FORMATS, garbage=st.binary(max_size=200))
def test_train_da_validation_accepts_only_usable_tables(df: pd.DataFrame, fmt: str, garbage: bytes) -> None:
    """What train-da's validation lets through is trainable: texts and labels present, two labels
    or more, all three splits, two labels in training, augmented rows only in training;
    everything else is an InputError naming the table."""
    with tempfile.TemporaryDirectory() as tmp:
        path = write_table(df, Path(tmp), fmt, garbage)
        try:
            table = prepare_table(read_text_table(path), path)
        except InputError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)
            return
    assert list(table.columns[:4]) == ["text", "label", "split", "augmented"]
    assert table["text"].map(lambda t: isinstance(t, str) and t.strip() != "").all()
    assert table["label"].map(lambda t: isinstance(t, str) and t.strip() != "").all()
    assert table["label"].nunique() >= 2
    assert set(table["split"]) == set(SPLITS)
    assert table.loc[table["split"] == "train", "label"].nunique() >= 2
    assert not (table["augmented"] & (table["split"] != "train")).any()


@pytest.mark.parametrize("content", [b"", b"text,label\n", b"\xff\xfe\x00garbage", b"text,label\n\"open,a\n"])
def test_train_da_unreadable_csv_is_one_line_error(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "t.csv"
    path.write_bytes(content)
    rc, err = run_stage(["train-da", "--data", str(path), "--out", str(tmp_path / "m"), "--epochs", "1"])
    assert rc == 2 and len(err) == 1 and str(path) in err[0]
    assert not (tmp_path / "m").exists()


def test_train_da_non_utf8_bytes_in_parquet_text_column(tmp_path: Path) -> None:
    """A binary text column with bytes that are not UTF-8 is bad input, not a UnicodeDecodeError."""
    path = tmp_path / "t.parquet"
    pd.DataFrame({"text": [b"caf\xe9 ok", b"where is it"] * 10, "label": TAGS[:2] * 10}).to_parquet(path)
    rc, err = run_stage(["train-da", "--data", str(path), "--out", str(tmp_path / "m"), "--epochs", "1"])
    assert rc == 2 and str(path) in err[-1]
    assert not (tmp_path / "m").exists()
