"""One source for every setting: the stage config dataclasses give the command-line setting options,
the pipeline schema and the defaults; the stage registry is what the CLI and the workflow read.

Wrong types in a config file or on the command line are one line and exit status 2 (the pipeline
config's: tests/test_hardening.py); every stage's --help imports neither torch nor transformers.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import REPO, cli_env, copy_workflow

from corpus_tools.cli import main
from corpus_tools.core.config import load_yaml, section_from_dict
from corpus_tools.core.errors import InputError
from corpus_tools.core.schema import check_pipeline_config, pipeline_schema, pipeline_sections, schema_text
from corpus_tools.core.settings import on_command_line, settings_of, spelled
from corpus_tools.core.stages import CORPUS_SECTIONS, SECTIONS, STAGES, load, workflow_configs
from corpus_tools.core.trainer import TrainerSettings

CONFIG = REPO / "pipelines" / "config"
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
TRAINERS = ("train_da", "simulator", "dagger", "dqn")
#: sections that describe the corpus's annotation convention (what its files use), not stage settings
CORPUS_DESCRIPTION = (*CORPUS_SECTIONS, "anvil")


def one_error_line(err: str, *parts: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for part in parts:
        assert part in lines[0], (part, lines[0])
    return lines[0]


def _keys(node: object) -> set[str]:
    if isinstance(node, dict):
        return set(node) | {k for v in node.values() for k in _keys(v)}
    if isinstance(node, list):
        return {k for v in node for k in _keys(v)}
    return set()


# --------------------------------------------------------------------------- one copy of each default

def test_committed_schema_is_the_generated_one() -> None:
    """pipelines/config/schema.yaml is `corpus-tools config-schema`'s output (regenerate it after a change)."""
    assert (CONFIG / "schema.yaml").read_text(encoding="utf-8") == schema_text()
    assert "default" not in _keys(pipeline_schema())  # the defaults live in the dataclasses only


def test_the_schema_types_every_section_field_by_field() -> None:
    schema = pipeline_schema()["properties"]
    for section in pipeline_sections():
        cls = load(SECTIONS[section])
        assert schema[section]["additionalProperties"] is False
        assert list(schema[section]["properties"]) == [s.name for s in settings_of(cls)]
    assert schema["synth"]["oneOf"][1]["properties"]["preset"]["enum"] == ["fixture", "ood", "paper"]
    assert schema["dqn"]["properties"]["loss"]["enum"] == ["mse", "huber", None]  # null: the preset's own


def _layered(base: dict, top: dict) -> dict:
    """`top` merged into `base` key by key, nested mappings too (how Snakemake layers --configfile)."""
    out = dict(base)
    for key, value in top.items():
        out[key] = _layered(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def test_paper_config_undoes_the_fixture_sizes_with_null() -> None:
    """default.yaml shrinks DAgger and every DQN preset for the fixture; paper.yaml's nulls give each
    preset its own size back (cold 10,000 episodes, the others 6,000), as if default.yaml had not set them."""
    from corpus_tools.policy.settings import DAggerConfig, DQNConfig

    base, paper = load_yaml(CONFIG / "default.yaml"), load_yaml(CONFIG / "paper.yaml")
    merged = _layered(base, paper)
    check_pipeline_config(merged, CONFIG / "schema.yaml")
    for name, preset in DQNConfig.presets().items():
        assert section_from_dict(DQNConfig, base["dqn"], base=preset).episodes < preset.episodes, name
        assert section_from_dict(DQNConfig, merged["dqn"], base=preset) == preset, name
    assert DQNConfig.cold().episodes == 10_000 and DQNConfig.paper().episodes == 6_000
    assert section_from_dict(DAggerConfig, merged["dagger"]) == DAggerConfig()
    assert section_from_dict(DAggerConfig, base["dagger"]).episodes < DAggerConfig().episodes
    from corpus_tools.evaluation.settings import EvalConfig

    assert section_from_dict(EvalConfig, merged["evaluate"]) == EvalConfig()
    assert section_from_dict(EvalConfig, base["evaluate"]).episodes < EvalConfig().episodes


def test_pipeline_configs_restate_no_default() -> None:
    """default.yaml sets only what differs from the dataclass defaults (the fixture's smaller runs), and
    paper.yaml only what differs from default.yaml: a copy of a default could drift from it."""
    base, paper = load_yaml(CONFIG / "default.yaml"), load_yaml(CONFIG / "paper.yaml")
    for name, config, under in (("default.yaml", base, {}), ("paper.yaml", paper, base)):
        for section, values in config.items():
            if section not in pipeline_sections() or section in CORPUS_DESCRIPTION:
                continue
            defaults = dataclasses.asdict(load(SECTIONS[section])())
            for key, value in values.items():
                assert value != (under.get(section) or {}).get(key, defaults[key]), (name, section, key)
    check_pipeline_config(base, CONFIG / "schema.yaml")
    check_pipeline_config({**base, **paper}, CONFIG / "schema.yaml")


def test_help_shows_the_dataclass_defaults() -> None:
    """Each setting option of a stage's --help shows its field's doc line and default value (DQN's:
    those of the default preset)."""
    for stage in STAGES:
        if stage.self_configured or not stage.sections:
            continue
        entries = {}  # option -> its help without whitespace (argparse wraps lines, also at hyphens)
        for block in re.split(r"\n(?=  -)", _help(stage.name)):
            entries[block.split()[0].rstrip(",")] = re.sub(r"\s+", "", block)
        for section in stage.sections:
            cls = load(SECTIONS[section])
            base = next(iter(cls.presets().values())) if hasattr(cls, "presets") else cls()
            for s in settings_of(cls):
                if not on_command_line(s.hint) or (stage.name, s.name) == ("train-policy", "init"):
                    continue
                entry = entries[f"--{s.name.replace('_', '-')}"]
                assert s.doc and re.sub(r"\s+", "", s.doc) in entry, (stage.name, s.name)
                assert re.sub(r"\s+", "", f"default: {spelled(getattr(base, s.name))}") in entry, (stage.name, s.name)


# --------------------------------------------------------------------------- shared trainer settings

@pytest.mark.parametrize("section", TRAINERS)
def test_trainers_share_their_settings_and_checks(section: str) -> None:
    cls = load(SECTIONS[section])
    assert issubclass(cls, TrainerSettings)
    assert {"lr", "batch_size", "dropout", "seed"} <= {f.name for f in dataclasses.fields(cls)}
    base = cls.presets()["paper"] if hasattr(cls, "presets") else cls()
    for name, bad in (("lr", 0.0), ("batch_size", 0), ("dropout", 1.0)):
        with pytest.raises(ValueError, match=name):
            dataclasses.replace(base, **{name: bad})


def test_yaml_keys_and_defaults_of_the_trainers_are_kept() -> None:
    """The shared base changed where the fields are declared, not their names or defaults."""
    cfg = {s: dataclasses.asdict(load(SECTIONS[s])()) for s in TRAINERS}
    assert (cfg["dagger"]["lr"], cfg["dagger"]["batch_size"], cfg["dagger"]["hidden1"]) == (1e-3, 128, 128)
    assert (cfg["dqn"]["lr"], cfg["dqn"]["hidden2"], cfg["dqn"]["episodes"]) == (1e-3, 64, 6000)
    assert (cfg["simulator"]["lr"], cfg["simulator"]["batch_size"], cfg["simulator"]["hidden"]) == (3e-3, 64, (64, 64))
    assert (cfg["train_da"]["lr"], cfg["train_da"]["batch_size"], cfg["train_da"]["dropout"]) == (2e-3, 32, 0.1)
    assert all(c["seed"] == 0 for c in cfg.values())


# --------------------------------------------------------------------------- type errors: one line, exit 2

def test_section_types_are_checked_field_by_field() -> None:
    cls = load(SECTIONS["train_da"])
    with pytest.raises(InputError, match=r"^f\.yaml: train_da\.epochs: expected an integer, got true$"):
        section_from_dict(cls, {"epochs": True}, "f.yaml")
    with pytest.raises(InputError, match=r'dagger\.lr: expected a number, got "fast"$'):
        section_from_dict(load(SECTIONS["dagger"]), {"lr": "fast"}, "f.yaml")
    with pytest.raises(InputError, match=r"write 3\.0e-4"):
        section_from_dict(load(SECTIONS["dagger"]), {"lr": "3e-4"}, "f.yaml")
    with pytest.raises(InputError, match=r"dqn\.loss: expected one of \"mse\", \"huber\", got \"l1\""):
        section_from_dict(load(SECTIONS["dqn"]), {"loss": "l1"}, "f.yaml")
    with pytest.raises(InputError, match=r"simulator\.hidden: expected a list of integers"):
        section_from_dict(load(SECTIONS["simulator"]), {"hidden": [64, "wide"]}, "f.yaml")
    with pytest.raises(InputError, match=r"dagger\.env\.reward\.z: expected a number"):
        section_from_dict(load(SECTIONS["dagger"]), {"env": {"reward": {"z": "big"}}}, "f.yaml")
    ok = section_from_dict(load(SECTIONS["record"]), {"max_turns": None, "episodes": 3}, "f.yaml")
    assert (ok.max_turns, ok.episodes) == (None, 3)
    assert section_from_dict(load(SECTIONS["simulator"]), {"hidden": [8, 8], "lr": 1}, "f.yaml").hidden == (8, 8)


@pytest.mark.parametrize(("stage", "section", "args", "parts"), [
    ("train-da", "train_da: {epochs: true}", ["--data", "t.parquet"], ("train_da.epochs", "true", "an integer")),
    ("train-policy", 'dagger: {lr: "fast"}', ["--algo", "dagger", "--tables", "tables"],
     ("dagger.lr", '"fast"', "a number")),
], ids=["train_da epochs", "dagger lr"])
def test_wrong_types_in_a_config_file_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], stage: str,
                                                   section: str, args: list[str], parts: tuple[str, ...]) -> None:
    (tmp_path / "f.yaml").write_text(section + "\n")
    assert main([stage, *args, "--config", str(tmp_path / "f.yaml"), "--out", str(tmp_path / "out")]) == 2
    one_error_line(capsys.readouterr().err, f"corpus-tools {stage}: error: {tmp_path / 'f.yaml'}", *parts)
    assert not (tmp_path / "out").exists()


def test_wrong_types_on_the_command_line_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for argv, parts in ((["train-da", "--data", "t", "--epochs", "true"], ("train_da.epochs", '"true"', "integer")),
                        (["train-policy", "--algo", "dagger", "--lr", "fast"], ("dagger.lr", '"fast"', "number")),
                        (["record", "--policy", "rule", "--noise", "loud"], ("record.noise", "one of")),
                        (["train-policy", "--algo", "dqn", "--rollouts", "3"], ("--rollouts", "not a dqn setting"))):
        with pytest.raises(SystemExit) as done:
            code = main([*argv, "--out", str(tmp_path / "out")])
            raise SystemExit(code)
        assert done.value.code == 2
        one_error_line(capsys.readouterr().err, f"corpus-tools {argv[0]}: error", *parts)


# --------------------------------------------------------------------------- the command line

_HELP_ALL = """
import contextlib, io, json, sys
from corpus_tools.cli import main
from corpus_tools.core.stages import STAGES
out = {}
for stage in STAGES:
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        try:
            main([stage.name, "--help"])
        except SystemExit:
            pass
    out[stage.name] = {"help": text.getvalue(), "heavy": sorted(m for m in ("torch", "transformers") if m in sys.modules)}
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def helps() -> dict[str, dict]:
    done = subprocess.run([sys.executable, "-c", _HELP_ALL], capture_output=True, text=True, env=cli_env(),
                          timeout=120, check=True)
    return json.loads(done.stdout)


def _help(stage: str) -> str:
    text = subprocess.run([sys.executable, "-m", "corpus_tools.cli", stage, "--help"], capture_output=True, text=True,
                          env=cli_env(COLUMNS="200"), timeout=60, check=True).stdout
    return text


def test_every_stage_help_is_light_and_complete(helps: dict[str, dict]) -> None:
    """--help imports neither torch nor transformers, describes the stage in its one line (not the
    module docstring), and every option and positional argument has a help text."""
    assert set(helps) == {s.name for s in STAGES}
    for stage in STAGES:
        entry = helps[stage.name]
        assert entry["heavy"] == [], (stage.name, entry["heavy"])
        text = entry["help"]
        usage, description = text.split("\n\n")[:2]
        assert usage.startswith(f"usage: corpus-tools {stage.name}")
        assert " ".join(description.split()) == stage.help, stage.name
        lines = text.splitlines()
        positional = False
        for i, line in enumerate(lines):
            positional = line == "positional arguments:" or (positional and line.startswith(" "))
            if line.startswith("  -") or (positional and re.match(r"^  \S", line)):
                follows = lines[i + 1] if i + 1 < len(lines) else ""
                assert re.search(r"\S {2,}\S", line.strip()) or re.match(r"^ {10,}\S", follows), (stage.name, line)
        constants = {n for n in vars(importlib.import_module(stage.module)) if re.fullmatch(r"[A-Z][A-Z0-9]*_[A-Z0-9_]+", n)}
        assert not {w for w in re.findall(r"\b[A-Z][A-Z0-9_]+\b", text) if w in constants}, stage.name  # values shown


def test_version_and_bare_usage(capsys: pytest.CaptureFixture[str]) -> None:
    from corpus_tools import __version__

    for flag in ("-V", "--version"):
        assert main([flag]) == 0
        assert capsys.readouterr().out.strip() == __version__
    assert main([]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.startswith("usage: corpus-tools")
    assert main(["-h"]) == 0
    listing = capsys.readouterr().out
    assert all(f"  {s.name} " in listing for s in STAGES)


# --------------------------------------------------------------------------- the registry

def test_registry_names_loadable_stages_and_sections() -> None:
    for stage in STAGES:
        assert callable(getattr(__import__(stage.module, fromlist=["run"]), "run")), stage.name
        assert stage.inputs is None or callable(load(stage.inputs)), stage.name
        assert set(stage.options) <= {"config", "tables", "splits", "simulator", "out"}
        assert set(stage.required) <= set(stage.options), stage.name
        for section in stage.sections:
            assert dataclasses.is_dataclass(load(SECTIONS[section])), section
    for path in SECTIONS.values():
        assert dataclasses.is_dataclass(load(path)), path


def test_the_workflow_reads_the_registry() -> None:
    """Every rule's stage config names a registry entry, and each entry is some rule's."""
    used = set()
    for rules in (REPO / "pipelines" / "rules").glob("*.smk"):
        used |= set(re.findall(r'stage_config\("(\w+)"\)', rules.read_text(encoding="utf-8")))
    assert used == set(workflow_configs())
    common = (REPO / "pipelines" / "rules" / "common.smk").read_text(encoding="utf-8")
    assert "STAGE_SECTIONS = workflow_configs()" in common


@pytest.mark.skipif(not SNAKEMAKE.is_file(), reason="snakemake is not installed in this environment")
def test_stage_config_jobs_write_the_registry_sections(tmp_path: Path) -> None:
    """In a dry run, each stage config job is handed the corpus sections and its registry sections."""
    copy_workflow(tmp_path)
    sections = {s: {} for s in SECTIONS if s not in ("synth", "simulated_study")}
    (tmp_path / "all.yaml").write_text(yaml.safe_dump({s: v for s, v in sections.items() if s not in CORPUS_SECTIONS}))
    done = subprocess.run([str(SNAKEMAKE), "-n", "-p", "--configfile", "all.yaml"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300, env=cli_env())
    assert done.returncode == 0, done.stderr[-2000:]
    written = {}
    for match in re.finditer(r"stage-config --sections '(\{.*?\})' --out \S+/config/(\w+)\.yaml", done.stdout):
        written[match.group(2)] = set(json.loads(match.group(1)))
    assert written == {name: {*CORPUS_SECTIONS, *secs} for name, secs in workflow_configs().items()
                       if name != "synth"}  # the fixture is committed: no synth rule


def test_null_keeps_the_default_only_where_null_is_no_value() -> None:
    """episodes: null keeps the base's episodes; value_offset (optional) and an Anvil layer's track
    (None: the layer is not read) take null as the value None."""
    from corpus_tools.policy.settings import DQNConfig

    base = DQNConfig(episodes=123, value_offset=1.5)
    cfg = section_from_dict(DQNConfig, {"episodes": None, "value_offset": None}, base=base)
    assert cfg.episodes == 123 and cfg.value_offset is None
