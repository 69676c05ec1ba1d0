"""The Gymnasium env as users reach it: `gymnasium.make` on a simulator folder written the way the
workflow writes it (inventory from the YAML config), `check_env`, `action_masks()` for MaskablePPO."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import corpus_tools  # noqa: F401  (registers the env id)
from corpus_tools.cli import main
from corpus_tools.core.config import load_corpus_config
from corpus_tools.core.errors import InputError
from corpus_tools.env.find_task import FindTaskEnv

DEFAULT_CONFIG = Path(__file__).parents[1] / "pipelines" / "config" / "default.yaml"


@pytest.fixture(scope="module")
def workflow_simulator(parsed_fixture: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A project folder holding models/fixture/simulator, fit with the workflow's inventory (the
    YAML leaves empty synonym lists out, so it is not spelled like `Inventory()`)."""
    root = tmp_path_factory.mktemp("project")
    out = root / "models" / "fixture" / "simulator"
    assert main(["fit-simulator", "--tables", str(parsed_fixture), "--out", str(out), "--config",
                 str(DEFAULT_CONFIG), "--epochs", "2"]) == 0
    return root


def test_readme_make_line_works_and_passes_check_env(workflow_simulator: Path, monkeypatch) -> None:
    monkeypatch.chdir(workflow_simulator)
    env = gymnasium.make("corpus_tools/FindTask-v0", simulator="models/fixture/simulator")
    check_env(env.unwrapped, skip_render_check=True)
    inner = env.unwrapped
    assert inner.inventory == load_corpus_config(DEFAULT_CONFIG).inventory  # the one stored with the model
    obs, info = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        mask = inner.action_masks()
        np.testing.assert_array_equal(mask, info["action_mask"].astype(bool))
        obs, _, term, trunc, info = env.step(int(rng.choice(np.flatnonzero(mask))))
        if term or trunc:
            obs, info = env.reset()
    assert env.observation_space.contains(obs)


def test_a_truly_different_inventory_is_refused_naming_the_field(workflow_simulator: Path) -> None:
    folder = workflow_simulator / "models" / "fixture" / "simulator"
    inv = load_corpus_config(DEFAULT_CONFIG).inventory
    assert FindTaskEnv(inventory=inv, simulator=folder).inventory == inv  # the same meaning: accepted
    other = dataclasses.replace(inv, locations=("drawer", "shelf", "fridge"))
    with pytest.raises(InputError, match="another inventory.*locations"):
        FindTaskEnv(inventory=other, simulator=folder)


def test_an_edited_inventory_in_the_model_folder_is_refused(workflow_simulator: Path, tmp_path: Path) -> None:
    folder = tmp_path / "simulator"
    shutil.copytree(workflow_simulator / "models" / "fixture" / "simulator", folder)
    cfg = folder / "config.json"
    cfg.write_text(cfg.read_text(encoding="utf-8").replace('"cabinet"', '"fridge"'), encoding="utf-8")
    with pytest.raises(InputError, match="does not match its inventory_hash"):
        FindTaskEnv(simulator=folder)


@pytest.mark.slow
def test_maskable_ppo_trains_on_the_env_without_a_wrapper(workflow_simulator: Path, monkeypatch) -> None:
    sb3_contrib = pytest.importorskip("sb3_contrib")
    monkeypatch.chdir(workflow_simulator)
    env = gymnasium.make("corpus_tools/FindTask-v0", simulator="models/fixture/simulator")
    model = sb3_contrib.MaskablePPO("MlpPolicy", env, n_steps=512, batch_size=128, seed=0, device="cpu")
    model.learn(total_timesteps=2_000)
    assert model.num_timesteps >= 2_000
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, action_masks=env.unwrapped.action_masks(), deterministic=True)
    assert env.unwrapped.action_masks()[int(action)]
