"""`jepa-shield ...`: one command per stage of the pipeline.

Commands import their stage lazily so that `jepa-shield --help` stays fast and a missing optional
extra only breaks the command that needs it.
"""

from __future__ import annotations

import logging

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)
eval_app = typer.Typer(no_args_is_help=True, help="Evaluation protocol levels 2-4 and power.")
bench_app = typer.Typer(no_args_is_help=True, help="Deployment and speed measurements.")
app.add_typer(eval_app, name="eval")
app.add_typer(bench_app, name="bench")


@app.callback()
def _root(verbose: bool = typer.Option(False, "--verbose", "-v", help="Debug logging.")) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )


@app.command()
def embodiments() -> None:
    """List the built-in embodiments and their live action channels."""
    from jepa_shield.embodiment import builtin_names, load_embodiment

    for name in builtin_names():
        emb = load_embodiment(name)
        typer.echo(f"{name:20s} {emb.kind:18s} dt={emb.dt:.4f}s  {', '.join(emb.live_channels)}")


@app.command()
def train(
    config: str = typer.Option("configs/cpu-small.yaml", help="Run configuration (YAML or preset)."),
    data: str = typer.Option(..., help="Collected dataset directory (LeRobot v3.0 layout)."),
    out: str = typer.Option(..., help="Run directory (resumed if it holds a checkpoint)."),
    encoder: str | None = typer.Option(None, help="Encoder weights: jepa-vit .pt or HF dir."),
    ablation: list[str] = typer.Option(
        [], help="no_action_cond | no_emb_cond | single_frame | no_cal_loss | no_failure_data"
    ),
    epochs: int | None = typer.Option(None, help="Override train.epochs."),
    device: str | None = typer.Option(None, help="Override the device (cpu, cuda)."),
    resume: bool = typer.Option(True, help="Resume from OUT/ckpt_last.pt if present."),
) -> None:
    """Train the action-conditioned JEPA world model (also under torchrun for DDP)."""
    from jepa_shield.train.trainer import run_config_with, train_from_dir

    cfg = run_config_with(config, encoder, ablation, epochs, device)
    summary = train_from_dir(cfg, data, out, resume=resume)
    typer.echo(f"trained {summary['step']} steps -> {out}/model.pt; val {summary.get('val', {})}")


@app.command("pretrain-encoder")
def pretrain_encoder(
    data: str = typer.Option(..., help="Collected dataset directory."),
    out: str = typer.Option(..., help="Output directory for encoder.pt."),
    config: str = typer.Option("configs/cpu-small.yaml", help="Run configuration (YAML or preset)."),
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
    workers: int = typer.Option(1, help="Worker processes (1: in this process)."),
    resume: bool = typer.Option(False, help="Continue a dataset: skip committed episodes."),
    candidate_every: int = typer.Option(20, help="Control steps between candidate sets (0: none)."),
    k: int = typer.Option(16, help="Candidates per set."),
    horizon_s: float = typer.Option(2.0, help="Candidate horizon, seconds."),
    candidates: str = typer.Option("noise", help="Candidate source: noise | rollouts."),
    max_steps: int | None = typer.Option(None, help="Cap on control steps per episode."),
    seed: int = typer.Option(0, help="Suite seed."),
    backend: str = typer.Option("process", help="process | ray."),
) -> None:
    """Collect base-policy trajectories with candidate sets and their realised outcomes."""
    from jepa_shield.data.collect import CandidateConfig, CollectConfig
    from jepa_shield.data.collect import collect as run_collect

    cfg = CollectConfig(suite=suite, episodes=episodes, seed=seed, candidate_every=candidate_every,
                        k=k, horizon_s=horizon_s, max_steps=max_steps,
                        candidates=CandidateConfig(mode=candidates))  # type: ignore[arg-type]
    r = run_collect(cfg, out, workers=workers, backend=backend, resume=resume, progress=True)  # type: ignore[arg-type]
    rel = r.decision_relevance
    typer.echo(f"{r.total_episodes} episodes in {out} ({len(r.committed_now)} new, {r.seconds:.1f} s, "
               f"{r.policy_steps / max(r.seconds, 1e-9):.0f} policy steps/s); success {r.success_rate:.0%}, "
               f"collided {r.collision_rate:.0%}")
    typer.echo(f"decision relevance: {rel.get('fraction_mixed', float('nan')):.1%} of {rel.get('n_sets', 0)} "
               f"candidate sets mixed (collision or stuck), {rel.get('fraction_mixed_collision', float('nan')):.1%} "
               "mixed on collision alone")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
