"""Hardening against adversarial input, one group per kind of failure an attacker's probe found:
data loss, models that load when they should be refused, unsafe publication, inputs accepted
that should be refused, integrity at rest, terminal safety. Every user error is one line on
stderr and exit status 2, never a traceback; nothing half-written is left behind."""

from __future__ import annotations

import errno
import io
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import FIXTURE_RAW, cli_command, cli_env, copy_workflow, hidden_entries, run_cli

from corpus_tools.cli import main
from corpus_tools.core.config import (
    CorpusConfig,
    Inventory,
    corpus_config_from_dict,
    load_yaml,
)
from corpus_tools.core.errors import InputError, terminal_safe
from corpus_tools.core.mcap_io import (
    TrajectoryWriter,
    log_message,
    read_mcap,
    read_metadata,
)
from corpus_tools.core.tables import MARKER, read_df, sha256_file, staged_dir
from corpus_tools.corpus.parse import TABLES, parse_corpus, write_tables
from corpus_tools.dialogue.features import OBSERVATION_LAYOUT
from corpus_tools.evaluation.chat import Perceiver, chat, parse_goal
from corpus_tools.perception.classifier import DAClassifier
from corpus_tools.perception.extractor import ActionExtractor, Lexicon
from corpus_tools.perception.textnorm import TextNormaliser
from corpus_tools.perception.train_da import DATrainConfig, prepare_table, train_da
from corpus_tools.policy.policies import CorpusExpert, RulePolicy
from corpus_tools.policy.qnet import QNetConfig, QNetwork

INV = Inventory()
TINY = DATrainConfig(epochs=1, embedding_size=16, hidden_size=32, num_layers=1, num_heads=2, intermediate_size=32,
                     vocab_size=200, patience=0)
WORDS = {"instruct": "bring me the cup", "query-w": "where is the ball", "reply-y": "yes that is it",
         "reply-n": "no not that one"}


def da_table(n: int = 40) -> pd.DataFrame:
    labels = list(WORDS)
    return pd.DataFrame({"text": [f"{WORDS[labels[i % 4]]} {i % 7}" for i in range(n)],
                         "label": [labels[i % 4] for i in range(n)]})


def one_error_line(stderr: str, stage: str) -> str:
    """The single error line of a failed stage (progress bars may precede it); no traceback."""
    assert "Traceback" not in stderr, stderr[-2000:]
    errors = [line for line in stderr.splitlines() if f"corpus-tools {stage}: error:" in line]
    assert len(errors) == 1, stderr[-2000:]
    return errors[0]


@pytest.fixture(scope="module")
def da_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny DA classifier folder written by train-da (one epoch: loading is tested, not accuracy)."""
    out = tmp_path_factory.mktemp("da") / "model"
    train_da(prepare_table(da_table(), "table"), out, TINY)
    return out


@pytest.fixture()
def tables_dir(tmp_path: Path) -> Path:
    out = tmp_path / "tables"
    write_tables(parse_corpus(FIXTURE_RAW, CorpusConfig()), out)
    return out


# --------------------------------------------------------------------------- 1. data loss

def foreign_folder(path: Path) -> Path:
    path.mkdir(parents=True)
    (path / "thesis.tex").write_text("years of work")
    return path


@pytest.mark.parametrize("stage", ["train-da", "train-policy", "parse", "fit-simulator", "extract"])
def test_stages_refuse_to_replace_a_folder_they_did_not_write(tmp_path: Path, stage: str,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = foreign_folder(tmp_path / "out")
    table = tmp_path / "t.csv"
    da_table().to_csv(table, index=False)
    argv = {"train-da": ["--data", table], "train-policy": ["--algo", "dqn", "--episodes", "1"],
            "parse": [FIXTURE_RAW], "fit-simulator": ["--tables", tmp_path / "none"],
            "extract": ["--moves", tmp_path / "none.parquet"]}[stage]
    assert main([stage, *map(str, argv), "--out", str(out)]) == 2
    line = one_error_line(capsys.readouterr().err, stage)
    assert str(out) in line and "refusing to replace" in line
    assert [p.name for p in out.iterdir()] == ["thesis.tex"] and hidden_entries(tmp_path) == []


def test_a_stage_never_replaces_another_stages_folder(tmp_path: Path) -> None:
    out = tmp_path / "x"
    with staged_dir(out, "synth") as tmp:
        (tmp / "a.txt").write_text("synth's")
    with pytest.raises(InputError, match="not written by parse"), staged_dir(out, "parse"):
        pass
    with staged_dir(out, "synth") as tmp:  # its own folder: replaced as a whole
        (tmp / "b.txt").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "b.txt"]
    (out / "notes.txt").write_text("added by hand")  # now the folder holds a file synth did not write
    with pytest.raises(InputError, match="did not write"), staged_dir(out, "synth"):
        pass
    assert (out / "notes.txt").read_text() == "added by hand"


# --------------------------------------------------------------------------- 2. model loads

def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _flip(path: Path, at: float = 0.5) -> None:
    data = bytearray(path.read_bytes())
    data[int(len(data) * at)] ^= 0x10
    path.write_bytes(bytes(data))


def _qnet_folder(path: Path) -> Path:
    QNetwork(QNetConfig(obs_dim=OBSERVATION_LAYOUT.size, n_actions=9, hidden1=16, hidden2=8)).save(path)
    return path


@pytest.mark.parametrize("damage", ["qnet folder", "other weights", "flipped weights", "stray textnorm",
                                    "no tokenizer", "label count", "extra file"])
def test_da_loader_refuses_foreign_damaged_or_incomplete_folders(da_model: Path, tmp_path: Path, damage: str,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "m"
    if damage == "qnet folder":
        _qnet_folder(folder)
    else:
        _copy(da_model, folder)
    if damage == "other weights":
        shutil.copy(_qnet_folder(tmp_path / "q") / "model.safetensors", folder / "model.safetensors")
    elif damage == "flipped weights":
        _flip(folder / "model.safetensors")
    elif damage == "stray textnorm":   # the normaliser is in tokenizer.json; a second one is not ours
        TextNormaliser().save(folder)
    elif damage == "no tokenizer":
        (folder / "spiece.model").unlink()
        (folder / "tokenizer.json").unlink()
    elif damage == "label count":
        config = json.loads((folder / "config.json").read_text())
        config["id2label"] = {"0": "instruct", "1": "query-w"}
        (folder / "config.json").write_text(json.dumps(config))
    elif damage == "extra file":
        (folder / "pytorch_model.bin").write_bytes(b"pickle")
    with pytest.raises(InputError) as info:
        DAClassifier.load(folder)
    assert str(folder) in str(info.value)
    assert main(["predict-da", str(folder), "where is the cup"]) == 2
    one_error_line(capsys.readouterr().err, "predict-da")


def _load_measuring_memory(module: str, cls: str, folder: Path) -> tuple[str, int]:
    """(the InputError's line, the growth of the peak resident memory in MB) of `cls.load(folder)` in a
    fresh interpreter (a model built for real would show in its peak memory)."""
    probe = ("import resource, sys\n"
             "from corpus_tools.core.errors import InputError\n"
             f"from {module} import {cls}\n"
             "before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
             f"try:\n    {cls}.load(sys.argv[1])\nexcept InputError as exc:\n    print(exc)\n"
             "print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) // 1024)\n")
    proc = subprocess.run([sys.executable, "-c", probe, str(folder)], capture_output=True, text=True, timeout=120,
                          env=cli_env())
    assert proc.returncode == 0, proc.stderr
    message, grown_mb = proc.stdout.strip().splitlines()
    return message, int(grown_mb)


def test_da_config_asking_for_huge_layers_is_refused_before_any_allocation(da_model: Path, tmp_path: Path) -> None:
    """config.json edited to hidden_size 65,536 (a 16 GiB model): refused by shape against the weights
    on disk, with the process's peak memory far below what building the model would take."""
    folder = tmp_path / "m"
    _copy(da_model, folder)
    config = json.loads((folder / "config.json").read_text())
    config.update(hidden_size=65536, intermediate_size=65536)
    (folder / "config.json").write_text(json.dumps(config))
    marker = json.loads((folder / MARKER).read_text())  # re-sealed, as a folder made by hand would be
    marker["sha256"]["config.json"] = sha256_file(folder / "config.json")
    (folder / MARKER).write_text(json.dumps(marker))
    message, grown_mb = _load_measuring_memory("corpus_tools.perception.classifier", "DAClassifier", folder)
    assert "wrong shape" in message and str(folder) in message
    assert grown_mb < 500  # MB: building the model for real would take 16 GiB and more


def test_da_loader_accepts_the_folder_train_da_wrote(da_model: Path) -> None:
    clf = DAClassifier.load(da_model)
    assert sorted(clf.labels) == sorted(WORDS)
    assert clf.tokenizer.backend_tokenizer.normalizer.normalize_str("Um, OK.") == "okay"


@pytest.mark.parametrize("damage", ["nan weight", "flipped weights", "da folder"])
def test_qnet_loader_refuses_nan_damaged_or_foreign_weights(da_model: Path, tmp_path: Path, damage: str) -> None:
    folder = tmp_path / "q"
    if damage == "da folder":
        _copy(da_model, folder)
    else:
        net = QNetwork(QNetConfig(obs_dim=OBSERVATION_LAYOUT.size, n_actions=9, hidden1=16, hidden2=8))
        if damage == "nan weight":
            with torch.no_grad():
                net.net[0].weight[0, 0] = float("nan")
        net.save(folder)
        if damage == "flipped weights":
            _flip(folder / "model.safetensors", 0.9)
    with pytest.raises(InputError, match=str(folder)):
        QNetwork.load(folder)
    assert QNetwork.load(_qnet_folder(tmp_path / "fine")) is not None


# --------------------------------------------------------------------------- 3. publication

def test_parse_publishes_its_tables_in_one_rename(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "proc"
    assert main(["parse", str(FIXTURE_RAW), "--out", str(out)]) == 0
    renames: list[tuple[str, str]] = []
    real = os.replace

    def replace(src: str, dst: str) -> None:
        renames.append((Path(src).name, Path(dst).name))
        real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    assert main(["parse", str(FIXTURE_RAW), "--out", str(out)]) == 0
    into_place = [r for r in renames if r[1] == "proc"]
    assert len(into_place) == 2 and into_place[1][0].startswith(".proc.stage-")  # old aside, new folder in
    assert not [r for r in renames if r[1].endswith(".parquet") and not r[0].startswith(".")]
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER] + [f"{t}.parquet" for t in TABLES])


def test_concurrent_writer_gets_one_clear_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "proc"
    with staged_dir(out, "parse"):
        assert main(["parse", str(FIXTURE_RAW), "--out", str(out)]) == 2
        assert "another corpus-tools run is writing this output" in one_error_line(capsys.readouterr().err, "parse")
    assert main(["parse", str(FIXTURE_RAW), "--out", str(out)]) == 0
    assert hidden_entries(tmp_path) == []


def test_full_disk_is_one_line_and_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    import pyarrow.parquet as pq

    def full(*args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pq, "write_table", full)
    assert main(["parse", str(FIXTURE_RAW), "--out", str(tmp_path / "proc")]) == 2
    assert "No space left on device" in one_error_line(capsys.readouterr().err, "parse")
    assert list(tmp_path.iterdir()) == []


def test_report_that_is_a_folder_is_refused_before_any_table(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "report").mkdir()
    assert main(["parse", str(FIXTURE_RAW), "--out", str(tmp_path / "proc"), "--report",
                 str(tmp_path / "report")]) == 2
    assert "is a folder" in one_error_line(capsys.readouterr().err, "parse")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_stale_temporaries_of_killed_runs_are_swept(tmp_path: Path) -> None:
    out = tmp_path / "proc"
    for stale in (".proc.stage-abcd1234.tmp", ".proc.old-abcd1234"):
        (tmp_path / stale).mkdir()
        (tmp_path / stale / "moves.parquet").write_bytes(b"half")
    (tmp_path / ".proc.lock").write_bytes(b"")  # left by a SIGKILL; the kernel released its lock
    (tmp_path / ".procx.stage-abcd1234.tmp").mkdir()  # another target's: not ours to remove
    assert main(["parse", str(FIXTURE_RAW), "--out", str(out)]) == 0
    assert [p.name for p in hidden_entries(tmp_path)] == [".procx.stage-abcd1234.tmp"]


def test_recording_removes_temporaries_of_killed_writers_only(tmp_path: Path) -> None:
    import fcntl

    out = tmp_path / "run.mcap"
    dead, alive = tmp_path / ".run.mcap.deadbeef.tmp", tmp_path / ".run.mcap.alive123.tmp"
    dead.write_bytes(b"x" * 1000)
    alive.write_bytes(b"y")
    fd = os.open(alive, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # a writer still at work
    try:
        assert main(["record", "--policy", "rule", "--episodes", "1", "--out", str(out)]) == 0
    finally:
        os.close(fd)
    assert out.is_file() and not dead.exists() and alive.exists()


def test_new_folders_get_the_umask_mode(tmp_path: Path) -> None:
    probe = tmp_path / "probe"
    probe.mkdir()
    for name in ("corpus", "proc"):
        with staged_dir(tmp_path / name, "synth") as tmp:
            (tmp / "f.txt").write_text("x")
        assert (tmp_path / name).stat().st_mode == probe.stat().st_mode


# --------------------------------------------------------------------------- 4. inputs

@pytest.mark.parametrize("size", ["0", "-1"])
def test_predict_da_refuses_non_positive_batch_sizes(da_model: Path, size: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["predict-da", str(da_model), "yes", "--batch-size", size]) == 2
    assert "--batch-size" in one_error_line(capsys.readouterr().err, "predict-da")


def test_predict_da_gives_no_label_to_missing_or_empty_text(da_model: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["predict-da", str(da_model), ""]) == 2
    one_error_line(capsys.readouterr().err, "predict-da")
    pd.DataFrame({"text": ["yes that is it", None, "  ", "where is the ball"]}).to_parquet(tmp_path / "in.parquet")
    assert main(["predict-da", str(da_model), "--input", str(tmp_path / "in.parquet"),
                 "--out", str(tmp_path / "pred.parquet")]) == 0
    pred = pd.read_parquet(tmp_path / "pred.parquet")
    assert pred["pred_label"].isna().tolist() == [False, True, True, False]
    assert pred["pred_prob"].isna().tolist() == [False, True, True, False]
    assert pred["pred_prob"].dropna().between(1 / len(WORDS), 1).all()


def _bad_da_tables() -> dict[str, tuple[pd.DataFrame, str]]:
    good = da_table(60)
    mostly_unlabelled = good.assign(label=[None if i % 5 < 3 else lab for i, lab in enumerate(good["label"])])
    variants = good.assign(label=[lab.upper() if i % 3 == 0 else lab for i, lab in enumerate(good["label"])])
    spaced = good.assign(label=[lab + " " if i % 3 == 0 else lab for i, lab in enumerate(good["label"])])
    split = np.resize(["train"] * 8 + ["val", "test"], len(good))
    only_test = good.assign(split=split, label=np.where(split == "test", "reply-w", good["label"]))
    many = pd.DataFrame({"text": [f"utterance {i}" for i in range(10_000)], "label": [f"c{i}" for i in range(10_000)]})
    return {"60% missing labels": (mostly_unlabelled, "lack a text or label"),
            "int text": (good.assign(text=range(len(good))), "non-text values"),
            "list text": (good.assign(text=[["a", "b"]] * len(good)), "non-text values"),
            "case variants": (variants, "differ only in case"),
            "space variants": (spaced, "leading or trailing spaces"),
            "label only in test": (only_test, "only outside the training split"),
            "10,000 one-row classes": (many, "distinct labels")}


@pytest.mark.parametrize("case", list(_bad_da_tables()))
def test_train_da_refuses_unusable_tables(tmp_path: Path, case: str, capsys: pytest.CaptureFixture[str]) -> None:
    df, reason = _bad_da_tables()[case]
    path = tmp_path / "t.parquet"
    df.to_parquet(path)
    assert main(["train-da", "--data", str(path), "--out", str(tmp_path / "m")]) == 2
    line = one_error_line(capsys.readouterr().err, "train-da")
    assert reason in line and str(path) in line
    assert not (tmp_path / "m").exists()


def test_parse_refuses_fifo_and_devices_without_hanging(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    shutil.copytree(FIXTURE_RAW, raw)
    os.mkfifo(raw / "pipe.eaf")
    done = run_cli("parse", raw, "--out", tmp_path / "a", timeout=120)
    assert done.returncode == 2 and "not a regular file" in one_error_line(done.stderr, "parse")
    (raw / "pipe.eaf").unlink()
    (raw / "zero.eaf").symlink_to("/dev/zero")
    done = run_cli("parse", raw, "--out", tmp_path / "b", timeout=120)
    assert done.returncode == 2 and "zero.eaf" in one_error_line(done.stderr, "parse")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_parse_reads_eaf_in_any_case_and_logs_what_it_skips(tmp_path: Path,
                                                            caplog: pytest.LogCaptureFixture) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    eafs = sorted(FIXTURE_RAW.glob("*.eaf"))
    shutil.copy(eafs[0], raw / "a.EAF")
    shutil.copy(eafs[1], raw / "b.eaf")
    shutil.copy(eafs[2], raw / ".hidden.eaf")
    shutil.copy(eafs[2], raw / ".eaf")
    (raw / "sub").mkdir()
    shutil.copy(eafs[3], raw / "sub" / "c.eaf")
    with caplog.at_level("INFO"):
        assert main(["parse", str(raw), "--out", str(tmp_path / "proc")]) == 0
    assert read_df(tmp_path / "proc" / "sessions.parquet", "sessions")["session_id"].tolist() == ["a", "b"]
    assert any(".hidden.eaf" in r.message and "sub/" in r.message for r in caplog.records)


def test_parse_refuses_one_session_under_two_names(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    raw = tmp_path / "raw"
    shutil.copytree(FIXTURE_RAW, raw)
    shutil.copy(raw / "session_000.eaf", raw / "copy_of_session_000.eaf")
    assert main(["parse", str(raw), "--out", str(tmp_path / "proc")]) == 2
    assert "same content as" in one_error_line(capsys.readouterr().err, "parse")


def test_config_files_are_read_strictly(tmp_path: Path) -> None:
    dup = tmp_path / "dup.yaml"
    dup.write_text("inventory:\n  types: [cup]\ninventory:\n  types: [ball]\n")
    with pytest.raises(InputError, match="duplicate key 'inventory'"):
        load_yaml(dup)
    with pytest.raises(InputError, match="Inventory.types must be a list"):
        corpus_config_from_dict({"inventory": {"types": "cup"}}, "cfg.yaml")


SNAKEMAKE = Path(sys.executable).parent / "snakemake"


@pytest.mark.skipif(not SNAKEMAKE.is_file(), reason="snakemake is not installed in this environment")
@pytest.mark.parametrize(("override", "reason"), [
    ("recrod: {episodes: 3}\n", "unknown key(s) ['recrod']"),
    ("seeds: [0, 1, 2]\nseeds: [3]\n", "duplicate key 'seeds'"),
    ('corpus: ".."\n', "does not match"),
    ("seeds: [0, 0, 1]\n", "non-unique"),
    ("raw_dir: data/raw/nowhere\n", "holds no .eaf or .anvil files"),
    ("train_da: {epochs: true}\n", "train_da.epochs: expected an integer, got true"),
    ('dagger: {lr: "fast"}\n', 'dagger.lr: expected a number, got "fast"'),
    ("record: {episodes: 0}\n", "bad record section: episodes must be an integer >= 1"),
    ("dqn: {train_every_steps: 4}\n", "(on the paper preset): bad dqn section: set exactly one of"),
], ids=["unknown key", "duplicate key", "corpus ..", "duplicate seeds", "missing raw_dir", "type int", "type float",
        "value", "value on a preset"])
def test_pipeline_config_is_validated_before_any_job(tmp_path: Path, override: str, reason: str) -> None:
    """Snakemake refuses a bad config before any job: one line on stderr, exit status 2, no output."""
    copy_workflow(tmp_path)
    (tmp_path / "bad.yaml").write_text(override)
    done = subprocess.run([str(SNAKEMAKE), "-n", "--configfile", "bad.yaml"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300, check=False, env=cli_env())
    assert done.returncode == 2, (done.stdout + done.stderr)[-3000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("config error: ") and reason in lines[0], done.stderr[-3000:]
    assert not (tmp_path / "data" / "processed").exists()


def test_record_and_experts_refuse_bad_options_and_files(da_model: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "r.mcap")
    assert main(["record", "--policy", "rule", "--max-turns", "0", "--out", out]) == 2
    assert "max_turns" in one_error_line(capsys.readouterr().err, "record")
    assert main(["record", "--policy", f"qnet:{da_model}", "--out", out]) == 2  # a DA folder is no Q-network
    one_error_line(capsys.readouterr().err, "record")
    (tmp_path / "expert.json").write_bytes(b'{"format": "\xff\xfe"}')
    with pytest.raises(InputError, match="expert.json"):
        CorpusExpert.load(tmp_path / "expert.json")
    assert main(["record", "--policy", f"expert:{tmp_path / 'expert.json'}", "--out", out]) == 2
    one_error_line(capsys.readouterr().err, "record")
    assert list(tmp_path.glob("*.mcap")) == []


# --------------------------------------------------------------------------- 5. integrity at rest

def _flips(data: bytes, n: int, seed: int) -> list[bytes]:
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        b = bytearray(data)
        b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        out.append(bytes(b))
    return out


def test_no_single_bit_flip_in_a_table_reads_back_as_other_values(tables_dir: Path, tmp_path: Path) -> None:
    src = tables_dir / "moves.parquet"
    reference = read_df(src, "moves")
    refused = 0
    for i, data in enumerate(_flips(src.read_bytes(), 200, seed=0)):
        path = tmp_path / f"f{i}.parquet"
        path.write_bytes(data)
        try:
            flipped = read_df(path, "moves")
        except InputError:
            refused += 1
        else:
            pd.testing.assert_frame_equal(flipped, reference)  # a flip in unused bytes: same values
        path.unlink()
    assert refused >= 150  # nearly every byte of a zstd Parquet file matters


def test_mcap_flips_outside_chunks_are_detected(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    with TrajectoryWriter(path, {"corpus": "x", "config_hash": "h", "seed": 0}) as writer:
        for i in range(50):
            writer.log("/eld/utterance", log_message(i * 10, "ELD", f"hello {i}", "episode", i), i * 10)
    data = path.read_bytes()
    meta_at = data.index(b"config_hash")  # the metadata record, outside every chunk
    summary_at = len(data) - 60  # in the summary section, before the footer
    for at in (meta_at, summary_at):
        damaged = bytearray(data)
        damaged[at] ^= 0x01
        path.write_bytes(bytes(damaged))
        with pytest.raises(InputError, match="CRC"):
            read_mcap(path)
        with pytest.raises(InputError, match="CRC"):
            read_metadata(path)
    path.write_bytes(data)
    assert len(read_mcap(path)) == 50


# --------------------------------------------------------------------------- 6. terminal safety

NASTY = "\x1b[2J\x1b]0;owned\x07hello\x00 \u202eevil"


def test_terminal_safe_escapes_everything_a_terminal_interprets() -> None:
    safe = terminal_safe(NASTY + "\nnext")
    assert not any(ord(c) < 32 or 0x7f <= ord(c) <= 0x9f or c == "\u202e" for c in safe)
    assert "\\x1b[2J" in safe and "\\x00" in safe and "\\n" in safe and "hello" in safe
    assert "\x1b" not in str(InputError(NASTY, "bad"))


def test_predict_da_echoes_input_terminal_safe(da_model: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["predict-da", str(da_model), NASTY]) == 0
    printed = capsys.readouterr().out
    assert "\x1b" not in printed and "\x00" not in printed and "\\x1b[2J" in printed
    assert printed.count("\n") == 1


def test_chat_echoes_input_terminal_safe() -> None:
    perceiver = Perceiver(lambda texts: ["instruct"] * len(texts), ActionExtractor(Lexicon.from_inventory(INV)), INV)
    out = io.StringIO()
    chat(io.StringIO(NASTY + "\nquit\n"), out, RulePolicy(), perceiver, INV, parse_goal("red-cup@drawer", INV))
    text = out.getvalue()
    assert "\x1b" not in text and "\x00" not in text and "\u202e" not in text and "\\x1b[2J" in text


def test_predict_output_table_keeps_the_text_as_given(da_model: Path, tmp_path: Path) -> None:
    """Escaping is for the terminal only: a written table holds the original text."""
    pd.DataFrame({"text": [NASTY]}).to_parquet(tmp_path / "in.parquet")
    assert main(["predict-da", str(da_model), "--input", str(tmp_path / "in.parquet"),
                 "--out", str(tmp_path / "out.parquet")]) == 0
    assert pd.read_parquet(tmp_path / "out.parquet")["text"].tolist() == [NASTY]


def test_sigterm_finishes_a_recording_and_leaves_no_temporary(tmp_path: Path) -> None:
    """SIGTERM (a cancelled Snakemake job) is handled like Ctrl-C: a finished MCAP, no temporary."""
    out = tmp_path / "run.mcap"
    proc = subprocess.Popen(cli_command("record", "--policy", "rule", "--episodes", "10000000", "--out", out),
                            env=cli_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not any(p.stat().st_size > 100_000 for p in tmp_path.glob(".run.mcap.*.tmp")):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in stderr
    assert read_metadata(out)["complete"] == "false" and hidden_entries(tmp_path) == []


def test_snakemake_timestamp_in_a_published_folder_is_not_foreign(tmp_path: Path) -> None:
    """Snakemake adds `.snakemake_timestamp` to directory() outputs after the job: the folder still
    verifies, and the stage may still replace it."""
    from corpus_tools.core.tables import staged_dir, verify_dir

    out = tmp_path / "model"
    with staged_dir(out, "fit-simulator") as tmp:
        (tmp / "weights.bin").write_bytes(b"w")
    (out / ".snakemake_timestamp").write_bytes(b"")
    verify_dir(out, "fit-simulator", ["weights.bin"])
    with staged_dir(out, "fit-simulator") as tmp:
        (tmp / "weights.bin").write_bytes(b"v")
    assert (out / "weights.bin").read_bytes() == b"v"


def test_qnet_config_asking_for_huge_layers_is_refused_before_any_allocation(tmp_path: Path) -> None:
    """A Q-network config.json edited to 100,000 units per layer (a 40 GB network) beside its own
    weights: refused by shape, with the process's peak memory far below what building it would take."""
    folder = _qnet_folder(tmp_path / "q")
    meta = json.loads((folder / "config.json").read_text())
    meta["qnet"].update(hidden1=100_000, hidden2=100_000)
    (folder / "config.json").write_text(json.dumps(meta))
    message, grown_mb = _load_measuring_memory("corpus_tools.policy.qnet", "QNetwork", folder)
    assert "wrong shape" in message and str(folder) in message
    assert grown_mb < 500  # MB
