"""WorldModel.score / energy / temperatures / save-load, and its refusals of bad input."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from _wm_helpers import (
    candidates,
    fixed_embedder,
    make_model,
    observation,
    sawyer_like,
    tiny_config,
)

from jepa_shield.types import ActionChunks, InputError, Observation, RiskEstimate
from jepa_shield.world_model import WorldModel, load_run


def test_score_returns_a_valid_estimate_for_every_candidate() -> None:
    rng = np.random.default_rng(0)
    model = make_model()
    cand = candidates(7, 40, rng)
    r = model.score(observation(model.cfg, rng), cand, sawyer_like())
    assert isinstance(r, RiskEstimate)
    r.validate(7)
    assert np.all(r.u > 0)  # ensemble + MC-dropout disagree a little even untrained
    assert len(set(np.round(r.p_coll, 9))) > 1  # candidates are told apart


def test_score_is_reproducible_and_batched_equals_per_candidate() -> None:
    rng = np.random.default_rng(1)
    model = make_model(tiny_config(heads={"mc_samples": 1}))
    obs, cand = observation(model.cfg, rng), candidates(5, 40, rng)
    a = model.score(obs, cand, sawyer_like())
    b = model.score(obs, cand, sawyer_like())
    np.testing.assert_array_equal(a.p_coll, b.p_coll)
    for k in range(5):
        one = model.score(obs, cand.select(np.array([k])), sawyer_like())
        np.testing.assert_allclose(one.p_coll[0], a.p_coll[k], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(one.p_prog[0], a.p_prog[k], rtol=1e-5, atol=1e-6)


def test_short_chunks_are_held_still_and_long_ones_cut() -> None:
    rng = np.random.default_rng(2)
    model = make_model(tiny_config(heads={"mc_samples": 1}))
    obs, cand = observation(model.cfg, rng), candidates(3, 16, rng)
    padded = np.concatenate([cand.actions, np.zeros((3, 24, 10))], axis=1)
    longer = np.concatenate([padded, rng.normal(size=(3, 10, 10))], axis=1)
    r1 = model.score(obs, cand, sawyer_like())
    r2 = model.score(obs, replace(cand, actions=padded), sawyer_like())
    r3 = model.score(obs, replace(cand, actions=longer), sawyer_like())
    np.testing.assert_allclose(r1.p_coll, r2.p_coll, rtol=1e-6)
    np.testing.assert_allclose(r1.p_coll, r3.p_coll, rtol=1e-6)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda o, c: (replace(o, state=np.zeros(5)), c), "observation.state"),
        (lambda o, c: (replace(o, state=np.full(6, np.nan)), c), "NaN"),
        (lambda o, c: (replace(o, goal=None), c), "goal"),
        (lambda o, c: (replace(o, goal=np.zeros(3)), c), "goal"),
        (lambda o, c: (o, replace(c, actions=c.actions[..., :9])), "candidates.actions"),
        (lambda o, c: (o, replace(c, actions=c.actions[0])), "candidates.actions"),
        (lambda o, c: (o, replace(c, actions=np.where(c.actions > 0.4, np.nan, c.actions))), "NaN"),
        (lambda o, c: (o, replace(c, dt=0.1)), "dt"),
        (lambda o, c: (o, replace(c, dt=0.002)), "blocks"),
        (lambda o, c: ("not an observation", c), "Observation"),
    ],
)
def test_score_rejects_bad_input(mutate, match) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(3)
    model = make_model()
    obs, cand = mutate(observation(model.cfg, rng), candidates(4, 40, rng))
    emb = sawyer_like(dt=cand.dt) if match == "blocks" else sawyer_like()
    with pytest.raises(InputError, match=match):
        model.score(obs, cand, emb)


def test_pixel_model_rejects_missing_short_or_nan_frames() -> None:
    rng = np.random.default_rng(4)
    cfg = tiny_config(encoder={"kind": "jepa-vit", "image_size": 16, "vit_patch": 4,
                               "vit_dim": 16, "vit_depth": 1, "vit_heads": 2})
    model = make_model(cfg)
    obs, cand = observation(cfg, rng), candidates(3, 40, rng)
    model.score(obs, cand, sawyer_like()).validate(3)
    for bad, match in (
        (replace(obs, rgb=None), "rgb"),
        (replace(obs, rgb=obs.rgb[:1]), "rgb"),
        (replace(obs, rgb=np.full((2, 16, 16, 3), np.nan, np.float32)), "NaN"),
        (replace(obs, rgb=np.full((2, 16, 16, 3), 3.0, np.float32)), r"\[0, 1\]"),
    ):
        with pytest.raises(InputError, match=match):
            model.score(bad, cand, sawyer_like())


def test_unseen_embodiment_is_refused_unless_allowed() -> None:
    rng = np.random.default_rng(5)
    model = make_model()
    obs, cand = observation(model.cfg, rng), candidates(2, 40, rng)
    with pytest.raises(InputError, match="trained on"):
        model.score(obs, cand, sawyer_like("go2"))
    model.allow_unseen_embodiments = True
    model.score(obs, cand, sawyer_like("go2")).validate(2)


def test_wrong_embedding_size_is_refused() -> None:
    rng = np.random.default_rng(6)
    model = make_model()
    model.embedder = lambda e: np.zeros(7, np.float32)
    with pytest.raises(InputError, match="embedding"):
        model.score(observation(model.cfg, rng), candidates(2, 40, rng), sawyer_like())


def test_temperatures_soften_probabilities_in_score() -> None:
    rng = np.random.default_rng(7)
    model = make_model(tiny_config(heads={"mc_samples": 1, "ensemble": 1}))
    obs, cand = observation(model.cfg, rng), candidates(6, 40, rng)
    base = model.score(obs, cand, sawyer_like())
    model.set_temperatures({"coll": 1e6})
    hot = model.score(obs, cand, sawyer_like())
    np.testing.assert_allclose(hot.p_coll, 0.5, atol=1e-5)
    np.testing.assert_allclose(hot.p_fail, base.p_fail)  # other heads untouched
    assert model.temperatures()["coll"] == 1e6
    with pytest.raises(KeyError):
        model.set_temperatures({"nope": 1.0})
    with pytest.raises(ValueError):
        model.set_temperatures({"fail": 0.0})


def test_energy_is_zero_distance_only_to_the_predicted_latent() -> None:
    rng = np.random.default_rng(8)
    model = make_model()
    obs, cand = observation(model.cfg, rng), candidates(4, 40, rng)
    e = model.energy(obs, cand, sawyer_like(), goal_obs=obs)
    assert e.shape == (4,) and np.all(e >= 0) and np.all(np.isfinite(e))
    assert len(set(np.round(e, 9))) == 4


def test_save_load_round_trip_and_load_run(tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    model = make_model(tiny_config(encoder={"kind": "jepa-vit", "image_size": 16, "vit_patch": 4,
                                            "vit_dim": 16, "vit_depth": 1, "vit_heads": 2}))
    model.set_temperatures({"coll": 2.0})
    obs, cand = observation(model.cfg, rng), candidates(3, 40, rng)
    ref = model.score(obs, cand, sawyer_like())
    model.save(tmp_path / "model.pt")
    back = WorldModel.load(tmp_path / "model.pt", embedder=fixed_embedder)
    assert back.trained_embodiments == ("sawyer",)
    assert back.temperatures()["coll"] == 2.0
    got = back.score(obs, cand, sawyer_like())
    np.testing.assert_array_equal(ref.p_coll, got.p_coll)
    np.testing.assert_array_equal(ref.u, got.u)
    (tmp_path / "temperatures.json").write_text(json.dumps({"fail": 3.0}))
    run = load_run(tmp_path)
    assert run.temperatures()["fail"] == 3.0
    with pytest.raises(FileNotFoundError):
        load_run(tmp_path / "missing")


def test_satisfies_the_scorer_protocol() -> None:
    from jepa_shield.types import Scorer

    assert isinstance(make_model(), Scorer)
    _ = (ActionChunks, Observation, torch)


def test_scores_with_the_real_embodiment_embedding() -> None:
    from jepa_shield.embodiment import builtin_names, load_embodiment
    from jepa_shield.embodiment.embedding import EMBEDDING_DIM

    rng = np.random.default_rng(10)
    cfg = tiny_config(emb_dim=EMBEDDING_DIM)
    torch.manual_seed(0)
    model = WorldModel(cfg, trained_embodiments=["sawyer"])  # default embedder: embed(emb)
    sawyer = load_embodiment("sawyer")
    cand = candidates(3, 40, rng, dt=sawyer.dt)
    model.score(observation(cfg, rng), cand, sawyer).validate(3)
    others = [n for n in builtin_names() if n != "sawyer"]
    if others:
        other = load_embodiment(others[0])
        with pytest.raises(InputError, match="trained on"):
            model.score(observation(cfg, rng), replace(cand, dt=other.dt), other)


def test_a_changed_embodiment_spec_is_refused_after_training(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    model = make_model()
    model.trained_embeddings = {"sawyer": fixed_embedder(None)}
    obs, cand = observation(model.cfg, rng), candidates(2, 40, rng)
    model.score(obs, cand, sawyer_like()).validate(2)
    model.save(tmp_path / "m.pt")
    back = WorldModel.load(tmp_path / "m.pt", embedder=lambda e: fixed_embedder(e) + 0.1)
    with pytest.raises(InputError, match="spec changed"):
        back.score(obs, cand, sawyer_like())
    back.allow_unseen_embodiments = True
    back.score(obs, cand, sawyer_like()).validate(2)


def test_forward_candidates_matches_score() -> None:
    rng = np.random.default_rng(12)
    model = make_model(tiny_config(heads={"mc_samples": 1}))
    obs, cand = observation(model.cfg, rng), candidates(5, 40, rng)
    r = model.score(obs, cand, sawyer_like())
    batch = {
        "state": torch.as_tensor(obs.state, dtype=torch.float32)[None],
        "goal": torch.as_tensor(obs.goal, dtype=torch.float32)[None],
        "emb": torch.as_tensor(fixed_embedder(None))[None],
        "cand_actions": torch.as_tensor(cand.actions, dtype=torch.float32)[None],
    }
    with torch.no_grad():
        logits = model.forward_candidates(batch)  # [M, 1, K, 4]
    assert logits.shape == (model.cfg.heads.ensemble, 1, 5, 4)
    p = torch.sigmoid(logits).mean(dim=0)[0]
    np.testing.assert_allclose(p[:, 1].numpy(), r.p_coll, rtol=1e-5, atol=1e-6)


PIXEL = {"kind": "jepa-vit", "image_size": 16, "vit_patch": 8, "vit_dim": 16, "vit_depth": 1,
         "vit_heads": 2}


@pytest.mark.parametrize("encoder", [{"kind": "state"}, PIXEL], ids=["state", "jepa-vit"])
def test_batched_score_equals_per_candidate_calls_under_mc_dropout(encoder: dict) -> None:
    """K=1 calls of score give each candidate the estimate it gets in the batched call, every
    field including u, with MC-dropout on: the masks are drawn per sample and shared by the
    candidates, and the history blocks (two context frames for jepa-vit) run once per sample."""
    rng = np.random.default_rng(13)
    model = make_model(tiny_config(encoder=encoder, heads={"mc_samples": 3}))
    assert model.cfg.context_blocks == (2 if encoder["kind"] == "jepa-vit" else 1)
    obs, cand = observation(model.cfg, rng), candidates(6, 40, rng)
    batched = model.score(obs, cand, sawyer_like())
    assert np.all(batched.u > 0)  # MC-dropout samples do disagree
    for k in (5, 0, 3):
        one = model.score(obs, cand.select(np.array([k])), sawyer_like())
        for f in ("p_prog", "p_coll", "p_stuck", "p_fail", "u"):
            np.testing.assert_allclose(
                getattr(one, f)[0], getattr(batched, f)[k], rtol=1e-5, atol=1e-7, err_msg=f
            )
    # a reordered candidate set permutes the estimates and changes nothing else
    perm = np.array([2, 0, 5, 1, 4, 3])
    shuffled = model.score(obs, cand.select(perm), sawyer_like())
    np.testing.assert_allclose(shuffled.p_coll, batched.p_coll[perm], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(shuffled.u, batched.u[perm], rtol=1e-5, atol=1e-7)
