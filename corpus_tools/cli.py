"""`corpus-tools <stage>`: one command per pipeline stage.

Each stage module defines `configure(parser)` (adds its arguments) and
`run(args) -> int`. Modules are imported only for the stage being run, so
`corpus-tools --help` stays fast (no torch import). Bad input raises
`InputError`, reported here as one line on stderr with exit status 2.
SIGTERM (what Snakemake and schedulers send to cancel a job) is handled like
Ctrl-C, so a cancelled stage removes its temporaries and exits 130.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys

from corpus_tools import __version__
from corpus_tools.core.errors import InputError

#: command -> (module, one-line help)
STAGES: dict[str, tuple[str, str]] = {
    "stage-config": ("corpus_tools.core.stage_config", "write one stage's effective config file (the workflow's per-stage writer)"),
    "synth": ("corpus_tools.corpus.synth", "generate a synthetic Find-task corpus as ELAN .eaf (or Anvil) files"),
    "parse": ("corpus_tools.corpus.parse", "parse .eaf/.anvil annotations into the sessions/tasks/moves/da_examples tables"),
    "split": ("corpus_tools.corpus.split", "80/10/10 stratified (or by-session) split of da_examples"),
    "augment": ("corpus_tools.perception.augment", "augment the training split of da_examples with nlpaug"),
    "train-da": ("corpus_tools.perception.train_da", "train the ALBERT dialogue-act classifier on any (text, label) table"),
    "predict-da": ("corpus_tools.perception.classifier", "classify utterances with a trained DA classifier folder"),
    "extract": ("corpus_tools.perception.extractor", "run/evaluate the NLTK action extractor on the moves table"),
    "fit-simulator": ("corpus_tools.simulator.bc_user", "fit the behaviour-cloned ELD user simulator"),
    "record": ("corpus_tools.evaluation.record", "record simulated episodes or corpus sessions to MCAP"),
    "fidelity": ("corpus_tools.evaluation.fidelity", "compare simulated dialogues with held-out corpus dialogues"),
    "train-policy": ("corpus_tools.policy.train_policy", "train the interaction manager (dagger | dqn)"),
    "evaluate": ("corpus_tools.evaluation.evaluate", "evaluate policies like the seed's Tables I and II"),
    "study": ("corpus_tools.evaluation.study", "analyse a user study: learning effect, baseline, errors, questionnaire"),
    "chat": ("corpus_tools.evaluation.chat", "play ELD by typing; a trained policy answers as HEL"),
    "timings": ("corpus_tools.evaluation.timings", "where a rebuild spent its time: Snakemake benchmark files as a table and plot"),
    "info": ("corpus_tools.evaluation.info", "summarise a Parquet table or MCAP file"),
}


def _stage_parser(name: str, module: str, help_: str) -> tuple[argparse.ArgumentParser, object]:
    mod = importlib.import_module(module)
    parser = argparse.ArgumentParser(prog=f"corpus-tools {name}", description=(mod.__doc__ or help_).strip(),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    mod.configure(parser)
    return parser, mod


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        lines = [f"  {n:<14} {h}" for n, (_, h) in STAGES.items()]
        print("usage: corpus-tools <stage> [options]   (corpus-tools <stage> --help for one stage)\n\n"
              "Turns annotated Find-task dialogues into a trained robot interaction manager.\n\n"
              "stages:\n" + "\n".join(lines))
        return 0
    if argv[0] == "--version":
        print(__version__)
        return 0
    name = argv[0]
    if name not in STAGES:
        print(f"corpus-tools: unknown stage {name!r}; see corpus-tools --help", file=sys.stderr)
        return 2
    parser, mod = _stage_parser(name, *STAGES[name])
    args = parser.parse_args(argv[1:])
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        return int(mod.run(args) or 0)
    except InputError as exc:
        print(f"corpus-tools {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"corpus-tools {name}: interrupted", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupt(signum: int, frame: object) -> None:
    """SIGTERM as KeyboardInterrupt: the stage's cleanup (temporaries, a finished MCAP) runs."""
    raise KeyboardInterrupt


if __name__ == "__main__":
    sys.exit(main())
