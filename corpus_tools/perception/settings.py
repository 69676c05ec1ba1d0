"""Settings of the perception stages: the `augment:`, `train_da:` and `extractor:` config sections
and the inputs of augment, train-da, predict-da and extract.

Light (neither torch, transformers, nltk nor nlpaug), so each stage's --help and the workflow's
config check import it fast; the stage modules import their config from here.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path

from corpus_tools.core.spec import CONFIDENCE_EDGES
from corpus_tools.core.trainer import TrainerSettings

# --------------------------------------------------------------------------- augment

#: order in which a copy passes through the augmenters
KINDS = ("synonym", "homophone", "swap", "delete", "spelling", "keyboard", "filler", "repeat", "asr")
#: filled pauses `filler` inserts
FILLER_WORDS = ("uh", "um", "er", "hmm")

#: words that carry the dialogue act itself: no synonym, spelling noise or deletion for them
PROTECTED_WORDS = (
    "yes", "yeah", "yep", "no", "nope", "not", "okay", "ok", "right", "alright", "sure", "thanks",
    "where", "what", "which", "who", "how", "why", "is", "are", "do", "does", "can", "could",
    "this", "that", "these", "those", "here", "there", "i", "you", "it", "the", "a", "an",
    "um", "uh", "er", "erm", "ah", "mhm", "hmm", "huh", "uh-huh", "oh", "so", "and", "or", "one",
    "in", "on", "at", "to", "of", "for", "with", "from", "under", "behind", "next", "top",
)


@dataclass(frozen=True)
class Noise:
    """One augmenter's strength."""

    #: probability that a copy passes through this augmenter
    p: float
    #: share of the copy's words it changes when applied (nlpaug `aug_p`; nlpaug changes at least one word)
    rate: float


@dataclass(frozen=True)
class AugmentConfig:
    """Hyperparameters of the augmentation of the training split.

    filler: rate = share of word gaps that get a filled pause; repeat: share of words that start a
    restart of one or two words; both change at least one place. They are off unless their p is
    set: with train-da's normaliser they did not raise accuracy on hand-written ASR-like transcripts
    or on the synthetic test split (benchmarks/bench_da.py).
    """

    #: augmented copies made per training row
    copies: int = 1
    #: seed of every augmentation draw
    seed: int = 0
    synonym: Noise = Noise(p=0.3, rate=0.2)
    homophone: Noise = Noise(p=0.25, rate=0.3)
    swap: Noise = Noise(p=0.1, rate=0.15)
    delete: Noise = Noise(p=0.15, rate=0.15)
    spelling: Noise = Noise(p=0.15, rate=0.15)
    keyboard: Noise = Noise(p=0.1, rate=0.1)
    filler: Noise = Noise(p=0.0, rate=0.15)
    repeat: Noise = Noise(p=0.0, rate=0.1)
    #: share of the characters of a chosen word that KeyboardAug changes
    keyboard_char_rate: float = 0.1
    #: the filled pauses `filler` draws from
    filler_words: tuple[str, ...] = FILLER_WORDS
    #: probability that a copy is lower-cased and unpunctuated like ASR output
    asr: float = 0.5
    #: never replaced by a synonym or misspelling and never deleted (the CLI adds the inventory's scene
    #: words: types, attributes, locations, synonyms)
    protected_words: tuple[str, ...] = PROTECTED_WORDS

    def __post_init__(self) -> None:
        if self.copies < 0:
            raise ValueError("copies must be >= 0")
        noises = [dataclasses.astuple(getattr(self, kind)) for kind in KINDS[:-1]]
        probs = [self.asr, self.keyboard_char_rate, *(x for noise in noises for x in noise)]
        if not all(0.0 <= x <= 1.0 for x in probs):
            raise ValueError("probabilities and rates must lie in [0, 1]")
        if self.filler.p > 0 and not self.filler_words:
            raise ValueError("filler needs filler_words")

    def probability(self, kind: str) -> float:
        return self.asr if kind == "asr" else getattr(self, kind).p


def augment_inputs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="split da_examples table (from `split`)")


# --------------------------------------------------------------------------- train-da

TINY = "tiny"


@dataclass(frozen=True)
class DATrainConfig(TrainerSettings):
    """Hyperparameters of the dialogue-act classifier.

    The step budget is `min(max_steps, epochs * batches per epoch)`: at most max_steps optimizer
    steps and at most `epochs` passes over the training rows (small tables stop at the epochs,
    large ones at the steps). The default budget (3,300 steps on the paper corpus's augmented
    table) takes 54-61 s on one core; 15 epochs took about 64 s for test accuracy 75.1 / 76.4 /
    75.6 % on seeds 0 / 1 / 2 against 75.3 / 74.5 / 75.7 % with the default (benchmarks/README.md).
    AdamW runs with a linear warm-up (warmup_ratio of the budget), then decays linearly to zero at
    the end of the budget.
    """

    #: learning rate of AdamW: the default suits `tiny`; use about 3e-5 for a pretrained backbone
    lr: float = 2e-3
    batch_size: int = 32
    #: `tiny` (random init, sized by the fields below), `minilm` (the hash-checked all-MiniLM-L6-v2 snapshot of
    #: the `pretrained` extra) or a local folder with any pretrained Hugging Face encoder (ALBERT, BERT, ...)
    backbone: str = TINY
    #: train and predict on ASR-like normalised text (`textnorm.TextNormConfig` defaults)
    normalise: bool = True
    #: embedding size of the `tiny` AlbertConfig
    embedding_size: int = 64
    #: hidden size of the `tiny` AlbertConfig
    hidden_size: int = 128
    #: layers of the `tiny` AlbertConfig
    num_layers: int = 2
    #: attention heads of the `tiny` AlbertConfig
    num_heads: int = 2
    #: feed-forward size of the `tiny` AlbertConfig
    intermediate_size: int = 256
    #: max_position_embeddings of the `tiny` model; texts are truncated to it
    max_length: int = 64
    #: with context, give the previous turn token type 1 (ALBERT's second-segment embedding), so the
    #: model tells the utterance from its context by more than position
    segment_ids: bool = True
    #: SentencePiece pieces asked for (a soft limit: small corpora get fewer). The context-aware
    #: classifier is measured with 500 (benchmarks/bench_da_context.py); the utterance-only model
    #: loses about 1.7 points with it on the paper corpus, so it is not the default
    vocab_size: int = 2000
    #: at most this many passes over the training rows
    epochs: int = 12
    #: at most this many optimizer steps
    max_steps: int = 4500
    #: AdamW weight decay
    weight_decay: float = 0.01
    #: share of the step budget spent warming the learning rate up
    warmup_ratio: float = 0.1
    #: gradient-norm clipping
    max_grad_norm: float = 1.0
    #: batches per window of shuffled rows sorted by length before being cut into batches (each batch is
    #: padded to its longest row only; 1, or a table of fewer than two windows: random batches)
    sort_window: int = 50
    #: validation macro-F1 (then accuracy) every this many steps (at least once an epoch, and after the
    #: last step); the best-scoring weights are kept
    eval_every: int = 300
    #: stop after this many validations without a better score (0: never)
    patience: int = 5
    #: validation fraction of the split made when the table has no split column
    val: float = 0.1
    #: test fraction of the split made when the table has no split column
    test: float = 0.1
    #: inverse regularisation of the TF-IDF logistic-regression baseline
    baseline_c: float = 10.0
    #: inference batch size
    eval_batch_size: int = 256
    #: torch threads
    threads: int = 1
    #: equal-width confidence bins of the expected calibration error (ECE) in metrics.json
    ece_bins: int = 15
    #: inner edges of the confidence buckets of metrics.json's calibration table (share of rows and
    #: accuracy per bucket, calibrated confidence of the test rows)
    confidence_edges: tuple[float, ...] = CONFIDENCE_EDGES

    def __post_init__(self) -> None:
        self.check(("embedding_size", "hidden_size", "num_layers", "num_heads", "intermediate_size", "max_length",
                    "vocab_size", "epochs", "max_steps", "sort_window", "eval_every", "eval_batch_size", "threads",
                    "ece_bins"),
                   warmup_ratio=0 <= self.warmup_ratio < 1, patience=self.patience >= 0,
                   confidence_edges=list(self.confidence_edges) == sorted(set(self.confidence_edges))
                   and all(0 < e < 1 for e in self.confidence_edges))


def train_da_inputs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="Parquet or CSV table of (text, label[, split])")
    parser.add_argument("--text-col", default="text", help="the utterance column (default: %(default)s)")
    parser.add_argument("--label-col", default="label", help="the dialogue-act column (default: %(default)s)")
    parser.add_argument("--split-col", default="split",
                        help="train/val/test column (default: %(default)s); absent: an 80/10/10 split made here")
    parser.add_argument("--dialogue-col", help="context: column naming the dialogue of each turn; with --order-col the "
                                               "previous turn becomes a second input segment (default: utterance only)")
    parser.add_argument("--order-col", help="context: column ordering the turns within a dialogue (e.g. start_s)")
    parser.add_argument("--speaker-col", help="context: column naming the speaker (marks a speaker change)")
    parser.add_argument("--context-label", action="store_true",
                        help="context: the previous turn's act (from --label-col) precedes its text; predict-da "
                             "then needs that column, holding known or predicted acts")


def predict_da_inputs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model_dir", type=Path, help="folder written by train-da")
    parser.add_argument("texts", nargs="*", help="utterances to classify")
    parser.add_argument("--input", type=Path, help="Parquet or CSV table of utterances")
    parser.add_argument("--text-col", default="text", help="text column of --input (default: %(default)s)")
    parser.add_argument("--batch-size", type=int, default=64,
                        help="texts per forward pass, at least 1 (default: %(default)s)")


# --------------------------------------------------------------------------- extract

@dataclass(frozen=True)
class ExtractorConfig:
    """Hyperparameters of the action extractor's lexicon and rules."""

    #: a corpus word joins the lexicon when it occurs in at least this many training moves ...
    min_count: int = 5
    #: ... and at least this share of those moves carry the same gold value for one slot
    #: (e.g. "beaker" -> type cup)
    min_precision: float = 0.9
    #: whose moves the lexicon learns from and the metrics score (the extractor perceives ELD, the user;
    #: every move is still extracted)
    speakers: tuple[str, ...] = ("ELD",)
    #: phrases resolved by the move's pointing target, a location or an object ("that one", "over there")
    deictic: tuple[str, ...] = ("this one", "that one", "this", "that", "these", "those",
                                "over there", "in there", "over here", "in here", "there", "here")
    #: words that negate the mentions after them ("not the red one")
    negators: tuple[str, ...] = ("not", "n't", "never")
    #: tokens that end a negation's scope ("no, the blue one")
    scope_breakers: tuple[str, ...] = ("no", "but", "yes", "yeah", ",", ".", ";", "!", "?", "...", "--")
    #: a determiner after a negated mention starts a new noun phrase, ending the scope
    #: ("not the red one the blue one")
    determiners: tuple[str, ...] = ("the", "a", "an", "this", "that", "these", "those", "it")
    #: "n't" right before one of these asks rather than negates ("isn't it the red one?")
    question_subjects: tuple[str, ...] = ("it", "that", "this", "there", "you", "i", "we")
    #: added to scikit-learn's English stop-word list; neither list is ever learned
    stop_words: tuple[str, ...] = ("um", "uh", "er", "erm", "hm", "hmm", "mm", "okay", "ok", "yeah")
    #: pointing during words with no deictic still fills slots that no spoken value contradicts
    #: ("the cup" + pointing at the drawer)
    point_without_deictic: bool = True
    #: a move with no words takes its slots from the pointing (the gold referents annotate utterances,
    #: and the pointing reaches the interaction manager as the move's point_target anyway)
    point_only_moves: bool = False
    #: a deictic with no pointing is resolved by the target of the move's own H-O action
    #: ("it's in here" while opening the drawer)
    ho_deixis: bool = True
    #: prepositions that introduce a landmark, not the referent: the mentions after one, up to and
    #: including the landmark's head (a type or a location), are left out ("the cup next to the green
    #: bottle" is the cup; docs/ANNOTATION.md)
    landmarks: tuple[str, ...] = ("next to", "behind", "beside", "in front of", "near", "under", "by", "above",
                                  "below")
    #: words that refer to an object or place without naming it; in context mode a move with one and no
    #: gesture of its own takes the latest salient object or place
    anaphors: tuple[str, ...] = ("it", "one", "them", "this", "that", "these", "those", "there", "here")
    #: anaphors that refer to a place
    place_words: tuple[str, ...] = ("there", "here")
    #: "the other one": the latest object's type, not its colour
    contrast_words: tuple[str, ...] = ("other",)
    #: phrases whose anaphor refers to talk or to the task, not to an object or place ("say that again?",
    #: "forget it", "where did I put it"): no context is taken
    non_referring: tuple[str, ...] = ("say that", "hear that", "catch that", "what was that", "put it", "forget it",
                                      "forget about it", "leave it", "where was it", "where is it", "what was it",
                                      "makes me think")

    def __post_init__(self) -> None:
        if self.min_count < 1 or not 0.0 < self.min_precision <= 1.0:
            raise ValueError("extractor min_count must be >= 1 and min_precision in (0, 1]")


def extract_inputs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--moves", required=True, type=Path, help="moves table (Parquet or CSV)")
    parser.add_argument("--ood", type=Path, help="a second moves table (another style) to score both modes on")
    parser.add_argument("--no-extractions", action="store_true", help="do not write extractions.parquet")
