"""One simulator per task for the whole sim test session (creating one costs about a second)."""

from __future__ import annotations

import pytest

pytest.importorskip("metaworld")

from jepa_shield.sim.metaworld_env import MetaWorldEnv, SimConfig
from jepa_shield.sim.suite import task_episodes

# Rendering on (64x64 RGB + depth, two context frames); tests that only need labels step with
# render=False.
TEST_CONFIG = SimConfig(image_size=64, context_frames=2)


@pytest.fixture(scope="session")
def sim_env():
    made: dict[str, MetaWorldEnv] = {}

    def get(task: str, episode: int = 0) -> MetaWorldEnv:
        if task not in made:
            made[task] = MetaWorldEnv(task, TEST_CONFIG)
        env = made[task]
        env.reset(task_episodes("mw10", task, episode + 1)[episode])
        return env

    yield get
    for e in made.values():
        e.close()
