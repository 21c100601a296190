"""`make demo` / `jepa-shield demo`: the whole pipeline into one report directory.

collect (mw10, with candidate sets) -> pretrain the jepa-vit encoder -> train the world model
(and B6's frozen-feature model, B7's goal-energy predictor) ->
calibrate (temperatures, conformal threshold) -> level 2 ->
level 3 -> level 4 -> README.md index. Every stage's output stays in the report directory, so a
rerun resumes what is already there.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DemoProfile:
    collect_episodes: int
    candidate_every: int  # control steps between recorded candidate sets
    pretrain_epochs: int
    train_epochs: int
    level2_seeds: tuple[int, ...]
    level2_rows: tuple[str, ...]
    level2_epochs: int
    level3_max_sets: int | None
    level4_episodes: int  # per seed and configuration
    level4_seeds: tuple[int, ...]
    level4_configs: tuple[str, ...] = ("B1", "B2", "B3", "B4", "B5", "B6", "B7", "B8", "B9")
    k: int = 16
    horizon_s: float = 1.0
    config: str = "configs/cpu-small.yaml"
    max_steps: int | None = None  # control steps per episode (None: the task's limit)
    train_overrides: dict[str, Any] = field(default_factory=dict)


PROFILES: dict[str, DemoProfile] = {
    # Seconds: every stage on a handful of episodes (tests).
    "smoke": DemoProfile(
        collect_episodes=4, candidate_every=10, pretrain_epochs=1, train_epochs=1,
        level2_seeds=(0,), level2_rows=("random", "rule-based", "full"), level2_epochs=1,
        level3_max_sets=8, level4_episodes=2, level4_seeds=(0,), k=4, horizon_s=0.5,
        max_steps=12, train_overrides={"max_steps": 4, "batch_size": 8},
    ),
    # The README's main command: about 30 minutes on 2 cores without a GPU.
    "default": DemoProfile(
        collect_episodes=80, candidate_every=20, pretrain_epochs=2, train_epochs=3,
        level2_seeds=(0, 1, 2),
        level2_rows=("random", "rule-based", "single-frame", "state", "no-action",
                     "no-calibration-loss", "full"),
        level2_epochs=2, level3_max_sets=None, level4_episodes=10, level4_seeds=(0,),
    ),
    # The paper's settings, for users with the compute.
    "paper": DemoProfile(
        collect_episodes=2000, candidate_every=10, pretrain_epochs=50, train_epochs=50,
        level2_seeds=(0, 1, 2),
        level2_rows=("random", "rule-based", "single-frame", "state", "no-action",
                     "no-calibration-loss", "full"),
        level2_epochs=50, level3_max_sets=None, level4_episodes=600, level4_seeds=(0, 1, 2),
        horizon_s=2.0, config="configs/gpu-paper.yaml",
    ),
}


def _stage(name: str, done: Path, fn: Any, timings: dict[str, float]) -> Any:
    """Run a stage unless its marker file exists; record its wall time."""
    if done.exists():
        log.info("stage %s already done (%s)", name, done)
        return json.loads(done.read_text())
    log.info("stage %s ...", name)
    t0 = time.perf_counter()
    result = fn()
    timings[name] = time.perf_counter() - t0
    done.parent.mkdir(parents=True, exist_ok=True)
    done.write_text(json.dumps(result, default=str))
    log.info("stage %s done in %.0f s", name, timings[name])
    return result


def tiny_dinov2(path: Path, image_size: int = 64) -> Path:
    """A small randomly initialised DINOv2 saved locally: B6's frozen-feature encoder when no
    pretrained DINOv2 weights are available offline (labelled as such in the report)."""
    from transformers import Dinov2Config, Dinov2Model

    if not (path / "config.json").exists():
        cfg = Dinov2Config(hidden_size=64, num_hidden_layers=2, num_attention_heads=4,
                           mlp_ratio=2, image_size=image_size, patch_size=8)  # fmt: skip
        Dinov2Model(cfg).save_pretrained(path)
        (path / "UNTRAINED").write_text("random initial weights: reports label B6 'untrained'\n")
    return path


def run_demo(out_dir: str | Path, profile: str = "default", workers: int = 2,
             dinov2: str | None = None) -> Path:
    """The pipeline; `dinov2` is a local DINOv2 weights directory for B6 (default: the
    architecture with random weights, reported as untrained)."""
    from jepa_shield.collect import CollectConfig, collect
    from jepa_shield.eval.level2 import Level2Config, calibrate_run, run_level2
    from jepa_shield.eval.level3 import Level3Config, run_level3
    from jepa_shield.eval.level4 import Level4Config, level4_controller, run_level4
    from jepa_shield.train.trainer import pretrain_from_dir, run_config_with, train_from_dir

    if profile not in PROFILES:
        raise ValueError(f"unknown demo profile {profile!r}; expected one of {sorted(PROFILES)}")
    p = PROFILES[profile]
    out = Path(out_dir)
    marks = out / ".stages"
    data = out / "data"
    timings: dict[str, float] = {}

    col = _stage("collect", marks / "collect.json", lambda: _collect_summary(collect(
        CollectConfig(episodes=p.collect_episodes, candidate_every=p.candidate_every, k=p.k,
                      horizon_s=2.0, max_steps=p.max_steps),
        data, workers=workers, progress=True, resume=True,
    )), timings)  # fmt: skip

    def cfg_with(encoder: str | None, epochs: int, extra: dict[str, Any] | None = None) -> Any:
        cfg = run_config_with(p.config, encoder=encoder, epochs=epochs)
        tr = {**p.train_overrides, **(extra or {})}
        return cfg.model_copy(update={"train": cfg.train.model_copy(update=tr)}) if tr else cfg

    def pretrain() -> dict[str, Any]:
        cfg = cfg_with(None, p.train_epochs)
        cfg = cfg.model_copy(
            update={"pretrain": cfg.pretrain.model_copy(update={"epochs": p.pretrain_epochs})}
        )
        return {"encoder": str(pretrain_from_dir(cfg, data, out / "encoder"))}

    enc = _stage("pretrain-encoder", marks / "pretrain.json", pretrain, timings)["encoder"]
    full = out / "runs" / "full"
    _stage(
        "train",
        marks / "train.json",
        lambda: _jsonable(train_from_dir(cfg_with(enc, p.train_epochs), data, full)),
        timings,
    )

    def train_b6() -> dict[str, Any]:
        cfg = cfg_with(dinov2 or str(tiny_dinov2(out / "dinov2-random")), p.train_epochs)
        model = cfg.model.model_copy(
            update={"encoder": cfg.model.encoder.model_copy(update={"kind": "dinov2"})}
        )
        return _jsonable(
            train_from_dir(cfg.model_copy(update={"model": model}), data, out / "runs" / "b6")
        )

    _stage("train-b6", marks / "train_b6.json", train_b6, timings)

    def train_b7() -> dict[str, Any]:
        from jepa_shield.train.goal_energy import train_goal_energy

        cfg = cfg_with(enc, p.train_epochs)
        return _jsonable(train_goal_energy(cfg, data, out / "runs" / "b7"))

    _stage("train-b7", marks / "train_b7.json", train_b7, timings)
    cal = _stage(
        "calibrate", marks / "calibrate.json", lambda: calibrate_run(full, str(data)), timings
    )
    for run in ("b6",):
        _stage(
            f"calibrate-{run}",
            marks / f"calibrate_{run}.json",
            lambda r=run: calibrate_run(out / "runs" / r, str(data)),
            timings,
        )

    l2 = Level2Config(config=p.config, seeds=p.level2_seeds, rows=p.level2_rows, encoder_path=enc,
                      train_overrides={"epochs": p.level2_epochs, **p.train_overrides})  # fmt: skip
    _stage(
        "level2",
        marks / "level2.json",
        lambda: _jsonable(run_level2(str(data), out / "level2", l2)),
        timings,
    )
    _stage(
        "level3",
        marks / "level3.json",
        lambda: _jsonable(
            run_level3(
                str(data), str(full), out / "level3", Level3Config(max_sets=p.level3_max_sets)
            )
        ),
        timings,
    )
    l4 = Level4Config(
        episodes=p.level4_episodes, seeds=p.level4_seeds, configs=p.level4_configs,
        controller=level4_controller(k=p.k),
        horizon_s=p.horizon_s, model_run=str(full), features_run=str(out / "runs" / "b6"),
        b7_run=str(out / "runs" / "b7"),
        workers=workers, max_steps=p.max_steps, record=("collision", "f4"),
    )  # fmt: skip
    _stage(
        "level4", marks / "level4.json", lambda: _jsonable(run_level4(l4, out / "level4")), timings
    )
    return write_index(out, p, profile, col, cal, timings)


def _collect_summary(r: Any) -> dict[str, Any]:
    return {"episodes": r.total_episodes, "success_rate": r.success_rate,
            "collision_rate": r.collision_rate, "decision_relevance": r.decision_relevance,
            "seconds": r.seconds}  # fmt: skip


def _jsonable(x: Any) -> Any:
    return json.loads(json.dumps(x, default=str))


def write_index(out: Path, p: DemoProfile, profile: str, col: dict[str, Any], cal: dict[str, Any],
                timings: dict[str, float]) -> Path:
    def section(title: str, path: Path) -> str:
        if not path.exists():
            return f"## {title}\n\n(not run)\n"
        body = path.read_text().split("\n", 1)[1]  # drop the sub-report's own title
        body = body.replace("](", f"]({path.parent.name}/").replace(
            f"]({path.parent.name}/http", "](http"
        )
        return f"## {title}\n{body}\n"

    rel = col.get("decision_relevance", {})
    times = ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()) or "(resumed)"
    md = f"""# jepa-shield demo report (profile `{profile}`)

Settings: {json.dumps(asdict(p))}

Stage wall times this run: {times}.

## Data

{col["episodes"]} episodes of `mw10` (episode range `train`, per-task indices from 0) from the
imperfect base policy, split by episode into train/val/calib/test: success
{100 * col["success_rate"]:.1f}%, episodes with a collision {100 * col["collision_rate"]:.1f}%.
Decision relevance: {100 * rel.get("fraction_mixed", float("nan")):.1f}% of {rel.get("n_sets", 0)}
recorded candidate sets are mixed (some candidates collide or get stuck within the candidates'
2 s horizon, others do not; level 4's figure below uses its own candidate horizon, stated there).

## Calibration

Temperatures fitted on the calibration split: \
{json.dumps({k: round(v, 3) for k, v in cal["temperatures"].items()})};
conformal p_coll threshold (alpha {cal["conformal"].get("alpha")}): \
{cal["conformal"].get("threshold")}
from {cal["n_pos"]} positives of {cal["n_calib"]} calibration windows.

{section("Level 2", out / "level2" / "README.md")}
{section("Level 3", out / "level3" / "README.md")}
{section("Level 4", out / "level4" / "README.md")}
"""
    from jepa_shield.eval.html import write_html

    index = out / "README.md"
    index.write_text(md)
    write_html(index)
    return index
