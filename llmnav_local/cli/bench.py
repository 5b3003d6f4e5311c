"""`llmnav-local bench`: run (or resume) the benchmark, then write the report; `bench report`
rebuilds the report from the records alone (no simulation)."""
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
from llmnav_local.fileio import FolderLock, disk_error
from llmnav_local.llm.config import EMBEDDED_MODEL

QUICK_TRIALS = 12  # point trials per scene with --quick
QUICK_AGENT_TRIALS = 2  # agent trials per scene per family with --quick
MAX_CLUSTER_WORKERS = 4096  # --workers with --address: the cluster's CPUs are not this machine's
INTERRUPTED = "\ninterrupted; rerun the same command to resume (the records are kept in --out)"

bench_app = typer.Typer(invoke_without_command=True, add_completion=False)


@bench_app.callback()
@friendly(interrupted=INTERRUPTED)
def bench(
    ctx: typer.Context,
    scene: Annotated[str, typer.Option("--scene", "-s", help="`all` or a comma list of scene names.")] = "all",
    method: Annotated[str, typer.Option(help="Comma list of methods: conventional, agent.")] = "conventional,agent",
    model: Annotated[str, typer.Option("--model", "-m", help="Comma list of models.toml names (or .gguf paths) for the agent.")] = EMBEDDED_MODEL,
    trials: Annotated[int, typer.Option(help="Point-target trials per scene (the first N of 600, round-robin over the 10 starts).")] = 600,
    agent_trials: Annotated[int, typer.Option(help="Agent trials per scene per instruction family.")] = 60,
    families: Annotated[Optional[str], typer.Option(help="Comma list of instruction families for the agent (default: all).")] = None,
    workers: Annotated[int, typer.Option(help="Workers: processes (they take the trials from one shared queue), "
                                              "or Ray actors with --backend ray.")] = 1,
    backend: Annotated[str, typer.Option(help="processes: --workers processes on this machine; ray: --workers Ray "
                                              "actors, on a local Ray started for this run or the cluster at "
                                              "--address (needs pip install 'llmnav-local\\[ray]'). Same records, "
                                              "same resume.")] = "processes",
    address: Annotated[Optional[str], typer.Option(help="With --backend ray: a running Ray cluster (auto, HOST:PORT, "
                                                        "ray://HOST:PORT) instead of a local Ray.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the trials and instructions.")] = 0,
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder; rerunning the same command there resumes.")] = Path("runs/bench"),
    quick: Annotated[bool, typer.Option(help=f"A smoke look: {QUICK_TRIALS} point trials per scene, {QUICK_AGENT_TRIALS} per family for the agent.")] = False,
    progress: Annotated[bool, typer.Option(help="Show a progress line on stderr.")] = True,
    planner: Annotated[str, typer.Option(help="robust (default): cost-aware A*, progress checks, replanning, recoveries; "
                                              "paper: the paper's pipeline unchanged, to reproduce its Table 1. Records say which ran.")] = "robust",
    time_limit: Annotated[Optional[float], typer.Option(help="Minutes: start no trial after this, report what is done; the same command resumes. Agent trials run in rounds of 10 per scene and family, so every cell is about equally far.")] = None,
) -> None:
    """Benchmark the conventional method and the LLM agent on seeded trials (the paper's Tables 1 and 2).

    Without a subcommand: run (or resume) the trials into --out/records.jsonl and write the report into --out/report.

    `bench report --out DIR` rebuilds that report from the records alone (no simulation).
    """
    if ctx.invoked_subcommand is not None:
        return
    from llmnav_local.bench.report import write_report
    from llmnav_local.bench.runner import BACKENDS, run_bench

    if quick:
        trials, agent_trials = min(trials, QUICK_TRIALS), min(agent_trials, QUICK_AGENT_TRIALS)
    if time_limit is not None and not (math.isfinite(time_limit) and time_limit > 0):
        raise LlmnavError(f"--time-limit must be a number of minutes > 0, got {time_limit:g}")
    if not 0 <= seed <= 2**32 - 1:
        raise LlmnavError(f"--seed must be a whole number in [0, {2**32 - 1}], got {seed}")
    if backend not in BACKENDS:
        raise LlmnavError(f"unknown --backend {backend!r}; available: {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise LlmnavError("--address needs --backend ray")
    if address is not None and not address.strip():
        raise LlmnavError("--address must name a Ray cluster (auto, HOST:PORT, ray://HOST:PORT)")
    if address is not None:
        if not 1 <= workers <= MAX_CLUSTER_WORKERS:
            raise LlmnavError(f"--workers must be in [1, {MAX_CLUSTER_WORKERS}], got {workers}")
    else:
        max_workers = max(1, os.cpu_count() or 1)
        if not 1 <= workers <= max_workers:
            raise LlmnavError(f"--workers must be in [1, {max_workers}] (the CPUs of this machine), got {workers}")
    if backend == "ray":
        from llmnav_local.bench.ray_backend import check_address, require_ray

        require_ray()  # not installed: how to install it, before any work
        check_address(address)
    check_out_dir(out)  # a file in the way fails now, not after the trials
    with FolderLock(out, what="bench", advice="wait for it or choose another --out"):  # one writer per --out
        check_out_dir(out / "report", "--out report folder")
        _interrupt_on_sigterm()  # `kill` of a background run stops its workers too, like Ctrl-C
        run = run_bench(out, scenes=scene, methods=method, models=model, trials=trials, agent_trials=agent_trials,
                        families=families, seed=seed, workers=workers, progress=progress,
                        time_limit_s=None if time_limit is None else time_limit * 60, planner=planner,
                        backend=backend, address=address)
        if not run.records:
            if run.planned:
                raise LlmnavError(f"the time limit ended before the first of {run.planned} trials finished; "
                                  "give a longer --time-limit (the same command resumes)")
            raise LlmnavError("no trials to run (--trials and --agent-trials are 0?)")
        try:
            rep = write_report(run.records, out / "report", unreachable=run.unreachable_share)
        except OSError as exc:
            kept = (f"all {len(run.records)} trial records are complete in {run.records_path}; free some space, "
                    f"then `llmnav-local bench report --out {out}` writes the report")
            raise disk_error(exc, kept=kept) or exc
    typer.echo(f"{len(run.records)} trials ({run.new} run now, {run.resumed} resumed) in {run.wall_s:.1f} s, "
               f"planner {planner}")
    if not run.complete:
        typer.secho(f"time limit reached: {len(run.records)} of {run.planned} trials done; the report covers those. "
                    "Rerun the same command to continue.", fg=typer.colors.YELLOW)
    typer.echo("unreachable targets: " + ", ".join(f"{sc} {100 * v:.1f}%" for sc, v in run.unreachable_share.items()))
    typer.echo(f"records   {run.records_path}")
    _print_report(rep)


def _print_report(rep) -> None:
    typer.echo(f"markdown  {rep.markdown}")
    typer.echo("csv       " + ", ".join(str(p) for p in rep.csv))
    typer.echo("png       " + ", ".join(str(p) for p in rep.png))
    typer.echo("")
    typer.echo(rep.table1)


@bench_app.command("report")
@friendly
def report(
    out: Annotated[Path, typer.Option("--out", "-o", help="The bench's --out folder, or the path of its records.jsonl.")] = Path("runs/bench"),
    report_dir: Annotated[Optional[Path], typer.Option("--report", help="Folder for the report (default: report/ next to the records).")] = None,
) -> None:
    """Rebuild every table and picture from the records alone (no simulation, no model).

    The same report the run wrote: the run's bench.json, next to the records, gives its job order and its unreachable shares.
    """
    from llmnav_local.bench.report import rebuild_report, records_path

    records = records_path(out)  # none there: say so before making any folder
    target = report_dir if report_dir is not None else records.parent / "report"
    check_out_dir(target, "--report folder" if report_dir is not None else "report folder")
    res = rebuild_report(records, target)
    planners = sorted({r.get("planner", "paper") for r in res.records})
    typer.echo(f"{len(res.records)} trials from {res.records_path}, planner {', '.join(planners)}"
               + ("" if res.manifest else " (no bench.json there: every record, in the job order rebuilt from their ids)")
               + (f"; {res.left_out} records of other commands left out" if res.left_out else ""))
    _print_report(res.report)


def _interrupt_on_sigterm() -> None:
    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # started in the background by a shell
        signal.signal(signal.SIGINT, handler)


def register(app: typer.Typer) -> None:
    """Add the `bench` command group (run, and `report`) to the `llmnav-local` app."""
    app.add_typer(bench_app, name="bench")
