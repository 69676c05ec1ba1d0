"""Train the HEL interaction manager: DAgger warm-up from the corpus expert, or DQN.

dagger: replays --tables into the corpus expert and runs DAgger against the user simulator
(--simulator, else the rule-based ELD). dqn: starts from --init (a checkpoint folder, or a DAgger
output folder's checkpoint of its `init_episode`) or from random weights (--preset cold).
--config YAML: `inventory:` plus a `dagger:` or `dqn:` section; --seed / --episodes override it.
Outputs are built beside --out and moved into place; what each writes: docs/ARCHITECTURE.md,
"train-policy".
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

import torch

from corpus_tools.core.config import Inventory, load_corpus_config, load_settings
from corpus_tools.core.errors import InputError
from corpus_tools.core.plotting import new_figure, save_png, twin_plot
from corpus_tools.core.tables import check_output_dir, staged_dir
from corpus_tools.dialogue.features import ObservationLayout
from corpus_tools.policy.dagger import train_dagger
from corpus_tools.policy.dqn import save_run, train_dqn
from corpus_tools.policy.history import resolve_init
from corpus_tools.policy.policies import CorpusExpert
from corpus_tools.policy.qnet import QNetwork
from corpus_tools.policy.settings import PRESETS, DAggerConfig, DQNConfig
from corpus_tools.simulator.load import load_user

log = logging.getLogger(__name__)

STAGE = "train-policy"


# --------------------------------------------------------------------------- inputs

def load_expert(tables: Path, inventory: Inventory, splits: Path | None = None) -> CorpusExpert:
    """The corpus expert fitted on the replay of `tables`/moves.parquet and tasks.parquet, on the
    train and val sessions of the session split only (`splits`, else the default split): the
    held-out test sessions never fit it."""
    return CorpusExpert.from_tables(tables, inventory, splits, ("train", "val"))


# --------------------------------------------------------------------------- plots

def plot_dagger(history: list[dict[str, Any]], out: Path) -> None:
    ep = [r["episode"] for r in history]
    fig = new_figure(6, 3.6)
    ax = fig.subplots()
    ax.plot(ep, [r["loss"] for r in history], marker=".")
    ax.set(xlabel="DAgger episode", ylabel="cross-entropy loss", title="DAgger training loss")
    save_png(fig, out / "loss.png")
    fig = new_figure(6, 3.6)
    ax = fig.subplots()
    twin_plot(ax, ep, ("success rate", [r["eval_success"] for r in history]),
              ("average turns", [r["eval_turns"] for r in history]), "DAgger episode")
    ax.set_title("DAgger checkpoints: greedy evaluation")
    save_png(fig, out / "success_turns.png")


def plot_dqn(windows: list[dict[str, Any]], out: Path, title: str) -> None:
    ep = [w["episode"] for w in windows]
    for name, left, right, what in (("loss_reward.png", "loss", "reward", "loss and reward"),
                                    ("success_turns.png", "success", "turns", "success and turns")):
        fig = new_figure(6, 3.6)
        ax = fig.subplots()
        labels = {"loss": "TD loss", "reward": "average reward", "success": "success rate", "turns": "average turns"}
        twin_plot(ax, ep, (labels[left], [w[left] for w in windows]), (labels[right], [w[right] for w in windows]),
                  "episode")
        ax.set_title(f"{title}: {what}")
        save_png(fig, out / name)


# --------------------------------------------------------------------------- stages


def _build(out: Path, work) -> Any:
    """Run `work(tmp)` in a `staged_dir` for `out`, published when it returns."""
    with staged_dir(out, STAGE) as tmp:
        return work(tmp)


def run_dagger(args: argparse.Namespace, inventory: Inventory) -> None:
    if args.tables is None:
        raise InputError("command line", "--algo dagger needs --tables (the corpus expert comes from them)")
    if args.init is not None or args.preset not in (None, PRESETS[0]):
        raise InputError("command line", "--init and --preset other than paper are DQN options")
    cfg = load_settings(DAggerConfig, args)
    expert = load_expert(args.tables, inventory, args.splits)
    user, user_name = load_user(args.simulator, inventory)

    def work(tmp: Path) -> list[dict[str, Any]]:
        expert.save(tmp / "expert.json")
        result = train_dagger(expert, cfg, tmp, user, inventory, progress=True)
        result.net.save(tmp / "final")
        plot_dagger(result.history, tmp)
        return result.history

    history = _build(args.out, work)
    best = max(history, key=lambda r: (r["eval_success"], -r["eval_turns"]))
    init = history[min(cfg.init_episode, len(history)) - 1]
    log.info("dagger: %d episodes x %d rollouts vs %s user, expert from %d corpus turns; final dataset %d, "
             "loss %.4f; ckpt %02d success %.3f turns %.2f; best ckpt %02d success %.3f turns %.2f -> %s",
             cfg.episodes, cfg.rollouts, user_name, expert.n_rows, history[-1]["dataset_size"],
             history[-1]["loss"], init["episode"], init["eval_success"], init["eval_turns"], best["episode"],
             best["eval_success"], best["eval_turns"], args.out)


def run_dqn(args: argparse.Namespace, inventory: Inventory) -> None:
    preset = args.preset or PRESETS[0]
    cfg = load_settings(DQNConfig, args, base=DQNConfig.preset(preset))
    init = None
    if cfg.init == "checkpoint":
        if args.init is None:
            raise InputError("command line", f"preset {preset} starts from a checkpoint: give --init "
                                             "(or --preset cold for random weights)")
        init = QNetwork.load(resolve_init(args.init))
    elif args.init is not None:
        raise InputError("command line", f"preset {preset} starts from random weights; drop --init")
    expert = load_expert(args.tables, inventory, args.splits) if args.tables is not None else None
    if expert is None and args.init is not None and (args.init / "expert.json").is_file():
        expert = CorpusExpert.load(args.init / "expert.json", ObservationLayout(inventory))  # DAgger's teacher
    if cfg.margin_weight > 0 and expert is None:
        raise InputError("command line", f"preset {preset} uses the margin term towards the corpus expert: give "
                                         "--tables, or --init a DAgger run folder (it holds expert.json)")
    user, user_name = load_user(args.simulator, inventory)
    torch.set_num_threads(1)

    def work(tmp: Path) -> Any:
        def checkpoint(episode: int, net: QNetwork) -> None:
            net.save(tmp / f"ckpt_{episode:05d}", extra={"policy": {"masked": cfg.masked},
                                                        "dqn": {"episode": episode, "preset": preset}})

        result = train_dqn(cfg, init, user, inventory, expert, checkpoint, progress=True)
        result.net.save(tmp / "final", extra={"policy": {"masked": cfg.masked},
                                              "dqn": {"episode": result.kept_episode, "preset": preset}})
        save_run(result, cfg, tmp, {"preset": preset, "user": user_name,
                                    "init": str(args.init) if args.init else "random"})
        plot_dqn(result.windows, tmp, f"DQN ({preset})")
        return result

    result = _build(args.out, work)
    kept = next(w for w in result.windows if w["episode"] == result.kept_episode)
    log.info("dqn (%s) vs %s user: %d episodes, %d transitions, %d updates in %.1f s; initial greedy success %.3f "
             "turns %.2f -> kept (%s, episode %d) success %.3f turns %.2f reward %.2f -> %s", preset, user_name,
             cfg.episodes, result.transitions, result.updates, result.wall_time_s,
             result.initial_eval["eval_success"], result.initial_eval["eval_turns"], cfg.keep, result.kept_episode,
             kept["eval_success"], kept["eval_turns"], kept["eval_reward"], args.out)


def run(args: argparse.Namespace) -> int:
    inventory = load_corpus_config(args.config).inventory
    check_output_dir(args.out, STAGE)
    (run_dagger if args.algo == "dagger" else run_dqn)(args, inventory)
    return 0
