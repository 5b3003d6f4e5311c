"""The one place where our errors meet the user: `error: message`, exit 1, never a traceback."""
from __future__ import annotations

import functools
import os
import sys

import click
import typer

from llmnav_local.errors import LlmnavError
from llmnav_local.fileio import disk_error

DEBUG_ENV = "LLMNAV_DEBUG"  # set to 1 to see the traceback of an unexpected error
# how a command ends on purpose (an exit code, a usage error): never caught as unexpected
PASS_THROUGH = (typer.Exit, typer.Abort, click.exceptions.Exit, click.exceptions.Abort, click.ClickException)


def friendly(fn=None, *, interrupted: str = "interrupted"):
    """Turn our own errors into `error: message` and exit code 1; Ctrl-C into `interrupted` and 130.

    Anything else is a bug of ours; it still reaches the user as one `error:` line and exit 1
    (with --verbose or LLMNAV_DEBUG=1 the traceback is shown instead).
    """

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
            except (*PASS_THROUGH, BrokenPipeError):  # `llmnav-local scenes | head`: main() ends quietly
                raise
            except Exception as exc:  # noqa: BLE001 - the last resort: no traceback for the user
                unexpected(exc)

        return wrapper

    return wrap(fn) if fn is not None else wrap


def unexpected(exc: BaseException) -> None:
    """One `error:` line for an exception we did not expect, then exit 1 (or re-raise when debugging).

    A full disk, a read-only folder, no permission (fileio.FS_ERRNOS) are not our bug: the line names
    the path and the cause, and nothing is said about a bug."""
    fs = disk_error(exc, _where(exc))
    if fs is not None:
        typer.secho(f"error: {fs}", fg=typer.colors.RED, err=True)
        raise typer.Exit(1) from None
    if debugging() or "--verbose" in sys.argv[1:]:
        raise exc
    text = str(exc).splitlines()[0] if str(exc).strip() else ""
    how = f"{DEBUG_ENV}=1" + (" or --verbose" if sys.argv[1:2] in (["run"], ["chat"]) else "")
    typer.secho(f"error: unexpected {type(exc).__name__}{': ' + text if text else ''} "
                f"(a bug in llmnav-local; rerun with {how} to see the traceback)", fg=typer.colors.RED, err=True)
    raise typer.Exit(1) from None


def debugging() -> bool:
    """LLMNAV_DEBUG=1 (checked by cli.env: 0, 1 or unset)."""
    return os.environ.get(DEBUG_ENV, "").strip() not in ("", "0")


def _where(exc: BaseException):
    """The path an OSError names, else the output folders this command checked (cli.outputs)."""
    if getattr(exc, "filename", None):
        return None
    from llmnav_local.cli.outputs import CHECKED

    return CHECKED[0] if CHECKED else None

# a long command stopped by Ctrl-C or SIGTERM: what was kept and how to go on
INTERRUPTED = "\ninterrupted; rerun the same command to resume (the records are kept in --out)"
