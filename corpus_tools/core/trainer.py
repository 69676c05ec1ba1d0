"""The settings every trained model shares, declared and checked once.

DAgger, DQN, the user simulator and the DA classifier each train a network with a learning rate,
minibatches, dropout and a seed; their config dataclasses derive from `TrainerSettings` (each
declares these fields again only where its default differs), so the YAML keys and the checks
are the same in all four.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TrainerSettings:
    """Learning rate, minibatch size, dropout and seed of a training run."""

    #: learning rate of the optimiser
    lr: float = 1e-3
    #: rows per minibatch
    batch_size: int = 128
    #: dropout of the network's hidden layers while training
    dropout: float = 0.1
    #: seed of every random draw of the run
    seed: int = 0

    def __post_init__(self) -> None:
        self.check()

    def check(self, positive: tuple[str, ...] = (), **conditions: bool) -> None:
        """ValueError naming each field that is not a positive integer (batch_size and `positive`) or
        whose condition fails (lr > 0, 0 <= dropout < 1, and the subclass's `conditions`).

        A subclass with checks of its own overrides `__post_init__` and calls this once with them."""
        bad = [n for n in ("batch_size", *positive)
               if not (isinstance(getattr(self, n), int) and getattr(self, n) > 0)]
        bad += [n for n, ok in {"lr": self.lr > 0, "dropout": 0 <= self.dropout < 1, **conditions}.items()
                if not ok]
        if bad:
            raise ValueError(f"invalid values of {bad} (sizes and counts are positive integers, lr > 0, "
                             "dropout in [0, 1); see each field's doc line for the others)")
