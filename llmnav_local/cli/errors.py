"""The one place where our errors meet the user: `error: message`, exit 1, never a traceback."""
from __future__ import annotations

import functools

import typer

from llmnav_local.errors import LlmnavError


def friendly(fn=None, *, interrupted: str = "interrupted"):
    """Turn our own errors into `error: message` and exit code 1; Ctrl-C into `interrupted` and 130."""

    def wrap(f):
        @functools.wraps(f)
        def wrapper(*args, **kwargs):
            try:
                return f(*args, **kwargs)
            except LlmnavError as exc:
                typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
                raise typer.Exit(1) from None
            except KeyboardInterrupt:
                typer.secho(interrupted, err=True)
                raise typer.Exit(130) from None

        return wrapper

    return wrap(fn) if fn is not None else wrap
