"""How close do `mw10-clutter` obstacles stand to the hand on its nominal path?

For each held-out episode: the obstacles' footprint distance to the hand's real footprint
(`ClutterConfig.hand_extent_m`, checked against the MuJoCo geometry in tests/sim/test_clutter.py)
swept along the nominal xy path (hand start -> object -> goal). An obstacle at 0 stands where the
hand itself passes; one within the sawyer spec's 1 cm sensor margin cannot be passed by a sound
shield whatever its cover. Tall posts only matter where the hand is at their height, so posts and
low walls are counted apart.

    python scripts/clutter_gaps.py --episodes 30
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from jepa_shield.sim.clutter import ClutterConfig, swept_hand
from jepa_shield.sim.registry import simulator_for
from jepa_shield.sim.suite import episodes


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--split", default="eval")
    p.add_argument("--margin-m", type=float, default=0.01, help="the spec's sensor margin")
    args = p.parse_args()
    warnings.filterwarnings("ignore")
    sim, cfg = simulator_for("mw10-clutter"), ClutterConfig()
    rows: list[tuple[int, str, float]] = []
    for i, ep in enumerate(episodes("mw10-clutter", args.episodes, args.seed, args.split)):
        env = sim.make_env(ep.task, {})
        env.reset(ep)
        o = env.mw_obs
        start = np.asarray(env.env.hand_init_pos)
        h, obj, g = (np.round(np.asarray(q, dtype=np.float64)[:2], 3)
                     for q in (start, o[4:7], o[36:39]))
        path = [h, g] if ep.task.startswith("reach") else [h, obj, g]
        hand = swept_hand(path, cfg)
        rows += [(i, ob.kind, float(ob.footprint_distance(hand).min())) for ob in env.obstacles]
        env.close()
    gaps = np.array([r[2] for r in rows])
    wall = np.array([r[1] == "wall" for r in rows])
    quart = np.round(np.quantile(gaps, [0.25, 0.5, 0.75]) * 100, 1)
    print(f"{len(rows)} obstacles in {args.episodes} episodes; gap from the hand's footprint (cm): "
          f"min {gaps.min() * 100:.1f}, quartiles {quart}")
    for thr, name in ((0.0, "overlap the hand's footprint"),
                      (args.margin_m, f"within the {args.margin_m * 100:.0f} cm sensor margin")):
        close = gaps <= thr
        eps = len({r[0] for r, c in zip(rows, close, strict=True) if c})
        print(f"  {name}: {close.sum()} ({close.mean():.0%}; posts {(close & ~wall).sum()}, "
              f"low walls {(close & wall).sum()}) in {eps} episodes")


if __name__ == "__main__":
    main()
