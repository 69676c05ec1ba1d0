"""`corpus-tools <stage>`: one command per pipeline stage, as the stage registry lists them.

Each stage's options are built from light modules only (corpus_tools/core/stages.py): the options
several stages share, declared here once; the stage's own inputs; one option per field of its config
sections, with the field's doc line and default as help. The stage module is imported only to run
it, so --help imports no torch. Bad input (`InputError`, a bad option) is one line on stderr with
exit status 2, and so is an OS error no stage turned into one (an unreadable input, a full disk);
SIGTERM is handled like Ctrl-C, so a cancelled stage removes its temporaries (130).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys
from pathlib import Path
from typing import Any

from corpus_tools import __version__
from corpus_tools.core.errors import InputError, os_error, terminal_safe
from corpus_tools.core.settings import (
    Setting,
    describe,
    from_text,
    item_hint,
    list_length,
    metavar,
    on_command_line,
    settings_of,
    spelled,
)
from corpus_tools.core.stages import CORPUS_SECTIONS, SECTIONS, STAGES, Stage, load, stage

USAGE = "usage: corpus-tools <stage> [options]   (corpus-tools --help lists the stages)"
#: the options several stages share: argparse keywords, and the help with `{}` for what it is to the stage
SHARED: dict[str, tuple[dict[str, Any], str]] = {
    "config": ({"type": Path, "metavar": "YAML"}, "YAML config: {}"),
    "tables": ({"type": Path, "metavar": "DIR"}, "folder of the parsed tables (from `parse`): {}"),
    "splits": ({"type": Path, "metavar": "FILE"},
               "session_split.parquet from `split`: {} (default: the default session split of the tables' sessions)"),
    "simulator": ({"type": Path, "metavar": "DIR"}, "behaviour-cloned user simulator folder (from `fit-simulator`): {}"),
    "out": ({"type": Path, "metavar": "PATH"}, "output: {}"),
}


class StageParser(argparse.ArgumentParser):
    """argparse whose usage errors are one line, `corpus-tools <stage>: error: ...`, exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {terminal_safe(message)} (see --help)\n")


class _Setting(argparse.Action):
    """Keeps a setting option's value in `namespace.settings` (what `config.load_settings` applies)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        _keep(namespace, self.dest, tuple(values) if isinstance(values, list) else values)


class _SettingFlag(argparse.BooleanOptionalAction):
    """A true/false setting: --name or --no-name."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        _keep(namespace, self.dest, not (option_string or "").startswith("--no-"))


def _keep(namespace: argparse.Namespace, name: str, value: Any) -> None:
    namespace.settings = {**getattr(namespace, "settings", {}), name: value}


def _text_parser(section: str, setting: Setting) -> Any:
    """argparse `type` for one word of a setting: its value, or an error naming section, field and type."""
    hint = item_hint(setting.hint)

    def parse(text: str) -> Any:
        try:
            return from_text(hint, text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{section}.{setting.name}: {exc}") from None

    parse.__name__ = describe(hint)
    return parse


def _default(cls: type, setting: Setting) -> str:
    """The default a setting option shows: the dataclass's, or each preset's where they differ."""
    if not hasattr(cls, "presets"):
        return f"default: {spelled(setting.default)}"
    values = {name: getattr(p, setting.name) for name, p in cls.presets().items()}
    first, *others = values.items()
    return f"default: {spelled(first[1])}" + "".join(f"; --preset {n}: {spelled(v)}" for n, v in others
                                                     if v != first[1])


def add_settings(parser: argparse.ArgumentParser, stage_: Stage) -> int:
    """One option per command-line field of the stage's config sections, grouped by section; a field of
    several sections (train-policy's dagger and dqn) is one option. A field whose option a stage input
    already takes (train-policy's --init) stays a config-file setting. Returns the options added."""
    fields: dict[str, list[tuple[str, type, Setting]]] = {}
    for section in stage_.sections:
        cls = load(SECTIONS[section])
        for setting in settings_of(cls):
            if on_command_line(setting.hint):
                fields.setdefault(setting.name, []).append((section, cls, setting))
    groups: dict[tuple[str, ...], Any] = {}
    added = 0
    for name, entries in fields.items():
        sections = tuple(section for section, _, _ in entries)
        if sections not in groups:
            keys = " and ".join(f"`{s}:`" for s in sections)
            groups[sections] = parser.add_argument_group(
                f"{' and '.join(sections)} settings", f"the {keys} section of --config; an option given here "
                                                      "overrides it")
        setting = entries[0][2]
        kwargs: dict[str, Any] = {"dest": name, "default": argparse.SUPPRESS,
                                  "help": _help(entries).replace("%", "%%")}
        if setting.hint is bool:
            kwargs["action"] = _SettingFlag
        else:
            kwargs.update(action=_Setting, type=_text_parser(sections[0], setting), nargs=list_length(setting.hint),
                          metavar=metavar(setting.hint))
        try:
            groups[sections].add_argument(f"--{name.replace('_', '-')}", **kwargs)
        except argparse.ArgumentError:
            continue
        added += 1
    return added


def _help(entries: list[tuple[str, type, Setting]]) -> str:
    """A setting option's help: the field's doc line and default, per section where they differ."""
    docs = {s.doc for _, _, s in entries}
    defaults = [(section, _default(cls, s)) for section, cls, s in entries]
    if len(docs) > 1:
        return "; ".join(f"{section}: {s.doc} ({d})" for (section, _, s), (_, d) in zip(entries, defaults))
    if len({d for _, d in defaults}) == 1:
        return f"{docs.pop()} ({defaults[0][1]})"
    return f"{docs.pop()} (" + "; ".join(f"{section} {d}" for section, d in defaults) + ")"


def stage_parser(stage_: Stage) -> argparse.ArgumentParser:
    """The stage's parser, built from light modules only (the registry, its inputs, its config classes)."""
    parser = StageParser(prog=f"corpus-tools {stage_.name}", description=stage_.help)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    if stage_.self_configured:
        importlib.import_module(stage_.module).configure(parser)
        return parser
    if stage_.inputs is not None:
        load(stage_.inputs)(parser)
    for name, purpose in stage_.options.items():
        kwargs, text = SHARED[name]
        if name == "config" and stage_.sections:
            parts = [*CORPUS_SECTIONS, *stage_.sections]
            text = f"YAML with the {', '.join(parts[:-1])} and {parts[-1]} sections" + ("; {}" if purpose else "{}")
        parser.add_argument(f"--{name}", required=name in stage_.required, help=text.format(purpose), **kwargs)
    parser.set_defaults(settings={})
    if add_settings(parser, stage_):
        parser.epilog = (f"Settings: the defaults shown, then the {' or '.join(f'`{s}:`' for s in stage_.sections)} "
                         "section of --config, then the options given.")
    return parser


def overview() -> str:
    lines = [f"  {s.name:<14} {s.help}" for s in STAGES]
    return (f"{USAGE}\n\nTurns annotated Find-task dialogues into a trained robot interaction manager.\n\n"
            "stages:\n" + "\n".join(lines) + "\n\noptions:\n  -h, --help     this list\n  -V, --version  the version")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        print(USAGE, file=sys.stderr)
        return 2
    if argv[0] in ("-h", "--help"):
        print(overview())
        return 0
    if argv[0] in ("-V", "--version"):
        print(__version__)
        return 0
    name = argv[0]
    found = stage(name)
    if found is None:
        print(f"corpus-tools: unknown stage {terminal_safe(name)!r}; see corpus-tools --help", file=sys.stderr)
        return 2
    args = stage_parser(found).parse_args(argv[1:])
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        return int(importlib.import_module(found.module).run(args) or 0)
    except InputError as exc:
        print(f"corpus-tools {name}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # one not met at a write or read that names it: unreadable input, full disk
        print(f"corpus-tools {name}: error: {os_error(exc.filename or '<file>', exc, 'access')}", file=sys.stderr)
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
