"""`jepa-shield reference --out DIR`: the world model's reference run on `mw10-clutter`.

collect (candidate sets from the level 4 proposer's sampler at the shared candidate horizon) ->
pretrain the jepa-vit encoder -> train the world model (window losses + per-candidate outcome
terms + L_rank, `configs/reference.yaml`) -> calibrate (temperatures, conformal threshold, J's
weights on the validation split) -> level 2 -> level 3 -> README.md with provenance.

Every stage leaves a marker in DIR/.stages; a rerun skips the finished stages and resumes the
unfinished one where it can (collection and training resume mid-way). Episodes come from the
named range `train` (sim/suite.py) and are split by whole episode into train / val (model and J
selection) / calib (temperatures, conformal) / test (levels 2 and 3): disjoint scenes, checked
by the provenance record before every evaluation. Level 4 evaluates on the range `eval`.
"""

from __future__ import annotations

import json
import platform
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from jepa_shield.config import CANDIDATE_HORIZON_S  # shared with collection and level 4

PILOT = "This is a PILOT: a bounded look at whether the method moves, not the reference result."


@dataclass(frozen=True)
class ReferenceProfile:
    suite: str
    episodes: int
    candidate_every: int  # control steps between recorded candidate sets
    pretrain_epochs: int
    train_epochs: int
    level2_rows: tuple[str, ...]
    level2_epochs: int
    level2_seeds: tuple[int, ...] = (0,)
    k: int = 16
    horizon_s: float = CANDIDATE_HORIZON_S
    config: str = "configs/reference.yaml"
    max_steps: int | None = None  # control steps per episode (None: the task's limit)
    level3_max_sets: int | None = None
    train_overrides: dict[str, Any] = field(default_factory=dict)
    pretrain_max_steps: int | None = None
    cpu_budget_h: float = 4.0  # the stated budget on 2 cores; the report gives the time taken


PROFILES: dict[str, ReferenceProfile] = {
    # Hours on 2 cores (collection dominates): several hundred episodes, whole episodes held out.
    "reference": ReferenceProfile(
        suite="mw10-clutter",
        episodes=400,
        candidate_every=5,
        pretrain_epochs=6,
        train_epochs=6,
        level2_rows=("random", "rule-based", "no-action", "full"),
        level2_epochs=4,
    ),
    # A bounded look (minutes): does within-set collision AUROC move off 0.5 at all?
    "pilot": ReferenceProfile(
        suite="mw10-clutter",
        episodes=24,
        candidate_every=10,
        pretrain_epochs=1,
        train_epochs=10,
        level2_rows=("random", "full"),
        level2_epochs=3,
        k=8,
        max_steps=120,
        level3_max_sets=200,
        cpu_budget_h=0.25,
    ),
    # Seconds: every stage on the toy simulator (tests).
    "toy": ReferenceProfile(
        suite="toy",
        episodes=8,
        candidate_every=5,
        pretrain_epochs=1,
        train_epochs=1,
        level2_rows=("random", "full"),
        level2_epochs=1,
        k=4,
        max_steps=30,
        level3_max_sets=16,
        train_overrides={"max_steps": 4, "batch_size": 8},
        pretrain_max_steps=4,
        cpu_budget_h=0.02,
    ),
}


def _command(out: Path, profile: str, workers: int) -> str:
    return f"jepa-shield reference --out {out} --profile {profile} --workers {workers}"


def run_reference(out_dir: str | Path, profile: str = "reference", workers: int = 2) -> Path:
    """Run (or resume) every stage; returns the report's README.md."""
    from jepa_shield.collect import CandidateConfig, CollectConfig, collect
    from jepa_shield.eval.demo import _collect_summary, _jsonable, _stage
    from jepa_shield.eval.level2 import Level2Config, calibrate_run, run_level2
    from jepa_shield.eval.level3 import Level3Config, choose_j_weights, run_level3
    from jepa_shield.train.trainer import pretrain_from_dir, run_config_with, train_from_dir

    if profile not in PROFILES:
        raise ValueError(
            f"unknown reference profile {profile!r}; expected one of {sorted(PROFILES)}"
        )
    p = PROFILES[profile]
    out = Path(out_dir)
    marks, data, full = out / ".stages", out / "data", out / "runs" / "full"
    timings: dict[str, float] = {}
    sampler = CandidateConfig(mode="sampler")  # the level 4 proposer's, as at deployment
    ccfg = CollectConfig(suite=p.suite, episodes=p.episodes, split="train", k=p.k,
                         candidate_every=p.candidate_every, horizon_s=p.horizon_s,
                         max_steps=p.max_steps, candidates=sampler)  # fmt: skip

    def collected() -> dict[str, Any]:
        return _collect_summary(collect(ccfg, data, workers=workers, progress=True, resume=True))

    col = _stage("collect", marks / "collect.json", collected, timings)

    def cfg_with(encoder: str | None) -> Any:
        cfg = run_config_with(p.config, encoder=encoder, epochs=p.train_epochs)
        pre = cfg.pretrain.model_copy(
            update={"epochs": p.pretrain_epochs, "max_steps": p.pretrain_max_steps}
        )
        return cfg.model_copy(
            update={"pretrain": pre, "train": cfg.train.model_copy(update=p.train_overrides)}
        )

    def pretrain() -> dict[str, str]:
        return {"encoder": str(pretrain_from_dir(cfg_with(None), data, out / "encoder"))}

    enc = _stage("pretrain", marks / "pretrain.json", pretrain, timings)["encoder"]
    train = _stage(
        "train",
        marks / "train.json",
        lambda: _jsonable(train_from_dir(cfg_with(enc), data, full)),
        timings,
    )

    def calibrate() -> dict[str, Any]:
        return {
            **calibrate_run(full, str(data)),
            "j_weights": choose_j_weights(full, str(data), "val"),
        }

    cal = _stage("calibrate", marks / "calibrate.json", calibrate, timings)
    l2 = Level2Config(config=p.config, seeds=p.level2_seeds, rows=p.level2_rows, encoder_path=enc,
                      train_overrides={"epochs": p.level2_epochs, **p.train_overrides})  # fmt: skip
    _stage(
        "level2",
        marks / "level2.json",
        lambda: _jsonable(run_level2(str(data), out / "level2", l2)),
        timings,
    )
    l3cfg = Level3Config(max_sets=p.level3_max_sets)
    l3 = _stage(
        "level3",
        marks / "level3.json",
        lambda: _jsonable(run_level3(str(data), str(full), out / "level3", l3cfg)),
        timings,
    )
    return write_report(out, profile, p, workers, ccfg, timings, (col, train, cal, l3))


def _versions() -> dict[str, str]:
    import subprocess
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("jepa-shield", "torch", "numpy", "mujoco", "metaworld"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    git = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                         cwd=Path(__file__).parent, check=False)  # fmt: skip
    out["git commit"] = git.stdout.strip() or "unknown"
    return out


def write_report(
    out: Path,
    profile: str,
    p: ReferenceProfile,
    workers: int,
    ccfg: Any,
    timings: dict[str, float],
    results: tuple[dict[str, Any], ...],
) -> Path:
    """README.md: the command, settings, versions, provenance and the headline numbers."""
    from jepa_shield.data.provenance import describe
    from jepa_shield.eval.html import write_html

    col, train, cal, l3 = results
    times = ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()) or "(all stages resumed)"

    full = out / "runs" / "full"
    w = l3.get("within_set_auroc_coll", {})
    md = f"""# jepa-shield world-model reference run (profile `{profile}`)

Command: `{_command(out, profile, workers)}` (a rerun skips every finished stage: DIR/.stages).
{PILOT if profile == "pilot" else ""}

Stated CPU budget: {p.cpu_budget_h:g} h on 2 cores. Stage wall times this run: {times};
collection took {col.get("seconds", float("nan")):.0f} s.

Settings: {json.dumps(asdict(p))}

Collection: {json.dumps(asdict(ccfg))}

Versions: {json.dumps(_versions())}

## Data

{col["episodes"]} episodes of `{p.suite}` from the named episode range `train`, split by whole
episode into train / val / calib / test (split seed 0): success {100 * col["success_rate"]:.1f}%,
episodes with a collision {100 * col["collision_rate"]:.1f}%. Candidate sets: every
{p.candidate_every} control steps, K = {p.k}, {p.horizon_s:g} s, drawn by the proposer's sampler.

## Model and provenance

{describe(full)}

Training: {json.dumps({k: train.get(k) for k in ("step", "total", "n_train", "params_trainable")})};
last validation: {json.dumps(train.get("val", {}), default=float)}.

Temperatures (binary heads; calibration split): {json.dumps(cal["temperatures"])}; conformal:
{json.dumps(cal["conformal"])}. J weights chosen on the validation split's candidate sets:
{json.dumps(cal["j_weights"]["weights"])} (mean realised cost {cal["j_weights"]["objective"]} vs
{cal["j_weights"]["default_objective"]} with the default weights, {cal["j_weights"]["sets"]} sets).

## Within-set collision AUROC (test split)

Mean over the {w.get("mixed_sets", 0)} mixed sets: {w.get("mean", float("nan")):.3f}; pooled over
all candidates: {w.get("pooled", float("nan")):.3f} (target: >= 0.80 mixed-set mean).

See `level2/README.md` and `level3/README.md` for levels 2 and 3.
"""
    index = out / "README.md"
    index.write_text(md)
    write_html(index)
    return index
