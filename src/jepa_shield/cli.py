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


def main() -> None:
    app()


if __name__ == "__main__":
    main()
