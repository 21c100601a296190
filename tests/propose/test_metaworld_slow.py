"""Proposers on real Meta-World states (slow: five mw10 episodes in the simulator).

Prints, per chunk extrapolation of the imperfect expert ("hold" / "decay") and for the sawyer spec
as shipped and with the j1 range relaxed to the robot's, the share of candidates that pass the
prefilter by source and the number of states where every candidate is dropped. Run with
`pytest tests/propose/test_metaworld_slow.py -m slow -s`.
"""

from __future__ import annotations

import collections

import numpy as np
import pytest

from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.propose import StepPolicy, default_mixture, prefilter_report, with_context

pytestmark = pytest.mark.slow

J1_ROBOT_UPPER_RAD = 2.2736  # Rethink URDF; Meta-World's MJCF narrows it to -0.5


def _relax_j1(emb: Embodiment) -> Embodiment:
    d = emb.model_dump()
    d["kinematics"]["joints"][1]["upper"] = J1_ROBOT_UPPER_RAD
    return Embodiment.model_validate(d)


def _keep_rates(mode: str, relax: bool, n_episodes: int = 5, steps: int = 12) -> dict[str, float]:
    from jepa_shield.propose.base_policy import ImperfectExpert
    from jepa_shield.sim.metaworld_env import PRESETS, MetaWorldEnv
    from jepa_shield.sim.suite import episodes

    keep: dict[str, list[bool]] = collections.defaultdict(list)
    states = all_dropped = 0
    for ep in episodes("mw10", 2 * n_episodes, seed=0)[::2]:
        env = MetaWorldEnv(ep.task, PRESETS["fast"])
        emb = _relax_j1(env.embodiment) if relax else env.embodiment
        obs = env.reset(ep)
        expert = ImperfectExpert(rng=np.random.default_rng(ep.seed))
        expert.reset(env)
        mix = default_mixture(StepPolicy(lambda o, e=expert, v=env: e.act(v, o), mode=mode))
        rng = np.random.default_rng(0)
        for _ in range(steps):
            state = env.robot_state()
            ctx = with_context(obs, state, targets=obs.state[4:7][None])  # object 1 position
            cand = mix.propose(ctx, emb, 16, rng)
            rep = prefilter_report(cand, emb, state)
            states += 1
            all_dropped += int(not rep.keep.any())
            keep["nominal"].append(bool(rep.keep[0]))
            for tag, k in zip(cand.source, rep.keep, strict=True):
                keep[tag.split(":")[0]].append(bool(k))
            res = env.execute_chunk(cand.actions[0, :2])
            obs = res[-1].obs
            if res[-1].done:
                break
        env.close()
    rates = {k: float(np.mean(v)) for k, v in keep.items()}
    rates["all_dropped_share"] = all_dropped / states
    return rates


def test_metaworld_keep_rates() -> None:
    pytest.importorskip("metaworld")
    table = {}
    for relax in (False, True):
        for mode in ("hold", "decay"):
            table[(relax, mode)] = _keep_rates(mode, relax)
            spec = "j1 relaxed" if relax else "sawyer.yaml"
            print(spec, mode, {k: round(v, 2) for k, v in table[(relax, mode)].items()})
    # the decaying extrapolation keeps at least as many expert chunks inside the limits
    for relax in (False, True):
        assert table[(relax, "decay")]["nominal"] >= table[(relax, "hold")]["nominal"]
