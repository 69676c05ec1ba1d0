"""Record interaction episodes, or parsed corpus sessions, as MCAP trajectories (topics: docs/DATA_DICTIONARY.md).

With --policy: N episodes of `FindTaskEnv` (episode i reset with seed S + i), the policy playing
HEL against the rule user or a behaviour-cloned simulator, every turn logged with HEL's belief,
the belief under clean perception and the noise injected. With --corpus: one MCAP per parsed
corpus session, with the real timing. Details: docs/ARCHITECTURE.md, "record".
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

from corpus_tools.core.progress import progress_bar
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
    is_recording,
)
from corpus_tools.core.spec import STATE_VARS, Intent, Var
from corpus_tools.core.tables import check_output_file, read_df
from corpus_tools.dialogue.eld_text import template_utterance
from corpus_tools.dialogue.hel_text import hel_slots, hel_utterance
from corpus_tools.env.find_task import BatchedFindTaskEnv, CodeNames, EnvConfig
from corpus_tools.env.noise import NoisyPerception, injected_kinds, with_noise
from corpus_tools.env.rollout import Observer, Step, rollout
from corpus_tools.evaluation.settings import RecordConfig
from corpus_tools.simulator.load import load_user
from corpus_tools.simulator.usermodel import UserPolicy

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
    from corpus_tools.perception.utterances import UtterancePool  # only needed with --tables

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




def _state_message(info: dict[str, Any], row: int) -> dict[str, Any]:
    """/im/state of slot `row` from a batched env's info: the belief HEL decided on, the clean one, the oracle."""
    def named(key: str) -> dict[str, Var]:
        return {v: Var(x) for v, x in zip(STATE_VARS, info[key][row].tolist(), strict=True)}

    return {**named("state"), "clean": named("clean_state"), "true": named("true_state")}


def record_episodes(policy: Policy, out: str | Path, *, episodes: int, seed: int, corpus: str,
                    env_config: EnvConfig | None = None, inventory: Inventory | None = None,
                    user: UserPolicy | None = None, realise: Realiser | None = None,
                    metadata: Mapping[str, Any] | None = None, progress: bool = False) -> RecordSummary:
    """Run `episodes` episodes (episode i reset with seed + i) with `policy` as HEL and write them to
    the MCAP file `out`: one `rollout` per episode on a batched env of one slot (the env
    `FindTaskEnv` steps), reset with the episode's seed, which also seeds its perception.
    Perception noise follows `env_config`'s rates (applied through `NoisyPerception`); `metadata`
    adds file-level keys (config_hash defaults to a hash of the settings)."""
    from corpus_tools.policy.policies import group_actor  # the policy layer (torch) only when recording episodes

    inv = inventory or Inventory()
    cfg = env_config or EnvConfig()
    perception = NoisyPerception.from_config(cfg, inv)
    env = BatchedFindTaskEnv(1, dataclasses.replace(cfg, ssre=0.0, wrong_da=0.0, wrong_point=0.0), inv, user,
                             perceive=perception.batch if perception.noise.active else None, autoreset=False)
    realise = realise or (lambda intent, _rng: template_utterance(intent, inv))
    actor = group_actor([policy], [np.random.default_rng(seed)], [0, 1], whole_groups=True)
    text_rng = np.random.default_rng([seed, 1])
    meta = {"corpus": corpus, "seed": seed, "episodes": episodes, "policy": getattr(policy, "name", "policy"),
            "config_hash": config_hash({"seed": seed, "episodes": episodes, "env": dataclasses.asdict(cfg),
                                        "policy": getattr(policy, "name", "policy")}),
            **(metadata or {})}
    successes = turns = 0
    with _interrupt_between_episodes() as interrupted, TrajectoryWriter(out, meta) as writer:
        recorder = _Recorder(env, EpisodeLogger(writer), perception, realise, text_rng)
        for i in progress_bar(range(episodes), desc="record", unit="episode", enabled=progress):
            recorder.episode, recorder.seed = i, seed + i
            rollout(env, actor, [recorder], seed=[seed + i])
            successes += recorder.success
            turns += recorder.turns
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


class _Recorder(Observer):
    """Logs the episode of a batched env's one slot (`rollout` observer): turn k logs ELD's act k
    (from the reset or the previous step's info), HEL's action on it and the step's reward."""

    def __init__(self, env: BatchedFindTaskEnv, logger: EpisodeLogger, perception: NoisyPerception,
                 realise: Realiser, text_rng: np.random.Generator) -> None:
        self.env, self.logger, self.perception = env, logger, perception
        self.realise, self.text_rng = realise, text_rng
        self.names = CodeNames(env.inventory)
        self.episode, self.seed, self.success, self.turns = 0, 0, False, 0
        self.kinds: tuple[str, ...] = ()

    def _take_kinds(self) -> tuple[str, ...]:
        """The noise kinds of the act just perceived (none if nothing was), cleared for the next."""
        kinds = injected_kinds(self.perception.last_flags, 0)
        self.perception.last_flags = None
        return kinds

    def on_reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self.logger.begin_episode(self.episode, self.seed, self.names.goal(self.env, 0)._asdict())
        self.kinds = self._take_kinds()

    def on_step(self, step: Step) -> None:
        info, nxt, codec = step.info, step.next_info, self.env.codec
        action = int(step.actions[0])
        target = self.names.target(int(nxt["hel_action"][0]), int(nxt["hel_target"][0]))
        slots = hel_slots(action, self.names.hypotheses(info["hypotheses"][0].tolist()), target, self.env.inventory)
        clean = codec.decode([x[0] for x in info["clean"]])
        perceived = codec.decode([x[0] for x in info["perceived"]])
        self.logger.step(None, self.realise(clean, self.text_rng), clean.to_dict(),
                         {**perceived.to_dict(), "noise": list(self.kinds)},
                         {"id": action, "target": target}, hel_utterance(action, self.text_rng, **slots),
                         _state_message(info, 0), float(step.reward[0]), bool(nxt["illegal"][0]))
        if step.terminated[0] or step.truncated[0]:
            self.logger.end_episode(None, success=bool(step.terminated[0]))
            self.success, self.turns = bool(step.terminated[0]), int(nxt["turn"][0])
        self.kinds = self._take_kinds()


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
    check_output_file(args.out, "record", inputs=[args.policy.partition(":")[2] or None, args.tables, args.simulator,
                                                 args.splits, args.config],
                      mine=is_recording)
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
