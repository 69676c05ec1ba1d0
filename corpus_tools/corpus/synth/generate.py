"""The ground truth of a synthetic corpus: scenes, task targets and sessions of simulated tasks.

Session i draws from four generators spawned from (seed, i): dialogue (scene, targets, every
word and act: `Talk`, `EldTurns`, `HelTurns`), timing (`Clock`, the date), annotation noise and
recognition, so the same seed and configuration give the same sessions, and a bigger corpus
extends a smaller one with the same seed.
"""

from __future__ import annotations

from collections import Counter
from datetime import datetime, timedelta, timezone
from typing import Mapping

import numpy as np

from corpus_tools.core.progress import progress_bar
from corpus_tools.core.config import Inventory
from corpus_tools.corpus.synth.config import SynthConfig
from corpus_tools.corpus.synth.eld import EldTurns
from corpus_tools.corpus.synth.hel import HelTurns
from corpus_tools.corpus.synth.noise import DA_NEIGHBOURS, annotation_noise, recognise
from corpus_tools.corpus.synth.talk import Talk
from corpus_tools.corpus.synth.task_state import TaskState
from corpus_tools.corpus.synth.timing import Clock, ms
from corpus_tools.corpus.synth.truth import Session, Task


def play_task(talk: Talk, inv: Inventory, scene: Mapping[str, list[str]], target: str, location: str) -> TaskState:
    """One Find task, ELD's opening first, then HEL and ELD in turn until the object is handed over
    or ELD gives up (at the latest `max_moves_per_task` - 4 moves in)."""
    state = TaskState(talk, inv, scene, target, location)
    eld, hel = EldTurns(state), HelTurns(state)
    eld.opening()
    while not state.done:
        if len(state.acts) >= state.cfg.max_moves_per_task - 4:
            eld.give_up()
            break
        hel.step()
        if not state.done:
            eld.step()
    return state


def _scene(rng: np.random.Generator, cfg: SynthConfig, inv: Inventory) -> dict[str, list[str]]:
    """Objects per location; a few 'focus' types get several colours, so wrong-colour distractors exist."""
    objects = inv.objects
    lo, hi = cfg.objects_per_location
    counts = [int(rng.integers(lo, hi + 1)) for _ in inv.locations]
    total = min(sum(counts), len(objects))
    focus = set(rng.choice(len(inv.types), size=min(3, len(inv.types)), replace=False).tolist())
    w = np.array([3.0 if inv.types.index(inv.split_object(o)[1]) in focus else 1.0 for o in objects])
    chosen = rng.choice(len(objects), size=total, replace=False, p=w / w.sum()).tolist()
    scene: dict[str, list[str]] = {}
    pos = 0
    for loc, n in zip(inv.locations, counts):
        scene[loc] = [objects[i] for i in chosen[pos:pos + n]]
        pos += n
    return scene


def _targets(rng: np.random.Generator, scene: Mapping[str, list[str]], inv: Inventory, n: int) -> list[str]:
    """Task targets, preferring objects with a same-type distractor somewhere in the scene."""
    placed = [o for loc in inv.locations for o in scene[loc]]
    types = Counter(inv.split_object(o)[1] for o in placed)
    w = np.array([3.0 if types[inv.split_object(o)[1]] > 1 else 1.0 for o in placed])
    n = min(n, len(placed))
    return [placed[i] for i in rng.choice(len(placed), size=n, replace=False, p=w / w.sum()).tolist()]


def _session_date(seed: int, index: int, rng: np.random.Generator) -> str:
    """The recording date of session `index` (ISO 8601): a day from the seed and index, a time drawn."""
    base = datetime(2014, 3, 3, 9, 0, 0, tzinfo=timezone(timedelta(hours=1)))
    day = (seed % 97) + index // 3
    return (base + timedelta(days=day, minutes=int(rng.integers(0, 8 * 60)),
                             seconds=int(rng.integers(0, 60)))).isoformat()


def check_inventory(inv: Inventory) -> None:
    """The generator speaks HCRC Map Task acts and the six H-O actions; refuse an inventory lacking them."""
    needed = {d for tags in DA_NEIGHBOURS.values() for d in tags} | set(DA_NEIGHBOURS)
    missing = sorted(needed - set(inv.da_tags)) + sorted(
        {"open", "close", "take-out", "show", "hand-over", "put-back"} - set(inv.ho_actions))
    if missing:
        raise ValueError(f"inventory lacks tags the generator uses: {missing}")
    if min(len(inv.types), len(inv.attributes), len(inv.locations)) < 2:
        raise ValueError("inventory needs at least 2 types, 2 attributes and 2 locations")


def _generate_session(index: int, seq: np.random.SeedSequence, cfg: SynthConfig, inv: Inventory,
                      seed: int) -> Session:
    """Session `index` from its seed sequence `seq` (module docstring: the four generators)."""
    rng_dialogue, rng_time, rng_noise, rng_asr = (np.random.default_rng(s) for s in seq.spawn(4))
    talk = Talk(rng_dialogue, cfg, inv)
    scene = _scene(rng_dialogue, cfg, inv)
    n_tasks = int(rng_dialogue.integers(cfg.tasks_per_session[0], cfg.tasks_per_session[1] + 1))
    targets = _targets(rng_dialogue, scene, inv, n_tasks)
    clock = Clock(rng_time, cfg, ms(float(rng_time.uniform(1.0, 5.0))))
    date = _session_date(seed, index, rng_time)
    initial = {loc: tuple(objs) for loc, objs in scene.items()}
    tasks: list[Task] = []
    for task_id, target in enumerate(targets):
        location = next(loc for loc in inv.locations if target in scene[loc])
        sim = play_task(talk, inv, scene, target, location)
        moves = [recognise(rng_asr, annotation_noise(rng_noise, clock.place(a), cfg.da_noise, inv.da_tags), cfg)
                 for a in sim.acts]
        start = moves[0].start_ms - ms(float(rng_time.uniform(0.1, 0.5)))
        end = clock.cursor + ms(float(rng_time.uniform(0.1, 0.5)))
        tasks.append(Task(task_id=task_id, target_object=target, target_type=sim.type, target_attribute=sim.attr,
                          target_location=location, start_ms=start, end_ms=end, success=sim.success,
                          moves=tuple(moves), eld_knows_location=sim.knows, opening=sim.opening,
                          misunderstanding=sim.misunderstanding, wrong_guesses=sim.wrong_guesses))
        if sim.success:
            scene[location].remove(target)
        clock.cursor = end + ms(clock.uniform(*cfg.task_gap_s))
    return Session(session_id=f"session_{index:03d}", seed=seed, date=date, scene=initial, tasks=tuple(tasks))


def generate_corpus(cfg: SynthConfig, inventory: Inventory, seed: int, progress: bool = False) -> list[Session]:
    """The ground truth of a synthetic corpus: `cfg.n_sessions` sessions, deterministic in `seed`.

    Session i depends only on (seed, i, cfg, inventory), so a bigger corpus
    extends a smaller one with the same seed.
    """
    check_inventory(inventory)
    children = np.random.SeedSequence(seed).spawn(cfg.n_sessions)
    return [_generate_session(i, seq, cfg, inventory, seed)
            for i, seq in enumerate(progress_bar(children, desc="synth", unit="session", enabled=progress))]
