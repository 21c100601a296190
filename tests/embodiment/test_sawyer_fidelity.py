"""The sawyer forward model against the Meta-World simulator it stands for (slow).

Runs the scripted experts, and at each control step predicts the next H steps of the hand from
the simulator's joint angles with the expert's (held) action, then compares with where the
simulated hand actually went. Prints the error distribution and how often the expert's commands
exceed the published joint velocity limits (what c3 would reject). Run with
`pytest tests/embodiment/test_sawyer_fidelity.py -m slow -s`.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from jepa_shield.embodiment import forward
from jepa_shield.embodiment.spec import load_embodiment
from jepa_shield.types import ACTION_DIM, RobotState

gym = pytest.importorskip("gymnasium")
metaworld = pytest.importorskip("metaworld")

TASKS = ("reach-v3", "push-wall-v3", "pick-place-v3", "door-open-v3")
REPEAT, MPS_PER_UNIT, H = 4, 0.8, 4  # CONTRACTS: action repeat 4, a[:3] * 0.8 m/s


def _shared_action(a: np.ndarray) -> np.ndarray:
    out = np.zeros(ACTION_DIM)
    out[3:6] = np.clip(a[:3], -1, 1) * MPS_PER_UNIT
    out[9] = np.clip(a[3], -1, 1)
    return out


@pytest.mark.slow
def test_sawyer_model_tracks_metaworld() -> None:
    from metaworld.policies import ENV_POLICY_MAP

    warnings.filterwarnings("ignore")
    emb = load_embodiment("sawyer")
    names = [j.name for j in emb.kinematics.joints]
    vel = np.array([j.vel_limit for j in emb.kinematics.joints])
    errors, naive, over_vel, untracked, steps = [], [], 0, 0, 0
    for task in TASKS:
        env = gym.make("Meta-World/MT1", env_name=task, seed=0)
        policy = ENV_POLICY_MAP[task]()
        obs, _ = env.reset(seed=0)
        u = env.unwrapped
        hand, q_log, acts = [], [], []
        for _ in range(60):
            a = policy.get_action(obs)
            q_log.append([u.data.joint(n).qpos[0] for n in names])
            hand.append(u.data.body("hand").xpos.copy())
            acts.append(_shared_action(a))
            for _ in range(REPEAT):
                obs, *_ = env.step(a)
        for t in range(len(acts) - H):
            state = RobotState(
                stamp=0.0, q=np.array(q_log[t]), qd=np.zeros(7), base_pose=np.zeros(3),
                base_twist=np.zeros(3), ee_pos=hand[t], ee_vel=np.zeros(3),
            )  # fmt: skip
            chunk = np.array(acts[t : t + H])[None]  # [1, H, A] what the expert did next
            tr = forward.rollout(emb, state, chunk, emb.dt)
            actual = np.array(hand[t + 1 : t + H + 1])  # [H, 3]
            errors.append(np.linalg.norm(tr.ee_pos[0, 1:] - actual, axis=-1))
            ideal = hand[t] + np.cumsum(chunk[0, :, 3:6] * emb.dt, axis=0)  # commanded path
            naive.append(np.linalg.norm(ideal - actual, axis=-1))
            over_vel += int((np.abs(tr.qd[0]) > vel).any())
            untracked += int(not tr.tracked[0])
            steps += 1
    err, cmd_err = np.concatenate(errors), np.concatenate(naive)
    print(
        f"\nsawyer vs Meta-World, {steps} chunks of H={H} over {TASKS}: hand error median "
        f"{np.median(err) * 100:.2f} cm, 95% {np.quantile(err, 0.95) * 100:.2f} cm, max "
        f"{err.max() * 100:.2f} cm (commanded path itself: median {np.median(cmd_err) * 100:.2f}"
        f" cm, 95% {np.quantile(cmd_err, 0.95) * 100:.2f} cm); chunks over a joint velocity limit "
        f"{over_vel / steps:.1%}, "
        f"untracked {untracked / steps:.1%}"
    )
    # the model must stand for the simulator to within the margins the shield adds
    assert np.median(err) < 0.02
