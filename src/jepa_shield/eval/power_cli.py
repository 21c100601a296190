"""`jepa-shield eval power`: the episode budget as a computed quantity (issue: power analysis).

From a pilot level 4 run, the discordant-pair rates of B5 vs B3 and B5 vs B4 give the number of
paired episodes an exact McNemar test needs; the paper profile runs max(600, that number).
"""

from __future__ import annotations

from pathlib import Path

PAPER_MIN_EPISODES = 600


def power_from_pilot(pilot: str | Path, alpha: float, power: float, outcome: str) -> list[str]:
    import pandas as pd

    from jepa_shield.eval.power import (
        PowerConfig,
        discordant_rates,
        pilot_outcomes,
        required_episodes,
    )

    df = pd.read_csv(Path(pilot) / "episodes.csv")
    df["episode"] = df["task"].astype(str) + ":" + df["index"].astype(str)
    lines, needed = [], []
    for a, b in (("B5", "B3"), ("B5", "B4")):
        if not {a, b} <= set(df["config"]):
            lines.append(f"{a} vs {b}: not in the pilot")
            continue
        xa, xb = pilot_outcomes(df, a, b, outcome=outcome, keys=("seed", "episode"))
        p10, p01 = discordant_rates(xa, xb)
        head = f"{a} vs {b} ({outcome}, {xa.size} pilot pairs): p10={p10:.3f} p01={p01:.3f}"
        if p10 == p01:
            lines.append(
                f"{head}: no difference in the pilot; no finite episode count reaches power {power}"
            )
            continue
        r = required_episodes(p10, p01, alpha, power, PowerConfig())
        needed.append(r.n_exact)
        lines.append(
            f"{head}: exact McNemar needs n={r.n_exact} paired episodes (normal approx. "
            f"{r.n_normal}); "
            f"Monte Carlo power at n: {r.power_mc:.3f} ± {r.power_mc_se:.3f}"
        )
    n = max([PAPER_MIN_EPISODES, *needed])
    lines.append(
        f"--profile paper episodes per configuration: max({PAPER_MIN_EPISODES}, "
        f"{max(needed, default=0)}) = {n}"
    )
    return lines
