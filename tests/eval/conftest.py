import pytest


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """A world-model run directory with a tiny, untrained state-encoder model for the sawyer."""
    from jepa_shield.embodiment.embedding import EMBEDDING_DIM
    from jepa_shield.world_model.config import parse_model_config
    from jepa_shield.world_model.model import WorldModel

    cfg = parse_model_config({
        "encoder": {"kind": "state", "state_token_dim": 6},
        "predictor": {"dim": 16, "depth": 1, "heads": 2, "cond_dim": 16, "max_blocks": 8},
        "heads": {"hidden": 16, "ensemble": 2, "mc_samples": 1},
        "state_dim": 18, "goal_dim": 3, "emb_dim": EMBEDDING_DIM,
        "horizons_s": [0.5], "stride": 10,
    })  # fmt: skip
    run = tmp_path_factory.mktemp("run")
    WorldModel(cfg, trained_embodiments=("sawyer",)).save(run / "model.pt")
    record_training_range(run)
    return run


@pytest.fixture(scope="session")
def tiny_b7_run(tmp_path_factory):
    """B7's run: a tiny untrained predictor without e_rob or goal input, and a goal bank of
    success frames attributed to mw10 train-range episodes (synthetic states)."""
    import numpy as np

    from jepa_shield.data import goals
    from jepa_shield.embodiment.embedding import EMBEDDING_DIM
    from jepa_shield.sim.suite import episodes
    from jepa_shield.types import Observation
    from jepa_shield.world_model.config import parse_model_config
    from jepa_shield.world_model.model import WorldModel

    cfg = parse_model_config({
        "encoder": {"kind": "state", "state_token_dim": 6},
        "predictor": {"dim": 16, "depth": 1, "heads": 2, "cond_dim": 16, "max_blocks": 8},
        "heads": {"hidden": 16, "ensemble": 2, "mc_samples": 1},
        "state_dim": 18, "goal_dim": 0, "emb_dim": EMBEDDING_DIM, "horizons_s": [0.5],
        "stride": 10, "embodiment_conditioning": False,
    })  # fmt: skip
    run = tmp_path_factory.mktemp("b7run")
    WorldModel(cfg, trained_embodiments=("sawyer",)).save(run / "model.pt")
    rng = np.random.default_rng(0)
    bank = [goals.Goal({"dataset": "mw10-train", "episode": i, "task": s.task, "seed": s.seed,
                        "index": s.index, "step": 30},
                       rng.normal(size=18).astype(np.float32), Observation(rng.normal(size=18)))
            for i, s in enumerate(episodes("mw10", 20))]  # fmt: skip
    goals.save(run, bank)
    record_training_range(run)
    return run


@pytest.fixture(scope="session")
def level4_recorded(tmp_path_factory):
    """One tiny level 4 run with every episode recorded: B3 (strips) and B9 (the oracle's risks)."""
    from jepa_shield.eval.level4 import Level4Config, level4_controller, run_level4

    out = tmp_path_factory.mktemp("level4_recorded")
    cfg = Level4Config(episodes=1, configs=("B3", "B9"),
                       controller=level4_controller(k=4, h_exec=2), horizon_s=0.5, max_steps=8,
                       strips=1, record=("all",))  # fmt: skip
    run_level4(cfg, out)
    return out


def record_training_range(run, n=20):
    """The run's provenance: as if trained on the first `n` episodes of mw10's train range."""
    from jepa_shield.data.provenance import record
    from jepa_shield.sim.suite import episodes

    eps = [
        {"task": s.task, "seed": s.seed, "index": s.index, "suite": s.suite}
        for s in episodes("mw10", n)
    ]
    record(run, "trained", {"mw10-train": eps})
