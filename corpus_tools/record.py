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
  utterance from `corpus_tools.e2e.UtterancePool` when `--tables` names the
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
import hashlib
import json
import logging
import signal
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

from corpus_tools.config import Inventory, load_corpus_config
from corpus_tools.env import EnvConfig, FindTaskEnv
from corpus_tools.errors import InputError
from corpus_tools.hel_text import hel_utterance
from corpus_tools.mcap_io import EpisodeLogger, TrajectoryWriter, corpus_sessions_to_mcap
from corpus_tools.noise import NOISE_UNIFORMS, N_NOISE_UNIFORMS, PerceptionNoise
from corpus_tools.spec import STATE_VARS, Intent, Var
from corpus_tools.state import (ACKNOWLEDGE, Goal, Hypotheses, state_of, update_from_hel,
                                update_from_user)
from corpus_tools.tables import read_df
from corpus_tools.usermodel import IntentCodes, UserPolicy

if TYPE_CHECKING:
    from corpus_tools.policies import Policy

log = logging.getLogger(__name__)

_USER_STUDY = PerceptionNoise()
#: Perception-noise presets: (ssre, wrong_da, wrong_point). "user-study" = the seed's measured rates
#: (PerceptionNoise's defaults: 6.4 % SSRE, 15.1 % wrong DAs, 13.6 % wrong pointing).
NOISE_PRESETS: dict[str, tuple[float, float, float]] = {
    "none": (0.0, 0.0, 0.0),
    "user-study": (_USER_STUDY.ssre, _USER_STUDY.wrong_da, _USER_STUDY.wrong_point),
}
NOISE_KINDS = ("ssre", "wrong_da", "wrong_pointing")
_U_SSRE, _U_WRONG_DA, _U_WRONG_POINT = (NOISE_UNIFORMS.index(k) for k in ("ssre", "wrong_da", "wrong_point"))
CORPUS_TABLES = ("moves", "tasks", "sessions")

#: ELD's words for a clean intent (rng -> text, or None for silence).
Realiser = Callable[[Intent, np.random.Generator], "str | None"]


def with_noise(config: EnvConfig, preset: str) -> EnvConfig:
    """`config` with the perception-noise rates of `preset` (a NOISE_PRESETS key)."""
    ssre, wrong_da, wrong_point = NOISE_PRESETS[preset]
    return dataclasses.replace(config, ssre=ssre, wrong_da=wrong_da, wrong_point=wrong_point)


def config_hash(settings: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON of `settings` (what a recording or report depends on)."""
    blob = json.dumps(settings, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


# --------------------------------------------------------------------------- perception noise with known kinds

@dataclass
class NoiseTally:
    """How many ELD acts could be corrupted, and how many were, per noise kind.

    SSRE and wrong-DA rates are per speech act (an act with a DA); as in
    `PerceptionNoise`, a wrong DA is drawn only for acts without an SSRE, so
    `wrong_da_rate` is over those. The wrong-pointing rate is per pointing act.
    """

    speech: int = 0
    ssre: int = 0
    wrong_da: int = 0
    pointing: int = 0
    wrong_point: int = 0

    def add(self, speech: np.ndarray, ssre: np.ndarray, wrong_da: np.ndarray, pointing: np.ndarray,
            wrong_point: np.ndarray) -> None:
        self.speech += int(speech.sum())
        self.ssre += int(ssre.sum())
        self.wrong_da += int(wrong_da.sum())
        self.pointing += int(pointing.sum())
        self.wrong_point += int(wrong_point.sum())

    def rates(self) -> dict[str, float]:
        def ratio(a: int, b: int) -> float:
            return a / b if b else float("nan")

        return {"ssre_rate": ratio(self.ssre, self.speech),
                "wrong_da_rate": ratio(self.wrong_da, self.speech - self.ssre),
                "wrong_point_rate": ratio(self.wrong_point, self.pointing)}


class NoisyPerception:
    """A perceive hook for either environment: `PerceptionNoise` with the kinds applied kept.

    `single` is FindTaskEnv's hook (Intent), `batch` BatchedFindTaskEnv's (IntentCodes).
    Uniforms come from the generator the environment passes (seeded by its reset).
    After each call `last_kinds` (single) or `last_flags` (batch: ssre, wrong_da,
    wrong_point boolean arrays) say what was injected; `tally` accumulates the counts.
    """

    def __init__(self, noise: PerceptionNoise) -> None:
        self.noise = noise
        self.codec = noise.codec
        self.tally = NoiseTally()
        self.last_kinds: tuple[str, ...] = ()
        self.last_flags: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @classmethod
    def from_config(cls, config: EnvConfig, inventory: Inventory) -> NoisyPerception:
        return cls(PerceptionNoise(inventory, ssre=config.ssre, wrong_da=config.wrong_da,
                                   wrong_point=config.wrong_point))

    def _flags(self, da: np.ndarray, point: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
        n = self.noise
        speech = da >= 0
        pointing = point >= 0
        ssre = speech & (u[:, _U_SSRE] < n.ssre)
        wrong_da = speech & ~ssre & (u[:, _U_WRONG_DA] < n.wrong_da)
        wrong_point = pointing & (u[:, _U_WRONG_POINT] < n.wrong_point)
        self.tally.add(speech, ssre, wrong_da, pointing, wrong_point)
        return ssre, wrong_da, wrong_point

    def batch(self, clean: IntentCodes, rng: np.random.Generator) -> IntentCodes:
        u = rng.random((len(clean.da), N_NOISE_UNIFORMS))
        self.last_flags = self._flags(clean.da, clean.point, u)
        return self.noise.corrupt_batch(clean, u)

    def single(self, clean: Intent, rng: np.random.Generator) -> Intent:
        u = rng.random((1, N_NOISE_UNIFORMS))
        codes = self.codec.encode(clean)
        flags = self._flags(np.array([codes[0]]), np.array([codes[5]]), u)
        self.last_kinds = tuple(k for k, f in zip(NOISE_KINDS, flags, strict=True) if f[0])
        return self.noise.corrupt_u(clean, u[0].tolist())


def clean_state(pre: Hypotheses, clean: Intent, last_hel: int | None, goal: Goal, believed: str,
                inventory: Inventory) -> tuple[Var, Var, Var]:
    """The state HEL would hold had ELD's act been perceived correctly: the clean act integrated
    into the hypotheses HEL held before it (`pre`), by the shared update rules."""
    return state_of(update_from_user(pre, clean, last_hel, inventory), goal, believed)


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
    from corpus_tools.e2e import UtterancePool  # only needed with --tables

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


def hel_slots(action: int, hyp: Hypotheses, target: str | None, inventory: Inventory) -> dict[str, str | None]:
    """Slot values for HEL's utterance (`hel_utterance` keywords): its hypotheses, with the
    action's own target (the location it opens, the object it shows)."""
    location = target if target in inventory.locations else hyp.location
    obj = target if target is not None and inventory.split_object(target) else hyp.object
    type_ = hyp.type if hyp.type is not None or obj is None else inventory.split_object(obj)[1]
    return {"type_": type_, "location": location, "obj": obj}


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


def load_user(simulator: Path | None, inventory: Inventory) -> UserPolicy | None:
    """The behaviour-cloned simulator in `simulator`, or None (the environments' rule user)."""
    if simulator is None:
        return None
    from corpus_tools.simulator import BCUser

    return BCUser.load(simulator, inventory)


def run(args: argparse.Namespace) -> int:
    if args.corpus is not None:
        paths = record_corpus(args.corpus, args.out, args.corpus_name, progress=True)
        log.info("record: %d corpus sessions of %s -> %s", len(paths), args.corpus, args.out)
        return 0
    if args.episodes < 1:
        raise InputError("--episodes", "must be >= 1")
    if args.out.suffix != ".mcap":
        raise InputError(args.out, "output of --policy must be a .mcap file")
    import torch

    from corpus_tools.policies import load_policy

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
                              user=load_user(args.simulator, inventory), realise=realise,
                              metadata={"config_hash": config_hash(settings), "noise": args.noise,
                                        "policy": args.policy, "eld_words": words}, progress=True)
    log.info("record: %d episodes (%d successful, %d turns, %d messages) of %s -> %s", summary.episodes,
             summary.successes, summary.turns, summary.messages, args.policy, args.out)
    return 0
