"""Fault tests: stages killed at chosen and at racing moments leave no half-written output, a
rerun reproduces an uninterrupted run byte for byte, an interrupted recording is a finished MCAP
file, and model folders are loaded from safetensors/JSON only (never by unpickling).

Kill points come two ways. Injected: a small driver replaces `os.replace` and
`pyarrow.parquet.write_table` in the stage's own interpreter and SIGKILLs itself at the k-th of
these write events (for a Parquet write, after truncating the half-written temporary file), so
every step of the write protocol is hit exactly. Racing: the real CLI in a subprocess is
SIGKILLed (or SIGINTed) as soon as its temporary output appears, as a user's Ctrl-C or a
scheduler's kill would come.
"""

from __future__ import annotations

import json
import pickle
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from conftest import (
    DA_EPOCHS,
    FIXTURE_RAW,
    TABLE_NAMES,
    PipelineRun,
    cli_command,
    cli_env,
    hidden_entries,
    run_cli,
    visible_files,
)

from corpus_tools.cli import main
from corpus_tools.core.errors import InputError
from corpus_tools.core.mcap_io import read_mcap, read_metadata
from corpus_tools.core.tables import MARKER, read_df
from corpus_tools.perception.classifier import DAClassifier
from corpus_tools.perception.extractor import Lexicon
from corpus_tools.policy.policies import CorpusExpert, QPolicy, load_policy
from corpus_tools.policy.qnet import QNetwork
from corpus_tools.simulator.bc_user import BCUser

#: Runs a CLI stage with `os.replace` and `pq.write_table` instrumented: every call is appended
#: to the event log (number, kind, target); at event number `kill_at` the process SIGKILLs itself
#: (before a rename; after a Parquet write, with the temporary file cut to half its size).
#: kill_at = 0 only logs (the uninterrupted reference run).
KILL_DRIVER = r"""
import json, os, signal, sys
import pyarrow.parquet as pq

log_path, kill_at, argv = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
log = open(log_path, "a", encoding="utf-8")
count = 0

def event(kind, target):
    global count
    count += 1
    log.write(json.dumps([count, kind, str(target)]) + "\n")
    log.flush()
    return count == kill_at

real_replace, real_write = os.replace, pq.write_table

def replace(src, dst, *args, **kwargs):
    if event("replace", dst):
        os.kill(os.getpid(), signal.SIGKILL)
    return real_replace(src, dst, *args, **kwargs)

def write_table(table, where, *args, **kwargs):
    real_write(table, where, *args, **kwargs)
    if event("write", where):
        with open(where, "r+b") as fh:
            fh.truncate(os.path.getsize(where) // 2)
        os.kill(os.getpid(), signal.SIGKILL)

os.replace, pq.write_table = replace, write_table
from corpus_tools.cli import main
sys.exit(main(argv))
"""

KILLED = -signal.SIGKILL


def run_with_kill(argv: list[str], kill_at: int, events: Path, cwd: Path) -> int:
    """Run `corpus-tools <argv>` under KILL_DRIVER; its exit status (-9 when the kill fired)."""
    cmd = [sys.executable, "-c", KILL_DRIVER, str(events), str(kill_at), json.dumps(argv)]
    return subprocess.run(cmd, cwd=cwd, env=cli_env(), capture_output=True, timeout=120).returncode


def read_events(path: Path) -> list[tuple[int, str, str]]:
    return [tuple(json.loads(line)) for line in path.read_text(encoding="utf-8").splitlines()]


def snapshot(paths: dict[str, Path]) -> dict[str, bytes]:
    return {name: p.read_bytes() for name, p in paths.items()}


def parse_outputs(out: Path, report: Path) -> dict[str, Path]:
    return {**{t: out / f"{t}.parquet" for t in TABLE_NAMES}, "report": report}


def assert_only_old_or_new(out: Path, report: Path, versions: list[dict[str, bytes]]) -> None:
    """Every parse output present is complete: readable with its schema and byte-equal to one of
    `versions` (the previous outputs, the new ones); nothing else is visible; temporaries are hidden."""
    if out.exists():
        assert [p.name for p in visible_files(out)] == sorted(f"{t}.parquet" for t in TABLE_NAMES
                                                              if (out / f"{t}.parquet").exists())
        assert [p.name for p in hidden_entries(out)] == [MARKER]
    for name, path in parse_outputs(out, report).items():
        if not path.exists():
            continue
        data = path.read_bytes()
        assert any(data == v[name] for v in versions), f"{path.name} is neither the old nor the new version"
        if name == "report":
            json.loads(data)
        else:
            assert len(read_df(path, name)) > 0
    for entry in hidden_entries(out.parent):
        assert is_leftover(entry), entry


def is_leftover(entry: Path) -> bool:
    """What a killed stage may leave beside its output: hidden temporaries (swept by the next run),
    the lock file, or the previous output renamed aside."""
    return entry.name.endswith((".tmp", ".lock")) or ".old-" in entry.name


# --------------------------------------------------------------------------- parse, injected kills

def test_parse_killed_at_every_rename_and_mid_write_then_rerun_matches(tmp_path: Path) -> None:
    """Fresh output folder: killed before each rename and while writing the first Parquet file,
    `parse` leaves either no output folder or the complete one; a rerun gives the reference bytes."""
    argv = ["parse", str(FIXTURE_RAW), "--out", "proc", "--report", "report.json"]
    ref_dir = tmp_path / "reference"
    ref_dir.mkdir()
    assert run_with_kill(argv, 0, tmp_path / "ref.events", ref_dir) == 0
    reference = snapshot(parse_outputs(ref_dir / "proc", ref_dir / "report.json"))
    events = read_events(tmp_path / "ref.events")
    kinds = [kind for _, kind, _ in events]
    assert kinds.count("write") == len(TABLE_NAMES)
    points = [n for n, kind, _ in events if kind == "replace"] + [kinds.index("write") + 1]
    for k in points:
        cwd = tmp_path / f"kill_{k:02d}"
        cwd.mkdir()
        assert run_with_kill(argv, k, cwd / "events", cwd) == KILLED, f"event {k} did not fire"
        out, report = cwd / "proc", cwd / "report.json"
        assert_only_old_or_new(out, report, [reference])
        if out.exists():  # the folder appears in one rename, complete
            assert all((out / f"{t}.parquet").exists() for t in TABLE_NAMES)
        assert main(argv[:2] + ["--out", str(out), "--report", str(report)]) == 0
        assert snapshot(parse_outputs(out, report)) == reference


def test_parse_killed_while_replacing_older_tables(tmp_path: Path) -> None:
    """Existing output folder: the new tables are published as one folder (old folder renamed
    aside, new one in); a kill at any rename leaves the old or the new set whole (or, between the
    two folder renames, no folder and the old one aside), never a mixture; a rerun gives the new."""
    old_raw = tmp_path / "old_raw"
    old_raw.mkdir()
    for eaf in sorted(FIXTURE_RAW.glob("*.eaf"))[:2]:
        shutil.copy(eaf, old_raw / eaf.name)
    argv = ["parse", str(FIXTURE_RAW), "--out", "proc", "--report", "report.json"]
    ref_dir = tmp_path / "reference"
    ref_dir.mkdir()
    assert run_with_kill(argv, 0, tmp_path / "ref.events", ref_dir) == 0
    new = snapshot(parse_outputs(ref_dir / "proc", ref_dir / "report.json"))
    cwd = tmp_path / "probe"
    cwd.mkdir()
    assert main(["parse", str(old_raw), "--out", str(cwd / "proc"), "--report", str(cwd / "report.json")]) == 0
    old = snapshot(parse_outputs(cwd / "proc", cwd / "report.json"))
    assert all(old[name] != new[name] for name in old)
    assert run_with_kill(argv, 0, cwd / "events", cwd) == 0  # count the events of a replacing run
    events = read_events(cwd / "events")
    into_out = [n for n, kind, target in events
                if kind == "replace" and not any(part.startswith(".") for part in Path(target).parts)]
    assert len(into_out) == 2  # the folder in one rename, then the report
    for k in [n for n, kind, _ in events if kind == "replace"]:
        cwd = tmp_path / f"kill_{k:02d}"
        cwd.mkdir()
        assert main(["parse", str(old_raw), "--out", str(cwd / "proc"), "--report", str(cwd / "report.json")]) == 0
        assert run_with_kill(argv, k, cwd / "events", cwd) == KILLED, f"event {k} did not fire"
        out, report = cwd / "proc", cwd / "report.json"
        assert_only_old_or_new(out, report, [old, new])
        if out.exists():
            assert all((out / f"{t}.parquet").exists() for t in TABLE_NAMES)
        else:
            aside = [p / "proc" for p in hidden_entries(cwd) if p.name.startswith(".proc.old-")]
            assert [snapshot({t: p / f"{t}.parquet" for t in TABLE_NAMES}) for p in aside] == [
                {t: old[t] for t in TABLE_NAMES}]
        assert main(argv[:2] + ["--out", str(out), "--report", str(report)]) == 0
        assert snapshot(parse_outputs(out, report)) == new


def folder_content(folder: Path) -> dict[str, bytes]:
    """relative path -> bytes of every file; metrics.json without its wall-time field."""
    content = {}
    for path in visible_files(folder):
        data = path.read_bytes()
        if path.name == "metrics.json":
            metrics = json.loads(data)
            metrics.pop("wall_time_s", None)
            data = json.dumps(metrics, sort_keys=True).encode()
        content[path.relative_to(folder).as_posix()] = data
    return content


def test_model_folder_killed_while_being_replaced(pipeline_runs: tuple[PipelineRun, PipelineRun],
                                                  tmp_path: Path) -> None:
    """A model folder is published by renaming the old one aside, then the new one in. Killed
    before either rename, the output is the old folder, whole, or (between the two) absent with
    the old one kept hidden beside it; never a mixture. A rerun publishes the new folder."""
    run_a = pipeline_runs[0]
    previous = run_a.out / "models" / "simulator"  # trained with more epochs: differs from the new one

    def setup(name: str) -> Path:
        out = tmp_path / name / "simulator"
        shutil.copytree(previous, out)
        return out

    def argv(out: Path) -> list[str]:
        return ["fit-simulator", "--tables", str(run_a.out / "proc"), "--out", str(out), "--epochs", "1"]

    counted = setup("count")
    assert run_with_kill(argv(counted), 0, tmp_path / "count.events", tmp_path) == 0
    new, old = folder_content(counted), folder_content(previous)
    assert new != old
    points = [n for n, kind, target in read_events(tmp_path / "count.events")
              if kind == "replace" and Path(target).name == "simulator"]
    assert len(points) == 2  # old folder aside, new folder in
    for k in points:
        out = setup(f"kill_{k:02d}")
        assert run_with_kill(argv(out), k, tmp_path / f"kill_{k:02d}.events", tmp_path) == KILLED
        if out.exists():
            assert folder_content(out) == old
        else:
            aside = [p / "simulator" for p in hidden_entries(out.parent) if p.name.startswith(".simulator.old-")]
            assert [folder_content(p) for p in aside] == [old]
        assert main(argv(out)) == 0
        assert folder_content(out) == new


# --------------------------------------------------------------------------- racing kills

def wait_for(condition: Callable[[], bool], proc: subprocess.Popen, timeout: float = 120) -> bool:
    """Poll `condition` every millisecond until it holds (True) or `proc` has ended (then: whether
    it holds now)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        if proc.poll() is not None:
            return condition()
        time.sleep(0.001)
    proc.kill()
    raise AssertionError("timed out waiting for the stage")


def tmp_dirs(parent: Path, name: str) -> list[Path]:
    return [p for p in hidden_entries(parent) if p.name.startswith(f".{name}.") and p.is_dir()]


def n_tables_in_tmp(parent: Path, name: str) -> int:
    return sum(1 for d in tmp_dirs(parent, name) for p in d.glob("*.parquet") if not p.name.startswith("."))


@pytest.mark.parametrize("moment", ["temporary folder appears", "two tables written"])
def test_parse_paper_corpus_sigkilled_mid_write(paper_corpus: Path, tmp_path: Path, moment: str) -> None:
    """The real CLI on the paper-scale corpus, SIGKILLed while it builds its output folder: no
    output folder, only hidden temporaries; a rerun gives the reference tables."""
    ref = tmp_path / "reference"
    assert main(["parse", str(paper_corpus), "--out", str(ref)]) == 0
    reference = {t: (ref / f"{t}.parquet").read_bytes() for t in TABLE_NAMES}
    ready = {"temporary folder appears": lambda: bool(tmp_dirs(tmp_path, "proc")),
             "two tables written": lambda: n_tables_in_tmp(tmp_path, "proc") >= 2}[moment]
    out = tmp_path / "proc"
    for _ in range(3):  # the stage may win the race (finish between the check and the kill)
        proc = subprocess.Popen(cli_command("parse", paper_corpus, "--out", out), env=cli_env(),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        hit = wait_for(ready, proc)
        proc.kill()
        if proc.wait() == KILLED and hit:
            break
        shutil.rmtree(out, ignore_errors=True)
    else:
        pytest.fail("the stage finished before every kill; the race was lost three times")
    assert not out.exists()
    assert all(is_leftover(p) for p in hidden_entries(tmp_path))
    assert main(["parse", str(paper_corpus), "--out", str(out)]) == 0
    assert {t: (out / f"{t}.parquet").read_bytes() for t in TABLE_NAMES} == reference


def test_train_da_sigkilled_mid_training_then_rerun_matches(pipeline_runs: tuple[PipelineRun, PipelineRun],
                                                            tmp_path: Path) -> None:
    """train-da killed while training leaves no model folder; the rerun equals the pipeline's model
    (same table, same arguments) byte for byte, apart from the wall-time field of metrics.json."""
    run_a = pipeline_runs[0]
    (tmp_path / "out").mkdir(parents=True)
    shutil.copy(run_a.out / "da_train.parquet", tmp_path / "out" / "da_train.parquet")
    args = ("train-da", "--data", "out/da_train.parquet", "--out", "out/models/da_classifier",
            "--epochs", str(DA_EPOCHS))
    models = tmp_path / "out" / "models"
    proc = subprocess.Popen(cli_command(*args), cwd=tmp_path, env=cli_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    hit = wait_for(lambda: models.is_dir() and any((d / "spiece.model").exists()
                                                   for d in tmp_dirs(models, "da_classifier")), proc)
    proc.kill()
    assert hit and proc.wait() == KILLED
    assert not (models / "da_classifier").exists()
    assert all(p.name.startswith(".da_classifier.") for p in hidden_entries(models))
    done = run_cli(*args, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    ours = models / "da_classifier"
    assert [p.name for p in hidden_entries(ours)] == [MARKER]
    assert folder_content(ours) == folder_content(run_a.out / "models" / "da_classifier")


# --------------------------------------------------------------------------- MCAP recordings

def start_recording(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    """`record` of far more rule-policy episodes than the test waits for."""
    out = tmp_path / "rec" / "run.mcap"
    proc = subprocess.Popen(cli_command("record", "--policy", "rule", "--episodes", "10000000", "--seed", "0",
                                        "--out", out), env=cli_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    return proc, out


def recording_tmp(out: Path) -> list[Path]:
    return [p for p in hidden_entries(out.parent) if p.name.startswith(f".{out.name}.")]


def tmp_size_over(out: Path, size: int) -> bool:
    """The recording's temporary file exists and is larger than `size` bytes (chunks written)."""
    try:
        return out.parent.is_dir() and any(p.stat().st_size > size for p in recording_tmp(out))
    except FileNotFoundError:  # renamed between listing and stat
        return False


@pytest.mark.parametrize("moment", ["writer just opened", "chunks flushed"])
def test_record_sigint_leaves_finished_mcap(tmp_path: Path, moment: str) -> None:
    """Ctrl-C during a long recording: exit status 130 and a finished, CRC-valid MCAP file whose
    status metadata says it is incomplete, holding every message written; no temporary left."""
    proc, out = start_recording(tmp_path)
    wait_for(lambda: tmp_size_over(out, 0 if moment == "writer just opened" else 200_000), proc)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr[-2000:]
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == "corpus-tools record: interrupted"
    assert out.is_file() and recording_tmp(out) == []
    meta = read_metadata(out)
    assert meta["complete"] == "false" and meta["end_reason"] == "KeyboardInterrupt"
    df = read_mcap(out, validate_crcs=True)
    assert int(meta["messages"]) == len(df)
    events = [m["event"] for m in df.loc[df["topic"] == "/episode", "message"]]
    starts, ends = events.count("start"), events.count("end")
    assert ends <= starts <= ends + 1
    if moment == "chunks flushed":
        assert ends >= 10


def test_interrupt_while_a_chunk_is_compressed_leaves_a_consistent_file(tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C lands wherever the recording is; the longest C call is compressing a chunk. The
    interrupt is made to arrive exactly there: the file left behind, if any, must read back
    every message its status record counts (not an index that silently hides them)."""
    import zstandard

    real = zstandard.compress
    calls = []

    def interrupted_compress(data: bytes, *args: object, **kwargs: object) -> bytes:
        calls.append(len(data))
        if len(calls) == 1:
            raise KeyboardInterrupt
        return real(data, *args, **kwargs)

    monkeypatch.setattr(zstandard, "compress", interrupted_compress)
    out = tmp_path / "run.mcap"
    assert main(["record", "--policy", "rule", "--episodes", "3000", "--seed", "0", "--out", str(out)]) == 130
    assert calls, "no chunk was compressed: the recording was too short to test"
    if out.exists():
        meta = read_metadata(out)
        assert len(read_mcap(out, validate_crcs=True)) == int(meta["messages"])
    assert recording_tmp(out) == []


def test_record_sigkill_leaves_no_mcap(tmp_path: Path) -> None:
    """A SIGKILL cannot be caught: the output name never appears, only the hidden temporary."""
    proc, out = start_recording(tmp_path)
    wait_for(lambda: tmp_size_over(out, 200_000), proc)
    proc.kill()
    proc.communicate(timeout=60)
    assert proc.returncode == KILLED
    assert not out.exists()
    assert [p.name.endswith(".tmp") for p in recording_tmp(out)] == [True]


# --------------------------------------------------------------------------- no pickle

PICKLE_SUFFIXES = {".bin", ".pt", ".pth", ".pkl", ".pickle", ".ckpt", ".joblib"}


def test_model_outputs_hold_no_pickle_files(pipeline_runs: tuple[PipelineRun, PipelineRun]) -> None:
    models = pipeline_runs[0].out / "models"
    files = visible_files(models)
    assert {p.suffix for p in files} & PICKLE_SUFFIXES == set()
    weights = [p for p in files if p.suffix == ".safetensors"]
    assert {p.parent.name for p in weights} >= {"da_classifier", "simulator", "ckpt_01"}
    for path in files:  # nothing else carries pickle's protocol-2+ header either
        assert path.read_bytes()[:2] not in {b"\x80\x02", b"\x80\x03", b"\x80\x04", b"\x80\x05"}, path


def _refuse(*args: object, **kwargs: object) -> None:
    raise AssertionError("a model loader tried to unpickle")


class _RefusingUnpickler(pickle.Unpickler):
    """Stays a class (code may subclass pickle.Unpickler on import) but cannot be instantiated."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        _refuse()


@pytest.fixture
def no_unpickling(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every unpickling route raise: torch.load, pickle.load / loads / Unpickler."""
    for module, name in ((torch, "load"), (pickle, "load"), (pickle, "loads")):
        monkeypatch.setattr(module, name, _refuse)
    monkeypatch.setattr(pickle, "Unpickler", _RefusingUnpickler)


def test_loaders_never_unpickle(pipeline_runs: tuple[PipelineRun, PipelineRun], no_unpickling: None) -> None:
    models = pipeline_runs[0].out / "models"
    classifier = DAClassifier.load(models / "da_classifier")
    assert classifier.predict(["where is the red cup"])[0] in classifier.labels
    assert BCUser.load(models / "simulator") is not None
    net = QNetwork.load(models / "dagger" / "ckpt_03")
    assert sum(p.numel() for p in net.parameters()) > 0
    assert QPolicy.load(models / "dagger" / "ckpt_03").net is not None
    assert load_policy(f"qnet:{models / 'dagger' / 'ckpt_01'}") is not None
    assert CorpusExpert.load(models / "dagger" / "expert.json").n_rows > 0
    assert Lexicon.load(models / "extractor" / "lexicon.json") is not None


def _swap_weights_for_pickle(src: Path, dst: Path) -> Path:
    """A copy of a model folder whose safetensors weights are replaced by torch.save pickles."""
    shutil.copytree(src, dst)
    (dst / "model.safetensors").unlink()
    for name in ("pytorch_model.bin", "model.pt"):
        torch.save({"weight": torch.zeros(2)}, dst / name)
    return dst


def test_loaders_refuse_pickle_only_folders(pipeline_runs: tuple[PipelineRun, PipelineRun], tmp_path: Path,
                                            no_unpickling: None) -> None:
    """Without model.safetensors a folder is refused with an InputError, never unpickled."""
    models = pipeline_runs[0].out / "models"
    for loader, src in ((DAClassifier.load, models / "da_classifier"), (BCUser.load, models / "simulator"),
                        (QNetwork.load, models / "dagger" / "ckpt_03")):
        folder = _swap_weights_for_pickle(src, tmp_path / f"{src.parent.name}_{src.name}")
        with pytest.raises(InputError, match="safetensors"):
            loader(folder)


@pytest.mark.parametrize("folder", ["da_classifier", "simulator", "dagger/ckpt_03"])
def test_truncated_weights_are_a_clean_error(pipeline_runs: tuple[PipelineRun, PipelineRun], tmp_path: Path,
                                             folder: str) -> None:
    """A weights file cut short (a copy interrupted, a full disk) is an InputError naming the
    folder or file, not a library traceback."""
    loader = {"da_classifier": DAClassifier.load, "simulator": BCUser.load, "dagger/ckpt_03": QNetwork.load}[folder]
    copy = tmp_path / "model"
    shutil.copytree(pipeline_runs[0].out / "models" / folder, copy)
    weights = copy / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])
    with pytest.raises(InputError, match=str(copy)):
        loader(copy)
