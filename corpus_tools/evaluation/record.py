"""Record interaction episodes, or parsed corpus sessions, as MCAP trajectories (DESIGN §8).

Two modes of `corpus-tools record`:

    corpus-tools record --policy SPEC --out FILE.mcap --episodes N --seed S
                        [--simulator MODEL_DIR] [--noise user-study|none] [--tables DIR]
                        [--corpus-name NAME] [--max-turns M] [--config YAML]
    corpus-tools record --corpus TABLES_DIR --out DIR [--corpus-name NAME]

The first runs N episodes of `FindTaskEnv` (episode i reset with seed S + i)
with the policy playing HEL against the rule user or a behaviour-cloned
simulator, and logs every turn with `mcap_io.EpisodeLogger`:

- `/eld/utterance`: ELD's words for the simulator's *clean* intent: a corpus
  utterance from `corpus_tools.perception.end_to_end.UtterancePool` when `--tables` names the
  processed tables, else a short template sentence (`template_utterance`);
  silence gives no utterance.
- `/eld/intent` (clean), `/eld/perceived` (after perception noise, with the
  noise kinds applied: ssre / wrong_da / wrong_pointing),
- `/hel/action` (id, name, DA, physical action, target), `/hel/utterance`
  (`hel_text.hel_utterance`), `/im/state`, `/reward`, `/episode`.

`/im/state` is the state HEL decided on (after integrating ELD's perceived
act); its `clean` value is the state HEL would hold had that act been
perceived correctly (same history, the clean act integrated by the shared
rules of `state.update_from_user`), so `injected` names the variables that
perception noise corrupted in this turn. Perception noise is applied here
(`NoisyPerception`, the env's perceive hook) so that the kinds injected are
known exactly; its rates are `EnvConfig`'s ssre / wrong_da / wrong_point.

File metadata: corpus, config_hash (sha256 of the canonical JSON of the
command's settings), seed and package version (added by the writer).

The second mode writes one MCAP per parsed corpus session with the real
timing (`mcap_io.corpus_sessions_to_mcap`).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import signal
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

from corpus_tools.core.config import Inventory, config_hash, load_corpus_config
from corpus_tools.core.errors import InputError
from corpus_tools.core.mcap_io import (
    EpisodeLogger,
    TrajectoryWriter,
    corpus_sessions_to_mcap,
)
from corpus_tools.core.spec import STATE_VARS, Intent, Var
from corpus_tools.core.tables import read_df
from corpus_tools.dialogue.belief import (
    ACKNOWLEDGE,
    Hypotheses,
    clean_state,
    update_from_hel,
)
from corpus_tools.dialogue.hel_text import hel_slots, hel_utterance
from corpus_tools.env.find_task import EnvConfig, FindTaskEnv
from corpus_tools.env.noise import NOISE_PRESETS, NoisyPerception, with_noise
from corpus_tools.simulator.usermodel import UserPolicy, load_user

if TYPE_CHECKING:
    from corpus_tools.policy.policies import Policy

log = logging.getLogger(__name__)

CORPUS_TABLES = ("moves", "tasks", "sessions")

#: ELD's words for a clean intent (rng -> text, or None for silence).
Realiser = Callable[[Intent, np.random.Generator], "str | None"]






# --------------------------------------------------------------------------- perception noise with known kinds







# --------------------------------------------------------------------------- ELD's words

def _noun_phrase(intent: Intent) -> str | None:
    if intent.type is not None:
        return " ".join(["the"] + [w for w in (intent.attribute, intent.type) if w is not None])
    return f"the {intent.attribute} one" if intent.attribute is not None else None


#: Sentence frames per DA: (frame for a noun phrase as object, frame for a bare answer).
_FRAMES: dict[str, str] = {
    "instruct": "Get me {obj}.", "explain": "I'm looking for {obj}.", "query-yn": "Is that {obj}?",
    "query-w": "Where is {obj}?", "check": "{bare}?", "reply-w": "{bare}.", "clarify": "I mean {obj}.",
    "reply-y": "Yes{tail}.", "reply-n": "No{tail}.", "acknowledge": "Okay.", "ready": "Okay, ready.",
    "align": "Okay?",
}


def template_utterance(intent: Intent, inventory: Inventory) -> str | None:
    """A short sentence for a clean intent: its DA's frame filled with the slots it carries
    (pointing at an object -> "that one", at a location -> "there"); None for silence. Used when
    no corpus utterance pool is available."""
    if intent.da is None:
        return None
    at_location = intent.point_target in inventory.locations
    noun = _noun_phrase(intent) or ("that one" if intent.point_target is not None and not at_location else None)
    where = f"in the {intent.location}" if intent.location else ("there" if at_location else None)
    bare = " ".join(x for x in (noun, where) if x) or "that one"
    obj = " ".join(x for x in (noun or ("the one" if where else "it"), where) if x)
    has_words = noun is not None or where is not None
    frame = _FRAMES.get(intent.da, "{bare}.")
    return frame.format(obj=obj, bare=bare[0].upper() + bare[1:], tail=f", {bare}" if has_words else "")


def utterance_realiser(tables: Path | None, inventory: Inventory) -> tuple[Realiser, str]:
    """ELD's words: corpus utterances (`e2e.UtterancePool` from the moves table in `tables`) when
    given, else templates. Returns the realiser and a name for the metadata."""
    if tables is None:
        return (lambda intent, rng: template_utterance(intent, inventory)), "template"
    from corpus_tools.perception.end_to_end import (
        UtterancePool,  # only needed with --tables
    )

    pool = UtterancePool.from_moves(read_df(Path(tables) / "moves.parquet", "moves"), inventory)
    return (lambda intent, rng: pool.realise_text(intent, rng) or None), f"corpus:{Path(tables).name}"


# --------------------------------------------------------------------------- simulated episodes

@dataclass(frozen=True)
class RecordSummary:
    """What a recording holds."""

    path: Path
    episodes: int
    successes: int
    turns: int
    messages: int




def _state_message(state: tuple[int, int, int], clean: tuple[int, int, int]) -> dict[str, Any]:
    return {**{v: Var(s) for v, s in zip(STATE_VARS, state, strict=True)},
            "clean": {v: Var(s) for v, s in zip(STATE_VARS, clean, strict=True)}}


def record_episodes(policy: Policy, out: str | Path, *, episodes: int, seed: int, corpus: str,
                    env_config: EnvConfig | None = None, inventory: Inventory | None = None,
                    user: UserPolicy | None = None, realise: Realiser | None = None,
                    metadata: Mapping[str, Any] | None = None, progress: bool = False) -> RecordSummary:
    """Run `episodes` FindTaskEnv episodes (episode i reset with seed + i) with `policy` as HEL and
    write them to the MCAP file `out`. Perception noise follows `env_config`'s rates (applied
    through `NoisyPerception`); `metadata` adds file-level keys (config_hash defaults to a
    hash of the settings)."""
    inv = inventory or Inventory()
    cfg = env_config or EnvConfig()
    perception = NoisyPerception.from_config(cfg, inv)
    env = FindTaskEnv(dataclasses.replace(cfg, ssre=0.0, wrong_da=0.0, wrong_point=0.0), inv, user,
                      perceive=perception.single if perception.noise.active else None)
    realise = realise or (lambda intent, _rng: template_utterance(intent, inv))
    rng = np.random.default_rng(seed)
    text_rng = np.random.default_rng([seed, 1])
    meta = {"corpus": corpus, "seed": seed, "episodes": episodes, "policy": getattr(policy, "name", "policy"),
            "config_hash": config_hash({"seed": seed, "episodes": episodes, "env": dataclasses.asdict(cfg),
                                        "policy": getattr(policy, "name", "policy")}),
            **(metadata or {})}
    successes = turns = 0
    with _interrupt_between_episodes() as interrupted, TrajectoryWriter(out, meta) as writer:
        logger = EpisodeLogger(writer)
        for i in tqdm(range(episodes), desc="record", unit="episode", disable=not progress):
            success, n = _record_one(env, policy, logger, perception, realise, i, seed + i, rng, text_rng)
            successes += success
            turns += n
            if interrupted.is_set():
                raise KeyboardInterrupt
        n_messages = writer.n_messages
    return RecordSummary(Path(out), episodes, successes, turns, n_messages)


@contextlib.contextmanager
def _interrupt_between_episodes() -> Iterator[threading.Event]:
    """Ctrl-C (SIGINT, main thread only) sets the yielded event instead of raising wherever the
    code is, so the recording stops after a whole episode and never inside the MCAP writer."""
    interrupted = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield interrupted
        return
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.set())
    try:
        yield interrupted
    finally:
        signal.signal(signal.SIGINT, previous)


def _record_one(env: FindTaskEnv, policy: Policy, logger: EpisodeLogger, perception: NoisyPerception,
                realise: Realiser, index: int, seed: int, rng: np.random.Generator,
                text_rng: np.random.Generator) -> tuple[bool, int]:
    """Play and log one episode; (success, turns). Turn k logs ELD's act k (from the reset or the
    previous step's info), HEL's action on it and the step's reward."""
    inv = env.inventory
    perception.last_kinds = ()
    obs, info = env.reset(seed=seed)
    goal = info["goal"]
    logger.begin_episode(index, seed, goal._asdict())
    kinds = perception.last_kinds
    clean = clean_state(Hypotheses(), info["clean_intent"], None, goal, info["believed_location"], inv)
    while True:
        action = int(policy.act(obs[None], info["action_mask"][None], rng)[0])
        perception.last_kinds = ()
        obs, reward, terminated, truncated, nxt = env.step(action)
        target = nxt["hel_target"]
        slots = hel_slots(action, info["hypotheses"], target, inv)
        logger.step(None, realise(info["clean_intent"], text_rng), info["clean_intent"].to_dict(),
                    {**info["perceived_intent"].to_dict(), "noise": list(kinds)},
                    {"id": action, "target": target}, hel_utterance(action, text_rng, **slots),
                    _state_message(info["state"], clean), reward, nxt["illegal"])
        if terminated or truncated:
            logger.end_episode(None, success=bool(terminated))
            return bool(terminated), int(nxt["turn"])
        done_by_hel = ACKNOWLEDGE if nxt["illegal"] else action
        pre = update_from_hel(info["hypotheses"], done_by_hel, target)
        clean = clean_state(pre, nxt["clean_intent"], done_by_hel, goal, nxt["believed_location"], inv)
        kinds, info = perception.last_kinds, nxt


# --------------------------------------------------------------------------- corpus sessions

def record_corpus(tables_dir: str | Path, out_dir: str | Path, corpus: str | None = None,
                  progress: bool = False) -> list[Path]:
    """One MCAP per parsed session of `tables_dir` (moves/tasks/sessions.parquet) into `out_dir`."""
    tables_dir = Path(tables_dir)
    dfs = {name: read_df(tables_dir / f"{name}.parquet", name) for name in CORPUS_TABLES}
    digest = config_hash({"tables": {name: len(df) for name, df in dfs.items()},
                          "sessions": sorted(dfs["sessions"]["source_sha256"].astype(str))})
    return corpus_sessions_to_mcap(dfs["moves"], dfs["tasks"], dfs["sessions"], out_dir,
                                   corpus or tables_dir.name, config_hash=digest, progress=progress)


# --------------------------------------------------------------------------- CLI

def configure(parser: argparse.ArgumentParser) -> None:
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--policy", help="HEL policy spec: random | rule | expert:PATH | qnet:PATH")
    mode.add_argument("--corpus", type=Path, metavar="TABLES_DIR",
                      help="convert the parsed sessions in this folder (moves/tasks/sessions.parquet)")
    parser.add_argument("--out", required=True, type=Path, help="FILE.mcap (--policy) or a folder (--corpus)")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0, help="episode i is reset with seed + i")
    parser.add_argument("--noise", choices=sorted(NOISE_PRESETS), default="user-study",
                        help="perception noise (default: the user study's rates)")
    parser.add_argument("--simulator", type=Path, help="behaviour-cloned ELD folder (default: the rule user)")
    parser.add_argument("--tables", type=Path, help="processed tables folder: realise ELD's words from "
                                                    "corpus utterances (default: templates)")
    parser.add_argument("--config", type=Path, help="YAML with the `inventory:` section")
    parser.add_argument("--corpus-name", help="corpus named in the metadata (default: the tables folder's "
                                              "name, or the simulator folder's)")
    parser.add_argument("--max-turns", type=int, help="episode limit (default M = 20)")




def run(args: argparse.Namespace) -> int:
    if args.corpus is not None:
        paths = record_corpus(args.corpus, args.out, args.corpus_name, progress=True)
        log.info("record: %d corpus sessions of %s -> %s", len(paths), args.corpus, args.out)
        return 0
    if args.episodes < 1:
        raise InputError("--episodes", "must be >= 1")
    if args.max_turns is not None and args.max_turns < 1:
        raise InputError("--max-turns", f"must be >= 1, got {args.max_turns}")
    if args.out.suffix != ".mcap":
        raise InputError(args.out, "output of --policy must be a .mcap file")
    import torch

    from corpus_tools.policy.policies import load_policy

    torch.set_num_threads(1)  # Q-network inference one observation at a time
    inventory = load_corpus_config(args.config).inventory
    env_config = with_noise(EnvConfig(max_turns=args.max_turns), args.noise)
    policy = load_policy(args.policy)
    realise, words = utterance_realiser(args.tables, inventory)
    corpus = args.corpus_name or (args.tables.name if args.tables else
                                  args.simulator.name if args.simulator else "none (rule user)")
    settings = {"policy": args.policy, "episodes": args.episodes, "seed": args.seed, "noise": args.noise,
                "simulator": str(args.simulator), "tables": str(args.tables), "words": words,
                "env": dataclasses.asdict(env_config), "inventory": dataclasses.asdict(inventory)}
    summary = record_episodes(policy, args.out, episodes=args.episodes, seed=args.seed, corpus=corpus,
                              env_config=env_config, inventory=inventory,
                              user=load_user(args.simulator, inventory)[0], realise=realise,
                              metadata={"config_hash": config_hash(settings), "noise": args.noise,
                                        "policy": args.policy, "eld_words": words}, progress=True)
    log.info("record: %d episodes (%d successful, %d turns, %d messages) of %s -> %s", summary.episodes,
             summary.successes, summary.turns, summary.messages, args.policy, args.out)
    return 0
