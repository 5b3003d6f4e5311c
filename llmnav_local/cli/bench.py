"""`llmnav-local bench`: run (or resume) the benchmark, then write the report; `bench report`
rebuilds the report from the records alone (no simulation)."""
from __future__ import annotations

import math
import os
import signal
from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli.errors import INTERRUPTED, friendly
from llmnav_local.cli.outputs import check_new_file, check_out_dir, unique_path
from llmnav_local.errors import LlmnavError, UserError
from llmnav_local.fileio import FolderLock, disk_error
from llmnav_local.llm.config import EMBEDDED_MODEL

QUICK_TRIALS = 12  # point trials per scene with --quick
QUICK_AGENT_TRIALS = 2  # agent trials per scene per family with --quick
MAX_CLUSTER_WORKERS = 4096  # --workers with --address: the cluster's CPUs are not this machine's

BenchModelOpt = Annotated[str, typer.Option("--model", "-m", help="Comma list of models.toml names (or .gguf paths) for the agent.")]
TrialsOpt = Annotated[int, typer.Option(help="Point-target trials per scene, round-robin over the 10 starts: the first N of the paper's 600, or more (the 600 first, then new targets from the same seed).")]
WorkersOpt = Annotated[int, typer.Option(help="Workers: processes (they take the trials from one shared queue), "
                                              "or Ray actors with --backend ray.")]
BackendOpt = Annotated[str, typer.Option(help="processes: --workers processes on this machine; ray: --workers Ray "
                                              "actors, on a local Ray started for this run or the cluster at "
                                              "--address (needs pip install 'llmnav-local\\[ray]'). Same records, "
                                              "same resume.")]
AddressOpt = Annotated[Optional[str], typer.Option(help="With --backend ray: a running Ray cluster (auto, HOST:PORT, "
                                                        "ray://HOST:PORT) instead of a local Ray.")]
BenchOutOpt = Annotated[Path, typer.Option("--out", "-o", help="Output folder; rerunning the same command there resumes.")]
QuickOpt = Annotated[bool, typer.Option(help=f"A smoke look: {QUICK_TRIALS} point trials per scene, {QUICK_AGENT_TRIALS} per family for the agent.")]
BenchPlannerOpt = Annotated[str, typer.Option(help="robust (default): cost-aware A*, progress checks, replanning, recoveries; "
                                              "paper: the paper's pipeline unchanged, to reproduce its Table 1. Records say which ran.")]
SetOpt = Annotated[Optional[list[str]], typer.Option("--set", metavar="NAME=VALUE", help="A setting of the drives "
                                                      "or the planner, e.g. ROBUST.turn_clearance_m=0.3 or "
                                                      "PLANNER.cost_penalty=1.5 (prefixes ROBUST, PAPER, PLANNER; "
                                                      "the names: sim/drive_settings.py, robotics/costgrid.py). "
                                                      "Repeatable; recorded in bench.json and in each record.")]
TimeLimitOpt = Annotated[Optional[float], typer.Option(help="Minutes: start no trial after this, report what is done; the same command resumes. Agent trials run in rounds of 10 per scene and family, so every cell is about equally far.")]
RecordOpt = Annotated[bool, typer.Option("--record", help="Write a ROS 2 bag (MCAP, rosbag2 folder) of each trial run now "
                                                          "into --out/bags/ (needs pip install 'llmnav-local\\[ros]').")]
BenchProfileOpt = Annotated[bool, typer.Option("--profile", help="After the run, print where the workers' time went, "
                                                            "section by section (physics, motion model, range scan, "
                                                            "controller, checks, planning, the rest). Every run "
                                                            "writes this profile into --out/bench.json and prints its "
                                                            "yardstick: wall / physics floor, where the physics floor "
                                                            "is the seconds all workers spent in the world's PyBullet "
                                                            "stepSimulation divided by the number of workers "
                                                            "(docs/results.md, Speed).")]
NoLiveOpt = Annotated[bool, typer.Option("--live", hidden=True, help="Refused: a bench is many worlds at once.")]

bench_app = typer.Typer(invoke_without_command=True, add_completion=False)


@bench_app.callback()
@friendly(interrupted=INTERRUPTED)
def bench(
    ctx: typer.Context,
    scene: Annotated[str, typer.Option("--scene", "-s", help="`all` or a comma list of scene names.")] = "all",
    method: Annotated[str, typer.Option(help="Comma list of methods: conventional, agent.")] = "conventional,agent",
    model: BenchModelOpt = EMBEDDED_MODEL,
    trials: TrialsOpt = 600,
    agent_trials: Annotated[int, typer.Option(help="Agent trials per scene per instruction family.")] = 60,
    families: Annotated[Optional[str], typer.Option(help="Comma list of instruction families for the agent (default: all).")] = None,
    workers: WorkersOpt = 1,
    backend: BackendOpt = "processes",
    address: AddressOpt = None,
    seed: Annotated[int, typer.Option(help="Seed of the trials and instructions.")] = 0,
    out: BenchOutOpt = Path("runs/bench"),
    quick: QuickOpt = False,
    progress: Annotated[bool, typer.Option(help="Show a progress line on stderr.")] = True,
    planner: BenchPlannerOpt = "robust",
    set_: SetOpt = None,
    time_limit: TimeLimitOpt = None,
    record: RecordOpt = False,
    profile: BenchProfileOpt = False,
    live: NoLiveOpt = False,
) -> None:
    """Benchmark the conventional method and the LLM agent on seeded trials (the paper's Tables 1 and 2).

    Without a subcommand: run (or resume) the trials into --out/records.jsonl and write the report into --out/report.

    `bench report --out DIR` rebuilds that report from the records alone (no simulation);
    `bench compare`, `bench diff`, `bench same-targets` and `bench drive-both` compare planners, methods
    and runs; `bench speed ...` and `bench soak ...` measure speed and memory.
    """
    if ctx.invoked_subcommand is not None:
        return
    if live:  # a live view follows one world; a bench runs many, in several workers, at once
        raise UserError("bench has no --live: it runs many worlds at once (in several workers), and a live view "
                        "follows one run. Watch one trial with `navigate --live` or `run --live`, or record "
                        "them (--record) and play a bag back with `replay --live BAG`")
    from llmnav_local.bench.runner import run_bench
    from llmnav_local.sim.drive_settings import parse_sets

    if quick:
        trials, agent_trials = min(trials, QUICK_TRIALS), min(agent_trials, QUICK_AGENT_TRIALS)
    _check_run_options(time_limit, seed, backend, address, workers)
    settings = parse_sets(set_)  # a bad NAME=VALUE fails now
    check_out_dir(out)  # a file in the way fails now, not after the trials
    with FolderLock(out, what="bench", advice="wait for it or choose another --out"):  # one writer per --out
        check_out_dir(out / "report", "--out report folder")
        _interrupt_on_sigterm()  # `kill` of a background run stops its workers too, like Ctrl-C
        run = run_bench(out, scenes=scene, methods=method, models=model, trials=trials, agent_trials=agent_trials,
                        families=families, seed=seed, workers=workers, progress=progress,
                        time_limit_s=None if time_limit is None else time_limit * 60, planner=planner,
                        backend=backend, address=address, settings=settings, record=record)
        rep = _write_report(run, out)
    _print_run(run, planner, out, record)
    _print_report(rep)
    _print_profile(run.profile, profile)


def _write_report(run, out: Path):
    """The report of a run's records (none: why); a full disk keeps the records and says how to go on."""
    from llmnav_local.bench.report import write_report

    if not run.records:
        if run.planned:
            raise LlmnavError(f"the time limit ended before the first of {run.planned} trials finished; "
                              "give a longer --time-limit (the same command resumes)")
        raise LlmnavError("no trials to run (--trials and --agent-trials are 0?)")
    try:
        rep = write_report(run.records, out / "report", unreachable=run.unreachable_share,
                           records_path=run.records_path)
    except OSError as exc:
        kept = (f"all {len(run.records)} trial records are complete in {run.records_path}; free some space, "
                f"then `llmnav-local bench report --out {out}` writes the report")
        raise disk_error(exc, kept=kept) or exc
    return rep


def _print_run(run, planner: str, out: Path, record: bool) -> None:
    """What ran, what a time limit left, where the records are."""
    typer.echo(f"{len(run.records)} trials ({run.new} run now, {run.resumed} resumed) in {run.wall_s:.1f} s, "
               f"planner {planner}")
    if not run.complete:
        typer.secho(f"time limit reached: {len(run.records)} of {run.planned} trials done; the report covers those. "
                    "Rerun the same command to continue.", fg=typer.colors.YELLOW)
    typer.echo("unreachable targets: " + ", ".join(f"{sc} {100 * v:.1f}%" for sc, v in run.unreachable_share.items()))
    typer.echo(f"records   {run.records_path}")
    if record:
        typer.echo(f"bags      {out / 'bags'} ({run.new} trials run now)")


def _check_run_options(time_limit: Optional[float], seed: int, backend: str, address: Optional[str],
                       workers: int) -> None:
    """The run's numbers and backend, before any work."""
    from llmnav_local.bench.runner import BACKENDS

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


def _print_profile(prof: dict | None, full: bool) -> None:
    """The run's yardstick (always) and, with --profile, every section."""
    if prof is None:
        if full:
            typer.echo("\nprofile: none (no trial ran now, or --backend ray)")
        return
    from llmnav_local.sim.profile import format_profile

    typer.echo("")
    if full:
        typer.echo(format_profile(prof))
    else:
        ratio = prof["wall_over_physics"]
        typer.echo(f"wall {prof['wall_s']:.1f} s, physics {prof['physics_s']:.1f} s over {prof['workers']} worker(s): "
                   f"wall / physics floor = {ratio:.2f}x" if ratio else f"wall {prof['wall_s']:.1f} s, no physics")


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


@bench_app.command("compare")
@friendly
def compare(
    records: Annotated[list[Path], typer.Argument(help="One records.jsonl (or .jsonl.gz) per planner; with two, "
                                                       "the paired SPL difference too.")],
    clustered: Annotated[bool, typer.Option("--clustered", help="Two files (paper, then robust): the SPL "
                                            "difference and the robust collisions per trial with 95 % intervals "
                                            "by trial, by start pose and by (start, target), resampling whole "
                                            "clusters (trials sharing a start are not independent).")] = False,
) -> None:
    """Tables of the conventional bench per planner and scene, from records alone (no simulation).

    SR on reachable targets (Wilson 95 %), collisions per trial, trials touching, SPL, SR on all targets, TL, NE; for robust records the share of trials with each recovery; with two files the SPL difference on the same trials (95 % paired bootstrap).
    """
    from llmnav_local.bench.compare import clustered_tables, planner_tables

    if clustered:
        if len(records) != 2:
            raise UserError(f"--clustered compares two records files (paper, then robust), got {len(records)}")
        typer.echo(clustered_tables(*records), nl=False)
        return
    typer.echo(planner_tables(records), nl=False)


@bench_app.command("diff")
@friendly
def diff(
    new: Annotated[Path, typer.Argument(help="A records.jsonl, e.g. of a run just made.")],
    reference: Annotated[Path, typer.Argument(help="The records.jsonl to hold it against; it may hold more trials.")],
    tol: Annotated[float, typer.Option(help="Allowed difference of a float field (default 0: exact).")] = 0.0,
    show: Annotated[int, typer.Option(help="Differences printed at most.")] = 20,
) -> None:
    """Are NEW's records the same as REFERENCE's, trial by trial, timings aside (wall_s, model_s, ...)?

    Prints the first differences and a count; exits 1 when any record differs or is missing.
    """
    from llmnav_local.bench.diff import diff_records

    if not (math.isfinite(tol) and tol >= 0):
        raise UserError(f"--tol must be a number >= 0, got {tol:g}")
    res = diff_records(new, reference, tol)
    for line in res.lines[:max(0, show)]:
        typer.echo(line)
    typer.echo(f"{res.compared} records compared with {reference}: {res.compared - res.changed} identical, "
               f"{res.changed} differ" + (" (timings aside)" if not res.changed else ""))
    if res.lines:
        raise typer.Exit(1)


@bench_app.command("same-targets")
@friendly(interrupted="\ninterrupted; the conventional records written so far are in --out")
def same_targets(
    records: Annotated[Path, typer.Argument(help="A records.jsonl with agent records.")],
    model: Annotated[Optional[str], typer.Option("--model", "-m", help="Only this model's agent records.")] = None,
    planner: Annotated[str, typer.Option(help="The conventional method's planner: robust or paper.")] = "robust",
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="A new JSONL file for the conventional records, one per agent record (default: runs/same_targets_<time>.jsonl).")] = None,
    progress: Annotated[bool, typer.Option(help="Show a progress line on stderr.")] = True,
) -> None:
    """The conventional method on the agent's own trials (same start, same true goal): SR of both by family."""
    from llmnav_local.bench.same_targets import same_targets as run
    from llmnav_local.robotics.planners import check_planner

    check_planner(planner)
    out = check_new_file(out, "--out") if out is not None else unique_path(check_out_dir(Path("runs")), "same_targets", ".jsonl")

    def show(k: int, n: int) -> None:
        if progress:
            typer.echo(f"\r{k}/{n}", nl=False, err=True)

    table = run(records, out, model, planner, show)
    if progress:
        typer.echo("", err=True)
    typer.echo(f"conventional records  {out}")
    typer.echo(table, nl=False)


@bench_app.command("drive-both", context_settings={"ignore_unknown_options": True})  # negative numbers
@friendly
def drive_both(
    scene: Annotated[str, typer.Argument(help="Scene name.")],
    x: Annotated[float, typer.Argument(help="Start x [m] (a trial's `start`).")],
    y: Annotated[float, typer.Argument(help="Start y [m].")],
    yaw: Annotated[float, typer.Argument(help="Start yaw [rad].")],
    gx: Annotated[float, typer.Argument(help="Goal x [m].")],
    gy: Annotated[float, typer.Argument(help="Goal y [m].")],
    zoom: Annotated[Optional[tuple[float, float, float, float]], typer.Option(
        help="Crop the picture to XMIN YMIN XMAX YMAX [m].")] = None,
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="A new PNG file (default: runs/drive_both_<scene>_<time>.png).")] = None,
) -> None:
    """Drive one trial with both planners (paper, robust); one picture with both trajectories.

    e.g. `bench drive-both kitchen -3.375 -2.625 -3.109 -2.18 0.11 --out kitchen.png`
    """
    import json

    from llmnav_local.robotics.goals import Target, check_in_room
    from llmnav_local.robotics.planners import cost_grid_of
    from llmnav_local.robotics.scene import load_scene
    from llmnav_local.sim.navigate import Navigator
    from llmnav_local.viz.plot import plot_compare

    if not all(math.isfinite(v) for v in (x, y, yaw, gx, gy, *(zoom or ()))):
        raise LlmnavError("the start, goal and --zoom must be finite numbers")
    sc = load_scene(scene)
    check_in_room(sc, x, y, what="start")
    check_in_room(sc, gx, gy, what="goal")
    out = check_new_file(out, "--out") if out is not None else unique_path(check_out_dir(Path("runs")), f"drive_both_{sc.name}", ".png")
    results = {}
    for planner in ("paper", "robust"):
        with Navigator(sc, planner=planner) as nav:
            res = nav.go(Target(xy=(gx, gy)), start=(x, y, yaw))
            results[planner] = res
            grid = nav.grid
            summary = res.summary()
            typer.echo(f"{planner} " + json.dumps({k: summary[k] for k in ("success", "final_dist_m", "trajectory_m",
                                                                          "collisions", "drive", "replans")})
                       + f" {[e['kind'] for e in summary['recoveries']]}")
    title = (f"{sc.title}: start ({x:.2f}, {y:.2f}, {yaw:.2f} rad) to ({gx:.2f}, {gy:.2f}); "
             "orange: the robust planner's inflation cost")
    typer.echo(plot_compare(out, sc, grid, results, title, zoom, cost_grid_of(grid).cost))


def _interrupt_on_sigterm() -> None:
    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # started in the background by a shell
        signal.signal(signal.SIGINT, handler)


def register(app: typer.Typer) -> None:
    """Add the `bench` command group (run, `report`, `compare`, `diff`, `same-targets`, `drive-both`,
    the goal decision's `decide`, `calibrate`, `rescore`, `decide-summary` from cli.decide, and the
    `speed` and `soak` groups) to the app."""
    from llmnav_local.cli import decide
    from llmnav_local.cli.soak import soak_app
    from llmnav_local.cli.speed import speed_app

    decide.register(bench_app)
    bench_app.add_typer(speed_app, name="speed")
    bench_app.add_typer(soak_app, name="soak")
    app.add_typer(bench_app, name="bench")
