"""Settings of fit-simulator: the `simulator:` config section.

Light (no torch), so `corpus-tools fit-simulator --help` and the workflow's config check import
it fast; `bc_user` imports its config from here.
"""

from __future__ import annotations

from dataclasses import dataclass

from corpus_tools.core.trainer import TrainerSettings


@dataclass(frozen=True)
class SimulatorConfig(TrainerSettings):
    """Hyperparameters of the behaviour-cloned user simulator.

    Adam on mini-batches; the best validation epoch's weights are kept. The sessions come from the
    corpus's session split (`corpus.split`): train fits, val stops early, test is held out.
    """

    lr: float = 3e-3
    batch_size: int = 64
    #: widths of the shared ReLU trunk (dropout after each layer while training)
    hidden: tuple[int, ...] = (64, 64)
    #: Adam weight decay
    weight_decay: float = 1e-5
    #: at most this many epochs
    epochs: int = 60
    #: stop after this many epochs without a better validation log-likelihood (by more than min_delta)
    patience: int = 6
    #: nats per row a validation log-likelihood must gain to count as better
    min_delta: float = 1e-4
    #: synthetic misunderstanding rows per eligible matching context of the training rows
    #: (`misunderstand.synthesize`)
    misunderstanding_ratio: float = 0.3
    #: pseudo-count of the baselines (add-`smoothing` unigram; bigram rows shrunk towards the unigram
    #: with that many pseudo-observations)
    smoothing: float = 1.0
    #: torch threads
    threads: int = 1

    def __post_init__(self) -> None:
        self.check(("epochs", "threads"),
                   hidden=bool(self.hidden) and all(isinstance(h, int) and h > 0 for h in self.hidden),
                   weight_decay=self.weight_decay >= 0, patience=self.patience >= 0, min_delta=self.min_delta >= 0,
                   misunderstanding_ratio=self.misunderstanding_ratio >= 0, smoothing=self.smoothing > 0)
