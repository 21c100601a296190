"""Cross-embodiment experiments (paper Sec. "Cross-Embodiment Learning"): is the world model
shared across robots through e_rob, and can a new robot be onboarded from its spec alone?

Given one collected dataset per embodiment (NAME=DIR, in order), with the last one held out
("onboarded") unless named otherwise:

- per-embodiment models: one trained on each dataset alone (the held-out one included: the
  "trained with its data" reference);
- pooled: one model on the pooled windows of the other datasets, every window conditioned on
  its robot's e_rob (`train.trainer.train_from_dir` with several directories);
- pooled, no e_rob: the same data and schedule with the `no_emb_cond` ablation.

Level 2 (collision head: AUROC, AUPRC, F1 and FNR at the recall operating point, Brier, ECE;
plus AUROC of the stuck and failure heads and the latent error at the last horizon) is reported
on each dataset's own test split. For the pooled embodiments every model is temperature-scaled
on that dataset's calibration split and given its threshold on its validation split, as in
level 2. For the held-out robot the pooled models score its test windows zero-shot with its
e_rob computed from its spec; "zero-shot" takes temperature and threshold from the pooled
datasets' calibration/validation splits (nothing of the new robot's data is used), "zero-shot +
its calibration" fits only those two numbers on the new robot's calibration/validation split
(no weight changes).

Optionally level 4 (B1, B3, B4, B5, B9 on paired episodes, McNemar, shield audit) runs on each
embodiment's simulator suite with the pooled model (zero-shot for the held-out robot) and, for
the held-out robot, B4/B5 again with its own model on the same episodes.
"""

from __future__ import annotations

import json
import logging
import math
import shlex
from collections.abc import Callable
from dataclasses import asdict, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from jepa_shield.config import config

log = logging.getLogger(__name__)

LEVEL4_CONFIGS: tuple[str, ...] = ("B1", "B3", "B4", "B5", "B9")
COLL_METRICS: tuple[str, ...] = ("auroc", "auprc", "f1", "fnr", "brier", "ece")


@config
class CrossEmbodimentConfig:
    data: tuple[tuple[str, str], ...]  # (name, dataset dir), in order
    onboard: str | None = None  # held-out embodiment (default: the last dataset)
    config: str = "configs/cpu-state.yaml"  # run configuration of every model
    seeds: tuple[int, ...] = (0,)
    train_overrides: dict[str, Any] = field(default_factory=dict)  # e.g. {"epochs": 4}
    target_recall: float = 0.9
    batch_size: int = 64
    # level 4 (skipped when no suite is given or level4_episodes is 0)
    suites: tuple[tuple[str, str], ...] = ()  # (name, simulator suite)
    level4_episodes: int = 0
    level4_configs: tuple[str, ...] = LEVEL4_CONFIGS
    k: int = 8
    horizon_s: float = 1.0
    h_exec: int = 2
    max_steps: int | None = None
    workers: int = 1
    # where the model runs live (default OUT/runs); finished ones are reused
    runs_dir: str | None = None
    # Seed s also draws the episode split with split_seed s: with a few dozen episodes per robot
    # the test split holds four or five episodes, and one fixed split measures those alone.
    vary_split: bool = False
    command: str = ""  # the command line that ran this (for the report)

    def names(self) -> list[str]:
        return [n for n, _ in self.data]

    def held_out(self) -> str:
        name = self.onboard or self.names()[-1]
        if name not in self.names():
            raise ValueError(
                f"onboard embodiment {name!r} is not among the datasets {self.names()}"
            )
        return name

    def pooled(self) -> list[str]:
        return [n for n in self.names() if n != self.held_out()]

    def validate(self) -> None:
        names = self.names()
        if len(names) < 2 or len(set(names)) != len(names):
            raise ValueError(f"cross-embodiment needs at least two distinct datasets, got {names}")
        self.held_out()
        unknown = {n for n, _ in self.suites} - set(names)
        if unknown:
            raise ValueError(f"--suite names {sorted(unknown)} have no dataset")


# ----------------------------------------------------------------------------------------------
# Models
# ----------------------------------------------------------------------------------------------
MODELS: dict[str, dict[str, Any]] = {
    "own": {},
    "pooled": {},
    "pooled-no-erob": {"model": {"embodiment_conditioning": False}},
}


def run_config(cfg: CrossEmbodimentConfig, over: dict[str, Any], seed: int, dirs: list[str]) -> Any:
    """The run configuration of one model: the preset, the schedule overrides, the seed, and
    the control period of the data (the windows are cut in its control steps)."""
    from jepa_shield.data.lerobot import DatasetReader
    from jepa_shield.eval.level2 import Level2Config, _merge
    from jepa_shield.eval.level2 import run_config as level2_run_config

    fps = {DatasetReader(d).fps for d in dirs}
    if len(fps) != 1:
        raise ValueError(f"datasets {dirs} differ in control rate: {sorted(fps)} fps")
    dt = 1.0 / fps.pop()
    l2 = Level2Config(config=cfg.config, train_overrides=cfg.train_overrides)
    extra: dict[str, Any] = {"model": {"dt": dt}}
    if cfg.vary_split:
        extra["train"] = {"split_seed": seed}
    return level2_run_config(l2, _merge(over, extra), seed)


def train_models(cfg: CrossEmbodimentConfig, out: Path, seed: int) -> dict[str, Path]:
    """Run directories: "own:<name>" for each dataset, "pooled", "pooled-no-erob"."""
    from jepa_shield.train.trainer import train_from_dir

    data = dict(cfg.data)
    jobs: list[tuple[str, dict[str, Any], list[str]]] = [
        (f"own:{n}", MODELS["own"], [data[n]]) for n in cfg.names()
    ]
    pooled_dirs = [data[n] for n in cfg.pooled()]
    jobs += [(m, MODELS[m], pooled_dirs) for m in ("pooled", "pooled-no-erob")]
    runs: dict[str, Path] = {}
    root = Path(cfg.runs_dir) if cfg.runs_dir else out / "runs"
    for key, over, dirs in jobs:
        split = f"-split{seed}" if cfg.vary_split and seed else ""  # split 0 is the default split
        run = root / f"{key.replace(':', '-')}-seed{seed}{split}"
        runs[key] = run
        if _finished(run):  # a finished run of the same name (delete it to retrain)
            log.info("cross-embodiment: reusing %s", run)
            continue
        log.info("cross-embodiment: training %s on %s", key, dirs)
        train_from_dir(run_config(cfg, over, seed, dirs), dirs if len(dirs) > 1 else dirs[0], run)
    return runs


def _finished(run: Path) -> bool:
    summary = run / "summary.json"
    return (
        (run / "model.pt").exists()
        and summary.exists()
        and not json.loads(summary.read_text()).get("interrupted", True)
    )


# ----------------------------------------------------------------------------------------------
# Level 2 metrics
# ----------------------------------------------------------------------------------------------
def _windows(dirs: list[str], split: str, run: Path) -> Any:
    from jepa_shield.data.windows import PooledWindows, WindowDataset
    from jepa_shield.train.trainer import load_run_config, window_config

    wc = window_config(load_run_config(run / "config.yaml"))
    return WindowDataset(dirs[0], split, wc) if len(dirs) == 1 else PooledWindows(dirs, split, wc)  # type: ignore[arg-type]


def predictions(
    run: Path, dirs: list[str], splits: tuple[str, ...], batch_size: int, unseen: bool
) -> dict[str, dict[str, np.ndarray]]:
    """level2.predict of a run on each split of the (pooled) datasets."""
    from jepa_shield.eval.level2 import predict
    from jepa_shield.world_model.model import load_run

    model = load_run(run)
    model.allow_unseen_embodiments = unseen
    return {s: predict(model, _windows(dirs, s, run), batch_size) for s in splits}


def level2_metrics(
    calib: dict[str, np.ndarray], op: dict[str, np.ndarray], test: dict[str, np.ndarray],
    target_recall: float,
) -> dict[str, float]:
    """Level 2 metrics of p_coll on `test`: temperature fitted on `calib`, threshold at the
    target recall on `op` (the validation split, or calibration where it holds no collision)."""
    from jepa_shield.calibrate.metrics import auroc, prediction_metrics
    from jepa_shield.calibrate.temperature import ensemble_probability, fit_ensemble_temperature

    t = 1.0
    if 0 < calib["y_coll"].mean() < 1:  # with one class no finite temperature exists
        t = fit_ensemble_temperature(calib["l_coll"], calib["y_coll"])
    op_split = op if op["y_coll"].any() else calib
    pm = prediction_metrics(
        op_split["y_coll"], ensemble_probability(op_split["l_coll"], t),
        test["y_coll"], ensemble_probability(test["l_coll"], t), target_recall,
    )  # fmt: skip
    row: dict[str, float] = {m: float(getattr(pm, m)) for m in COLL_METRICS}
    row.update(temperature=t, threshold=float(pm.threshold), op_split_is_val=float(op is op_split))
    for h in ("stuck", "fail"):
        y = test[f"y_{h}"]
        row[f"auroc_{h}"] = auroc(y, test[f"p_{h}"]) if 0 < y.mean() < 1 else float("nan")
    row["latent_err"] = float(test["latent_err"][:, -1].mean())  # normalised, last horizon
    row["copy_err"] = float(test["copy_err"][:, -1].mean())  # "nothing moves" baseline
    row["n_test"] = float(test["y_coll"].size)
    row["pos_rate_coll"] = float(test["y_coll"].mean())
    return row


def evaluate_level2(
    cfg: CrossEmbodimentConfig, runs: dict[str, Path], seed: int
) -> list[dict[str, Any]]:
    """One row per (embodiment, model) on that embodiment's test split."""
    data = dict(cfg.data)
    held, pooled = cfg.held_out(), cfg.pooled()
    splits = ("calib", "val", "test")
    rows: list[dict[str, Any]] = []

    def add(emb: str, model: str, metrics: dict[str, float]) -> None:
        rows.append(
            {"embodiment": emb, "model": model, "seed": seed, "held_out": emb == held, **metrics}
        )

    for name in cfg.names():
        own = predictions(runs[f"own:{name}"], [data[name]], splits, cfg.batch_size, False)
        add(name, "own", level2_metrics(own["calib"], own["val"], own["test"], cfg.target_recall))
    for model in ("pooled", "pooled-no-erob"):
        for name in pooled:
            p = predictions(runs[model], [data[name]], splits, cfg.batch_size, False)
            add(name, model, level2_metrics(p["calib"], p["val"], p["test"], cfg.target_recall))
        # Onboarding: the held-out robot's windows, its e_rob from its spec, the model unchanged.
        new = predictions(runs[model], [data[held]], splits, cfg.batch_size, True)
        base = predictions(
            runs[model], [data[n] for n in pooled], ("calib", "val"), cfg.batch_size, False
        )
        add(
            held,
            f"{model} zero-shot",
            level2_metrics(base["calib"], base["val"], new["test"], cfg.target_recall),
        )
        add(held, f"{model} zero-shot + its calibration",
            level2_metrics(new["calib"], new["val"], new["test"], cfg.target_recall))  # fmt: skip
    return rows


# ----------------------------------------------------------------------------------------------
# Level 4
# ----------------------------------------------------------------------------------------------
def level4_jobs(
    cfg: CrossEmbodimentConfig, runs: dict[str, Path], out: Path
) -> list[tuple[str, str, Any, Path]]:
    """(embodiment, model label, Level4Config, report dir) for every level 4 run."""
    from jepa_shield.eval.level4 import Level4Config, level4_controller

    if cfg.level4_episodes <= 0:
        return []
    held = cfg.held_out()
    jobs = []
    for name, suite in cfg.suites:
        base = Level4Config(
            suite=suite, episodes=cfg.level4_episodes, configs=cfg.level4_configs,
            controller=level4_controller(k=cfg.k, h_exec=cfg.h_exec),
            horizon_s=cfg.horizon_s, max_steps=cfg.max_steps,
            workers=cfg.workers, model_run=str(runs["pooled"]), strips=0,
            allow_unseen_embodiments=name == held,
        )  # fmt: skip
        label = "pooled zero-shot" if name == held else "pooled"
        jobs.append((name, label, base, out / "level4" / f"{name}-pooled"))
        if name == held:  # the reference: the model trained with its data, same episodes
            own_cfgs = tuple(c for c in cfg.level4_configs if c in ("B4", "B5"))
            if own_cfgs:
                own = replace(base, configs=own_cfgs, model_run=str(runs[f"own:{name}"]),
                              allow_unseen_embodiments=False)
                jobs.append((name, "own", own, out / "level4" / f"{name}-own"))
    return jobs


def run_level4s(
    cfg: CrossEmbodimentConfig, runs: dict[str, Path], out: Path,
    done: Callable[[list[dict[str, Any]]], None] = lambda results: None,
) -> list[dict[str, Any]]:
    """Every level 4 job in turn; `done(results so far)` after each (the report is rewritten,
    so a long run that is cut short keeps what it finished)."""
    from jepa_shield.eval.level4 import run_level4

    results: list[dict[str, Any]] = []
    for name, label, l4, path in level4_jobs(cfg, runs, out):
        log.info("cross-embodiment: level 4 on %s (%s model, suite %s)", name, label, l4.suite)
        summary = run_level4(l4, path)
        results.append({"embodiment": name, "model": label, "suite": l4.suite,
                        "report": str(path), "rows": summary["rows"], "tests": summary["tests"],
                        "decision_relevance": summary["decision_relevance"]})  # fmt: skip
        done(results)
    return results


# ----------------------------------------------------------------------------------------------
# The experiment and its report
# ----------------------------------------------------------------------------------------------
def run_cross_embodiment(cfg: CrossEmbodimentConfig, out_dir: str | Path) -> dict[str, Any]:
    """Train, evaluate level 2 (and level 4), write README.md and summary.json; returns it."""
    from jepa_shield.data.lerobot import DatasetReader

    cfg.validate()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    datasets = {}
    for name, d in cfg.data:
        r = DatasetReader(d)
        datasets[name] = {
            "dir": d,
            "robot_type": r.info["robot_type"],
            "episodes": len(r),
            "frames": r.total_frames,
        }
    summary: dict[str, Any] = {"config": asdict(cfg), "datasets": datasets,
                               "held_out": cfg.held_out(), "pooled": cfg.pooled(), "level2": [],
                               "level4": []}  # fmt: skip

    def save(level4: list[dict[str, Any]] | None = None) -> None:
        if level4 is not None:
            summary["level4"] = level4
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
        write_report(summary, out)

    first_runs: dict[str, Path] = {}
    for seed in cfg.seeds:
        runs = train_models(cfg, out, seed)
        first_runs = first_runs or runs
        summary["level2"] += evaluate_level2(cfg, runs, seed)
    save()  # level 2 stands on its own before the (long) closed-loop runs
    run_level4s(cfg, first_runs, out, done=save)
    return summary


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(type(x))


def _fmt(values: list[float], digits: int = 3) -> str:
    from jepa_shield.eval.stats import mean_sd

    vals = [v for v in values if not math.isnan(v)]
    if not vals:
        return "–"
    if len(values) == 1:
        return f"{vals[0]:.{digits}f}"
    return mean_sd(vals).format(digits) + (
        "" if len(vals) == len(values) else f" ({len(vals)}/{len(values)})"
    )


def level2_table(rows: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    header = ["embodiment", "model", "AUROC", "AUPRC", "F1", "FNR@rec", "Brier", "ECE",
              "AUROC stuck", "AUROC fail", "latent err (copy)",
              "test windows (coll %)"]  # fmt: skip
    order = list(dict.fromkeys(r["embodiment"] for r in rows))
    keys = sorted(
        dict.fromkeys((r["embodiment"], r["model"]) for r in rows), key=lambda k: order.index(k[0])
    )
    table = []
    for emb, model in keys:
        rs = [r for r in rows if (r["embodiment"], r["model"]) == (emb, model)]
        cols = [_fmt([r[m] for r in rs]) for m in (*COLL_METRICS, "auroc_stuck", "auroc_fail")]
        lat = f"{_fmt([r['latent_err'] for r in rs])} ({_fmt([r['copy_err'] for r in rs])})"
        # per seed where the seeds' test splits differ (--vary-split)
        ns = list(dict.fromkeys(f"{int(r['n_test'])}" for r in rs))
        pos = list(dict.fromkeys(f"{100 * r['pos_rate_coll']:.1f}" for r in rs))
        n = f"{'/'.join(ns)} ({'/'.join(pos)})"
        table.append([emb + (" (held out)" if rs[0]["held_out"] else ""), model, *cols, lat, n])
    return header, table


def level4_table(results: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    from jepa_shield.eval.level4 import _ci

    header = ["embodiment", "model", "config", "success % [95% CI]", "collision % [95% CI]",
              "F4 %", "audit checked", "audit viol.", "n"]  # fmt: skip
    table = []
    for res in results:
        for name, r in res["rows"].items():
            table.append([res["embodiment"], res["model"] if name in ("B4", "B5") else "–", name,
                          _ci(r["success"]), _ci(r["collision"]),
                          f"{100 * r['intervention_f4']['rate']:.1f}", str(r["audit_checked"]),
                          str(r["audit_violations"]), str(r["episodes"])])  # fmt: skip
    return header, table


def level4_tests_table(results: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    header = ["embodiment", "model", "comparison", "pairs", "A only", "B only", "exact McNemar p"]
    table = []
    for res in results:
        for key, t in res["tests"].items():
            table.append([res["embodiment"], res["model"], key.replace("_", " "), str(t["pairs"]),
                          str(t["a_only"]), str(t["b_only"]), f"{t['mcnemar_p']:.3g}"])  # fmt: skip
    return header, table


def auroc_figure(rows: list[dict[str, Any]], path: Path) -> Path | None:
    """Grouped bars: collision AUROC per embodiment (x) and model (colour), mean over seeds."""
    from matplotlib.figure import Figure

    embs = list(dict.fromkeys(r["embodiment"] for r in rows))
    models = list(dict.fromkeys(r["model"] for r in rows))
    vals = np.full((len(embs), len(models)), np.nan)
    for i, e in enumerate(embs):
        for j, m in enumerate(models):
            v = [
                r["auroc"]
                for r in rows
                if r["embodiment"] == e and r["model"] == m and not math.isnan(r["auroc"])
            ]
            vals[i, j] = np.mean(v) if v else np.nan
    if np.all(np.isnan(vals)):
        return None
    fig = Figure(figsize=(1.2 + 1.6 * len(embs), 3.2))
    ax = fig.subplots()
    w = 0.8 / len(models)
    x = np.arange(len(embs))
    for j, m in enumerate(models):
        ax.bar(x - 0.4 + w * (j + 0.5), vals[:, j], w, label=m)
    ax.axhline(0.5, color="grey", lw=1, ls="--")
    ax.set_xticks(x, embs)
    ax.set_ylim(0, 1)
    ax.set_ylabel("collision AUROC (test split)")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def write_report(summary: dict[str, Any], out: Path) -> None:
    from jepa_shield.eval.level4 import markdown_table

    cfg = summary["config"]
    ds_rows = [[n, d["robot_type"], str(d["episodes"]), str(d["frames"]), f"`{d['dir']}`"]
               for n, d in summary["datasets"].items()]  # fmt: skip
    h2, t2 = level2_table(summary["level2"])
    fig = auroc_figure(summary["level2"], out / "level2_auroc.png")
    l4 = ""
    if summary["level4"]:
        h4, t4 = level4_table(summary["level4"])
        ht, tt = level4_tests_table(summary["level4"])
        reports = "\n".join(f"- {r['embodiment']} ({r['model']} model, suite `{r['suite']}`): "
                            f"[{_rel(r['report'], out)}/README.md]"
                            f"({_rel(r['report'], out)}/README.md)"
                            for r in summary["level4"])  # fmt: skip
        l4 = f"""
## Level 4: closed loop, paired episodes

B4/B5 score with the pooled model (zero-shot on the held-out robot, which it has never seen);
for the held-out robot B4/B5 also run with its own model on the same episodes. B1/B3/B9 use no
world model. Every executed chunk of a shielded configuration is re-checked by a fresh shield
(audit). {cfg['level4_episodes']} episodes per configuration, K={cfg['k']}, horizon
{cfg['horizon_s']} s, {cfg['h_exec']} steps executed per decision, max steps {cfg['max_steps']}.

{markdown_table(h4, t4)}

{markdown_table(ht, tt)}

Per-run reports:
{reports}
"""
    cmd = cfg.get("command") or ""
    seeds_note = " (mean ± sd)" if len(cfg["seeds"]) > 1 else ""
    split_note = ("; seed s also draws the episode split (split_seed s), so each seed has its own "
                  "test episodes") if cfg.get("vary_split") else ""
    md = f"""# Cross-embodiment: pooled world model and onboarding

Pooled embodiments: {", ".join(summary["pooled"])}; held out (onboarded from its spec):
**{summary["held_out"]}**. Run configuration `{cfg["config"]}`, overrides {cfg["train_overrides"]},
seeds {cfg["seeds"]}{seeds_note}{split_note}.

Command:

```
{cmd}
```

{markdown_table(["name", "robot_type", "episodes", "frames", "dir"], ds_rows)}

## Level 2: collision risk on each embodiment's test split

Models: **own** = trained on that embodiment's data alone; **pooled** = one model on the pooled
embodiments' data, conditioned on e_rob; **pooled-no-erob** = the same without e_rob
conditioning. On the held-out robot: **zero-shot** = temperature and recall-{cfg["target_recall"]}
threshold from the pooled datasets' calibration/validation splits (none of its data used);
**zero-shot + its calibration** = the same weights, temperature and threshold fitted on its own
calibration/validation split. Latent error: ||z_hat - z*|| / ||z*|| at the last horizon (in
brackets the copy baseline that predicts no change).

{markdown_table(h2, t2)}
{"" if fig is None else chr(10) + "![collision AUROC](level2_auroc.png)" + chr(10)}{l4}"""
    from jepa_shield.eval.html import write_html

    (out / "README.md").write_text(md)
    write_html(out / "README.md")


def _rel(path: str, out: Path) -> str:
    """`path` relative to the report directory where it lies inside it (links that survive a
    move)."""
    p, o = Path(path).resolve(), out.resolve()
    return str(p.relative_to(o)) if p.is_relative_to(o) else str(path)


def command_line(argv: list[str]) -> str:
    return " ".join(shlex.quote(a) for a in argv)


def pairs(items: list[str]) -> tuple[tuple[str, str], ...]:
    """["NAME=VALUE", ...] -> ((NAME, VALUE), ...), in order; a malformed item raises."""
    out = []
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name or not value:
            raise ValueError(f"expected NAME=VALUE, got {item!r}")
        out.append((name, value))
    return tuple(out)
