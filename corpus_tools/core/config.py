"""Scene inventory, tag sets and tier naming: the one config section every stage reads.

The defaults here equal the `inventory:` and `tiers:` sections of
`pipelines/config/default.yaml`; a YAML file may override any key, so another
corpus's tier naming or scene maps in without code changes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from argparse import Namespace
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

import yaml

from corpus_tools.core.errors import InputError
from corpus_tools.core.settings import checked, did_you_mean, mismatch, optional, settings_of
from corpus_tools.core.stages import SECTIONS, WORKFLOW_KEYS, section_of

T = TypeVar("T")

SPEAKERS = ("ELD", "HEL")

#: HCRC Map Task move set (the corpus's DA scheme derives from it).
DEFAULT_DA_TAGS = (
    "instruct", "explain", "check", "align", "query-yn", "query-w",
    "acknowledge", "reply-y", "reply-n", "reply-w", "clarify", "ready",
)
DEFAULT_HO_ACTIONS = ("open", "close", "take-out", "show", "hand-over", "put-back")


@dataclass(frozen=True)
class Inventory:
    """Closed sets the parser checks values against, plus synonyms for perception and synthesis."""

    #: dialogue-act tags of the `*-da` tiers
    da_tags: tuple[str, ...] = DEFAULT_DA_TAGS
    #: haptic-ostensive actions of the `*-ho` tiers
    ho_actions: tuple[str, ...] = DEFAULT_HO_ACTIONS
    #: object types of the scene
    types: tuple[str, ...] = ("cup", "ball", "bottle", "plate", "spoon")
    #: object attributes (an object id is `<attribute>-<type>`)
    attributes: tuple[str, ...] = ("red", "blue", "green", "yellow", "white")
    #: locations of the scene
    locations: tuple[str, ...] = ("drawer", "shelf", "cabinet")
    #: other words for a type, attribute or location (perception and synthesis)
    synonyms: dict[str, tuple[str, ...]] = field(default_factory=lambda: {
        "cup": ("mug",), "ball": (), "bottle": ("flask",), "plate": ("dish",), "spoon": (),
        "drawer": (), "shelf": ("rack",), "cabinet": ("cupboard",),
        "red": (), "blue": (), "green": (), "yellow": (), "white": (),
    })

    def object_id(self, attribute: str, type_: str) -> str:
        return f"{attribute}-{type_}"

    def split_object(self, object_id: str) -> tuple[str, str] | None:
        """`red-cup` -> (`red`, `cup`), or None if the id is not an inventory object."""
        attr, sep, typ = object_id.partition("-")
        if sep and attr in self.attributes and typ in self.types:
            return attr, typ
        return None

    @property
    def objects(self) -> tuple[str, ...]:
        return tuple(self.object_id(a, t) for t in self.types for a in self.attributes)

    def is_target(self, value: str) -> bool:
        """A pointing or H-O target: a location id or an object id."""
        return value in self.locations or self.split_object(value) is not None


@dataclass(frozen=True)
class TierNames:
    """Tier names per role; `{speaker}` is replaced by ELD or HEL."""

    #: the utterance tier of a role
    utt: str = "{speaker}-utt"
    #: the dialogue-act tier (a child of the utterance tier)
    da: str = "{speaker}-da"
    #: the gold-referent tier (a child of the utterance tier)
    ref: str = "{speaker}-ref"
    #: the pointing tier
    point: str = "{speaker}-point"
    #: the haptic-ostensive action tier
    ho: str = "{speaker}-ho"
    #: the tier of the Find tasks
    task: str = "task"
    #: how each role is written in tier names, e.g. {"ELD": "Elder", "HEL": "Helper"}
    speaker_labels: dict[str, str] = field(default_factory=lambda: {"ELD": "ELD", "HEL": "HEL"})

    def name(self, kind: str, speaker: str | None = None) -> str:
        pattern = getattr(self, kind)
        return pattern.format(speaker=self.speaker_labels.get(speaker, speaker)) if speaker else pattern


@dataclass(frozen=True)
class CorpusConfig:
    inventory: Inventory = field(default_factory=Inventory)
    tiers: TierNames = field(default_factory=TierNames)


def _build(cls: type, data: dict[str, Any], source: str) -> Any:
    known = {f.name: f for f in fields(cls)}
    unknown = set(data) - set(known)
    if unknown:
        raise InputError(source, f"unknown key(s) in {cls.__name__}: {sorted(unknown)}"
                                 f"{did_you_mean(sorted(unknown), known)}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        default = known[key].default_factory() if callable(known[key].default_factory) else known[key].default
        if isinstance(default, (tuple, dict)) and not isinstance(value, list if isinstance(default, tuple) else dict):
            want = "a list" if isinstance(default, tuple) else "a mapping"
            raise InputError(source, f"{cls.__name__}.{key} must be {want}, got {type(value).__name__} {value!r:.60}")
        if key == "synonyms":
            kwargs[key] = {k: tuple(v or ()) for k, v in value.items()}
        elif key == "speaker_labels":
            kwargs[key] = {"ELD": "ELD", "HEL": "HEL", **value}
        elif isinstance(value, list):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    return cls(**kwargs)


def section_from_dict(cls: type[T], data: Mapping[str, Any] | None, source: object = "<config>", *,
                      base: T | None = None, section: str | None = None) -> T:
    """One config section as a frozen dataclass: `base` (default `cls()`) with the keys of `data` replaced.

    The one loader every stage's config uses. Unknown keys and values of the wrong type (checked
    against the field's annotation, `settings.checked`) are an InputError of one line naming
    `source`, the section and field, the value and the expected type; invalid values (the
    dataclass's own `__post_init__` checks) one naming the section. YAML lists become tuples;
    a mapping given for a field whose value is a dataclass replaces that nested dataclass's fields
    the same way (e.g. `env: {reward: {Z: 10}}`). A key set to null keeps `base`'s value (a
    preset's, or the default) unless null is one of its values (an optional field: there null is
    None): how a config layered on another undoes one of its settings (paper.yaml on default.yaml).
    `section` defaults to the registry's name of `cls`.
    """
    name = section or section_of(cls)
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise InputError(source, f"the {name} section must be a mapping, not {type(data).__name__}")
    hints = {s.name: s.hint for s in settings_of(cls)}
    unknown = sorted(set(data) - set(hints))
    if unknown:
        raise InputError(source, f"unknown key(s) in the {name} section: {unknown}{did_you_mean(unknown, hints)}")
    current = base if base is not None else cls()
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if value is None and not optional(hints[key]):
            continue  # null where null is no value: keep the base's
        old = getattr(current, key)
        if dataclasses.is_dataclass(old) and isinstance(value, Mapping):
            kwargs[key] = section_from_dict(type(old), value, source, base=old, section=f"{name}.{key}")
            continue
        try:
            kwargs[key] = checked(hints[key], value)
        except TypeError:
            raise InputError(source, f"{name}.{key}: {mismatch(hints[key], value)}") from None
    try:
        return dataclasses.replace(current, **kwargs)
    except (TypeError, ValueError) as exc:
        raise InputError(source, f"bad {name} section: {exc}") from None


def load_stage_section(cls: type[T], path: str | Path | None, section: str | None = None,
                       overrides: Mapping[str, Any] | None = None, base: T | None = None) -> T:
    """A stage's settings: the `section` of its YAML config file (no file: `base` or the dataclass
    defaults), then the command line's `overrides` that were given (None values are not), both
    checked by `section_from_dict` (one line naming the file or "command line" when wrong)."""
    data = load_config(path).get(section or section_of(cls)) if path is not None else None
    cfg = section_from_dict(cls, data, path or "<defaults>", base=base, section=section)
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    return section_from_dict(cls, given, "command line", base=cfg, section=section) if given else cfg


def load_settings(cls: type[T], args: Namespace, base: T | None = None) -> T:
    """A stage's settings from its parsed command line: the section of `cls` in `--config`, then the
    setting options given (`args.settings`, what `corpus_tools.cli` collects). An option of
    another section (train-policy's dagger options with --algo dqn) is an InputError."""
    given = dict(getattr(args, "settings", None) or {})
    names = {s.name for s in settings_of(cls)}
    foreign = sorted(k for k in given if k not in names)
    if foreign:
        raise InputError("command line", f"--{foreign[0].replace('_', '-')} is not a {section_of(cls)} setting")
    return load_stage_section(cls, getattr(args, "config", None), overrides=given, base=base)


def corpus_config_from_dict(data: dict[str, Any] | None, source: str = "<config>") -> CorpusConfig:
    data = data or {}
    inv = _build(Inventory, data.get("inventory") or {}, source)
    tiers = _build(TierNames, data.get("tiers") or {}, source)
    return CorpusConfig(inventory=inv, tiers=tiers)


class _StrictLoader(yaml.SafeLoader):
    """safe_load that refuses a key given twice in one mapping (PyYAML keeps the last silently)."""


def _unique_mapping(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """A YAML mapping (duplicate keys refused); InputError naming the file otherwise."""
    p = Path(path)
    try:
        data = yaml.load(p.read_text(encoding="utf-8"), Loader=_StrictLoader)  # a SafeLoader subclass
    except FileNotFoundError:
        raise InputError(p, "config file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(p, f"cannot read config ({exc.__class__.__name__})") from None
    except yaml.MarkedYAMLError as exc:
        where = f" at line {exc.problem_mark.line + 1}" if exc.problem_mark else ""
        raise InputError(p, f"not valid YAML: {exc.problem}{where}") from None
    except yaml.YAMLError as exc:
        raise InputError(p, f"not valid YAML ({exc.__class__.__name__})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise InputError(p, "config must be a mapping")
    if _expanded_size(data) > MAX_YAML_NODES:
        raise InputError(p, f"YAML expands to more than {MAX_YAML_NODES} values (anchors and aliases that "
                            "multiply): refusing it")
    return data


#: The most values a YAML file may expand to: aliases share one object when loaded, but whatever
#: walks or dumps the config (Snakemake's config dump) sees every copy (an "alias bomb").
MAX_YAML_NODES = 100_000


def _expanded_size(data: Any) -> int:
    """The number of values in `data` with every alias expanded, counted up to MAX_YAML_NODES + 1."""
    stack, seen = [data], 0
    while stack and seen <= MAX_YAML_NODES:
        value = stack.pop()
        seen += 1
        if isinstance(value, dict):
            stack.extend(value.keys())
            stack.extend(value.values())
        elif isinstance(value, list):
            stack.extend(value)
    return seen


def load_config(path: str | Path) -> dict[str, Any]:
    """A config file given to a stage (`load_yaml`): every top-level key a section of the registry or
    one of the workflow's keys, so a misspelt section (`inventroy:`) is an error naming the nearest
    valid one, never silently replaced by the defaults."""
    data = load_yaml(path)
    unknown = sorted(str(k) for k in data if k not in SECTIONS and k not in WORKFLOW_KEYS)
    if unknown:
        hint = did_you_mean(unknown, [*SECTIONS, *WORKFLOW_KEYS])
        raise InputError(path, f"unknown top-level key(s) {unknown}{hint}")
    return data


def load_corpus_config(path: str | Path | None) -> CorpusConfig:
    """Read the `inventory`/`tiers` sections of a YAML file (other keys are ignored)."""
    if path is None:
        return CorpusConfig()
    data = load_config(path)
    return corpus_config_from_dict(
        {k: data[k] for k in ("inventory", "tiers") if k in data}, str(path))


def write_stage_config(path: str | Path, sections: dict[str, Any], log_path: str | Path | None = None) -> None:
    """Write one stage's effective config: the corpus sections (inventory, tiers) plus its own section.

    The pipeline gives each stage a file of its own, so changing one stage's
    parameters reruns only that stage and what depends on it.
    """
    from corpus_tools.core.tables import atomic_write_text

    data = {k: v for k, v in sections.items() if v is not None}
    corpus_config_from_dict({k: data[k] for k in ("inventory", "tiers") if k in data}, str(path))
    atomic_write_text(yaml.safe_dump(data, sort_keys=True), path)
    if log_path is not None:
        atomic_write_text(f"stage config {Path(path).name}: sections {sorted(data)}\n", log_path)


def config_hash(settings: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON of `settings` (what a recording or report depends on)."""
    blob = json.dumps(settings, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()
