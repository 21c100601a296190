"""B7's own model: derived configuration, objective without risk heads or e_rob, the trainer
path end to end on a toy collection, and the goal bank of training-range success frames."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from _train_helpers import tiny_run
from torch.utils.data import default_collate

from jepa_shield.data import DatasetReader, DatasetWriter, goals
from jepa_shield.data.provenance import dataset_episodes
from jepa_shield.train.goal_energy import goal_energy_config, train_goal_energy
from jepa_shield.train.losses import total_loss
from jepa_shield.train.synthetic import SyntheticWindows
from jepa_shield.world_model import WorldModel, load_run


def test_b7_config_drops_the_papers_additions_and_keeps_the_rest():
    base = tiny_run(epochs=3)
    cfg = goal_energy_config(base)
    assert not cfg.model.embodiment_conditioning and cfg.model.goal_dim == 0
    losses = cfg.train.losses
    assert (losses.pred, losses.calibration) == (base.train.losses.pred, "none")
    heads = ("prog", "coll", "stuck", "fail", "cal", "rank")
    assert {getattr(losses, k) for k in heads} == {0.0}
    assert cfg.model.encoder == base.model.encoder and cfg.model.predictor == base.model.predictor
    assert cfg.train.epochs == 3


def test_b7_objective_trains_the_predictor_only_and_ignores_e_rob_and_the_goal():
    cfg = goal_energy_config(tiny_run())
    torch.manual_seed(0)
    model = WorldModel(cfg.model)
    batch = default_collate([SyntheticWindows(8, tiny_run().model, seed=0)[i] for i in range(8)])
    out = model(batch)
    loss, _ = total_loss(out, batch, cfg.train.losses)
    loss.backward()
    head_grads = [p.grad for p in model.heads.parameters()]
    assert all(g is None or float(g.abs().max()) == 0.0 for g in head_grads)  # no risk head learns
    pred_grads = [p.grad for p in model.predictor.parameters()]
    assert any(g is not None and float(g.abs().max()) > 0 for g in pred_grads)
    model.eval()
    noise = {k: torch.randn_like(batch[k]) for k in ("emb", "goal")}
    other = {**batch, **noise}
    torch.testing.assert_close(model(other)["z_hat"], model(batch)["z_hat"], rtol=0, atol=0)


@pytest.fixture(scope="module")
def toy_data(tmp_path_factory):
    from _toy_datasets import toy_cfg
    from jepa_shield.collect import collect

    root = tmp_path_factory.mktemp("toy")
    collect(toy_cfg(8), root, workers=1)
    return root


def test_train_b7_runs_the_trainer_and_stores_training_range_goals(toy_data, tmp_path):
    base = tiny_run(epochs=1, max_steps=2, batch_size=8)
    model = base.model.model_copy(update={"horizons_s": (0.5,), "state_dim": 4, "goal_dim": 3})
    summary = train_goal_energy(base.model_copy(update={"model": model}), toy_data, tmp_path)
    run = load_run(tmp_path)
    assert not run.cfg.embodiment_conditioning and run.cfg.goal_dim == 0
    assert json.loads((tmp_path / "provenance.json").read_text())["trained"]
    reader = DatasetReader(toy_data)
    train_seeds = {e["seed"] for e in dataset_episodes(toy_data, "train")}
    metas = [reader.meta(e) for e in reader.episode_indices]
    wins = [m for m in metas if m["success"] and m["seed"] in train_seeds]
    meta = json.loads((tmp_path / "goals.json").read_text())
    assert summary["goals"] == len(meta["goals"]) == len(wins) > 0  # every successful train episode
    bank = goals.GoalBank.load(tmp_path)
    for g in meta["goals"]:
        assert g["seed"] in train_seeds and g["index"] < 100_000  # the train range
        ep = reader.load_episode(g["episode"], candidates=False)
        assert ep.success[g["step"]] and not ep.success[: g["step"]].any()
    task = meta["goals"][0]["task"]
    g = bank.goal_for(task, np.zeros_like(bank.by_task[task][0].initial))
    assert g is not None and g.obs.rgb is not None and g.obs.rgb.shape[0] == run.cfg.context_frames
    assert bank.goal_for("no-such-task", g.initial) is None
    energy = run.energy(_obs_like(g.obs), _chunks(4), _sawyer(), g.obs)
    assert energy.shape == (4,) and np.all(np.isfinite(energy))


def test_goal_bank_picks_the_nearest_initial_state_and_detects_tampering(tmp_path):
    from jepa_shield.types import Observation

    def goal(s: int) -> goals.Goal:
        source = {"task": "t", "seed": s, "index": s, "episode": s, "dataset": "d", "step": 1}
        obs = Observation(np.full(3, 10.0 + s))
        return goals.Goal(source, np.full(3, float(s), np.float32), obs)

    bank = [goal(s) for s in range(3)]
    goals.save(tmp_path, bank)
    loaded = goals.GoalBank.load(tmp_path)
    assert loaded.goal_for("t", np.array([1.9, 2.2, 2.0])).source["seed"] == 2
    assert loaded.goal_for("t", np.array([0.4, 0.0, 0.1])).source["seed"] == 0
    data = bytearray((tmp_path / "goals.npz").read_bytes())
    data[-10] ^= 1
    (tmp_path / "goals.npz").write_bytes(bytes(data))
    with pytest.raises(goals.DatasetError, match="checksum"):
        goals.GoalBank.load(tmp_path)


def test_goals_refuse_episodes_outside_the_train_range(toy_data, tmp_path):
    reader = DatasetReader(toy_data)
    eps = [reader.load_episode(e, candidates=False) for e in reader.episode_indices]
    for ep in eps:
        ep.config = {**ep.config, "task_episode": 300_000 + int(ep.config["task_episode"])}
    w = DatasetWriter(tmp_path / "d", _info(reader))
    w.commit(eps)
    with pytest.raises(goals.DatasetError, match="'train' range"):
        goals.collect_goals([tmp_path / "d"])


def _info(reader):
    from jepa_shield.data import DatasetInfo

    tasks = tuple(reader.tasks.values())
    return DatasetInfo(fps=reader.fps, robot_type=reader.info["robot_type"], tasks=tasks)


def _obs_like(goal_obs):
    from jepa_shield.types import Observation

    return Observation(state=np.asarray(goal_obs.state) + 0.1, rgb=goal_obs.rgb)


def _chunks(k):
    from jepa_shield.types import ACTION_DIM, ActionChunks

    emb = _sawyer()
    a = np.random.default_rng(0).normal(0, 0.05, (k, 10, ACTION_DIM)) * emb.mask  # [K, H, A]
    return ActionChunks(a, emb.dt, emb.mask)


def _sawyer():
    from jepa_shield.embodiment import load_embodiment

    return load_embodiment("sawyer")
