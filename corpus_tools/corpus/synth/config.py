"""The parameters of the synthetic corpus generator (`SynthConfig`, the `synth:` config section) and
its named presets.

Kept free of the generator's imports (numpy and the rest), so that reading the parameters, for a
command line or a config check, costs only the dataclass.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Mapping

from corpus_tools.core.config import section_from_dict

DEFAULT_SEED = 20250


@dataclass(frozen=True)
class SynthConfig:
    """Parameters of the generative model (the `synth:` section of a config file).

    Probabilities are per opportunity (e.g. `p_mishear` per ELD utterance that
    carries a slot). Ranges are inclusive (lo, hi) pairs. The defaults are the
    `paper` preset, calibrated against docs/ARCHITECTURE.md ("Calibration of the synthetic
    corpus"): about 7,600 DA-labelled utterances, 10-16 moves per task, 15-30 % misunderstood
    tasks, a few percent unsuccessful, a TF-IDF + logistic-regression baseline between 65 % and
    85 % on the utterance alone.
    """

    n_sessions: int = 78                 # recording sessions (one .eaf each)
    tasks_per_session: tuple[int, int] = (6, 10)
    objects_per_location: tuple[int, int] = (3, 5)
    #: shares of ELD's opening request: (type only, location only, type and location, neither)
    opening_mix: tuple[float, float, float, float] = (0.44, 0.08, 0.28, 0.20)
    p_attr_with_type: float = 0.6        # ELD names the colour whenever naming the type
    p_eld_knows: float = 0.55            # ELD knows the location (else guesses)
    p_guess_right: float = 0.45          # a guess (first or later) hits the true location
    p_dont_know: float = 0.3             # a guessing ELD asked "where" first says "I don't know"
    p_mishear: float = 0.13              # HEL takes one slot of an ELD utterance for another value
    p_hel_guess_colour: float = 0.6      # HEL, lacking the colour, takes one out instead of asking
    p_hel_ask_location: float = 0.75     # HEL, lacking the location, asks "where" instead of searching
    p_verify_location: float = 0.18      # HEL points at the location and checks before opening
    p_verify_type: float = 0.12          # HEL checks the type before searching ("a cup?")
    p_hel_ack: float = 0.35              # HEL acknowledges new information ("okay")
    p_give_up: float = 0.12              # ELD gives up after a failed search of a guessed place
    p_give_up_repair: float = 0.04       # ELD gives up after rejecting a shown object
    p_eld_ready: float = 0.55            # ELD starts a task with "okay"/"alright" (ready)
    p_eld_point: float = 0.3             # ELD points (with deixis) when naming a location or object
    p_eld_ho: float = 0.03               # ELD opens the location herself ("it's in here")
    p_eld_query: float = 0.08            # ELD asks while HEL searches ("do you see it?")
    p_filler: float = 0.16               # an utterance gets a filler (uh, um, well)
    p_disfluency: float = 0.08           # an utterance gets a repetition or false start
    p_repair: float = 0.05               # a colour repair "the red- the blue one"
    p_synonym: float = 0.25              # a synonym (mug, cupboard) instead of the inventory word
    da_noise: float = 0.035              # annotation noise: label swapped for a plausible neighbour
    words_per_second: float = 2.5
    pause_s: tuple[float, float] = (0.2, 1.5)
    ho_duration_s: tuple[float, float] = (1.0, 3.0)
    point_duration_s: tuple[float, float] = (0.5, 1.5)
    task_gap_s: tuple[float, float] = (2.0, 6.0)
    max_moves_per_task: int = 60         # ELD gives up when a task runs this long
    surface_locations: tuple[str, ...] = ("shelf", "rack", "table", "counter")  # "on the", not "in the"
    style: str = "home"                  # "home" (paper) or "ood": the held-out style (other idiolects)
    frame_concentration: float = 1.0     # Dirichlet concentration of a speaker's preference over phrasings
    p_descriptor: float = 0.15           # an object NP gets a descriptor outside the inventory ("big", "tea")
    p_sublocation: float = 0.15          # a location gets a sub-location ("top drawer")
    p_point_slip: float = 0.5            # ELD names the colour while her pointing lands on a neighbour
    p_landmark: float = 0.3              # ELD places the object by a landmark ("next to the plates")
    p_narrative: float = 0.7             # ELD adds a narrative or a reason (scaled by her verbosity)
    p_off_task: float = 0.25             # ELD makes an off-task remark while HEL searches
    p_self_talk: float = 0.25            # a guessing ELD talks to herself before answering
    p_hear_repair: float = 0.06          # HEL asks ELD to repeat ("sorry, where?")
    p_confirm: float = 1.0               # after a failed search for a misheard type/colour, HEL asks to confirm
    #                                      (0 gives the generator without confirmations, draw for draw)
    p_eld_repair: float = 0.04           # ELD asks HEL to repeat a question ("pardon?")
    p_abandon: float = 0.05              # ELD abandons her first request and restarts
    p_backchannel: float = 0.5           # HEL backchannels ("mhm") during a long ELD turn, overlapping it
    p_asr_error: float = 0.064           # an utterance's recogniser output has a serious error (the text tier)
    p_asr_minor: float = 0.5             # the recogniser drops a filler or fragment (per filler/fragment)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.startswith("p_") or f.name == "da_noise":
                if not 0.0 <= value <= 1.0:
                    raise ValueError(f"{f.name} must be in [0, 1], got {value}")
            elif isinstance(value, tuple) and f.name not in ("opening_mix", "surface_locations"):
                if len(value) != 2 or value[0] > value[1] or value[0] < 0:
                    raise ValueError(f"{f.name} must be a (lo, hi) pair with 0 <= lo <= hi, got {value}")
        if len(self.opening_mix) != 4 or min(self.opening_mix) < 0 or sum(self.opening_mix) <= 0:
            raise ValueError("opening_mix needs 4 non-negative weights")
        if self.n_sessions < 1 or self.tasks_per_session[0] < 1 or self.objects_per_location[0] < 1:
            raise ValueError("n_sessions, tasks_per_session and objects_per_location must be >= 1")
        if self.style not in ("home", "ood") or self.frame_concentration <= 0:
            raise ValueError(f"style must be home or ood and frame_concentration > 0, got {self.style!r}, "
                             f"{self.frame_concentration}")
        if self.words_per_second <= 0 or self.max_moves_per_task < 12:
            raise ValueError("words_per_second must be > 0 and max_moves_per_task >= 12")


#: Named parameter sets. `fixture` is tiny and raises rare phenomena so each occurs at least once.
PRESETS: dict[str, SynthConfig] = {
    "paper": SynthConfig(),
    "ood": SynthConfig(n_sessions=16, style="ood", frame_concentration=0.5, p_narrative=0.8, p_off_task=0.35,
                       p_landmark=0.4, p_asr_error=0.1),
    "fixture": SynthConfig(n_sessions=5, tasks_per_session=(5, 6), opening_mix=(0.35, 0.15, 0.3, 0.2),
                           p_attr_with_type=0.3, p_give_up=0.35, p_give_up_repair=0.1,
                           p_eld_ho=0.6, p_mishear=0.2, p_hel_guess_colour=0.95, p_eld_query=0.15,
                           p_disfluency=0.15, p_repair=0.2, da_noise=0.05, p_hear_repair=0.15,
                           p_eld_repair=0.15, p_abandon=0.15, p_asr_error=0.12),
}


def synth_config_from_dict(data: Mapping[str, Any], base: SynthConfig, source: str) -> SynthConfig:
    """Override `base` with the keys of a `synth:` config section (lists become tuples)."""
    return section_from_dict(SynthConfig, data, source, base=base, section="synth")

