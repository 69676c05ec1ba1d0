"""Settings of the evaluation stages: the `fidelity:`, `record:`, `evaluate:`, `study:` and
`simulated_study:` config sections and the inputs of record, evaluate and study.

Light (no torch, scipy or matplotlib), so each stage's --help and the workflow's config check
import it fast; the stage modules import their config from here.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from corpus_tools.env.config import EnvConfig
from corpus_tools.env.noise import NOISE_PRESETS

#: the perception-noise presets a recording may use
NoisePreset = Literal[tuple(sorted(NOISE_PRESETS))]  # type: ignore[valid-type]
POLICY_SPECS = "random | rule | expert:PATH | qnet:PATH"


@dataclass(frozen=True)
class FidelityConfig:
    """How many dialogues the fidelity report simulates, and from which seed."""

    #: simulated dialogues per user model
    episodes: int = 1000
    #: episode i is seeded seed + i
    seed: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.episodes, int) and self.episodes >= 1):
            raise ValueError("episodes must be an integer >= 1")


@dataclass(frozen=True)
class RecordConfig:
    """What `record --policy` writes to MCAP."""

    #: episodes to record
    episodes: int = 10
    #: episode i is reset with seed + i
    seed: int = 0
    #: perception noise (the user study's rates, or none)
    noise: NoisePreset = "user-study"
    #: episode limit (none: the reward's M)
    max_turns: int | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.episodes, int) and self.episodes >= 1):
            raise ValueError("episodes must be an integer >= 1")
        if self.noise not in NOISE_PRESETS:
            raise ValueError(f"noise must be one of {sorted(NOISE_PRESETS)}")
        if self.max_turns is not None and self.max_turns < 1:
            raise ValueError("max_turns must be >= 1")


def record_inputs(parser: argparse.ArgumentParser) -> None:
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--policy", help=f"HEL policy spec: {POLICY_SPECS}")
    mode.add_argument("--corpus", type=Path, metavar="TABLES_DIR",
                      help="convert the parsed sessions in this folder (moves/tasks/sessions.parquet)")
    parser.add_argument("--corpus-name", help="corpus named in the metadata (default: the tables folder's "
                                              "name, or the simulator folder's)")


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation settings: every policy under the same seeds and conditions."""

    #: episodes per run and condition
    episodes: int = 1000
    #: training seeds ({seed} policies) = the number of runs
    seeds: tuple[int, ...] = (0, 1, 2)
    #: seed of the evaluation episodes (`episode_seeds`)
    eval_seed: int = 0
    #: MCAP episodes per policy (0: none)
    record_episodes: int = 5
    #: level of the intervals (Wilson for rates, t for means)
    confidence: float = 0.95
    #: the least share of a belief key's held-out corpus counts that makes an action eligible
    eligible_share: float = 0.2
    #: rows of the policy table
    table_rows: int = 40
    #: the environment (the trainers' `env:` mapping); the noise rates are set per condition and the
    #: error module is switched off
    env: EnvConfig = field(default_factory=EnvConfig)

    def __post_init__(self) -> None:
        if (self.episodes < 1 or not self.seeds or len(set(self.seeds)) != len(self.seeds) or self.record_episodes < 0
                or not 0 < self.confidence < 1):
            raise ValueError("episodes must be >= 1, seeds non-empty and distinct (a repeated run would narrow the "
                             "intervals), record_episodes >= 0, confidence in (0, 1)")
        if not 0 < self.eligible_share <= 1 or self.table_rows < 1:
            raise ValueError("eligible_share must lie in (0, 1] and table_rows be >= 1")


@dataclass(frozen=True)
class SimulatedStudyConfig:
    """The simulated user study of the workflow (`evaluate --as-study`, then `study`)."""

    #: simulated subjects
    subjects: int = 12
    #: trials per subject
    trials: int = 10

    def __post_init__(self) -> None:
        if self.subjects < 2 or self.trials < 2:
            raise ValueError("a study needs at least 2 subjects and 2 trials each")


def evaluate_inputs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", action="append", default=[], metavar="NAME=SPEC",
                        help="a policy to evaluate (load_policy spec; {seed} = one model per training seed); "
                             "repeatable. Default: random, rule, exhaustive and the expert")
    parser.add_argument("--expert", required=True, type=Path, help="corpus expert JSON (the expert-agreement reference)")
    parser.add_argument("--curves", action="append", default=[], metavar="NAME=DIR",
                        help="a DAgger / DQN output folder with metrics.csv ({seed} allowed); repeatable")
    parser.add_argument("--corpus", default="unspecified", help="corpus name for the report's heading "
                                                                "(default: %(default)s)")
    parser.add_argument("--da-model", type=Path, help="trained DA classifier folder (end-to-end condition)")
    parser.add_argument("--extractor", type=Path, help="action extractor folder (end-to-end condition)")
    parser.add_argument("--as-study", type=int, metavar="N_SUBJECTS",
                        help="also write trials.csv: a simulated user study of N_SUBJECTS subjects")
    parser.add_argument("--study-trials", type=int, default=SimulatedStudyConfig.trials, metavar="T",
                        help="trials per subject (default: %(default)s)")
    parser.add_argument("--study-policy", metavar="NAME", help="policy the subjects use (default: the last --policy)")


@dataclass(frozen=True)
class StudyConfig:
    """Settings of the user-study analysis."""

    #: K, the trials counted as the learning phase
    first_trials: int = 3
    #: level of the Shapiro–Wilk test that picks the paired test (and of the significance marks)
    alpha: float = 0.05
    #: level of Cronbach's alpha's interval
    confidence: float = 0.95

    def __post_init__(self) -> None:
        if self.first_trials < 1 or not 0 < self.alpha < 1 or not 0 < self.confidence < 1:
            raise ValueError("first_trials must be >= 1, alpha and confidence in (0, 1)")


def study_inputs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("trials", type=Path, metavar="TRIALS", help="trials table (.csv or .parquet)")
    parser.add_argument("--questionnaire", type=Path, metavar="TABLE",
                        help="questionnaire table (subject, item, construct, score; .csv or .parquet)")
    parser.add_argument("--baseline", type=Path, metavar="TABLE",
                        help="the baseline system's per-subject values (subject + metric columns)")
    parser.add_argument("--baseline-aggregate", action="append", default=[], metavar="METRIC=MEAN:N[:HALF_WIDTH]",
                        help="a baseline known only by mean and n (values assumed uniformly distributed; repeatable)")
    parser.add_argument("--baseline-name", default="baseline",
                        help="the baseline's name in the report, e.g. HBATN (default: %(default)s)")
