"""The `llmnav-local` command line: thin typer commands over the other packages."""
from llmnav_local.cli.app import app, main

__all__ = ["app", "main"]
