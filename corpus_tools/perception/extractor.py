"""Action extractor: the type, attribute, location and object a move refers to.

NLTK tokenisation and lemmatisation, a lexicon from the scene inventory extended from the training
sessions' gold referents, and fusion with the move's pointing. The move-level extractor is scored
against `ref_*`; the context mode (`ContextResolver`) also resolves what the move leaves to the
dialogue so far and is scored against `intent_*`. The `extract` stage builds the lexicon, runs the
extractor over the moves table and scores it on the held-out sessions (docs/ARCHITECTURE.md,
"The action extractor").
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import re
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import pandas as pd
from nltk.stem import SnowballStemmer, WordNetLemmatizer
from nltk.tokenize import TreebankWordTokenizer
from sklearn.feature_extraction.text import ENGLISH_STOP_WORDS

from corpus_tools.core.progress import progress_bar
from corpus_tools.core.config import Inventory, load_corpus_config, load_settings
from corpus_tools.core.errors import InputError
from corpus_tools.core.tables import (
    atomic_write_table,
    atomic_write_text,
    check_output_dir,
    read_df,
    staged_dir,
    versioned_table,
)
from corpus_tools.corpus.split import load_or_make_split, sessions_of
from corpus_tools.perception.settings import ExtractorConfig
from corpus_tools.perception.utterances import plural_forms
from corpus_tools.perception.wordnet_offline import wordnet_available

log = logging.getLogger(__name__)

#: Slots read from words; `object` is derived from attribute + type (or the pointed object id).
WORD_SLOTS = ("type", "attribute", "location")
SLOTS = (*WORD_SLOTS, "object")
REQUIRED_COLUMNS = ("session_id", "speaker", "text", "point_target",
                    "ref_type", "ref_attribute", "ref_location", "ref_object")
#: Gold levels: the move-level (explicit) referents, and the intent level (absent in old tables: = ref).
GOLD_LEVELS = ("ref", "intent")
STAGE = "extract"
LEXICON_FORMAT = 1


# ---------------------------------------------------------------- tokens and lemmas

_TOKENIZER = TreebankWordTokenizer()


def tokenize(text: str) -> list[str]:
    """Lower-case Treebank tokens; hyphens split words and mark cut-offs ("red-" -> "red").

    A full stop inside a turn ("the blue ball. my son ...") is split off like the final one.
    """
    tokens: list[str] = []
    for tok in _TOKENIZER.tokenize(re.sub(r"(\w)\.(?=\s)", r"\1 .", text.lower())):
        parts = [p for p in tok.split("-") if p] if re.search(r"\w", tok) else [tok]
        tokens.extend(parts)
    return tokens


@functools.cache
def _lemmatizer() -> tuple[str, Callable[[str], str]]:
    """WordNet's noun lemmatiser when its data is installed, else the Snowball stemmer."""
    if wordnet_available():
        name, fn = "wordnet", WordNetLemmatizer().lemmatize
    else:
        name, fn = "snowball", SnowballStemmer("english").stem
    log.info("extractor lemmatisation: %s", name)
    return name, fn


def lemmatizer_name() -> str:
    return _lemmatizer()[0]


@functools.lru_cache(maxsize=65536)
def lemma(token: str) -> str:
    """The form lexicon lookups compare (a WordNet lemma or a Snowball stem)."""
    return _lemmatizer()[1](token)


def phrase_key(phrase: str) -> tuple[str, ...]:
    return tuple(lemma(t) for t in tokenize(phrase))


# ---------------------------------------------------------------- lexicon


@dataclass(frozen=True)
class LexEntry:
    """One phrase of the lexicon and the slot value it names."""

    phrase: str
    slot: str
    value: str
    source: str  # inventory | synonym | plural | corpus
    count: int = 0  # corpus entries: training moves containing the word
    precision: float = 1.0  # corpus entries: share of them with this gold value


@dataclass(frozen=True)
class Rules:
    """The closed word lists and fusion switches the extractor needs besides the content lexicon."""

    deictic: tuple[str, ...]
    negators: tuple[str, ...]
    scope_breakers: tuple[str, ...]
    determiners: tuple[str, ...]
    question_subjects: tuple[str, ...]
    point_without_deictic: bool
    point_only_moves: bool
    ho_deixis: bool
    landmarks: tuple[str, ...] = ()   # absent from lexicon files written before landmarks were known
    anaphors: tuple[str, ...] = ()    # absent from lexicon files written before the context mode
    place_words: tuple[str, ...] = ()
    contrast_words: tuple[str, ...] = ()
    non_referring: tuple[str, ...] = ()

    @classmethod
    def from_config(cls, cfg: ExtractorConfig) -> Rules:
        return cls(**{f.name: getattr(cfg, f.name) for f in fields(cls)})


class Lexicon:
    """Phrase -> (slot, value) map plus the scene's ids and function words; saved as JSON."""

    def __init__(self, entries: Iterable[LexEntry], inventory: Inventory, rules: Rules) -> None:
        self.entries: tuple[LexEntry, ...] = tuple(entries)
        self.inventory = inventory
        self.rules = rules
        self._index: dict[tuple[str, ...], LexEntry] = {}
        for entry in self.entries:  # the first entry of a key wins: inventory before corpus
            key = phrase_key(entry.phrase)
            if key:
                self._index.setdefault(key, entry)
        self._deictic = {tuple(tokenize(p)) for p in rules.deictic}
        self._max_len = max((len(k) for k in [*self._index, *self._deictic]), default=1)

    # construction
    @classmethod
    def from_inventory(cls, inventory: Inventory, config: ExtractorConfig | None = None) -> Lexicon:
        """Inventory values, their synonyms and the plural forms of the nouns."""
        cfg = config or ExtractorConfig()
        slot_of = {v: "type" for v in inventory.types}
        slot_of.update({v: "attribute" for v in inventory.attributes})
        slot_of.update({v: "location" for v in inventory.locations})
        entries: list[LexEntry] = []
        for value, slot in slot_of.items():
            entries.append(LexEntry(value, slot, value, "inventory"))
            entries.extend(LexEntry(s, slot, value, "synonym") for s in inventory.synonyms.get(value, ()))
        for entry in list(entries):
            if entry.slot != "attribute":
                entries.extend(LexEntry(p, entry.slot, entry.value, "plural") for p in plural_forms(entry.phrase))
        return cls(entries, inventory, Rules.from_config(cfg))

    def extend_from_moves(self, moves: pd.DataFrame, config: ExtractorConfig | None = None) -> Lexicon:
        """A copy with the words the gold referents of `moves` tie to one slot value.

        Counted once per move over the configured speakers; stop words, function
        words and words already in the lexicon are never learned.
        """
        cfg = config or ExtractorConfig()
        learned = learn_words(moves, self, cfg)
        return Lexicon([*self.entries, *learned], self.inventory, self.rules)

    # lookups
    def knows(self, token: str) -> bool:
        return (lemma(token),) in self._index

    def match(self, tokens: Sequence[str], lemmas: Sequence[str], i: int) -> tuple[int, LexEntry | None] | None:
        """Longest deictic phrase or lexicon phrase starting at token i: (length, entry, or None for a deictic)."""
        for n in range(min(self._max_len, len(tokens) - i), 0, -1):
            if tuple(tokens[i:i + n]) in self._deictic:
                return n, None
            entry = self._index.get(tuple(lemmas[i:i + n]))
            if entry is not None:
                return n, entry
        return None

    def target_values(self, target: str | None) -> dict[str, str]:
        """Slot values a pointing target names: a location id, or an object id's type and attribute."""
        if not target:
            return {}
        if target in self.inventory.locations:
            return {"location": target}
        parts = self.inventory.split_object(target)
        if parts is None:
            return {}
        return {"attribute": parts[0], "type": parts[1]}

    @property
    def learned(self) -> tuple[LexEntry, ...]:
        return tuple(e for e in self.entries if e.source == "corpus")

    def __len__(self) -> int:
        return len(self.entries)

    # persistence
    def to_dict(self) -> dict[str, Any]:
        inv = self.inventory
        return {
            "format": LEXICON_FORMAT,
            "lemmatizer": lemmatizer_name(),
            "inventory": {"types": list(inv.types), "attributes": list(inv.attributes),
                          "locations": list(inv.locations)},
            "rules": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self.rules).items()},
            "entries": [asdict(e) for e in self.entries],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<lexicon>") -> Lexicon:
        try:
            if data["format"] != LEXICON_FORMAT:
                raise InputError(source, f"lexicon format {data['format']} is not {LEXICON_FORMAT}")
            inv = Inventory(**{k: tuple(v) for k, v in data["inventory"].items()})
            rules = Rules(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["rules"].items()})
            entries = [LexEntry(**e) for e in data["entries"]]
            return cls(entries, inv, rules)
        except (KeyError, TypeError) as exc:
            raise InputError(source, f"not a lexicon file ({exc.__class__.__name__}: {exc})") from None

    def save(self, path: str | Path) -> None:
        atomic_write_text(json.dumps(self.to_dict(), indent=1) + "\n", path)

    @classmethod
    def load(cls, path: str | Path) -> Lexicon:
        p = Path(path)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(p, "lexicon file not found") from None
        except json.JSONDecodeError as exc:
            raise InputError(p, f"not valid JSON (line {exc.lineno})") from None
        return cls.from_dict(data, str(p))


def _clean(value: object) -> str | None:
    """Table cell -> value or None (NaN, None and "" are all missing)."""
    if value is None or (isinstance(value, float) and value != value) or value is pd.NA:
        return None
    text = str(value)
    return text or None


def learn_words(moves: pd.DataFrame, lexicon: Lexicon, cfg: ExtractorConfig) -> list[LexEntry]:
    """Corpus words whose moves mostly carry one gold slot value (frequent and precise enough)."""
    blocked = ENGLISH_STOP_WORDS | set(cfg.stop_words)
    for phrase in (*cfg.deictic, *cfg.negators):
        blocked |= set(tokenize(phrase))
    rows = moves[moves["speaker"].isin(cfg.speakers)] if "speaker" in moves else moves
    n_moves: Counter[str] = Counter()
    surface: dict[str, Counter[str]] = defaultdict(Counter)
    with_value: Counter[tuple[str, str, str]] = Counter()
    for rec in rows[["text", *(f"ref_{s}" for s in WORD_SLOTS)]].itertuples(index=False):
        text = _clean(rec[0])
        if text is None:
            continue
        gold = {s: _clean(v) for s, v in zip(WORD_SLOTS, rec[1:], strict=True)}
        keys: set[str] = set()
        for tok in tokenize(text):
            if tok.isalpha() and len(tok) > 1 and tok not in blocked and not lexicon.knows(tok):
                keys.add(lemma(tok))
                surface[lemma(tok)][tok] += 1
        for key in keys:
            n_moves[key] += 1
            with_value.update((key, s, v) for s, v in gold.items() if v is not None)
    best: dict[str, LexEntry] = {}
    for (key, slot, value), hits in sorted(with_value.items()):
        count = n_moves[key]
        precision = hits / count
        if count < cfg.min_count or precision < cfg.min_precision:
            continue
        entry = LexEntry(surface[key].most_common(1)[0][0], slot, value, "corpus", count, round(precision, 4))
        if key not in best or precision > best[key].precision:
            best[key] = entry
    return [best[k] for k in sorted(best)]


# ---------------------------------------------------------------- extraction


#: The kinds of evidence `ActionExtractor.extract_with_evidence` reports, weakest first by intent.
NO_EVIDENCE = "no referent"
EVIDENCE = (NO_EVIDENCE, "conflicting cues", "one cue", "agreeing cues", "deictic resolved by gesture")
#: The kind `evidence_buckets` gives a move whose slots the dialogue context changed.
CONTEXT_EVIDENCE = "resolved by context"


@dataclass(frozen=True)
class Extraction:
    """What a move refers to; `object` is `<attribute>-<type>` when both are known."""

    type: str | None = None
    attribute: str | None = None
    location: str | None = None
    object: str | None = None


@dataclass
class Mention:
    """Slot values named at one point of an utterance (a deictic carries the pointed target's)."""

    values: dict[str, str]
    negated: bool
    deictic: bool
    landmark: bool = False

    @property
    def counts(self) -> bool:
        """Whether the mention names the referent (not negated, not a landmark)."""
        return not self.negated and not self.landmark


@dataclass
class _Scope:
    """Negation scope while scanning left to right."""

    open: bool = False
    has_mention: bool = False


class ActionExtractor:
    """Words + pointing (+ the move's own H-O action) -> Extraction, using one Lexicon."""

    def __init__(self, lexicon: Lexicon) -> None:
        self.lexicon = lexicon
        self._rules = lexicon.rules

    def mentions(self, text: str | None, deixis_target: str | None = None) -> list[Mention]:
        """Slot mentions in text order, each marked negated or not; deictics carry `deixis_target`'s values."""
        tokens = tokenize(text) if text else []
        lemmas = [lemma(t) for t in tokens]
        found: list[Mention] = []
        scope = _Scope()
        landmark = False
        landmarks = [tuple(p.split()) for p in self._rules.landmarks]
        i = 0
        while i < len(tokens):
            tok = tokens[i]
            if tok in self._rules.negators and not self._is_question(tokens, i):
                scope = _Scope(open=True)
            elif tok in self._rules.scope_breakers or (scope.has_mention and tok in self._rules.determiners):
                scope = _Scope()
            if tok in self._rules.scope_breakers:
                landmark = False
            elif any(m.counts for m in found) and any(tuple(tokens[i:i + len(p)]) == p for p in landmarks):
                landmark = True   # a landmark places a referent already named ("on top of the shelf" is none)
            hit = self.lexicon.match(tokens, lemmas, i)
            if hit is None:
                i += 1
                continue
            length, entry = hit
            if entry is not None:
                found.append(Mention({entry.slot: entry.value}, scope.open, deictic=False, landmark=landmark))
                if landmark and entry.slot in ("type", "location"):   # the landmark's head ends it
                    landmark = False
            else:
                found.append(Mention(self.lexicon.target_values(deixis_target), scope.open, deictic=True))
            if scope.open:
                scope.has_mention = True
            i += length
        return found

    def _is_question(self, tokens: Sequence[str], i: int) -> bool:
        """ "isn't it ...?" / "wasn't that ...?": an auxiliary's n't before its subject asks, not negates."""
        return tokens[i] == "n't" and i + 1 < len(tokens) and tokens[i + 1] in self._rules.question_subjects

    def extract(self, text: str | None, point_target: str | None = None,
                ho_target: str | None = None) -> Extraction:
        """The last mention of each slot that is neither negated nor a landmark wins; deictics take the pointed target
        (else, with `ho_deixis`, the target of the move's H-O action); pointing without a
        deictic fills the slots no spoken value contradicts."""
        return self.extract_with_evidence(text, point_target, ho_target)[0]

    def extract_with_evidence(self, text: str | None, point_target: str | None = None,
                              ho_target: str | None = None) -> tuple[Extraction, str]:
        """`extract`'s result and its evidence (one of `EVIDENCE`): what the slots rest on, the
        extractor's confidence in the bucketed form `evidence_buckets` scores."""
        rules = self._rules
        text, point_target, ho_target = _clean(text), _clean(point_target), _clean(ho_target)
        words = bool(text and text.strip())
        if not words and not rules.point_only_moves:
            return Extraction(), NO_EVIDENCE
        deixis_target = point_target or (ho_target if rules.ho_deixis else None)
        mentions = self.mentions(text, deixis_target)
        spoken = {k: v for m in mentions if m.counts and not m.deictic for k, v in m.values.items()}
        conflict = any(spoken.get(k, v) != v for m in mentions if m.counts and not m.deictic
                       for k, v in m.values.items())
        if any(spoken.get(k, v) != v for m in mentions if m.deictic for k, v in m.values.items()):
            mentions = [m for m in mentions if not m.deictic]   # words that contradict the gesture win
            conflict = True
        chosen: dict[str, str] = {}
        cues = 0
        for m in mentions:
            if m.counts and m.values:
                chosen.update(m.values)
                cues += 1
        if (rules.point_without_deictic or not words) and not any(m.deictic for m in mentions):
            pointed = self.lexicon.target_values(point_target)
            if all(chosen.get(slot, value) == value for slot, value in pointed.items()):
                chosen = {**pointed, **chosen}
                cues += bool(pointed)
            elif pointed:
                conflict = True
        attr, typ = chosen.get("attribute"), chosen.get("type")
        obj = self.lexicon.inventory.object_id(attr, typ) if attr and typ else None
        if not chosen:
            evidence = NO_EVIDENCE
        elif conflict:
            evidence = "conflicting cues"
        elif any(m.deictic and m.counts and m.values for m in mentions):
            evidence = "deictic resolved by gesture"
        else:
            evidence = "one cue" if cues <= 1 else "agreeing cues"
        return Extraction(type=typ, attribute=attr, location=chosen.get("location"), object=obj), evidence


def extract_moves(moves: pd.DataFrame, extractor: ActionExtractor, progress: bool = False) -> pd.DataFrame:
    """A copy of `moves` with pred_type/pred_attribute/pred_location/pred_object columns.

    Reads text, point_target and (when present) ho_target; each distinct
    combination is extracted once.
    """
    missing = [c for c in ("text", "point_target") if c not in moves.columns]
    if missing:
        raise ValueError(f"moves lack columns {missing}")
    no_ho = pd.Series(None, index=moves.index, dtype=object)
    columns = (moves["text"], moves["point_target"], moves["ho_target"] if "ho_target" in moves.columns else no_ho)
    keys = list(zip(*(map(_clean, col) for col in columns), strict=True))
    cache = {k: extractor.extract(*k) for k in progress_bar(dict.fromkeys(keys), desc="extract", unit="move",
                                                    enabled=progress)}
    out = moves.copy()
    for slot in SLOTS:
        out[f"pred_{slot}"] = pd.Series([getattr(cache[k], slot) for k in keys], index=moves.index, dtype=object)
    return out


# ---------------------------------------------------------------- context


@dataclass
class DialogueContext:
    """What the task's dialogue so far makes salient, as perceived: the latest object (type and
    colour as far as known) and place mentioned, shown, pointed at or opened, and which came last."""

    object: dict[str, str] = field(default_factory=dict)
    location: str | None = None
    latest: str | None = None   # "object" or "location"
    said_type: dict[str, str] = field(default_factory=dict)   # speaker -> the type they named last

    def see_object(self, values: dict[str, str]) -> None:
        """An object referred to: a new type replaces the colour known for the old one."""
        if "type" in values and values["type"] != self.object.get("type"):
            self.object = {}
        self.object.update({k: values[k] for k in ("type", "attribute") if k in values})
        self.latest = "object"

    def see_location(self, location: str) -> None:
        self.location, self.latest = location, "location"


class ContextResolver:
    """Context mode: each move's extraction completed from the `DialogueContext` of the moves before it.

    Rules (what the words leave open, never what they state; a slot is filled only when empty):
    1. A colour without a type ("the red one", "the red") takes the type its speaker named last
       (an ellipsis continues the speaker's own description), else the latest object's.
    2. A move with an anaphor and no gesture of its own refers back: "there"/"here" to the latest
       place (not in "there it is", "here you go": those present an object); "it", "that (one)",
       "this", "one" in a move that names nothing to the latest salient entity: the latest object
       (its type only after "other": "the other one"), or the latest place. Negation does not stop
       this: "no, not that one" refers to the object it rejects.
    Then the move's own words, pointing and H-O action update the context.
    """

    def __init__(self, extractor: ActionExtractor) -> None:
        self.extractor = extractor
        self.lexicon = extractor.lexicon
        rules = extractor.lexicon.rules
        self._anaphors, self._places = set(rules.anaphors), set(rules.place_words)
        self._contrast = set(rules.contrast_words)
        self._non_referring = rules.non_referring

    def resolve(self, extraction: Extraction, text: str | None, point_target: str | None,
                ho_target: str | None, ctx: DialogueContext, speaker: str | None = None) -> Extraction:
        """`extraction` (the move-level reading of `speaker`'s move) completed from `ctx`."""
        tokens = tokenize(text) if text else []
        words = set(tokens)
        chosen = {s: v for s in WORD_SLOTS if (v := getattr(extraction, s)) is not None}
        if "attribute" in chosen and "type" not in chosen:
            own = ctx.said_type.get(speaker) if speaker is not None else None
            if own is not None or "type" in ctx.object:
                chosen["type"] = own or ctx.object["type"]
        joined = f" {' '.join(tokens)} "
        talk = any(f" {' '.join(tokenize(p))} " in joined for p in self._non_referring)
        presents = any(a in self._places and b in ("it", "you", "we") for a, b in zip(tokens, tokens[1:], strict=False))
        if words & self._anaphors and point_target is None and ho_target is None and not talk:
            if words & self._places and not presents and "location" not in chosen and ctx.location is not None:
                chosen["location"] = ctx.location
            elif not chosen and words & (self._anaphors - self._places):
                if ctx.latest == "object":
                    keep = ("type",) if words & self._contrast else ("type", "attribute")
                    chosen.update({k: v for k, v in ctx.object.items() if k in keep})
                elif ctx.latest == "location" and "location" not in chosen:
                    chosen["location"] = ctx.location  # type: ignore[assignment]
        attr, typ = chosen.get("attribute"), chosen.get("type")
        obj = self.lexicon.inventory.object_id(attr, typ) if attr and typ else None
        return Extraction(type=typ, attribute=attr, location=chosen.get("location"), object=obj)

    def observe(self, resolved: Extraction, point_target: str | None, ho_target: str | None,
                ctx: DialogueContext, speaker: str | None = None, named_type: str | None = None) -> None:
        """What the move makes salient: its place and object in words, then its gesture or H-O target
        (`named_type`: the type the words name, remembered as the speaker's own)."""
        if named_type is not None and speaker is not None:
            ctx.said_type[speaker] = named_type
        if resolved.location is not None:
            ctx.see_location(resolved.location)
        named = {k: v for k in ("type", "attribute") if (v := getattr(resolved, k)) is not None}
        if named:
            ctx.see_object(named)
        for target in (point_target, ho_target):
            shown = self.lexicon.target_values(target)
            if "location" in shown:
                ctx.see_location(shown["location"])
            elif shown:
                ctx.see_object(shown)


def context_order(moves: pd.DataFrame) -> list[Any]:
    """The index labels of `moves` in dialogue order (session, start time, task, move)."""
    keys = [c for c in ("session_id", "start_s", "task_id", "move_idx") if c in moves.columns]
    return moves.sort_values(keys, kind="stable").index.tolist() if keys else moves.index.tolist()


def evidence_buckets(scored: pd.DataFrame, extractor: ActionExtractor, gold: str = "intent",
                     pred: str = "ctx") -> list[dict[str, Any]]:
    """The extractor's confidence table: per kind of evidence (`EVIDENCE`; "resolved by context"
    where the context mode changed the move's own extraction), the share of `scored`'s moves, their
    count and whole-move accuracy of `{pred}_*` against `{gold}_*`; shares sum to 1."""
    kinds, right = [], []
    for row in scored.to_dict("records"):
        kind = extractor.extract_with_evidence(row["text"], row["point_target"], row.get("ho_target"))[1]
        if any(_clean(row[f"pred_{s}"]) != _clean(row[f"{pred}_{s}"]) for s in SLOTS):
            kind = CONTEXT_EVIDENCE
        kinds.append(kind)
        right.append(all(_clean(row[f"{gold}_{s}"]) == _clean(row[f"{pred}_{s}"]) for s in SLOTS))
    table = pd.DataFrame({"kind": kinds, "right": right})
    n = max(len(table), 1)
    return [{"evidence": kind, "n": int((table["kind"] == kind).sum()),
             "share": float((table["kind"] == kind).sum() / n),
             "accuracy": float(table.loc[table["kind"] == kind, "right"].mean()) if (table["kind"] == kind).any()
             else None} for kind in (*EVIDENCE, CONTEXT_EVIDENCE)]


def extract_moves_in_context(moves: pd.DataFrame, extractor: ActionExtractor) -> pd.DataFrame:
    """A copy of `moves` with ctx_type/ctx_attribute/ctx_location/ctx_object: the context mode.

    The context starts empty at each task (each session, without `task_id`) and runs over the
    moves of both speakers in dialogue order; only perceived values enter it.
    """
    resolver = ContextResolver(extractor)
    no_ho = pd.Series(None, index=moves.index, dtype=object)
    ho = moves["ho_target"] if "ho_target" in moves.columns else no_ho
    task = moves["task_id"] if "task_id" in moves.columns else no_ho
    out: dict[Any, Extraction] = {}
    ctx, current = DialogueContext(), None
    for i in context_order(moves):
        key = (moves.at[i, "session_id"], _clean(task.at[i]))
        if key != current:
            ctx, current = DialogueContext(), key
        text, point, target = _clean(moves.at[i, "text"]), _clean(moves.at[i, "point_target"]), _clean(ho.at[i])
        speaker = _clean(moves.at[i, "speaker"])
        alone = extractor.extract(text, point, target)
        resolved = resolver.resolve(alone, text, point, target, ctx, speaker)
        said = extractor.extract(text).type if alone.type is not None else None   # named, not pointed at
        resolver.observe(resolved, point, target, ctx, speaker, said)
        out[i] = resolved
    result = moves.copy()
    for slot in SLOTS:
        result[f"ctx_{slot}"] = pd.Series([getattr(out[i], slot) for i in moves.index], index=moves.index,
                                          dtype=object)
    return result


def with_intent_gold(moves: pd.DataFrame) -> pd.DataFrame:
    """`moves` with `intent_*` columns: as given, or the `ref_*` values when a table has none
    (a corpus annotated without the intent level: every value counts as explicit)."""
    missing = {f"intent_{s}": moves[f"ref_{s}"] for s in SLOTS if f"intent_{s}" not in moves.columns}
    return moves.assign(**missing) if missing else moves


# ---------------------------------------------------------------- evaluation


def slot_scores(gold: Sequence[object], pred: Sequence[object]) -> dict[str, float | int]:
    """Precision/recall/F1 of one slot.

    TP: prediction equals the non-null gold value. Every other non-null prediction
    is a FP (gold null or different); every non-null gold value not predicted
    exactly is a FN (so a wrong value counts as both). Undefined ratios are 0.
    """
    g = [_clean(v) for v in gold]
    p = [_clean(v) for v in pred]
    tp = sum(1 for a, b in zip(g, p, strict=True) if a is not None and a == b)
    n_pred = sum(b is not None for b in p)
    n_gold = sum(a is not None for a in g)
    return _prf(tp, n_pred - tp, n_gold - tp)


def _prf(tp: int, fp: int, fn: int) -> dict[str, float | int]:
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"precision": precision, "recall": recall, "f1": f1, "tp": tp, "fp": fp, "fn": fn}


def evaluate(df: pd.DataFrame, gold: str = "ref", pred: str = "pred") -> dict[str, Any]:
    """Per-slot scores of `{pred}_*` against `{gold}_*` (default pred_* against ref_*), their micro
    average, and whole-move exact match."""
    per_slot = {s: slot_scores(df[f"{gold}_{s}"].tolist(), df[f"{pred}_{s}"].tolist()) for s in SLOTS}
    micro = _prf(*(sum(int(per_slot[s][k]) for s in SLOTS) for k in ("tp", "fp", "fn")))
    exact = [all(_clean(r[f"{gold}_{s}"]) == _clean(r[f"{pred}_{s}"]) for s in SLOTS)
             for r in df[[f"{c}_{s}" for c in (gold, pred) for s in SLOTS]].to_dict("records")]
    return {"n_moves": len(df), "slots": per_slot, "micro": micro,
            "exact_match": sum(exact) / len(exact) if exact else 0.0}


# ---------------------------------------------------------------- the `extract` stage


def split_sessions(moves: pd.DataFrame, splits: Path | None, source: str) -> tuple[set[str], set[str], pd.Series]:
    """(fit, test) session ids from the corpus's session split, and each move's split label
    (train / val / test, as the split table says): the lexicon is learned on the train and val
    sessions, scored on the held-out test sessions (`corpus.split`)."""
    sessions = moves["session_id"].astype(str)
    split = load_or_make_split(splits, sessions.unique().tolist(), splits or source)
    test = sessions_of(split, "test") & set(sessions)
    fit = set(sessions) - test
    if not fit or not test:
        raise InputError(splits or source, "the split leaves no training or no test session")
    labels = sessions.map(dict(zip(split["session_id"].astype(str), split["split"].astype(str), strict=True)))
    return fit, test, labels


def read_moves(path: Path) -> pd.DataFrame:
    """A moves table (Parquet, or CSV) with the columns the extractor needs."""
    if not path.exists():
        raise InputError(path, "moves table not found")
    if path.suffix.lower() == ".csv":
        try:
            df = pd.read_csv(path, dtype=str, keep_default_na=True)
        except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
            raise InputError(path, f"not a readable CSV file ({exc.__class__.__name__})") from None
    else:
        df = read_df(path)
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(path, f"moves table lacks columns {missing}")
    return df


def intent_metrics(scored: pd.DataFrame) -> dict[str, Any]:
    """Both modes against the intent-level gold: the move alone (pred_*) and in context (ctx_*)."""
    return {"without_context": evaluate(scored, "intent", "pred"), "with_context": evaluate(scored, "intent", "ctx")}


def _metrics(scored: pd.DataFrame, baseline: pd.DataFrame, cfg: ExtractorConfig,
             extractor: ActionExtractor) -> dict[str, Any]:
    """Held-out scores over the configured speakers, plus the fit sessions' (train + val) and
    by-speaker views, the baseline, and the confidence buckets (`evidence_buckets`, intent-level
    gold, context mode)."""
    def part(df: pd.DataFrame, *splits: str) -> pd.DataFrame:
        return df[df["split"].isin(splits) & df["speaker"].isin(cfg.speakers)]

    test = part(scored, "test")
    return {
        "test": evaluate(test),
        "test_intent": intent_metrics(test),
        "train": evaluate(part(scored, "train", "val")),
        "test_by_speaker": {sp: evaluate(g) for sp, g in scored[scored["split"] == "test"].groupby("speaker")},
        "baseline_inventory_lexicon_test": evaluate(part(baseline, "test")),
        "test_moves_with_text": int(test["text"].map(_clean).notna().sum()),
        "test_moves_with_pointing": int(test["point_target"].map(_clean).notna().sum()),
        "test_confidence_buckets": evidence_buckets(test, extractor),
    }


def run(args: argparse.Namespace) -> int:
    inventory = load_corpus_config(args.config).inventory
    cfg = load_settings(ExtractorConfig, args)
    check_output_dir(args.out, STAGE)
    moves = with_intent_gold(read_moves(args.moves))
    ood = with_intent_gold(read_moves(args.ood)) if args.ood else None
    train_ids, test_ids, split = split_sessions(moves, args.splits, str(args.moves))
    base_lexicon = Lexicon.from_inventory(inventory, cfg)
    lexicon = base_lexicon.extend_from_moves(moves[split != "test"], cfg)
    extractor = ActionExtractor(lexicon)
    scored = extract_moves_in_context(extract_moves(moves, extractor, progress=True), extractor).assign(split=split)
    baseline = extract_moves(moves, ActionExtractor(base_lexicon)).assign(split=split)
    metrics = {
        "config": asdict(cfg), "lemmatizer": lemmatizer_name(),
        "n_train_sessions": len(train_ids), "n_test_sessions": len(test_ids),
        "lexicon_size": len(lexicon), "learned_words": [asdict(e) for e in lexicon.learned],
        **_metrics(scored, baseline, cfg, extractor),
    }
    if ood is not None:
        ood_scored = extract_moves_in_context(extract_moves(ood, extractor), extractor)
        ood_eld = ood_scored[ood_scored["speaker"].isin(cfg.speakers)]
        metrics["ood"] = {"moves": str(args.ood), "n_sessions": int(ood["session_id"].nunique()),
                          "move_level": evaluate(ood_eld), "intent": intent_metrics(ood_eld)}
    out: Path = args.out
    with staged_dir(out, STAGE) as tmp:
        lexicon.save(tmp / "lexicon.json")
        atomic_write_text(json.dumps(metrics, indent=1) + "\n", tmp / "extractor_metrics.json")
        if not args.no_extractions:
            atomic_write_table(versioned_table(scored), tmp / "extractions.parquet")
    f1 = {s: round(metrics["test"]["slots"][s]["f1"], 4) for s in SLOTS}
    intent = {k: round(v["micro"]["f1"], 4) for k, v in metrics["test_intent"].items()}
    log.info("extract: %d moves (%d test sessions), lexicon %d entries (%d learned); test slot F1 %s; "
             "intent micro-F1 %s -> %s", len(moves), len(test_ids), len(lexicon), len(lexicon.learned), f1, intent, out)
    return 0
