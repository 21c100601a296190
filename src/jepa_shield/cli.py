"""`jepa-shield ...`: one command per stage of the pipeline.

Commands import their stage lazily so that `jepa-shield --help` stays fast and a missing optional
extra only breaks the command that needs it.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import typer

from jepa_shield.config import CANDIDATE_HORIZON_S

if TYPE_CHECKING:
    from jepa_shield.backend import BackendConfig

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)
eval_app = typer.Typer(no_args_is_help=True, help="Evaluation protocol levels 2-4 and power.")
bench_app = typer.Typer(no_args_is_help=True, help="Deployment and speed measurements.")
app.add_typer(eval_app, name="eval")
app.add_typer(bench_app, name="bench")


@app.callback()
def _root(verbose: bool = typer.Option(False, "--verbose", "-v", help="Debug logging.")) -> None:
    from jepa_shield.sim.rendering import configure_rendering

    configure_rendering()  # before anything imports mujoco
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )


# Where episodes run (collection, level 4): options shared by the commands that run episodes.
_BACKEND: Any = typer.Option("process", help="process (local pool) | ray.")
_RAY_ADDRESS: Any = typer.Option(
    None, help="Ray cluster to join (default: $RAY_ADDRESS; neither: a local Ray instance)."
)
_CPUS: Any = typer.Option(1.0, "--cpus-per-episode", help="Ray: CPUs reserved per episode.")
_MEMORY: Any = typer.Option(
    0.0, "--memory-gb-per-episode", help="Ray: memory reserved per episode (0: none)."
)
_GPUS: Any = typer.Option(
    0.0, "--gpus-per-episode", help="Ray: GPUs per world-model episode, where the cluster has GPUs."
)


def _backend(backend: str, workers: int, ray_address: str | None, cpus: float, memory_gb: float,
             gpus: float) -> BackendConfig:  # fmt: skip
    from jepa_shield.backend import BackendConfig

    return BackendConfig(kind=backend, workers=workers, address=ray_address, cpus=cpus,  # type: ignore[arg-type]
                         memory_gb=memory_gb, gpus=gpus)  # fmt: skip


@app.command()
def embodiments() -> None:
    """List the built-in embodiments and their live action channels."""
    from jepa_shield.embodiment import builtin_names, load_embodiment

    for name in builtin_names():
        emb = load_embodiment(name)
        typer.echo(f"{name:20s} {emb.kind:18s} dt={emb.dt:.4f}s  {', '.join(emb.live_channels)}")


@app.command()
def train(
    config: str = typer.Option(
        "configs/cpu-small.yaml", help="Run configuration (YAML or preset)."
    ),
    data: list[str] = typer.Option(
        ..., help="Collected dataset directory (LeRobot v3.0 layout); repeat to pool datasets."
    ),
    out: str = typer.Option(..., help="Run directory (resumed if it holds a checkpoint)."),
    encoder: str | None = typer.Option(None, help="Encoder weights: jepa-vit .pt or HF dir."),
    ablation: list[str] = typer.Option(
        [], help="no_action_cond | no_emb_cond | single_frame | no_cal_loss | no_failure_data"
    ),
    epochs: int | None = typer.Option(None, help="Override train.epochs."),
    device: str | None = typer.Option(None, help="Override the device (cpu, cuda)."),
    resume: bool = typer.Option(True, help="Resume from OUT/ckpt_last.pt if present."),
    mapping: str | None = typer.Option(
        None, help="Robot mapping file (YAML) for LeRobot datasets not written by jepa-shield."
    ),
) -> None:
    """Train the action-conditioned JEPA world model (also under torchrun for DDP)."""
    from jepa_shield.train.trainer import run_config_with, train_from_dir

    cfg = run_config_with(config, encoder, ablation, epochs, device)
    if mapping is not None:
        window = {**cfg.train.window, "mapping": mapping}
        cfg = cfg.model_copy(update={"train": cfg.train.model_copy(update={"window": window})})
    summary = train_from_dir(cfg, data[0] if len(data) == 1 else data, out, resume=resume)
    typer.echo(f"trained {summary['step']} steps -> {out}/model.pt; val {summary.get('val', {})}")
    if summary.get("untrained_heads"):
        typer.echo(
            f"heads untrained: {', '.join(summary['untrained_heads'])} (no labels in the data)"
        )


@app.command("train-b7")
def train_b7(
    config: str = typer.Option("configs/cpu-small.yaml", help="B5's run configuration."),
    data: list[str] = typer.Option(..., help="Collected dataset directory; repeat to pool."),
    out: str = typer.Option(..., help="Run directory (resumed if it holds a checkpoint)."),
    encoder: str | None = typer.Option(None, help="Encoder weights: jepa-vit .pt or HF dir."),
    epochs: int | None = typer.Option(None, help="Override train.epochs."),
    device: str | None = typer.Option(None, help="Override the device (cpu, cuda)."),
) -> None:
    """Train B7's V-JEPA 2-AC-style predictor (no e_rob, goal input or risk heads) and goal bank."""
    from jepa_shield.train.goal_energy import train_goal_energy
    from jepa_shield.train.trainer import run_config_with

    cfg = run_config_with(config, encoder, (), epochs, device)
    summary = train_goal_energy(cfg, data[0] if len(data) == 1 else data, out)
    typer.echo(f"B7: trained {summary['step']} steps -> {out}/model.pt; goal bank: "
               f"{summary['goals']} success frames over {len(summary['goal_tasks'])} tasks")


@app.command("warm-up")
def warm_up() -> None:
    """Compile the shield's kernels now (cached for later processes), not on a first step."""
    from jepa_shield.shield.warmup import warm_up as run

    seconds = run()
    typer.echo(
        f"shield kernels ready: {sum(seconds.values()):.1f} s over {len(seconds)} embodiments"
    )


@app.command("pretrain-encoder")
def pretrain_encoder(
    data: str = typer.Option(..., help="Collected dataset directory."),
    out: str = typer.Option(..., help="Output directory for encoder.pt."),
    config: str = typer.Option(
        "configs/cpu-small.yaml", help="Run configuration (YAML or preset)."
    ),
    device: str | None = typer.Option(None, help="Override the device (cpu, cuda)."),
) -> None:
    """Pretrain the jepa-vit encoder in-domain (masked latent prediction, EMA target)."""
    from jepa_shield.train.trainer import pretrain_from_dir, run_config_with

    cfg = run_config_with(config, device=device)
    if device is not None:
        cfg = cfg.model_copy(
            update={"pretrain": cfg.pretrain.model_copy(update={"device": device})}
        )
    typer.echo(f"encoder -> {pretrain_from_dir(cfg, data, out)}")


@app.command()
def collect(
    out: str = typer.Option(..., help="Dataset directory (LeRobot v3.0 layout)."),
    suite: str = typer.Option("mw10", help="Task suite."),
    episodes: int = typer.Option(20, help="Episodes 0..N-1 of the suite."),
    workers: int = typer.Option(
        1, help="Episodes at once (process: 1 runs in this process; ray: 0 fills the cluster)."
    ),
    resume: bool = typer.Option(False, help="Continue a dataset: skip committed episodes."),
    candidate_every: int = typer.Option(20, help="Control steps between candidate sets (0: none)."),
    k: int = typer.Option(16, help="Candidates per set."),
    horizon_s: float = typer.Option(
        CANDIDATE_HORIZON_S, help="Candidate horizon, seconds (shared with level 4)."
    ),
    candidates: str = typer.Option("noise", help="Candidate source: noise | sampler | rollouts."),
    max_steps: int | None = typer.Option(None, help="Cap on control steps per episode."),
    seed: int = typer.Option(0, help="Suite seed."),
    split: str = typer.Option("train", help="Episode range: train | calibrate | tune | eval."),
    backend: str = _BACKEND,
    ray_address: str | None = _RAY_ADDRESS,
    cpus: float = _CPUS,
    memory_gb: float = _MEMORY,
    gpus: float = _GPUS,
) -> None:
    """Collect base-policy trajectories with candidate sets and their realised outcomes."""
    from jepa_shield.collect import CandidateConfig, CollectConfig
    from jepa_shield.collect import collect as run_collect

    cfg = CollectConfig(
        suite=suite,
        episodes=episodes,
        seed=seed,
        split=split,
        candidate_every=candidate_every,
        k=k,
        horizon_s=horizon_s,
        max_steps=max_steps,
        candidates=CandidateConfig(mode=candidates),  # type: ignore[arg-type]
    )
    where = _backend(backend, workers, ray_address, cpus, memory_gb, gpus)
    r = run_collect(cfg, out, backend=where, resume=resume, progress=True)
    rel = r.decision_relevance
    typer.echo(
        f"{r.total_episodes} episodes in {out} ({len(r.committed_now)} new in {r.seconds:.1f} s: "
        f"{r.policy_steps} policy + {r.branch_steps} candidate-branch control steps); "
        f"success {r.success_rate:.0%}, collided {r.collision_rate:.0%}"
    )
    typer.echo(
        f"decision relevance: {rel.get('fraction_mixed', float('nan')):.1%} of "
        f"{rel.get('n_sets', 0)} "
        f"candidate sets mixed (collision or stuck within the candidates' {horizon_s:g} s "
        f"horizon), "
        f"{rel.get('fraction_mixed_collision', float('nan')):.1%} mixed on collision alone"
    )
    typer.echo(f"episodes run again after their worker died: {len(r.retried)} {sorted(r.retried)}")



@app.command()
def calibrate(
    model: str = typer.Option(..., help="Trained world-model run directory."),
    data: str = typer.Option(..., help="The dataset it was trained on (its calibration split)."),
    alpha: float = typer.Option(
        0.1, help="Conformal miscoverage: FNR of p_coll rejection <= alpha."
    ),
    delta: float | None = typer.Option(None, help="PAC confidence 1-delta over calibration draws."),
    j_weights: bool = typer.Option(
        True, help="Also choose J's weights on the validation split's candidate sets."
    ),
) -> None:
    """Fit head temperatures and the conformal p_coll threshold on the calibration split (and J's
    weights on the validation split's candidate sets)."""
    from jepa_shield.eval.level2 import calibrate_run
    from jepa_shield.eval.level3 import choose_j_weights

    res = calibrate_run(model, data, alpha, delta)
    typer.echo(f"temperatures {res['temperatures']}; conformal threshold "
               f"{res['conformal']['threshold']} ({res['n_pos']} positives of {res['n_calib']}) "
               f"-> {model}/temperatures.json, {model}/conformal.json")  # fmt: skip
    if j_weights:
        rec = choose_j_weights(model, data)
        typer.echo(f"J weights {rec['weights']} (realised cost {rec['objective']} vs "
                   f"{rec['default_objective']} with the defaults, {rec['sets']} validation sets) "
                   f"-> {model}/j_weights.json")  # fmt: skip


@eval_app.command("level2")
def eval_level2(
    data: str = typer.Option(..., help="Collected dataset directory."),
    out: str = typer.Option(..., help="Report directory."),
    seeds: list[int] = typer.Option([0, 1, 2], help="Training seeds."),
    config: str = typer.Option("configs/cpu-small.yaml", help="Run configuration."),
    encoder: str | None = typer.Option(None, help="Pretrained jepa-vit checkpoint (encoder.pt)."),
    vjepa2: str | None = typer.Option(None, help="Local V-JEPA 2 weights directory (adds a row)."),
    dinov2: str | None = typer.Option(None, help="Local DINOv2 weights directory (adds a row)."),
    rows: list[str] = typer.Option([], help="Subset of rows (default: all)."),
    epochs: int | None = typer.Option(None, help="Override train.epochs for every row."),
) -> None:
    """Level 2: frozen-encoder risk prediction table, reliability and ROC/PR figures."""
    from jepa_shield.eval.level2 import DEFAULT_ROWS, Level2Config, run_level2

    cfg = Level2Config(
        config=config, seeds=tuple(seeds), rows=tuple(rows) or DEFAULT_ROWS, encoder_path=encoder,
        vjepa2_dir=vjepa2, dinov2_dir=dinov2,
        train_overrides={"epochs": epochs} if epochs else None,
    )  # fmt: skip
    run_level2(data, out, cfg)
    typer.echo(f"level 2 report -> {out}/README.md")


@eval_app.command("level3")
def eval_level3(
    data: str = typer.Option(..., help="Collected dataset directory (with candidate sets)."),
    model: str = typer.Option(..., help="Trained world-model run directory."),
    out: str = typer.Option(..., help="Report directory."),
    max_sets: int | None = typer.Option(None, help="Cap on candidate sets scored."),
) -> None:
    """Level 3: multi-step latent prediction error and offline reranking of candidate sets."""
    from jepa_shield.eval.level3 import Level3Config, run_level3

    run_level3(data, model, out, Level3Config(max_sets=max_sets))
    typer.echo(f"level 3 report -> {out}/README.md")


@eval_app.command("level4")
def eval_level4(
    out: str = typer.Option(..., help="Report directory."),
    suite: str = typer.Option("mw10", help="Task suite."),
    episodes: int = typer.Option(20, help="Episodes per seed and configuration."),
    seeds: list[int] = typer.Option([0], help="Evaluation seeds."),
    configs: list[str] = typer.Option(
        ["B1", "B2", "B3", "B4", "B5", "B6", "B7", "B8", "B9"], help="Configurations."
    ),
    model: str | None = typer.Option(None, help="World-model run for B4, B5."),
    b7_model: str | None = typer.Option(None, help="B7's run (`train-b7`); without it, no B7."),
    features_model: str | None = typer.Option(None, help="B6: run over a frozen-feature encoder."),
    features_label: str = typer.Option("", help="A note beside B6's encoder (read from its run)."),
    split: str = typer.Option(
        "eval", help="Episode range: eval | tune (sim/suite.py EPISODE_RANGES)."
    ),
    k: int = typer.Option(16, help="Candidates per step."),
    horizon_s: float = typer.Option(
        CANDIDATE_HORIZON_S, help="Candidate horizon, seconds (shared with collection)."
    ),
    h_exec: int = typer.Option(2, help="Control steps executed per decision."),
    detour_fraction: float = typer.Option(
        0.5,
        help="Share of the K candidates that are clearance-aware detours (0: policy samples only).",
    ),
    workers: int = typer.Option(
        1, help="Jobs (one task's episodes) at once (ray: 0 fills the cluster)."
    ),
    max_steps: int | None = typer.Option(
        None, help="Control steps per episode (default: the task's limit)."
    ),
    conformal: float | None = typer.Option(
        None, help="Conformal p_coll rejection threshold for B4/B5."
    ),
    profile: str = typer.Option(
        "default", help="default | paper (600 episodes, 3 seeds, K=16, 2 s)."
    ),
    record: list[str] = typer.Option(
        [],
        help="Rerun recordings of these episodes: all | collision (a shield miss under a shielded "
             "configuration) | f4 | failure.",
    ),
    backend: str = _BACKEND,
    ray_address: str | None = _RAY_ADDRESS,
    cpus: float = _CPUS,
    memory_gb: float = _MEMORY,
    gpus: float = _GPUS,
) -> None:
    """Level 4: closed loop with B1..B9 on held-out paired episodes, McNemar, simulator audit."""
    from jepa_shield.eval.level4 import Level4Config, level4_controller, run_level4

    if profile == "paper":
        episodes, seeds, k, horizon_s = max(episodes, 600), [0, 1, 2], 16, 2.0
    controller = level4_controller(k=k, h_exec=h_exec, conformal_threshold=conformal)
    cfg = Level4Config(
        suite=suite,
        episodes=episodes,
        seeds=tuple(seeds),
        split=split,
        configs=tuple(c.upper() for c in configs),
        controller=controller,
        horizon_s=horizon_s,
        detour_fraction=detour_fraction,
        model_run=model,
        features_run=features_model,
        b7_run=b7_model,
        features_label=features_label,
        workers=workers,
        record=tuple(record),
        max_steps=max_steps,
    )
    summary = run_level4(cfg, out, _backend(backend, workers, ray_address, cpus, memory_gb, gpus))
    typer.echo(f"level 4 report -> {out}/README.md; shield misses (simulator contacts during "
               f"admitted chunks): {len(summary['misses'])}")


@eval_app.command("cross-embodiment")
def eval_cross_embodiment(
    data: list[str] = typer.Option(
        ..., help="NAME=DIR, one per embodiment (the last is held out)."
    ),
    out: str = typer.Option(..., help="Report directory."),
    onboard: str | None = typer.Option(None, help="Held-out embodiment NAME (default: the last)."),
    config: str = typer.Option("configs/cpu-state.yaml", help="Run configuration of every model."),
    seeds: list[int] = typer.Option([0], help="Training seeds."),
    epochs: int | None = typer.Option(None, help="Override train.epochs."),
    suite: list[str] = typer.Option([], help="NAME=SUITE: run level 4 for that embodiment."),
    level4_episodes: int = typer.Option(0, help="Level 4 episodes per configuration (0: none)."),
    configs: list[str] = typer.Option(
        ["B1", "B3", "B4", "B5", "B9"], help="Level 4 configurations."
    ),
    k: int = typer.Option(8, help="Level 4 candidates per step."),
    horizon_s: float = typer.Option(
        CANDIDATE_HORIZON_S, help="Level 4 candidate horizon, seconds."
    ),
    max_steps: int | None = typer.Option(None, help="Level 4 control steps per episode."),
    workers: int = typer.Option(1, help="Level 4 worker processes."),
    runs: str | None = typer.Option(
        None, help="Model runs directory (default OUT/runs; finished runs are reused)."
    ),
    vary_split: bool = typer.Option(
        False, help="Seed s also draws the episode split (split_seed s)."
    ),
) -> None:
    """Pooled vs per-embodiment world models, no-e_rob ablation, onboarding (level 2, level 4)."""
    import sys

    from jepa_shield.eval.cross_embodiment import CrossEmbodimentConfig, command_line, pairs
    from jepa_shield.eval.cross_embodiment import run_cross_embodiment as run

    cfg = CrossEmbodimentConfig(
        data=pairs(data),
        onboard=onboard,
        config=config,
        seeds=tuple(seeds),
        train_overrides={"epochs": epochs} if epochs else {},
        suites=pairs(suite),
        level4_episodes=level4_episodes,
        level4_configs=tuple(c.upper() for c in configs),
        k=k,
        horizon_s=horizon_s,
        max_steps=max_steps,
        workers=workers,
        runs_dir=runs,
        vary_split=vary_split,
        command=command_line(["jepa-shield", *sys.argv[1:]]),
    )
    run(cfg, out)
    typer.echo(f"cross-embodiment report -> {out}/README.md")


@eval_app.command("power")
def eval_power(
    pilot: str = typer.Option(..., help="A level 4 report directory (its episodes.csv)."),
    alpha: float = typer.Option(0.05, help="Significance level."),
    power: float = typer.Option(0.8, help="Target power."),
    outcome: str = typer.Option("success", help="Paired outcome: success | collision."),
) -> None:
    """Paired episodes an exact McNemar test needs for B5 vs B3 and B5 vs B4, from a pilot."""
    from jepa_shield.eval.power_cli import power_from_pilot

    for line in power_from_pilot(pilot, alpha, power, outcome):
        typer.echo(line)


@app.command()
def view(
    out: str = typer.Option("episode.rrd", help="Recording to write (.rrd)."),
    dataset: str | None = typer.Option(None, help="A collected dataset: view one of its episodes."),
    episode: int = typer.Option(0, help="Dataset episode index."),
    config: str = typer.Option(
        "B3", help="Level 4 configuration to run the episode under (B1..B9)."
    ),
    suite: str = typer.Option("mw10", help="Level 4 suite."),
    task: str = typer.Option("reach-wall", help="Level 4 task."),
    index: int = typer.Option(
        300_000,
        help="Level 4 episode index within the task, as in its episodes.csv (the eval range starts "
             "at 300000).",
    ),
    seed: int = typer.Option(0, help="Level 4 evaluation seed."),
    model: str | None = typer.Option(None, help="World-model run (B4, B5; B7: its train-b7 run)."),
    k: int = typer.Option(16, help="Candidates per step."),
    horizon_s: float = typer.Option(
        CANDIDATE_HORIZON_S, help="Candidate horizon, seconds (shared with collection)."
    ),
    max_steps: int | None = typer.Option(None, help="Control steps (default: the task's limit)."),
    open_viewer: bool = typer.Option(
        False, "--open", help="Open the recording in the rerun viewer."
    ),
) -> None:
    """One episode as a rerun recording: frames, tool path, obstacles, candidates by verdict,
    risks and J, rungs, contacts. From a dataset (--dataset) or a level 4 run (the default)."""
    from jepa_shield.eval import viewer

    if dataset is not None:
        from jepa_shield.eval.trace import dataset_trace

        path = viewer.write_recording(dataset_trace(dataset, episode), out)
    else:
        from jepa_shield.eval.level4 import Level4Config, level4_controller

        cfg = Level4Config(suite=suite, seeds=(seed,), configs=(config.upper(),),
                           controller=level4_controller(k=k), horizon_s=horizon_s, model_run=model,
                           b7_run=model, max_steps=max_steps)  # fmt: skip
        path = viewer.level4_recording(config.upper(), task, index, cfg, out)
    typer.echo(f"recording -> {path}")
    why = viewer.open_viewer(path) if open_viewer else None
    if why is not None:
        typer.echo(f"not opened: {why}; open it with `rerun {path}` where there is one")


@app.command()
def demo(
    out: str = typer.Option("reports/demo", help="Report directory."),
    profile: str = typer.Option("default", help="default (CPU, ~30 min) | smoke (tests) | paper."),
    workers: int = typer.Option(2, help="Worker processes for collection and level 4."),
    dinov2: str | None = typer.Option(None, help="Local DINOv2 weights directory for B6."),
) -> None:
    """The whole pipeline: collect, pretrain, train, calibrate, levels 2-4, one report."""
    from jepa_shield.eval.demo import run_demo

    index = run_demo(out, profile, workers, dinov2)
    typer.echo(f"report -> {index}")


@app.command()
def reference(
    out: str = typer.Option("reports/reference", help="Report directory (a rerun resumes)."),
    profile: str = typer.Option("reference", help="reference (<= 4 h on 2 cores) | pilot | toy."),
    workers: int = typer.Option(2, help="Worker processes for collection."),
) -> None:
    """The world model's reference run on mw10-clutter: collect, pretrain, train, calibrate,
    levels 2 and 3, one report with provenance; finished stages are skipped."""
    from jepa_shield.eval.reference import run_reference

    typer.echo(f"report -> {run_reference(out, profile, workers)}")


@bench_app.command("base-policy")
def bench_base_policy(
    suite: str = typer.Option("mw10", help="Task suite."),
    per_task: int = typer.Option(10, help="Episodes per task."),
    preset: str = typer.Option(
        "default", help="Perturbation preset (default | mild | expert | noise-only)."
    ),
    seed: int = typer.Option(0, help="Suite seed (fixes the episodes)."),
) -> None:
    """Success and collision rates of the imperfect base policy, per task and overall."""
    from jepa_shield.propose.rates import measure_rates, summarise

    for task, (s, c, n) in summarise(measure_rates(suite, per_task, preset, seed)).items():
        typer.echo(f"{task:18s} success {s:6.1%}  collision {c:6.1%}  (n={n})")


@app.command()
def serve(
    model: str = typer.Option(
        ..., "--model", help="Training run directory; or preset:NAME (untrained) or stand-in."
    ),
    keys: str = typer.Option(..., "--keys", help="Key directory made by `jepa-shield keys`."),
    bind: str = typer.Option("tcp://127.0.0.1:5555", "--bind", help="ZeroMQ endpoint."),
    embodiment: list[str] = typer.Option(["sawyer"], "--embodiment", "-e", help="Served robots."),
    device: str = typer.Option("cpu", "--device", help="Where the world model runs."),
    allow_remote: bool = typer.Option(False, "--allow-remote", help="Allow a non-loopback bind."),
    compute_timeout_s: float = typer.Option(1.0, "--compute-timeout-s"),
) -> None:
    """Serve world-model rankings to authenticated robots (edge side of the edge-cloud split)."""
    from jepa_shield.edge import RankingServer, ServerConfig, ServerKeys
    from jepa_shield.embodiment import load_embodiment
    from jepa_shield.eval.deploy import build_scorer

    scorer, info, _, _ = build_scorer(model, device)
    cfg = ServerConfig(compute_timeout_s=compute_timeout_s, allow_remote_bind=allow_remote)
    embs = [load_embodiment(e) for e in embodiment]
    server = RankingServer(scorer, embs, ServerKeys.from_dir(keys), bind, cfg)
    typer.echo(f"serving {info.name} ({info.params / 1e6:.2f} M params) on {bind}; Ctrl-C stops")
    server.serve_forever()


@app.command()
def keys(
    out: str = typer.Option(..., "--out", help="Key directory (created if needed)."),
    client: list[str] = typer.Option(["robot"], "--client", help="Robot key pairs to add."),
) -> None:
    """Generate CURVE keys: the server pair (once) and one authorized pair per robot."""
    from jepa_shield.edge import generate

    for path in generate(out, tuple(client)):
        typer.echo(str(path))


@bench_app.command("deploy")
def bench_deploy(
    model: str = typer.Option("preset:cpu-small", "--model", help="Run, preset:NAME, stand-in."),
    embodiment: str = typer.Option("sawyer", "--embodiment"),
    k: int = typer.Option(16, "--k"),
    horizon_s: float = typer.Option(2.0, "--horizon-s"),
    decisions: int = typer.Option(50, "--decisions"),
    delta_max_ms: float = typer.Option(300.0, "--delta-max-ms"),
    device: str = typer.Option("cpu", "--device", help="On-robot column's device."),
    edge_device: str = typer.Option("cpu", "--edge-device", help="Edge server's device."),
    threads: int = typer.Option(1, "--threads"),
    skip_edge: bool = typer.Option(False, "--skip-edge"),
    out: str | None = typer.Option(None, "--out", help="Write the numbers as JSON here."),
) -> None:
    """Deployment table: on-robot vs edge-assisted latency, throughput, memory, timeouts."""
    from pathlib import Path

    from rich.console import Console

    from jepa_shield.eval.deploy import DeployConfig, run_deploy, write_report

    cfg = DeployConfig(
        model=model, embodiment=embodiment, k=k, horizon_s=horizon_s, decisions=decisions,
        delta_max_s=delta_max_ms / 1e3, device=device, edge_device=edge_device, threads=threads,
        skip_edge=skip_edge,
    )  # fmt: skip
    report = run_deploy(cfg)
    Console(width=140).print(report.table())
    if out:
        write_report(report, Path(out))


def main() -> None:
    app()


if __name__ == "__main__":
    main()
