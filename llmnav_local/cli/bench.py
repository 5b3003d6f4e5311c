"""The `llmnav-local bench` command: run (or resume) the benchmark, then write the report."""
from __future__ import annotations

import math
import os
import signal
from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli.errors import friendly
from llmnav_local.cli.outputs import check_out_dir
from llmnav_local.errors import LlmnavError
from llmnav_local.llm.config import EMBEDDED_MODEL

QUICK_TRIALS = 12  # point trials per scene with --quick
QUICK_AGENT_TRIALS = 2  # agent trials per scene per family with --quick


def bench(
    scene: Annotated[str, typer.Option("--scene", "-s", help="`all` or a comma list of scene names.")] = "all",
    method: Annotated[str, typer.Option(help="Comma list of methods: conventional, agent.")] = "conventional,agent",
    model: Annotated[str, typer.Option("--model", "-m", help="Comma list of models.toml names (or .gguf paths) for the agent.")] = EMBEDDED_MODEL,
    trials: Annotated[int, typer.Option(help="Point-target trials per scene (the first N of 600, round-robin over the 10 starts).")] = 600,
    agent_trials: Annotated[int, typer.Option(help="Agent trials per scene per instruction family.")] = 60,
    families: Annotated[Optional[str], typer.Option(help="Comma list of instruction families for the agent (default: all).")] = None,
    workers: Annotated[int, typer.Option(help="Worker processes.")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the trials and instructions.")] = 0,
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder; rerunning the same command there resumes.")] = Path("runs/bench"),
    quick: Annotated[bool, typer.Option(help=f"A smoke look: {QUICK_TRIALS} point trials per scene, {QUICK_AGENT_TRIALS} per family for the agent.")] = False,
    progress: Annotated[bool, typer.Option(help="Show a progress line on stderr.")] = True,
    planner: Annotated[str, typer.Option(help="robust (default): cost-aware A*, progress checks, replanning, recoveries; "
                                              "paper: the paper's pipeline unchanged, to reproduce its Table 1. Records say which ran.")] = "robust",
    time_limit: Annotated[Optional[float], typer.Option(help="Minutes: start no trial after this, report what is done; the same command resumes. Agent trials run in rounds of 10 per scene and family, so every cell is about equally far.")] = None,
) -> None:
    """Benchmark the conventional method and the LLM agent on seeded trials (the paper's Tables 1 and 2)."""
    from llmnav_local.bench.report import write_report
    from llmnav_local.bench.runner import run_bench

    if quick:
        trials, agent_trials = min(trials, QUICK_TRIALS), min(agent_trials, QUICK_AGENT_TRIALS)
    if time_limit is not None and not (math.isfinite(time_limit) and time_limit > 0):
        raise LlmnavError(f"--time-limit must be a number of minutes > 0, got {time_limit:g}")
    if not 0 <= seed <= 2**32 - 1:
        raise LlmnavError(f"--seed must be a whole number in [0, {2**32 - 1}], got {seed}")
    max_workers = max(1, os.cpu_count() or 1)
    if not 1 <= workers <= max_workers:
        raise LlmnavError(f"--workers must be in [1, {max_workers}] (the CPUs of this machine), got {workers}")
    check_out_dir(out)  # a file in the way fails now, not after the trials
    check_out_dir(out / "report", "--out report folder")
    _interrupt_on_sigterm()  # `kill` of a background run stops its workers too, like Ctrl-C
    run = run_bench(out, scenes=scene, methods=method, models=model, trials=trials, agent_trials=agent_trials,
                    families=families, seed=seed, workers=workers, progress=progress,
                    time_limit_s=None if time_limit is None else time_limit * 60, planner=planner)
    if not run.records:
        if run.planned:
            raise LlmnavError(f"the time limit ended before the first of {run.planned} trials finished; "
                              "give a longer --time-limit (the same command resumes)")
        raise LlmnavError("no trials to run (--trials and --agent-trials are 0?)")
    rep = write_report(run.records, out / "report", unreachable=run.unreachable_share)
    typer.echo(f"{len(run.records)} trials ({run.new} run now, {run.resumed} resumed) in {run.wall_s:.1f} s, "
               f"planner {planner}")
    if not run.complete:
        typer.secho(f"time limit reached: {len(run.records)} of {run.planned} trials done; the report covers those. "
                    "Rerun the same command to continue.", fg=typer.colors.YELLOW)
    typer.echo("unreachable targets: " + ", ".join(f"{sc} {100 * v:.1f}%" for sc, v in run.unreachable_share.items()))
    typer.echo(f"records   {run.records_path}")
    typer.echo(f"markdown  {rep.markdown}")
    typer.echo("csv       " + ", ".join(str(p) for p in rep.csv))
    typer.echo("png       " + ", ".join(str(p) for p in rep.png))
    typer.echo("")
    typer.echo(rep.table1)


def _interrupt_on_sigterm() -> None:
    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # started in the background by a shell
        signal.signal(signal.SIGINT, handler)


def register(app: typer.Typer) -> None:
    """Add the `bench` command to the `llmnav-local` app."""
    message = "\ninterrupted; rerun the same command to resume (the records are kept in --out)"
    app.command("bench")(friendly(bench, interrupted=message))
