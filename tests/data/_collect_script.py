"""Run a toy collection in its own process (the crash-safety test kills this with SIGKILL)."""

import sys

from jepa_shield.collect import TOY, CollectConfig, collect

if __name__ == "__main__":
    out, episodes, workers, resume = (
        sys.argv[1],
        int(sys.argv[2]),
        int(sys.argv[3]),
        sys.argv[4] == "1",
    )
    cfg = CollectConfig(suite="toy", episodes=episodes, candidate_every=5, k=6, horizon_s=0.5,
                        sim={"max_steps": 20})
    collect(cfg, out, workers=workers, resume=resume, sim=TOY)
