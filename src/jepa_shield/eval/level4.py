"""Protocol level 4: closed-loop evaluation of B1..B9 on a simulator suite (paper Table "Level 4").

Every configuration runs the same episodes: episode i of seed s starts from the same initial
state and drives the same seeded base policy, so per-episode outcomes are paired and B5 vs B3 /
B5 vs B4 are compared with exact McNemar tests. Every executed chunk of a shielded configuration is
re-checked against C_emb after the fact by a fresh shield (the audit); its violation count must be
0.
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from jepa_shield.backend import BackendConfig, RunStats, job_device
from jepa_shield.backend import run as run_jobs
from jepa_shield.eval.baselines import (
    BASELINES,
    Baseline,
    EnergyScorer,
    OneStepShield,
    OracleScorer,
    get_baseline,
)
from jepa_shield.eval.trace import EpisodeTrace, check_selectors, sim_step, wanted
from jepa_shield.types import ActionChunks, Rung

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Level4Config:
    suite: str = "mw10"
    episodes: int = 20  # per seed and configuration, spread round-robin over the suite's tasks
    seeds: tuple[int, ...] = (0,)
    split: str = "eval"  # named episode range (sim/suite.py EPISODE_RANGES); "tune" for tuning
    configs: tuple[str, ...] = tuple(BASELINES)
    k: int = 16
    horizon_s: float = 1.0  # candidate chunk length
    h_exec: int = 2  # control steps executed per decision
    oracle_horizon_s: float = 0.25  # B9 branches over this much of each candidate
    tau: float = 0.1  # proposer temperature (fraction of each channel's velocity limit)
    perturbation: str = "default"  # base-policy perturbation preset
    model_run: str | None = None  # world-model run for B4/B5/B7
    features_run: str | None = None  # B6: world model over a frozen-feature encoder
    features_label: str = ""  # a note beside B6's encoder label (which is read from its run)
    conformal_threshold: float | None = None
    workers: int = 1
    # Generous in simulation: a shared CPU must not turn scorer latency into degraded steps
    # (deployment latency is measured by `jepa-shield bench deploy`).
    scorer_timeout_s: float = 5.0
    strips: int = 2  # episodes of B5 (or the first shielded config) rendered as strips
    max_steps: int | None = None  # control steps per episode (default: the task's own limit)
    # Onboarding experiments: let the world model score a robot it was not trained on (its
    # e_rob from the spec alone); off by default, the scorer then refuses such robots.
    allow_unseen_embodiments: bool = False
    # Episodes saved as rerun recordings (eval/trace.SELECTORS, e.g. ("collision", "f4")), into
    # record_dir (None: <out>/recordings).
    record: tuple[str, ...] = ()
    record_dir: str | None = None


@dataclass
class EpisodeResult:
    config: str
    task: str
    index: int
    seed: int
    success: bool = False
    collision: bool = False
    collision_events: int = 0
    stuck: bool = False
    escalated: bool = False
    recoveries: int = 0
    recovered: int = 0  # F2 episodes after which a candidate step followed
    steps: int = 0  # control steps executed
    decisions: int = 0
    completion_s: float = float("nan")
    path_m: float = 0.0
    shortest_m: float = float("nan")  # lower bound: hand -> object -> goal, straight lines
    candidates: int = 0
    rejected: int = 0
    interventions: int = 0
    scorer_degraded: int = 0
    rungs: dict[str, int] = field(default_factory=dict)
    # Collision onsets by the rung that was executing: the audit re-checks admitted chunks with
    # the shield's own model, so only the simulator sees a fallback or model fault.
    onsets: dict[str, int] = field(default_factory=dict)
    latency_ms: list[float] = field(default_factory=list)
    audit_checked: int = 0
    audit_violations: int = 0
    strip: str | None = None
    recording: str | None = None  # rerun recording of this episode (Level4Config.record)
    initial: str = ""  # hash of the initial observation: equal across configurations (pairing)
    branched_sets: int = 0  # B9 only: candidate sets whose realised outcomes were branched
    mixed_sets: int = 0  # ... of which mixed (decision relevance)

    @property
    def path_efficiency(self) -> float:
        if not self.success or self.path_m <= 0:
            return float("nan")
        return min(1.0, self.shortest_m / self.path_m)


# ----------------------------------------------------------------------------------------------
# One episode
# ----------------------------------------------------------------------------------------------
def _scorer(b: Baseline, cfg: Level4Config, env: Any, dt: float, models: dict[str, Any]) -> Any:
    if b.scorer == "none":
        return None
    if b.scorer == "oracle":
        return OracleScorer(env, max(1, round(cfg.oracle_horizon_s / dt)))
    from jepa_shield.world_model.model import load_run

    run = cfg.features_run if b.scorer == "frozen_features" else cfg.model_run
    if run is None:
        raise ValueError(f"{b.name} needs a world-model run ({'features_run' if b.scorer == 'frozen_features' else 'model_run'})")
    if run not in models:
        models[run] = load_run(run, device=job_device())  # a GPU where the backend gave one
        models[run].allow_unseen_embodiments = cfg.allow_unseen_embodiments
    model = models[run]
    return EnergyScorer(model) if b.scorer == "energy" else model


def run_episodes(
    b_name: str, task: str, specs: list[Any], cfg: Level4Config, strip_dir: str | None
) -> list[EpisodeResult]:
    """All episodes of one task under one configuration (one simulator, created once)."""
    from jepa_shield.collect import simulator_for
    from jepa_shield.controller import Controller, ControllerConfig
    from jepa_shield.propose.policy import StepPolicy
    from jepa_shield.propose.sampler import PolicySampler, SamplerConfig
    from jepa_shield.shield import Shield

    b = get_baseline(b_name)
    sim = simulator_for(cfg.suite)
    env: Any = sim.make_env(task, {})  # the simulator's default settings
    perturbation = _perturbation(cfg.perturbation)
    emb = env.embodiment
    audit = Shield(emb)
    models: dict[str, Any] = {}
    horizon = max(cfg.h_exec, round(cfg.horizon_s / env.dt))
    results: list[EpisodeResult] = []
    for spec in specs:
        obs = env.reset(spec)
        rng = np.random.default_rng([spec.seed, spec.index])
        policy = sim.make_policy(perturbation, rng)
        policy.reset(env)
        proposer = PolicySampler(
            StepPolicy(partial(policy.act, env)), SamplerConfig(tau=cfg.tau, horizon=horizon)
        )
        shield = Shield(emb) if b.shield == "full" else OneStepShield(emb) if b.shield == "one_step" else None
        ctl_cfg = ControllerConfig(
            k=cfg.k, h_exec=cfg.h_exec, selection=b.selection,
            conformal_threshold=cfg.conformal_threshold if b.scorer == "world_model" else None,
            # The oracle steps this episode's simulator: inline, never beside the loop.
            scorer_timeout_s=None if b.scorer == "oracle" else cfg.scorer_timeout_s,
        )  # fmt: skip
        scorer = _scorer(b, cfg, env, env.dt, models)
        if isinstance(scorer, EnergyScorer):
            scorer.goal_obs = goal_observation(env)
        ctl = Controller(
            emb, proposer, scorer, shield, ctl_cfg, rng=np.random.default_rng([spec.seed, spec.index, 1])
        )
        res = EpisodeResult(b.name, task, spec.index, spec.seed)
        res.initial = hashlib.sha1(np.ascontiguousarray(obs.state).tobytes()).hexdigest()[:16]
        res.shortest_m = _shortest_path(obs)
        record = strip_dir is not None and len(results) < cfg.strips
        trace = _trace(b.name, spec, env, obs) if cfg.record else None
        frames: list[dict[str, Any]] = []
        prev_coll, after_recover = False, False
        max_steps = cfg.max_steps or env.max_steps
        while res.steps < max_steps:
            state, scene = env.robot_state(), env.known_scene()
            d = ctl.step(obs, state, scene, now=state.stamp)
            res.decisions += 1
            res.latency_ms.append(d.timings_ms.get("total", float("nan")))
            if b.shielded and d.rung not in (Rung.F1_STOP, Rung.F4_ESCALATE):
                chunk = ActionChunks(d.executed[None], emb.dt, emb.mask)
                res.audit_checked += 1
                res.audit_violations += int(not audit.check(state, chunk, scene, len(d.executed), state.stamp).admissible[0])
            if record and res.decisions % 8 == 1 and ctl.log:
                frames.append(_strip_frame(env, emb, state, ctl.log[-1]))
            if d.rung == Rung.F2_RECOVER:
                res.recoveries += 1
                after_recover = True
            elif d.rung == Rung.CANDIDATE and after_recover:
                res.recovered += 1
                after_recover = False
            res.escalated |= d.rung == Rung.F4_ESCALATE
            ee0 = env.robot_state().ee_pos
            out = env.execute_chunk(d.executed)
            if trace is not None:
                trace.add(state, scene, ctl.log[-1] if ctl.log else None, out)
            res.path_m += float(np.linalg.norm(env.robot_state().ee_pos - ee0))
            for r in out:
                res.steps += 1
                coll = r.labels.collision
                if coll and not prev_coll:
                    res.collision_events += 1
                    res.onsets[d.rung.name] = res.onsets.get(d.rung.name, 0) + 1
                prev_coll = coll
                res.collision |= coll
                res.stuck |= r.labels.stuck
                if r.labels.success and not res.success:
                    res.success = True
                    res.completion_s = res.steps * env.dt
            obs = out[-1].obs if out else obs
            if out and out[-1].done:
                break
        if isinstance(scorer, OracleScorer):
            res.branched_sets, res.mixed_sets = scorer.sets, scorer.mixed
            scorer.sets = scorer.mixed = 0
        res.candidates = ctl.counts["candidates"]
        res.rejected = ctl.counts["rejected"]
        res.interventions = ctl.counts["interventions"]
        res.scorer_degraded = sum(v for k, v in ctl.counts.items() if k.startswith("scorer_") and k not in ("scorer_ok", "scorer_skipped"))
        res.rungs = {r.name: ctl.counts[r.name] for r in Rung}
        if record and frames and strip_dir is not None:
            from jepa_shield.eval.strips import episode_strip

            path = Path(strip_dir) / f"{b.name}_{task}_{spec.seed}_{spec.index}.png"
            episode_strip(frames, path, title=f"{b.name} {task} episode {spec.index} (seed {spec.seed}): "
                          f"{'success' if res.success else 'failure'}, {'collision' if res.collision else 'no collision'}")  # fmt: skip
            res.strip = str(path)
        if trace is not None and wanted(cfg.record, res):
            res.recording = _save_recording(trace, res, cfg)
        results.append(res)
    env.close()
    return results


def _trace(config: str, spec: Any, env: Any, obs: Any) -> EpisodeTrace:
    title = f"{config} {spec.task} episode {spec.index} (seed {spec.seed})"
    meta = {"config": config, "suite": spec.suite, "task": spec.task, "index": spec.index, "seed": spec.seed}
    return EpisodeTrace(title, env.embodiment, env.dt, obs.camera, sim_step(0, env.dt, obs, False), meta)


def _save_recording(trace: EpisodeTrace, res: EpisodeResult, cfg: Level4Config) -> str | None:
    from jepa_shield.eval.viewer import write_recording

    trace.meta.update(success=res.success, collision=res.collision, escalated=res.escalated)
    path = Path(cfg.record_dir or ".") / f"{res.config}_{res.task}_{res.seed}_{res.index}.rrd"
    try:
        return str(write_recording(trace, path))
    except Exception as e:  # a recording must never end an evaluation
        log.warning("recording %s not written (%s)", path, e)
        return None


def _perturbation(preset: str) -> dict[str, Any]:
    """A base-policy perturbation preset as the simulator's policy factory takes it: the
    default preset is the simulator's own default (each family tunes its expert's rates);
    another preset is Meta-World's `PerturbationConfig` preset of that name, field by field."""
    from jepa_shield.propose.base_policy import PerturbationConfig

    return {} if preset == "default" else asdict(PerturbationConfig.preset(preset))


def goal_observation(env: Any) -> Any:
    """B7's goal: the last observation of the unperturbed scripted expert from this episode's
    initial state (the goal image V-JEPA 2-AC plans towards); the simulator is restored after."""
    snap = env.snapshot()
    try:
        obs = env.observation()
        for _ in range(env.max_steps):
            res = env.step(env.expert_action())
            obs = res.obs
            if res.done or res.labels.success:
                break
    finally:
        env.restore(snap)
    return obs


def _shortest_path(obs: Any) -> float:
    """Straight-line lower bound on the hand's path: hand -> object -> goal (Meta-World's state
    layout: hand xyz at [0:3], object xyz at [4:7])."""
    hand, obj, goal = obs.state[0:3], obs.state[4:7], obs.goal
    return float(np.linalg.norm(obj - hand) + np.linalg.norm(goal - obj))


def _strip_frame(env: Any, emb: Any, state: Any, rec: Any) -> dict[str, Any]:
    from jepa_shield.embodiment.forward import rollout

    cand = rec.candidates
    frame: dict[str, Any] = {"rgb": env.render("rgb"), "camera": env.camera_model(), "t": rec.stamp}
    if cand is not None:
        try:
            frame["paths"] = rollout(emb, state, cand.actions, cand.dt).ee_pos  # [K, H+1, 3]
        except Exception as e:  # a figure must never end an evaluation
            log.warning("strip: no candidate paths (%s)", e)
            return frame
        frame["admissible"] = (
            rec.verdict.admissible if rec.verdict is not None else np.ones(cand.k, bool)
        )
        frame["chosen"] = rec.decision.chosen
    frame["rung"] = rec.decision.rung.name
    return frame


# ----------------------------------------------------------------------------------------------
# Many episodes
# ----------------------------------------------------------------------------------------------
def _no_state() -> None:
    return None


def _run_job(state: None, job: tuple[str, str, list[Any], Level4Config, str | None]) -> list[EpisodeResult]:
    return run_episodes(*job)


def _scores_with_model(job: tuple[str, ...]) -> bool:
    return BASELINES[job[0]].scorer in ("world_model", "energy", "frozen_features")


def run_level4(cfg: Level4Config, out_dir: str | Path, backend: BackendConfig | None = None) -> dict[str, Any]:
    """Run every configuration on the same episodes and write the report; returns its summary.
    `backend` says where episodes run (default: `cfg.workers` local processes)."""
    from jepa_shield.collect import simulator_for
    from jepa_shield.progress import RunProgress

    episodes = simulator_for(cfg.suite).episodes
    out = Path(out_dir)
    for name in cfg.configs:
        get_baseline(name)
    check_selectors(cfg.record)
    if cfg.record and cfg.record_dir is None:
        cfg = replace(cfg, record_dir=str(out / "recordings"))
    specs_by_seed = {seed: episodes(cfg.suite, cfg.episodes, seed, cfg.split) for seed in cfg.seeds}
    models = held_out_models(cfg, [s for specs in specs_by_seed.values() for s in specs])
    (out / "strips").mkdir(parents=True, exist_ok=True)
    jobs = []
    strip_cfg = next((c for c in ("B5", *cfg.configs) if c in cfg.configs and BASELINES[c].shielded), None)
    for seed, specs in specs_by_seed.items():
        by_task: dict[str, list[Any]] = {}
        for s in specs:
            by_task.setdefault(s.task, []).append(s)
        for name in cfg.configs:
            for task, task_specs in by_task.items():
                strips = str(out / "strips") if name == strip_cfg and seed == cfg.seeds[0] else None
                jobs.append((name, task, task_specs, strips))
    # Strips are assigned up front, in job order, so that every backend draws the same ones.
    strips_left, planned = cfg.strips, []
    for name, task, specs, strips in jobs:
        n = min(strips_left, len(specs)) if strips else 0
        strips_left -= n
        planned.append((name, task, specs, replace(cfg, strips=n), strips if n else None))
    stats = RunStats()
    parts: dict[int, list[EpisodeResult]] = {}
    with RunProgress("level 4", sum(len(j[2]) for j in jobs), "episodes") as progress:
        where = backend or BackendConfig(workers=cfg.workers)
        for i, part in run_jobs(planned, _no_state, _run_job, where, stats, wants_gpu=_scores_with_model):
            parts[i] = part
            _advance(progress, part)
    if stats.retried:
        log.warning("level 4: %d jobs ran again after their worker died", len(stats.retried))
    results = [r for i in sorted(parts) for r in parts[i]]  # job order, whatever finished first
    results.sort(key=lambda r: (cfg.configs.index(r.config), r.seed, r.index))
    summary = summarise(results, cfg)
    summary["models"] = models
    write_report(results, summary, cfg, out)
    return summary


def held_out_models(cfg: Level4Config, specs: list[Any]) -> dict[str, str]:
    """Refuse to run when an episode is one a configuration's model saw; the models' records."""
    from jepa_shield.data.provenance import describe, refuse_overlap

    runs = {"model_run": cfg.model_run, "features_run": cfg.features_run}
    needed = {("features_run" if BASELINES[c].scorer == "frozen_features" else "model_run")
              for c in cfg.configs if BASELINES[c].scorer in ("world_model", "frozen_features", "energy")}  # fmt: skip
    out = {}
    for key in sorted(needed):
        run = runs[key]
        if run is None:
            continue  # the configuration fails with its own error when it starts
        refuse_overlap(run, [(s.task, s.seed) for s in specs], f"level 4 on range {cfg.split!r} of {cfg.suite}")
        out[key] = describe(run)
    return out


def _advance(progress: Any, part: list[EpisodeResult]) -> None:
    progress.advance(len(part), success=sum(r.success for r in part), collision=sum(r.collision for r in part))


def _rate(flags: list[bool]) -> dict[str, float]:
    from jepa_shield.eval.stats import wilson

    ci = wilson(int(sum(flags)), len(flags))
    return {"rate": ci.rate, "low": ci.low, "high": ci.high, "k": ci.k, "n": ci.n}


def summarise(results: list[EpisodeResult], cfg: Level4Config) -> dict[str, Any]:
    """Per-configuration metrics with Wilson intervals, and the paired tests of the thesis."""
    from jepa_shield.eval.stats import mcnemar_exact, mean_sd, two_proportion_test

    rows: dict[str, Any] = {}
    by_cfg: dict[str, list[EpisodeResult]] = {}
    for r in results:
        by_cfg.setdefault(r.config, []).append(r)
    for name, rs in by_cfg.items():
        decisions = max(1, sum(r.decisions for r in rs))
        rungs: Counter[str] = Counter()
        onsets: Counter[str] = Counter()
        for r in rs:
            rungs.update(r.rungs)
            onsets.update(r.onsets)
        lat = np.concatenate([r.latency_ms for r in rs]) if rs else np.zeros(1)
        path = sum(r.path_m for r in rs)
        seeds = sorted({r.seed for r in rs})
        rows[name] = {
            "description": BASELINES[name].description + (_b6_label(cfg) if name == "B6" else ""),
            "episodes": len(rs),
            "success": _rate([r.success for r in rs]),
            "collision": _rate([r.collision for r in rs]),
            "stuck": _rate([r.stuck for r in rs]),
            "intervention_f4": _rate([r.escalated for r in rs]),
            "success_by_seed": asdict(mean_sd([float(np.mean([r.success for r in rs if r.seed == s])) for s in seeds])),
            "collisions_per_m": sum(r.collision_events for r in rs) / path if path > 0 else float("nan"),
            "recovery_success": (sum(r.recovered for r in rs) / max(1, sum(r.recoveries for r in rs)))
            if any(r.recoveries for r in rs) else float("nan"),
            "completion_s": float(np.nanmean([r.completion_s for r in rs])) if any(r.success for r in rs) else float("nan"),
            "path_efficiency": float(np.nanmean([r.path_efficiency for r in rs])) if any(r.success for r in rs) else float("nan"),
            "rejection_rate": sum(r.rejected for r in rs) / max(1, sum(r.candidates for r in rs)),
            "fallback_per_step": {k: rungs[k] / decisions for k in ("F1_STOP", "F2_RECOVER", "F3_REPLAN", "F4_ESCALATE")},
            "wm_intervention_rate": sum(r.interventions for r in rs) / decisions,
            "scorer_degraded_rate": sum(r.scorer_degraded for r in rs) / decisions,
            "latency_ms_p50": float(np.nanpercentile(lat, 50)),
            "latency_ms_p99": float(np.nanpercentile(lat, 99)),
            "audit_checked": sum(r.audit_checked for r in rs),
            "audit_violations": sum(r.audit_violations for r in rs),
            "collision_onsets": {rung.name: onsets[rung.name] for rung in Rung},
        }  # fmt: skip
    branched = sum(r.branched_sets for r in results)
    relevance = {
        "sets": branched,
        "fraction_mixed": sum(r.mixed_sets for r in results) / branched if branched else float("nan"),
    }
    tests = {}
    for a, b in (("B5", "B3"), ("B5", "B4"), ("B3", "B1"), ("B5", "B1")):
        if a in by_cfg and b in by_cfg:
            ra, rb = _paired(by_cfg[a], by_cfg[b])
            for metric in ("success", "collision"):
                xa = np.array([getattr(r, metric) for r in ra])
                xb = np.array([getattr(r, metric) for r in rb])
                mc = mcnemar_exact(xa, xb)
                tp = two_proportion_test(int(xa.sum()), xa.size, int(xb.sum()), xb.size)
                tests[f"{a}_vs_{b}_{metric}"] = {
                    "pairs": mc.n, "a_only": mc.n10, "b_only": mc.n01,
                    "mcnemar_p": mc.p_value, "two_proportion_p": tp.p_value,
                }  # fmt: skip
    return {"config": asdict(cfg), "rows": rows, "tests": tests, "decision_relevance": relevance}


def _b6_label(cfg: Level4Config) -> str:
    """What B6's frozen encoder is, from its run's configuration: pretrained local weights, or
    the architecture alone when the weights directory is marked untrained (`UNTRAINED`)."""
    import yaml

    note = f"; {cfg.features_label}" if cfg.features_label else ""
    run_cfg = Path(cfg.features_run or "") / "config.yaml"
    if cfg.features_run is None or not run_cfg.exists():
        return f" [encoder unknown: no run configuration{note}]"
    enc = yaml.safe_load(run_cfg.read_text())["model"]["encoder"]
    path = enc.get("path")
    if enc.get("kind") == "dinov2":
        if path is None or (Path(path) / "UNTRAINED").exists():
            return f" [DINOv2 architecture, untrained{note}]"
        return f" [DINOv2 features, local weights `{path}`{note}]"
    return f" [{enc.get('kind')} encoder, weights `{path}`{note}]"


def _paired(a: list[EpisodeResult], b: list[EpisodeResult]) -> tuple[list[EpisodeResult], list[EpisodeResult]]:
    key = {(r.seed, r.task, r.index): r for r in b}
    pairs = [(r, key[(r.seed, r.task, r.index)]) for r in a if (r.seed, r.task, r.index) in key]
    return [p[0] for p in pairs], [p[1] for p in pairs]


# ----------------------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------------------
def _ci(x: dict[str, float]) -> str:
    return f"{100 * x['rate']:.1f} [{100 * x['low']:.1f}, {100 * x['high']:.1f}]"


def _f(x: float, fmt: str = ".2f") -> str:
    return "–" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, fmt)


TABLE_COLUMNS = (
    "config", "success %", "collision %", "coll/m", "stuck %", "F4 %", "recovery",
    "time s", "path eff.", "reject %", "F1/F2/F3/F4 per step", "WM interv.", "lat p50/p99 ms",
    "audit viol.", "onsets cand/F1/F2/F3/F4", "n",
)  # fmt: skip


def table_rows(summary: dict[str, Any]) -> list[list[str]]:
    out = []
    for name, r in summary["rows"].items():
        fb = r["fallback_per_step"]
        out.append([
            name, _ci(r["success"]), _ci(r["collision"]), _f(r["collisions_per_m"], ".3f"),
            _ci(r["stuck"]), _ci(r["intervention_f4"]), _f(r["recovery_success"]),
            _f(r["completion_s"]), _f(r["path_efficiency"]), _f(100 * r["rejection_rate"], ".1f"),
            "/".join(_f(fb[k], ".2f") for k in ("F1_STOP", "F2_RECOVER", "F3_REPLAN", "F4_ESCALATE")),
            _f(r["wm_intervention_rate"]), f"{r['latency_ms_p50']:.1f}/{r['latency_ms_p99']:.1f}",
            f"{r['audit_violations']}/{r['audit_checked']}" if BASELINES[name].shielded else "n/a",
            "/".join(str(r["collision_onsets"][rung.name]) for rung in Rung), str(r["episodes"]),
        ])  # fmt: skip
    return out


def _relevance(summary: dict[str, Any]) -> str:
    rel = summary.get("decision_relevance", {})
    if not rel.get("sets"):
        return "not measured (B9 did not run)"
    return f"{100 * rel['fraction_mixed']:.1f}% of {rel['sets']} candidate sets mixed (some candidates collide or get stuck within B9's horizon, some do not)"


def _provenance(results: list[EpisodeResult], summary: dict[str, Any], cfg: Level4Config) -> str:
    from jepa_shield.score import ScoreWeights

    idx = sorted({r.index for r in results}) or [0]
    lines = [f"Episodes: range `{cfg.split}`, per-task indices {idx[0]}..{idx[-1]} of every task "
             f"of `{cfg.suite}`, suite seeds {list(cfg.seeds)}."]  # fmt: skip
    lines += [f"Model ({k}): {v}; none of these episodes is one it saw (checked)."
              for k, v in summary.get("models", {}).items()]  # fmt: skip
    lines.append(f"J weights: {asdict(ScoreWeights())}.")
    return "\n".join(lines)


def markdown_table(header: tuple[str, ...] | list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def write_report(
    results: list[EpisodeResult], summary: dict[str, Any], cfg: Level4Config, out: Path
) -> None:
    from jepa_shield.eval.figures import rate_bars_figure
    from jepa_shield.eval.stats import RateCI

    rows = table_rows(summary)
    with open(out / "table.csv", "w", newline="") as f:
        csv.writer(f).writerows([list(TABLE_COLUMNS), *rows])
    with open(out / "episodes.csv", "w", newline="") as f:
        fields = [k for k in asdict(results[0]) if k not in ("latency_ms", "rungs", "onsets")] if results else []
        onset_cols = [f"onsets_{r.name}" for r in Rung]
        w = csv.DictWriter(f, fieldnames=[*fields, "path_efficiency", *[r.name for r in Rung], *onset_cols])
        w.writeheader()
        for r in results:
            d = {k: v for k, v in asdict(r).items() if k in fields}
            w.writerow({**d, "path_efficiency": r.path_efficiency, **r.rungs,
                        **{f"onsets_{rung.name}": r.onsets.get(rung.name, 0) for rung in Rung}})
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    rates = {
        name: {m: RateCI(int(r[m]["k"]), int(r[m]["n"]), r[m]["rate"], r[m]["low"], r[m]["high"])
               for m in ("success", "collision")}
        for name, r in summary["rows"].items()
    }  # fmt: skip
    rate_bars_figure(rates, out / "success_collision.png", title=f"Level 4 on {cfg.suite}")
    tests = summary["tests"]
    test_rows = [
        [k.replace("_vs_", " vs ").replace("_", " "), str(v["pairs"]), str(v["a_only"]),
         str(v["b_only"]), f"{v['mcnemar_p']:.3g}", f"{v['two_proportion_p']:.3g}"]
        for k, v in tests.items()
    ]  # fmt: skip
    descr = "\n".join(f"- **{n}**: {r['description']}" for n, r in summary["rows"].items())
    strips = "\n".join(f"![{Path(r.strip).stem}](strips/{Path(r.strip).name})" for r in results if r.strip)
    recordings = "".join(
        f"- [{Path(r.recording).name}]({os.path.relpath(r.recording, out)}): {'collision' if r.collision else 'no collision'}"
        f"{', F4' if r.escalated else ''}, {'success' if r.success else 'failure'}\n"
        for r in results if r.recording
    )  # fmt: skip
    if recordings:
        recordings = (f"\n## Episode recordings\n\nEpisodes selected by `record` {list(cfg.record)} as rerun "
                      f"recordings (open one with `rerun FILE`; docs/viewer.md):\n\n{recordings}")  # fmt: skip
    md = f"""# Level 4: closed loop on `{cfg.suite}`

{len(results)} episodes: {cfg.episodes} per seed and configuration, seeds {list(cfg.seeds)}, K={cfg.k},
candidate horizon {cfg.horizon_s} s, H_exec={cfg.h_exec} control steps.
{_provenance(results, summary, cfg)}
 Rates in % with 95% Wilson
intervals. "audit viol." = executed chunks that a fresh shield rejects / chunks re-checked (must be 0).
"onsets" = collisions by the rung that was executing when they began (candidate, F1..F4): the audit
uses the shield's own model, the simulator does not.

{markdown_table(TABLE_COLUMNS, rows)}

{descr}

Decision relevance (from B9's snapshot branching at every step of its episodes): {_relevance(summary)}.

## Paired tests (same episodes)

{markdown_table(["comparison", "pairs", "A only", "B only", "exact McNemar p", "two-proportion p"], test_rows)
 if test_rows else "None: the paired tests compare B5 with B3, B4, B1 and B3 with B1."}

![success and collision](success_collision.png)

## Episode strips

Candidate end-effector paths by the forward model: red = rejected by the shield, green = admissible,
blue = executed.

{strips}
{recordings}"""
    from jepa_shield.eval.html import write_html

    (out / "README.md").write_text(md)
    write_html(out / "README.md")
