"""The environment's settings (`EnvConfig`): light, so that configs and `--help` need no env code,
and below both the env and its perception noise."""

from __future__ import annotations

from dataclasses import dataclass, field

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import RewardConfig

STATE_MODES = ("belief", "paper", "oracle")


@dataclass(frozen=True)
class EnvConfig:
    """Environment hyperparameters. Rates of 0 switch a component off.

    reward: the paper's reward (r, Z, M). max_turns: episode limit (default M).
    p_know: ELD knows where the goal is (else guesses). p_recall: after HEL shows ELD's
    guessed location is wrong, ELD names the true location (else another untried one).
    n_objects: objects per location (>= 2). same_type_weight: sampling weight of goal-type
    distractors relative to others. error_rate: the error module, MATCH -> MISMATCH in that
    share of the variables a turn makes MATCH (0.25 in the paper's training).
    ssre / wrong_da / wrong_point: perception noise (the user study had 0.064 / 0.151 /
    0.136). state: "belief" (HEL's belief and its own memory, the default), "paper" (the
    seed's three variables alone: the memory block stays zero) or "oracle" (the ablation that
    compares HEL's hypotheses with the hidden goal). camera_miss: the share of HEL's looks into
    a location in which its camera sees nothing there (what it sees feeds its memory).
    da_confidence: (share, accuracy) of the four confidence buckets of perception (train-da's
    calibration table, `confidence_buckets`); a perceived act's bucket is drawn given whether it
    is right, DA and slots (P(bucket | right) is proportional to share x accuracy, P(bucket |
    wrong) to share x (1 - accuracy)). The default is the paper pipeline's tiny ALBERT on its
    test split.
    """

    reward: RewardConfig = field(default_factory=RewardConfig)
    max_turns: int | None = None
    p_know: float = 0.7
    p_recall: float = 0.5
    n_objects: int = 3
    same_type_weight: float = 3.0
    error_rate: float = 0.0
    ssre: float = 0.0
    wrong_da: float = 0.0
    wrong_point: float = 0.0
    state: str = "belief"
    camera_miss: float = 0.05
    da_confidence: tuple[tuple[float, float], ...] = ((0.23, 0.48), (0.17, 0.55), (0.28, 0.85), (0.32, 0.95))

    def __post_init__(self) -> None:
        if self.state not in STATE_MODES:
            raise ValueError(f"state must be one of {STATE_MODES}")

    @property
    def turn_limit(self) -> int:
        return self.max_turns if self.max_turns is not None else self.reward.max_turns

    def check(self, inventory: Inventory) -> None:
        """Raise ValueError for settings the scene cannot satisfy."""
        n_loc, n_obj = len(inventory.locations), len(inventory.objects)
        if not 2 <= self.n_objects <= n_obj // n_loc:
            raise ValueError(f"n_objects must lie in [2, {n_obj // n_loc}] for this inventory")
        if self.turn_limit < 1:
            raise ValueError("max_turns must be >= 1")
        for name in ("p_know", "p_recall", "error_rate", "ssre", "wrong_da", "wrong_point", "camera_miss"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1]")
        table = self.da_confidence
        if (len(table) != 4 or any(len(row) != 2 or not 0 < row[0] <= 1 or not 0 < row[1] < 1 for row in table)):
            raise ValueError("da_confidence must be four (share, accuracy) pairs, shares in (0, 1], accuracies "
                             "in (0, 1)")
