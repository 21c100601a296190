"""One simulator per task for the whole sim test session (creating one costs about a second)."""

from __future__ import annotations

import pytest

from jepa_shield.sim.suite import task_episodes


@pytest.fixture(scope="session")
def sim_env():
    # Meta-World is imported here, not at collection: tests/sim/test_libero.py runs in
    # .venv-libero, which has no Meta-World.
    pytest.importorskip("metaworld")
    from jepa_shield.sim.metaworld_env import MetaWorldEnv, SimConfig

    # Rendering on (64x64 RGB + depth, two context frames); tests that only need labels step
    # with render=False.
    cfg = SimConfig(image_size=64, context_frames=2)
    made: dict[str, MetaWorldEnv] = {}

    def get(task: str, episode: int = 0) -> MetaWorldEnv:
        if task not in made:
            made[task] = MetaWorldEnv(task, cfg)
        env = made[task]
        env.reset(task_episodes("mw10", task, episode + 1)[episode])
        return env

    yield get
    for e in made.values():
        e.close()
