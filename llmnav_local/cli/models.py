"""`llmnav-local models`: the models.toml entries and whether their files are present."""
from __future__ import annotations

import typer

from llmnav_local.cli.errors import friendly

models_app = typer.Typer(help="Models: list the models.toml entries (no subcommand).", invoke_without_command=True,
                         add_completion=False)


@models_app.callback()
@friendly
def models(ctx: typer.Context) -> None:
    """List the models of models.toml and whether their GGUF file is present."""
    if ctx.invoked_subcommand is None:
        list_models()


def list_models() -> None:
    """List the models of models.toml and whether their GGUF file is present."""
    from llmnav_local.llm.config import config_files, load_models

    _, entries = load_models()
    typer.echo(f"{'name':<16} {'present':<8} {'n_ctx':>6} {'reasoning':<9} file")
    for name, spec in entries.items():
        path = spec.path()
        present = path is not None and path.exists()
        mark = typer.style("yes", fg=typer.colors.GREEN) if present else typer.style("no", fg=typer.colors.YELLOW)
        where = str(path) if path else f"(package {spec.package} not installed)"
        typer.echo(f"{name:<16} {mark:<{8 + len(mark) - 3}} {spec.n_ctx:>6} {spec.reasoning:<9} {where}")
        if spec.description:
            typer.echo(f"{'':<16} {spec.description}")
    typer.echo("config files: " + ", ".join(str(f) for f in config_files()))


def register(app: typer.Typer) -> None:
    """Add the `models` command group to the `llmnav-local` app."""
    app.add_typer(models_app, name="models")
