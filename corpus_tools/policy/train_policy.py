"""Train the HEL interaction manager: DAgger warm-up from the corpus expert, or DQN.

    corpus-tools train-policy --algo dagger --tables DIR --out DIR [--simulator MODEL_DIR]
    corpus-tools train-policy --algo dqn --init DAGGER_OUT_OR_CKPT --out DIR [--preset paper|alternative]
    corpus-tools train-policy --algo dqn --preset cold --out DIR

dagger: replays the tables (moves, tasks) into the corpus expert (saved as expert.json),
runs DAgger (`dagger.DAggerConfig`) against the user simulator (the behaviour-cloned one
from --simulator, else the rule-based ELD) and writes ckpt_01 .. ckpt_25, metrics.json /
metrics.csv and the training curves (loss.png, success_turns.png).

dqn: starts from --init (a checkpoint folder, or a DAgger output folder: its ckpt of the
configured init episode, 10 by default) or from random weights (--preset cold), trains
with `dqn.DQNConfig` and writes ckpt_XXXXX every checkpoint_every episodes, final/ (the
last network), metrics.json / metrics.csv (windows), episodes.csv and the curves
(loss_reward.png, success_turns.png). With --tables the windows also report agreement
with the corpus expert.

--config YAML: `inventory:` plus a `dagger:` or `dqn:` section (keys of the dataclass,
`env:` a nested mapping of env.EnvConfig); --seed / --episodes override it. Outputs are
built in a temporary folder next to --out and moved into place at the end.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
from pathlib import Path
from typing import Any

import matplotlib

from corpus_tools.simulator.usermodel import load_user

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from corpus_tools.core.config import Inventory, load_corpus_config, load_yaml  # noqa: E402
from corpus_tools.core.errors import InputError  # noqa: E402
from corpus_tools.core.tables import check_output_dir, read_df, staged_dir  # noqa: E402
from corpus_tools.dialogue.features import ObservationLayout  # noqa: E402
from corpus_tools.dialogue.replay import replay_corpus  # noqa: E402
from corpus_tools.policy.dagger import DAggerConfig, ckpt_name, train_dagger  # noqa: E402
from corpus_tools.policy.dqn import PRESETS, DQNConfig, save_run, train_dqn  # noqa: E402
from corpus_tools.policy.policies import CorpusExpert  # noqa: E402
from corpus_tools.policy.qnet import QNetwork  # noqa: E402

log = logging.getLogger(__name__)

STAGE = "train-policy"


# --------------------------------------------------------------------------- inputs

def load_expert(tables: Path, inventory: Inventory) -> CorpusExpert:
    """The corpus expert fitted on the replay of `tables`/moves.parquet and tasks.parquet."""
    if not tables.is_dir():
        raise InputError(tables, "tables folder not found")
    moves = read_df(_table(tables, "moves"), "moves")
    tasks = read_df(_table(tables, "tasks"), "tasks")
    replay = replay_corpus(moves, tasks, inventory)
    try:
        return CorpusExpert.fit(replay, ObservationLayout(inventory))
    except ValueError as exc:
        raise InputError(tables, str(exc)) from None


def _table(folder: Path, name: str) -> Path:
    path = folder / f"{name}.parquet"
    if not path.is_file():
        raise InputError(path, f"{name} table not found")
    return path




def resolve_init(path: Path, episode: int) -> Path:
    """A checkpoint folder, or a DAgger output folder's ckpt of `episode`."""
    if (path / "model.safetensors").is_file():
        return path
    nested = path / ckpt_name(episode)
    if (nested / "model.safetensors").is_file():
        return nested
    raise InputError(path, f"neither a checkpoint nor a DAgger output folder with {nested.name}/")


def _section(args: argparse.Namespace, name: str) -> dict[str, Any] | None:
    return load_yaml(args.config).get(name) if args.config else None


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {k: getattr(args, k) for k in ("seed", "episodes") if getattr(args, k) is not None}


def _replace(cfg: Any, args: argparse.Namespace) -> Any:
    try:
        return dataclasses.replace(cfg, **_overrides(args))
    except ValueError as exc:
        raise InputError("command line", f"bad option: {exc}") from None


# --------------------------------------------------------------------------- plots

def _twin_plot(path: Path, x: list, left: tuple[str, list], right: tuple[str, list], title: str,
               xlabel: str) -> None:
    """One PNG with two series on twin y axes."""
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
    pts = [(a, b) for a, b in zip(x, left[1], strict=True) if b is not None]
    ax.plot([p[0] for p in pts], [p[1] for p in pts], color="tab:blue", marker=".", label=left[0])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(left[0], color="tab:blue")
    ax2 = ax.twinx()
    pts = [(a, b) for a, b in zip(x, right[1], strict=True) if b is not None]
    ax2.plot([p[0] for p in pts], [p[1] for p in pts], color="tab:orange", marker=".", label=right[0])
    ax2.set_ylabel(right[0], color="tab:orange")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_dagger(history: list[dict[str, Any]], out: Path) -> None:
    ep = [r["episode"] for r in history]
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
    ax.plot(ep, [r["loss"] for r in history], marker=".")
    ax.set(xlabel="DAgger episode", ylabel="cross-entropy loss", title="DAgger training loss")
    fig.tight_layout()
    fig.savefig(out / "loss.png")
    plt.close(fig)
    _twin_plot(out / "success_turns.png", ep, ("success rate", [r["eval_success"] for r in history]),
               ("average turns", [r["eval_turns"] for r in history]),
               "DAgger checkpoints: greedy evaluation", "DAgger episode")


def plot_dqn(windows: list[dict[str, Any]], out: Path, title: str) -> None:
    ep = [w["episode"] for w in windows]
    _twin_plot(out / "loss_reward.png", ep, ("TD loss", [w["loss"] for w in windows]),
               ("average reward", [w["reward"] for w in windows]), f"{title}: loss and reward", "episode")
    _twin_plot(out / "success_turns.png", ep, ("success rate", [w["success"] for w in windows]),
               ("average turns", [w["turns"] for w in windows]), f"{title}: success and turns", "episode")


# --------------------------------------------------------------------------- stages


def _build(out: Path, work) -> Any:
    """Run `work(tmp)` in a `staged_dir` for `out`, published when it returns."""
    with staged_dir(out, STAGE) as tmp:
        return work(tmp)


def run_dagger(args: argparse.Namespace, inventory: Inventory) -> None:
    if args.tables is None:
        raise InputError("command line", "--algo dagger needs --tables (the corpus expert comes from them)")
    if args.init is not None or args.preset not in (None, "paper"):
        raise InputError("command line", "--init and --preset other than paper are DQN options")
    cfg = _replace(DAggerConfig.from_dict(_section(args, "dagger"), args.config or "<defaults>"), args)
    expert = load_expert(args.tables, inventory)
    user, user_name = load_user(args.simulator, inventory)

    def work(tmp: Path) -> list[dict[str, Any]]:
        expert.save(tmp / "expert.json")
        result = train_dagger(expert, cfg, tmp, user, inventory, progress=True)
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
    preset = args.preset or "paper"
    base = DQNConfig.preset(preset)
    cfg = _replace(DQNConfig.from_dict(_section(args, "dqn"), base, args.config or "<defaults>"), args)
    init = None
    if cfg.init == "checkpoint":
        if args.init is None:
            raise InputError("command line", f"preset {preset} starts from a checkpoint: give --init "
                                             "(or --preset cold for random weights)")
        init_episode = DAggerConfig.from_dict(_section(args, "dagger"), args.config or "<defaults>").init_episode
        init = QNetwork.load(resolve_init(args.init, init_episode))
    elif args.init is not None:
        raise InputError("command line", f"preset {preset} starts from random weights; drop --init")
    expert = load_expert(args.tables, inventory) if args.tables is not None else None
    user, user_name = load_user(args.simulator, inventory)
    torch.set_num_threads(1)

    def work(tmp: Path) -> Any:
        def checkpoint(episode: int, net: QNetwork) -> None:
            net.save(tmp / f"ckpt_{episode:05d}", extra={"policy": {"masked": cfg.masked},
                                                        "dqn": {"episode": episode, "preset": preset}})

        result = train_dqn(cfg, init, user, inventory, expert, checkpoint, progress=True)
        result.net.save(tmp / "final", extra={"policy": {"masked": cfg.masked},
                                              "dqn": {"episode": cfg.episodes, "preset": preset}})
        save_run(result, cfg, tmp, {"preset": preset, "user": user_name,
                                    "init": str(args.init) if args.init else "random"})
        plot_dqn(result.windows, tmp, f"DQN ({preset})")
        return result

    result = _build(args.out, work)
    last = result.windows[-1]
    log.info("dqn (%s) vs %s user: %d episodes, %d transitions, %d updates in %.1f s; initial greedy success %.3f "
             "turns %.2f -> final success %.3f turns %.2f reward %.2f -> %s", preset, user_name, cfg.episodes,
             result.transitions, result.updates, result.wall_time_s, result.initial_eval["eval_success"],
             result.initial_eval["eval_turns"], last["eval_success"], last["eval_turns"], last["eval_reward"],
             args.out)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", required=True, choices=("dagger", "dqn"))
    parser.add_argument("--tables", type=Path, help="processed tables folder (moves, tasks): the corpus expert")
    parser.add_argument("--simulator", type=Path, help="behaviour-cloned user simulator folder (default: rule ELD)")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--init", type=Path, help="dqn: checkpoint or DAgger output folder to start from")
    parser.add_argument("--preset", choices=PRESETS, help="dqn: paper (default) | alternative | cold")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--episodes", type=int)
    parser.add_argument("--config", type=Path, help="YAML with inventory: and dagger: / dqn: sections")


def run(args: argparse.Namespace) -> int:
    inventory = load_corpus_config(args.config).inventory
    check_output_dir(args.out, STAGE)
    (run_dagger if args.algo == "dagger" else run_dqn)(args, inventory)
    return 0
