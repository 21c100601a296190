"""`jepa-shield eval power` reads a level 4 pilot's episodes.csv and sizes the paired test."""

import csv

from jepa_shield.eval.power import PowerConfig, required_episodes
from jepa_shield.eval.power_cli import PAPER_MIN_EPISODES, power_from_pilot


def _pilot(path, outcomes):
    with open(path / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(
            f, fieldnames=["config", "task", "index", "seed", "success", "collision"]
        )
        w.writeheader()
        for config, flags in outcomes.items():
            for i, ok in enumerate(flags):
                w.writerow({"config": config, "task": "reach-wall", "index": i, "seed": 0,
                            "success": ok, "collision": False})  # fmt: skip


def test_pilot_discordant_rates_give_the_exact_mcnemar_episode_count(tmp_path):
    n = 40  # B5 alone succeeds in 8 episodes, B3 alone in 2: p10 = 0.2, p01 = 0.05
    b5 = [i < 20 for i in range(n)]
    b3 = [(i < 12) or (20 <= i < 22) for i in range(n)]
    b4 = [i < 20 for i in range(n)]  # identical to B5: no discordant pairs
    _pilot(tmp_path, {"B3": b3, "B4": b4, "B5": b5})
    lines = power_from_pilot(tmp_path, 0.05, 0.8, "success")
    expected = required_episodes(0.2, 0.05, 0.05, 0.8, PowerConfig()).n_exact
    assert f"n={expected} paired episodes" in lines[0] and "p10=0.200 p01=0.050" in lines[0]
    assert "no difference in the pilot" in lines[1]
    assert lines[-1].endswith(f"= {max(PAPER_MIN_EPISODES, expected)}")
