"""Record interaction episodes, or parsed corpus sessions, as MCAP trajectories (topics: docs/DATA_DICTIONARY.md).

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

`/im/state` is HEL's belief it decided on (after integrating ELD's perceived
act); its `clean` value is the belief HEL would hold had that act been
perceived correctly (the environment's `info["clean_state"]`), so `injected`
names the variables that perception noise changed in this turn; `true` is
the oracle comparison with the hidden goal (`info["true_state"]`), for
analysis only. Perception noise is applied here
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

from corpus_tools.core.config import (
    Inventory,
    config_hash,
    load_corpus_config,
    load_settings,
)
from corpus_tools.core.errors import InputError
from corpus_tools.core.mcap_io import (
    EpisodeLogger,
    TrajectoryWriter,
    corpus_sessions_to_mcap,
)
from corpus_tools.core.spec import STATE_VARS, Intent, Var
from corpus_tools.core.tables import read_df
from corpus_tools.dialogue.eld_text import template_utterance
from corpus_tools.dialogue.hel_text import hel_slots, hel_utterance
from corpus_tools.env.find_task import EnvConfig, FindTaskEnv
from corpus_tools.env.noise import NoisyPerception, with_noise
from corpus_tools.evaluation.settings import RecordConfig
from corpus_tools.simulator.usermodel import UserPolicy, load_user

if TYPE_CHECKING:
    from corpus_tools.policy.policies import Policy

log = logging.getLogger(__name__)

CORPUS_TABLES = ("moves", "tasks", "sessions")

#: ELD's words for a clean intent (rng -> text, or None for silence).
Realiser = Callable[[Intent, np.random.Generator], "str | None"]






# --------------------------------------------------------------------------- perception noise with known kinds







# --------------------------------------------------------------------------- ELD's words







def utterance_realiser(tables: Path | None, inventory: Inventory,
                       splits: Path | None = None) -> tuple[Realiser, str]:
    """ELD's words: utterances of the held-out test sessions of the corpus in `tables`
    (`UtterancePool`; the session split in `splits`, else the default one) when given, else
    templates. Returns the realiser and a name for the metadata."""
    if tables is None:
        return (lambda intent, rng: template_utterance(intent, inventory)), "template"
    from corpus_tools.perception.end_to_end import (
        UtterancePool,  # only needed with --tables
    )

    pool = UtterancePool.held_out(tables, inventory, splits)
    return (lambda intent, rng: pool.realise_text(intent, rng) or None), f"corpus:{Path(tables).name}:test"


# --------------------------------------------------------------------------- simulated episodes

@dataclass(frozen=True)
class RecordSummary:
    """What a recording holds."""

    path: Path
    episodes: int
    successes: int
    turns: int
    messages: int




def _state_message(info: dict[str, Any]) -> dict[str, Any]:
    def named(state: tuple[int, ...]) -> dict[str, Var]:
        return {v: Var(x) for v, x in zip(STATE_VARS, state, strict=True)}

    return {**named(info["state"]), "clean": named(info["clean_state"]), "true": named(info["true_state"])}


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
    """Ctrl-C and SIGTERM (main thread only) set the yielded event instead of raising wherever the
    code is, so the recording stops after a whole episode and never inside the MCAP writer."""
    interrupted = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield interrupted
        return
    previous = {sig: signal.signal(sig, lambda *_: interrupted.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield interrupted
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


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
    while True:
        action = int(policy.act(obs[None], info["action_mask"][None], rng)[0])
        perception.last_kinds = ()
        obs, reward, terminated, truncated, nxt = env.step(action)
        target = nxt["hel_target"]
        slots = hel_slots(action, info["hypotheses"], target, inv)
        logger.step(None, realise(info["clean_intent"], text_rng), info["clean_intent"].to_dict(),
                    {**info["perceived_intent"].to_dict(), "noise": list(kinds)},
                    {"id": action, "target": target}, hel_utterance(action, text_rng, **slots),
                    _state_message(info), reward, nxt["illegal"])
        if terminated or truncated:
            logger.end_episode(None, success=bool(terminated))
            return bool(terminated), int(nxt["turn"])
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

def run(args: argparse.Namespace) -> int:
    if args.corpus is not None:
        paths = record_corpus(args.corpus, args.out, args.corpus_name, progress=True)
        log.info("record: %d corpus sessions of %s -> %s", len(paths), args.corpus, args.out)
        return 0
    cfg = load_settings(RecordConfig, args)
    if args.out.suffix != ".mcap":
        raise InputError(args.out, "output of --policy must be a .mcap file")
    import torch

    from corpus_tools.policy.policies import load_policy

    torch.set_num_threads(1)  # Q-network inference one observation at a time
    inventory = load_corpus_config(args.config).inventory
    env_config = with_noise(EnvConfig(max_turns=cfg.max_turns), cfg.noise)
    policy = load_policy(args.policy)
    realise, words = utterance_realiser(args.tables, inventory, args.splits)
    corpus = args.corpus_name or (args.tables.name if args.tables else
                                  args.simulator.name if args.simulator else "none (rule user)")
    settings = {"policy": args.policy, "episodes": cfg.episodes, "seed": cfg.seed, "noise": cfg.noise,
                "simulator": str(args.simulator), "tables": str(args.tables), "words": words,
                "env": dataclasses.asdict(env_config), "inventory": dataclasses.asdict(inventory)}
    summary = record_episodes(policy, args.out, episodes=cfg.episodes, seed=cfg.seed, corpus=corpus,
                              env_config=env_config, inventory=inventory,
                              user=load_user(args.simulator, inventory)[0], realise=realise,
                              metadata={"config_hash": config_hash(settings), "noise": cfg.noise,
                                        "policy": args.policy, "eld_words": words}, progress=True)
    log.info("record: %d episodes (%d successful, %d turns, %d messages) of %s -> %s", summary.episodes,
             summary.successes, summary.turns, summary.messages, args.policy, args.out)
    return 0
