"""Hardening, round two: one group per kind of failure the second probe found. Outputs are
published whole or not at all and replace only what the stage wrote itself; OS errors, damaged
and out-of-range input are one line and exit status 2; what reaches a terminal is escaped."""

from __future__ import annotations

import errno
import os
import resource
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from conftest import FIXTURE_RAW, cli_command, cli_env, copy_workflow, hidden_entries
from eaf_builder import EafBuilder
from test_hardening import one_error_line

from corpus_tools.cli import main
from corpus_tools.core import tables
from corpus_tools.core.config import CorpusConfig
from corpus_tools.core.errors import InputError
from corpus_tools.core.mcap_io import TrajectoryWriter, read_metadata
from corpus_tools.core.tables import read_df, read_marker
from corpus_tools.corpus.parse import parse_corpus, write_tables


@pytest.fixture(scope="module")
def parsed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("parsed") / "tables"
    write_tables(parse_corpus(FIXTURE_RAW, CorpusConfig()), out)
    return out


def _fail_on_nth_write(monkeypatch: pytest.MonkeyPatch, n: int, err: int = errno.ENOSPC) -> None:
    """`tables.atomic_write_table`'s n-th call (1-based) fails as a full disk would."""
    real = tables.atomic_write_table
    calls = {"n": 0}

    def write(table, path):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == n:
            raise tables.os_error(path, OSError(err, os.strerror(err)))
        real(table, path)

    monkeypatch.setattr(tables, "atomic_write_table", write)


# --------------------------------------------------------------------------- 1. split: one run, whole

def test_split_full_disk_after_the_first_table_keeps_the_previous_run(parsed: Path, tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "split"
    data = str(parsed / "da_examples.parquet")
    assert main(["split", "--data", data, "--out", str(out), "--seed", "1"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert read_marker(out)["stage"] == "split"
    _fail_on_nth_write(monkeypatch, 2)
    assert main(["split", "--data", data, "--out", str(out), "--seed", "2"]) == 2
    assert "No space left" in one_error_line(capsys.readouterr().err, "split")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # never the new sessions beside old rows
    assert hidden_entries(tmp_path) == []


def test_split_refuses_a_users_folder_and_its_own_input(parsed: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "split.parquet").write_bytes(b"my own work")
    assert main(["split", "--data", str(parsed / "da_examples.parquet"), "--out", str(mine)]) == 2
    assert "refusing to replace" in one_error_line(capsys.readouterr().err, "split")
    assert (mine / "split.parquet").read_bytes() == b"my own work"
    assert main(["split", "--data", str(parsed / "da_examples.parquet"), "--out", str(parsed)]) == 2
    one_error_line(capsys.readouterr().err, "split")
    assert read_marker(parsed)["stage"] == "parse"


# --------------------------------------------------------------------------- 2. single-file outputs

def test_single_file_outputs_never_overwrite_foreign_files(parsed: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    eaf = raw / "s1.eaf"
    eaf.write_bytes(min(FIXTURE_RAW.glob("*.eaf")).read_bytes())
    annotation = eaf.read_bytes()
    assert main(["parse", str(raw), "--out", str(tmp_path / "t"), "--report", str(eaf)]) == 2
    assert "inside the input folder" in one_error_line(capsys.readouterr().err, "parse")
    other = tmp_path / "notes.json"
    other.write_text('{"mine": 1}')
    assert main(["parse", str(raw), "--out", str(tmp_path / "t"), "--report", str(other)]) == 2
    assert "not one corpus-tools parse wrote" in one_error_line(capsys.readouterr().err, "parse")
    report = tmp_path / "report.json"
    for _ in range(2):  # its own report: replaced
        assert main(["parse", str(raw), "--out", str(tmp_path / "t2"), "--report", str(report)]) == 0
        assert main(["parse", str(raw), "--out", str(tmp_path / "t3"), "--report", str(report)]) == 0
    assert eaf.read_bytes() == annotation and other.read_text() == '{"mine": 1}'

    moves = parsed / "moves.parquet"
    before = moves.read_bytes()
    assert main(["augment", "--data", str(parsed / "da_examples.parquet"), "--out", str(moves)]) == 2
    assert "published by parse" in one_error_line(capsys.readouterr().err, "augment")
    assert main(["augment", "--data", str(parsed / "da_examples.parquet"),
                 "--out", str(parsed / "da_examples.parquet")]) == 2
    assert "an input" in one_error_line(capsys.readouterr().err, "augment")
    assert moves.read_bytes() == before

    my = tmp_path / "my.mcap"
    my.write_bytes(b"a recording of my own")
    assert main(["record", "--policy", "random", "--episodes", "1", "--out", str(my)]) == 2
    assert "refusing to overwrite" in one_error_line(capsys.readouterr().err, "record")
    assert my.read_bytes() == b"a recording of my own"
    ours = tmp_path / "ours.mcap"
    for seed in (1, 2):  # its own recording: replaced
        assert main(["record", "--policy", "random", "--episodes", "1", "--seed", str(seed), "--out", str(ours)]) == 0
    assert read_metadata(ours)["seed"] == "2"


# --------------------------------------------------------------------------- 4. OS errors: one line

def test_mcap_writer_os_errors_are_one_line_and_leave_nothing(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    meta = {"corpus": "c", "config_hash": "h", "seed": 0}
    long_name = tmp_path / ("x" * 300 + ".mcap")
    with pytest.raises(InputError, match="File name too long"), TrajectoryWriter(long_name, meta):
        pass
    real_write = os.write

    class Full:
        """A file object whose writes fail as a full disk (or a read-only folder) would."""

        def __init__(self, fh, err):  # type: ignore[no-untyped-def]
            self.fh, self.err = fh, err

        def write(self, data):  # type: ignore[no-untyped-def]
            raise OSError(self.err, os.strerror(self.err))

        def __getattr__(self, name):  # type: ignore[no-untyped-def]
            return getattr(self.fh, name)

    for err in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG):
        out = tmp_path / f"r{err}.mcap"
        real_fdopen = os.fdopen
        monkeypatch.setattr(os, "fdopen", lambda fd, mode, _e=err, _f=real_fdopen: Full(_f(fd, mode), _e))
        with pytest.raises(InputError, match=os.strerror(err)), TrajectoryWriter(out, meta) as writer:
            writer.log("/reward", {"value": 1.0, "illegal": False}, 0)
        monkeypatch.setattr(os, "fdopen", real_fdopen)
        assert not out.exists() and hidden_entries(tmp_path) == []
    assert os.write is real_write


def test_record_under_a_file_size_limit_is_one_line(tmp_path: Path) -> None:
    out = tmp_path / "big.mcap"

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    proc = subprocess.run(cli_command("record", "--policy", "random", "--episodes", "200", "--out", str(out)),
                          env=cli_env(), capture_output=True, text=True, preexec_fn=limit, timeout=300, check=False)
    assert proc.returncode == 2
    assert "File too large" in one_error_line(proc.stderr, "record")
    assert not out.exists() and hidden_entries(tmp_path) == []


def _denied(path: object, *args: object, **kwargs: object) -> None:
    raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))


def test_unreadable_inputs_are_one_line(parsed: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    from corpus_tools.evaluation import info

    with monkeypatch.context() as patch:  # a mode-000 raw folder (root reads it anyway: the error is made)
        patch.setattr(Path, "iterdir", _denied)
        assert main(["parse", str(FIXTURE_RAW), "--out", str(tmp_path / "t")]) == 2
    assert "Permission denied" in one_error_line(capsys.readouterr().err, "parse")
    monkeypatch.setattr(info, "open", _denied, raising=False)
    assert main(["info", str(parsed / "moves.parquet")]) == 2
    assert "Permission denied" in one_error_line(capsys.readouterr().err, "info")
    assert not (tmp_path / "t").exists()


# --------------------------------------------------------------------------- 5. numbers and text at the edge

PRIMARY = (Path(__file__).parent / "data" / "anvil" / "primary" / "session_a.anvil").read_text(encoding="latin-1")


@pytest.mark.parametrize(("old", "new", "expected"), [
    ('start="0.1"', 'start="1e306"', "start '1e306' is not a non-negative number"),  # was OverflowError
    ('start="0.1"', 'start="1e300"', "at most 15 digits"),  # was a task of 1e300 s
    ('start="0.1"', 'start="1_3.5"', "start '1_3.5' is not"),  # was read as 13.5
    ('start="0.1"', 'start="inf"', "is not a non-negative number"),
    ('<el index="0" start="0.1"', '<el index="' + "9" * 5000 + '" start="0.1"', "at most 15 digits"),
    ('>okay<', '>is it <b>the</b> red cup<', "holds markup <b>"),  # was stored as "is it"
])
def test_anvil_numbers_and_markup_are_refused(tmp_path: Path, old: str, new: str, expected: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert old in PRIMARY
    raw = tmp_path / "raw"
    raw.mkdir()
    (raw / "s.anvil").write_text(PRIMARY.replace(old, new, 1), encoding="latin-1")
    assert main(["parse", str(raw), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys.readouterr().err, "parse")
    assert expected in line and "s.anvil" in line
    assert not (tmp_path / "out").exists()


def test_eaf_mixed_content_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    b = EafBuilder()
    b.task(0, 10_000, "find red-cup at drawer")
    b.utt("ELD", 100, 1_000, "is it MARK red cup", "query-yn")
    raw = tmp_path / "raw"
    b.write(raw / "s.eaf")
    eaf = raw / "s.eaf"
    eaf.write_text(eaf.read_text(encoding="utf-8").replace("MARK", "<b>the</b>"), encoding="utf-8")
    assert main(["parse", str(raw), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys.readouterr().err, "parse")
    assert "holds markup <b>" in line and "ANNOTATION_VALUE" in line


# --------------------------------------------------------------------------- 6. config keys and YAML size

@pytest.mark.parametrize(("text", "expected"), [
    ("inventroy:\n  types: [cup]\n", "'inventroy' -> 'inventory'"),  # was: the default inventory
    ("tier:\n  eld_speech: X\n", "'tier' -> 'tiers'"),
    ("split:\n  sed: 3\n", "'sed' -> 'seed'"),
])
def test_misspelt_config_keys_name_the_nearest_valid_one(parsed: Path, tmp_path: Path, text: str, expected: str,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "c.yaml"
    config.write_text(text)
    assert main(["split", "--data", str(parsed / "da_examples.parquet"), "--config", str(config),
                 "--out", str(tmp_path / "s")]) == 2
    assert expected in one_error_line(capsys.readouterr().err, "split")


def test_pipeline_config_unknown_keys_name_the_nearest_valid_one(tmp_path: Path) -> None:
    from corpus_tools.core.schema import check_pipeline_config

    schema = Path(__file__).parents[1] / "pipelines" / "config" / "schema.yaml"
    with pytest.raises(InputError, match="'sedes' -> 'seeds'"):
        check_pipeline_config({"corpus": "c", "raw_dir": "r", "seeds": [0], "sedes": [1]}, schema)
    with pytest.raises(InputError, match="'episods' -> 'episodes'"):
        check_pipeline_config({"corpus": "c", "raw_dir": "r", "seeds": [0], "evaluate": {"episods": 3}}, schema)


def test_yaml_alias_bomb_is_refused(tmp_path: Path) -> None:
    from corpus_tools.core.config import load_yaml

    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="expands to more than"):
        load_yaml(bomb)


# --------------------------------------------------------------------------- 5. study inputs

def _trials(n_subjects: int = 5, n_trials: int = 6) -> pd.DataFrame:
    rows = [{"subject": f"s{s}", "trial": t + 1, "turns": 5 + (t * s) % 3, "success": t % 2, "inputs": 4,
             "non_eligible": t % 2, "speech_acts": 4, "ssre": 1, "wrong_da": 1, "pointing_acts": 2,
             "wrong_point": 0, "perceived_ok": 3, "im_non_eligible": t % 2}
            for s in range(n_subjects) for t in range(n_trials)]
    return pd.DataFrame(rows)


def _study(tmp_path: Path, frame: pd.DataFrame, *extra: str) -> int:
    path = tmp_path / "trials.csv"
    frame.to_csv(path, index=False)
    return main(["study", str(path), "--out", str(tmp_path / "study"), *extra])


def test_study_accepts_consistent_trials(tmp_path: Path) -> None:
    assert _study(tmp_path, _trials(), "--baseline-aggregate", "success=0.4:12") == 0


@pytest.mark.parametrize(("change", "extra", "expected"), [
    ({"ssre": 9}, (), "ssre (9) exceeds speech_acts"),  # was an SSRE rate above 100 %
    ({"wrong_da": 4}, (), "wrong_da (4) exceeds speech_acts - ssre"),
    ({"trial": 1.5}, (), "is not a whole number"),
    ({}, ("--baseline-aggregate", "success=1.7:10"), "a rate in [0, 1]"),
    ({}, ("--baseline-aggregate", "turns=7.1:100000000"), "N <= 10000"),  # was 8 GB and a minute
    ({}, ("--first-trials", "6"), "no subject has a trial after the first 6"),  # was a traceback
])
def test_study_refuses_inconsistent_input(tmp_path: Path, change: dict, extra: tuple[str, ...], expected: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    frame = _trials().astype({"trial": float})
    for column, value in change.items():
        frame.loc[3, column] = value
    assert _study(tmp_path, frame, *extra) == 2
    assert expected in one_error_line(capsys.readouterr().err, "study")
    assert not (tmp_path / "study").exists()


def test_study_without_any_response_is_no_traceback(tmp_path: Path) -> None:
    frame = _trials().assign(inputs=0, non_eligible=0, perceived_ok=0, im_non_eligible=0)
    assert _study(tmp_path, frame) == 0  # system accuracy undefined everywhere: an empty panel


# --------------------------------------------------------------------------- 7. terminal safety

ESC = "\x1b]0;owned\x07\x1b[2J"


def test_info_escapes_values_and_mcap_names(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    table = tmp_path / "t.parquet"
    tables.atomic_write_table(tables.versioned_table(pd.DataFrame({f"col{ESC}": [f"v{ESC}"] * 3})), table)
    mcap = tmp_path / "m.mcap"
    with TrajectoryWriter(mcap, {"corpus": f"c{ESC}", "config_hash": "h", "seed": 0, f"k{ESC}": "v"}) as writer:
        writer.log("/reward", {"value": 1.0, "illegal": False}, 0)
    for path in (table, mcap):
        assert main(["info", str(path)]) == 0
        out, err = capsys.readouterr()
        assert "\x1b" not in out + err and "\\x1b" in out


def test_parse_skipped_entries_log_is_escaped(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    for eaf in FIXTURE_RAW.glob("*.eaf"):
        (raw / eaf.name).write_bytes(eaf.read_bytes())
    (raw / f"notes{ESC}.txt").write_text("x")
    with caplog.at_level("INFO"):
        assert main(["parse", str(raw), "--out", str(tmp_path / "out")]) == 0
    line = next(r.getMessage() for r in caplog.records if "skipped" in r.getMessage())
    assert "skipped 1 entries" in line and "\x1b" not in line and "\\x1b" in line


# --------------------------------------------------------------------------- 4. damaged names, bad seeds

def test_a_flipped_byte_in_a_parquet_column_name_is_refused(parsed: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    data = bytearray((parsed / "tasks.parquet").read_bytes())
    data[data.index(b"target_object") + 2] = 0xFF  # the first copy: Arrow's schema of the names
    damaged = tmp_path / "tasks.parquet"
    damaged.write_bytes(bytes(data))
    with pytest.raises(InputError, match="not a readable Parquet file"):  # was UnicodeDecodeError
        read_df(damaged, "tasks")
    assert main(["info", str(damaged)]) == 2
    one_error_line(capsys.readouterr().err, "info")


def test_synth_refuses_a_negative_seed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["synth", "--seed", "-1", "--out", str(tmp_path / "raw")])
    assert exit_.value.code == 2 and "non-negative" in capsys.readouterr().err
    assert not (tmp_path / "raw").exists()


# --------------------------------------------------------------------------- 8. a raw folder of Anvil files

SNAKEMAKE = Path(sys.executable).parent / "snakemake"


@pytest.mark.skipif(not SNAKEMAKE.is_file(), reason="snakemake is not installed in this environment")
def test_workflow_accepts_a_raw_folder_of_anvil_files_only(tmp_path: Path) -> None:
    copy_workflow(tmp_path)
    anvil = tmp_path / "data" / "raw" / "anvil"
    anvil.mkdir(parents=True)
    src = Path(__file__).parent / "data" / "anvil" / "primary" / "session_a.anvil"
    (anvil / "session_a.anvil").write_bytes(src.read_bytes())
    (tmp_path / "c.yaml").write_text("raw_dir: data/raw/anvil\ncorpus: anvil\n")
    done = subprocess.run([str(SNAKEMAKE), "-n", "--configfile", "c.yaml"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300, check=False, env=cli_env())
    assert done.returncode == 0 and "holds no" not in done.stderr, (done.stdout + done.stderr)[-3000:]


def test_predict_da_out_never_overwrites_an_input_or_a_foreign_file(pipeline_runs, tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    model = pipeline_runs[0].out / "models" / "da_classifier"
    table = tmp_path / "in.csv"
    table.write_text("text\nis it the red cup\nyes\n", encoding="utf-8")
    raw = tmp_path / "x.eaf"
    raw.write_text("<ANNOTATION_DOCUMENT/>", encoding="utf-8")
    for out, expected in ((table, "an input"), (raw, "not one corpus-tools predict-da wrote")):
        before = out.read_bytes()
        assert main(["predict-da", str(model), "--input", str(table), "--out", str(out)]) == 2
        assert expected in one_error_line(capsys.readouterr().err, "predict-da")
        assert out.read_bytes() == before
    ours = tmp_path / "pred.csv"
    for _ in range(2):  # its own output: replaced
        assert main(["predict-da", str(model), "--input", str(table), "--out", str(ours)]) == 0
    assert list(pd.read_csv(ours).columns) == ["text", "pred_label", "pred_prob"]


def test_train_da_refuses_one_column_as_text_and_label(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    table = tmp_path / "t.csv"
    table.write_text("text,label\n" + "".join(f"row {i},ready\n" for i in range(20)), encoding="utf-8")
    assert main(["train-da", "--data", str(table), "--text-col", "label", "--label-col", "label",
                 "--out", str(tmp_path / "m")]) == 2
    assert "the same column 'label'" in one_error_line(capsys.readouterr().err, "train-da")
    assert not (tmp_path / "m").exists()
