"""The `synth` stage: resolve the configuration, generate the corpus, write and publish it.

`write_corpus` renders every session (ELAN .eaf, or Anvil .anvil with the tracks of the config's
`anvil:` section) plus `synth_report.json` and installs them as the output folder in one rename.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping, Sequence

from corpus_tools import __version__
from corpus_tools.core.config import CorpusConfig, load_corpus_config, load_yaml
from corpus_tools.core.errors import InputError
from corpus_tools.core.tables import staged_dir
from corpus_tools.corpus.anvil import AnvilMapping, load_anvil_mapping
from corpus_tools.corpus.anvil_writer import render_anvil
from corpus_tools.corpus.eaf_writer import render_eaf
from corpus_tools.corpus.parse import SYNTH_REPORT
from corpus_tools.corpus.synth.config import DEFAULT_SEED, PRESETS, SynthConfig, synth_config_from_dict
from corpus_tools.corpus.synth.generate import check_inventory, generate_corpus
from corpus_tools.corpus.synth.layout import session_document
from corpus_tools.corpus.synth.report import corpus_report
from corpus_tools.corpus.synth.truth import Session

log = logging.getLogger(__package__)


def _install(payload: Mapping[str, bytes], out_dir: Path) -> None:
    """Publish the rendered files as the folder `out_dir` with `tables.staged_dir` (one rename, never
    a half-written corpus); an existing `out_dir` must be empty or an earlier synth output."""
    with staged_dir(out_dir, "synth") as tmp:
        for name, data in payload.items():
            (tmp / name).write_bytes(data)


FORMATS = ("eaf", "anvil")


def write_corpus(sessions: Sequence[Session], out_dir: str | Path, corpus: CorpusConfig | None = None,
                 extra_report: Mapping[str, Any] | None = None, fmt: str = "eaf",
                 anvil: AnvilMapping | None = None) -> dict[str, Any]:
    """Render every session to .eaf (or .anvil with `anvil`'s tracks), add synth_report.json,
    install into `out_dir`; returns the report."""
    corpus = corpus or CorpusConfig()
    report = {**dict(extra_report or {}), **corpus_report(sessions, corpus.tiers, corpus.inventory)}
    if fmt == "anvil":
        mapping = anvil or AnvilMapping()
        try:
            payload = {f"{s.session_id}.anvil": render_anvil(session_document(s, corpus.tiers), corpus.tiers,
                                                             mapping) for s in sessions}
        except ValueError as exc:
            raise InputError("anvil config", str(exc)) from None
    else:
        payload = {f"{s.session_id}.eaf": render_eaf(session_document(s, corpus.tiers)) for s in sessions}
    payload[SYNTH_REPORT] = (json.dumps(report, indent=2, sort_keys=True) + "\n").encode("utf-8")
    _install(payload, Path(out_dir))
    return report


def resolve_config(preset: str | None, config_path: str | Path | None,
                   sessions: int | None) -> tuple[SynthConfig, CorpusConfig]:
    """Preset (default `paper`), then the config file's `synth:` section, then --sessions."""
    cfg = PRESETS[preset or "paper"]
    corpus = load_corpus_config(config_path)
    if config_path is not None:
        section = load_yaml(config_path).get("synth") or {}
        if not isinstance(section, dict):
            raise InputError(config_path, "synth: must be a mapping")
        cfg = synth_config_from_dict(section, cfg, str(config_path))
    if sessions is not None:
        if sessions < 1:
            raise InputError("--sessions", f"must be >= 1, got {sessions}")
        cfg = replace(cfg, n_sessions=sessions)
    try:
        check_inventory(corpus.inventory)
    except ValueError as exc:
        raise InputError(config_path or "<default config>", str(exc)) from None
    return cfg, corpus


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="output folder for session_NNN.eaf (.anvil) files")
    parser.add_argument("--format", choices=FORMATS, default="eaf",
                        help="annotation format: ELAN .eaf (default) or Anvil .anvil with the tracks of the "
                             "config's anvil: section")
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None,
                        help="parameter set (default: paper); --sessions/--seed/--config override it")
    parser.add_argument("--sessions", type=int, default=None, help="number of sessions")
    parser.add_argument("--seed", type=_seed, default=None, help=f"random seed, >= 0 (default {DEFAULT_SEED})")
    parser.add_argument("--config", type=Path, default=None,
                        help="YAML with inventory:/tiers: sections and an optional synth: section (SynthConfig)")


def _seed(text: str) -> int:
    """argparse type of --seed: a non-negative integer (NumPy's generators take no negative seed)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"--seed {text!r} is not a non-negative integer")
    return value


def run(args: argparse.Namespace) -> int:
    cfg, corpus = resolve_config(args.preset, args.config, args.sessions)
    seed = DEFAULT_SEED if args.seed is None else args.seed
    t0 = time.perf_counter()
    sessions = generate_corpus(cfg, corpus.inventory, seed, progress=True)
    config_dump = {k: list(v) if isinstance(v, tuple) else v for k, v in vars(cfg).items()}
    report = write_corpus(sessions, args.out, corpus, {
        "generator": f"corpus-tools {__version__} synth", "preset": args.preset or "paper", "seed": seed,
        "synth_config": config_dump}, fmt=args.format, anvil=load_anvil_mapping(args.config))
    log.info("synth: wrote %d sessions, %d tasks, %d DA-labelled utterances (synthetic) to %s in %.1f s",
             report["n_sessions"], report["n_tasks"], report["n_utterances"], args.out, time.perf_counter() - t0)
    return 0
