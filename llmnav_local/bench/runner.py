"""Run benchmark trials, stream one JSON line per finished trial, resume a killed run.

    run_bench(out, scenes=["kitchen"], methods=["conventional"], trials=600, workers=2)

Layout of `out`: `trials/trials_<scene>.json` (the seeded trials, written once) and
`records.jsonl` (one record per finished trial, flushed per line). Rerunning the same command
skips every trial whose key is already in `records.jsonl`; a half-written last line (a kill
mid-write) is cut off first. Trials are deterministic (the world is restored to a snapshot before
each one), so a resumed run ends with the same records as an uninterrupted one, timings aside.

Methods (`run_trial.py`): `conventional` drives the ground-truth goal with `Navigator.go` (no language, su None);
`agent` gives the instruction to the LLM loop (`agent.loop.Agent`) with a fresh `Session` on the
trial's start pose, and checks from the goals it planned whether it understood (SU).

With `workers > 1`, that many "spawn" processes take the trials from one shared queue
(`workers.JobQueue`): each start pose's trials are one worker's (its caches stay warm), in job order,
and a worker whose own are done takes the last of the longest list left, so no worker idles while
a trial is left; each builds its own Navigator per scene and loads each model once, and sends records back to this
process, which alone writes the file (in the order they finish). `backend="ray"` runs the same
trials on Ray actors instead (`ray_backend.py`), one machine or a cluster; records come back the same way,
and a worker lost with its node has its trial redone on another (`ray_pool.py`).

`bench.json` (`records.write_manifest`) holds the last command's job order and unreachable shares,
so `report.rebuild_report` makes the same report from the records alone, without a simulator.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

from llmnav_local.errors import UserError
from llmnav_local.fileio import FolderLock, disk_error
from llmnav_local.robotics.grid import DEFAULT_INFLATION_M, build_occupancy
from llmnav_local.robotics.planners import DEFAULT_PLANNER, check_planner
from llmnav_local.robotics.scene import load_scene, scene_files
from llmnav_local.sim.drive_settings import DriveSettings
from llmnav_local.bench.instructions import Family, TaskBuilder, load_families
from llmnav_local.bench.records import (RECORDS_FILE, RecordsFile, read_manifest, read_records, slim_record,
                                        write_manifest)
from llmnav_local.bench.run_trial import Job, ModelFactory, record_key
from llmnav_local.bench.reference import ReferencePlanner
from llmnav_local.bench.trialset import MAX_POINT_TRIALS, N_TARGETS, load_or_generate, targets_for
from llmnav_local.bench.workers import WorkerKilled, run_in_process, run_parallel
from llmnav_local.sim.profile import bench_profile

METHODS = ("conventional", "agent")
BACKENDS = ("processes", "ray")
AGENT_ROUND = 10  # agent tasks per scene and family in one round of the job order

@dataclass
class BenchRun:
    out: Path
    records_path: Path
    records: list[dict]  # of this run's jobs, in job order
    new: int  # trials run now
    resumed: int  # trials found in the file already
    wall_s: float
    unreachable_share: dict = field(default_factory=dict)  # scene -> share of point targets
    planned: int = 0  # trials the command asks for
    # where the time went (sim.profile.bench_profile: wall, physics floor, sections); None with Ray
    # or when no trial ran now
    profile: dict | None = None
    # what Ray workers lost with their nodes cost (ray_backend.Recovery.as_dict); None when none was
    recovery: dict | None = None

    @property
    def complete(self) -> bool:
        return len(self.records) >= self.planned


# --- what to run ------------------------------------------------------------------------------

def resolve_scenes(spec: str | list[str]) -> list[str]:
    """`all`, a comma list, or a list of names -> scene names; unknown names raise UserError."""
    names = spec.split(",") if isinstance(spec, str) else list(spec)
    names = list(dict.fromkeys(n.strip() for n in names if n.strip()))  # a name given twice runs once
    known = scene_files()
    if names == ["all"]:
        return list(known)
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise UserError(f"unknown scene {', '.join(bad) or '(none)'}; available: all, {', '.join(known)}")
    return names


def resolve_families(spec: str | list[str] | None) -> list[Family]:
    fams = load_families()
    if spec is None or spec == "all" or spec == ["all"]:
        return list(fams.values())
    names = spec.split(",") if isinstance(spec, str) else list(spec)
    names = list(dict.fromkeys(n.strip() for n in names if n.strip()))
    bad = [n for n in names if n not in fams]
    if bad or not names:
        raise UserError(f"unknown instruction family {', '.join(bad) or '(none)'}; available: {', '.join(fams)}")
    return [fams[n] for n in names]


def _point_family(fams: dict[str, Family]) -> Family:
    if "coordinates" in fams:
        return fams["coordinates"]
    for f in fams.values():
        if f.kind == "coordinates":
            return f
    raise UserError("no instruction family of kind 'coordinates' (bench/instructions/coordinates.toml)")


def plan_jobs(out: Path, scenes: list[str], methods: list[str], models: list[str], trials: int,
              agent_trials: int, families: list[Family], seed: int) -> tuple[list[Job], dict]:
    """Every (method, model, task) to run, method-, model- then scene-major; and unreachable shares."""
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise UserError(f"unknown method {', '.join(bad) or '(none)'}; available: {', '.join(METHODS)}")
    if "agent" in methods and not models:
        raise UserError("the agent method needs at least one --model")
    point_family = _point_family(load_families())
    per_scene: dict[str, dict] = {}
    shares = {}
    for name in scenes:
        scene = load_scene(name)
        grid = build_occupancy(scene)
        ref = ReferencePlanner(scene, radius_m=DEFAULT_INFLATION_M)
        n_targets = targets_for(trials) if "conventional" in methods else N_TARGETS
        st = load_or_generate(scene, seed, out / "trials", n_targets=n_targets, grid=grid, ref=ref)
        shares[name] = st.unreachable_share
        builder = TaskBuilder(scene, st, grid, ref)
        tasks = {}
        if "conventional" in methods:
            tasks["conventional"] = builder.build(point_family, trials)
        if "agent" in methods:
            tasks["agent"] = [builder.build(f, agent_trials) for f in families]
        per_scene[name] = tasks
    jobs = []
    for method in methods:
        for model in (models if method == "agent" else [None]):
            if method == "agent":
                # in rounds of AGENT_ROUND tasks per scene and family, so a run stopped early
                # (--time-limit, Ctrl-C) has every cell about equally far; scene-major inside a
                # round keeps the KV cache of a scene's system prompt warm
                longest = max((len(f) for name in scenes for f in per_scene[name][method]), default=0)
                order = [task for r in range(0, longest, AGENT_ROUND) for name in scenes
                         for fam in per_scene[name][method] for task in fam[r:r + AGENT_ROUND]]
            else:
                order = [task for name in scenes for task in per_scene[name][method]]
            for task in order:
                if math.isnan(task.goal_xy[0]):
                    continue  # no approach point from this start: nothing to judge against
                jobs.append(Job(record_key(method, model, task.id), method, model, task))
    return jobs, shares


# --- the driver -------------------------------------------------------------------------------

def agent_configs_for(models: list[str], override=None) -> dict:
    """AgentConfig per model from its models.toml entry (or `override` for every model)."""
    from llmnav_local.agent.config import agent_config
    from llmnav_local.llm.config import resolve_model

    out = {}
    for name in models:
        if override is not None:
            out[name] = override
            continue
        out[name] = agent_config(resolve_model(name))
    return out


def run_bench(out: str | Path, *args, **kwargs) -> BenchRun:
    """Run (or resume) a benchmark into `out`; see the module docstring. Arguments as `_run_bench`.

    One process writes an `out` at a time: a second gets a UserError naming the first (pid, start)
    and changes nothing there (fileio.FolderLock). A full or read-only disk is a DiskError that
    says how many records are complete; the records file never ends in a torn line.
    """
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise disk_error(exc, out) or exc
    with FolderLock(out, what="bench", advice="wait for it or choose another --out"):
        return _run_bench(out, *args, **kwargs)


def _run_bench(out: str | Path, scenes="all", methods=("conventional",), models=(), trials: int = 600,
              agent_trials: int = 60, families=None, seed: int = 0, workers: int = 1,
              model_factory: ModelFactory | None = None, agent_config=None, progress: bool = True,
              time_limit_s: float | None = None, planner: str = DEFAULT_PLANNER, backend: str = "processes",
              address: str | None = None, settings: DriveSettings | None = None,
              record: bool = False) -> BenchRun:
    """The work of `run_bench`, with `out` locked.

    `model_factory(name)` replaces loading from models.toml (tests inject a queued fake); it must
    be picklable (a module-level function or class) when `workers > 1`. `agent_config` replaces
    every model's AgentConfig from its models.toml entry. `time_limit_s`: start no trial after
    that many seconds (trials under way finish); the run is then partial (`BenchRun.complete`
    is False) and the same call later resumes it. `planner`: "robust" (default) or "paper" (the
    paper's pipeline, to reproduce its Table 1); every record says which ran, and one `out` holds
    one planner's records (a record without the field was written before planners existed: paper).
    `backend`: "processes" (default; `workers` spawned processes, or this one for 1) or "ray" (`workers`
    Ray actors on a local Ray this call starts, or on the cluster at `address`, e.g. "auto"; a worker
    lost with its node has its trial redone on another, `BenchRun.recovery` says what it cost).
    `settings`: the drives' and the planner's settings (sim.drive_settings; None: the defaults),
    all of them in bench.json, those not the defaults in every record; one `out` holds one
    setting's records.
    `record`: a ROS 2 bag of each trial run now into `out/bags/` (run_trial.bag_name; with Ray on a
    cluster, on the machine that ran it). Needs the `ros` extra.
    """
    planner = check_planner(planner)
    settings = settings or DriveSettings()
    _check_backend(backend, address)
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    record_dir = _record_dir(out) if record else None
    _check_counts(workers, trials, agent_trials, time_limit_s)
    deadline = None if time_limit_s is None else time.time() + time_limit_s
    scene_names = resolve_scenes(scenes)
    methods, models = _methods_and_models(methods, models)
    fams = resolve_families(families)
    configs = _agent_configs(methods, models, agent_config, model_factory)
    jobs, shares = plan_jobs(out, scene_names, methods, models, trials, agent_trials, fams, seed)
    path = out / RECORDS_FILE
    done = _done_records(path, jobs, planner, settings)
    todo = [j for j in jobs if j.key not in done]
    manifest = partial(write_manifest, out, [j.key for j in jobs], shares, planner, settings.as_dict())
    profiles: list[dict] = []
    # the profile of the last run that ran trials stays in bench.json until this one has run some
    with RecordsFile(path, jobs, done, progress, first=lambda: manifest(_last_profile(out))) as records_file:
        n_workers, recovery = _run_todo(todo, backend, workers, address, model_factory, configs, records_file.write,
                                        deadline, planner, settings, record_dir, profiles,
                                        kept=lambda: records_file.kept(fix=""))
    records = [done[j.key] for j in jobs if j.key in done]
    new = len(records) - (len(jobs) - len(todo))
    wall = time.perf_counter() - t0
    prof = bench_profile(profiles, wall, n_workers, new) if profiles and new else None
    lost = recovery.as_dict() if recovery is not None and recovery.redone else None
    if prof is not None or lost is not None:
        records_file.on_disk(lambda: manifest(prof or _last_profile(out), lost))
    return BenchRun(out, path, records, new, len(jobs) - len(todo), wall, shares,
                    planned=len(jobs), profile=prof, recovery=lost)


def _check_backend(backend: str, address: str | None) -> None:
    """A backend we have, an address only with Ray, and Ray installed and the address answering."""
    if backend not in BACKENDS:
        raise UserError(f"unknown backend {backend!r}; available: {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise UserError("--address needs --backend ray")
    if backend == "ray":
        from llmnav_local.bench.ray_backend import check_address, require_ray

        require_ray()  # not installed: say how to install it, before any work
        check_address(address)


def _record_dir(out: Path) -> Path:
    """`out/bags/`, made now, for `--record`; without the `ros` extra a UserError before any work."""
    from llmnav_local.viz.bag import INSTALL_HINT, bag_support

    if not bag_support():
        raise UserError(f"--record writes ROS 2 bags, which needs {INSTALL_HINT}")
    record_dir = out / "bags"
    try:
        record_dir.mkdir(exist_ok=True)
    except OSError as exc:
        raise disk_error(exc, record_dir) or exc
    return record_dir


def _check_counts(workers: int, trials: int, agent_trials: int, time_limit_s: float | None) -> None:
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    if trials < 0 or agent_trials < 0:
        raise UserError("--trials and --agent-trials must be >= 0")
    if trials > MAX_POINT_TRIALS:
        raise UserError(f"--trials {trials}: at most {MAX_POINT_TRIALS:,} point trials a scene")
    if time_limit_s is not None and time_limit_s <= 0:
        raise UserError(f"--time-limit must be > 0 minutes, got {time_limit_s / 60:g}")


def _names(spec) -> list[str]:
    """A comma list or a list of names -> the names, stripped, each once, in order."""
    items = spec.split(",") if isinstance(spec, str) else spec
    return list(dict.fromkeys(m.strip() for m in items if m.strip()))


def _methods_and_models(methods, models) -> tuple[list[str], list[str]]:
    """The known methods asked for, and the models (none unless the agent method runs)."""
    methods = _names(methods)
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise UserError(f"unknown method {', '.join(bad) or '(none)'}; available: {', '.join(METHODS)}")
    return methods, (_names(models) if "agent" in methods else [])


def _agent_configs(methods: list[str], models: list[str], agent_config, model_factory) -> dict:
    """Each model's AgentConfig; an unknown model, or (loading from models.toml) a missing model
    file, fails here, before any work."""
    if "agent" not in methods:
        return {}
    configs = agent_configs_for(models, agent_config)  # unknown model -> ModelError here
    if model_factory is None:
        from llmnav_local.llm.config import resolve_model

        for name in models:
            resolve_model(name).require_path()
    return configs


def _done_records(path: Path, jobs: list[Job], planner: str, settings: DriveSettings) -> dict[str, dict]:
    """The records already in `path` (slim), checked to be this command's: the same trials, the
    same planner, the same settings; else a UserError that asks for a new --out."""
    done = {k: slim_record(r) for k, r in read_records(path).items()}
    for job in jobs:
        rec = done.get(job.key)
        if rec is not None and rec.get("instruction") != job.task.instruction:
            raise UserError(f"{path} holds a different trial under {job.key} (instructions changed?); "
                            "use a new --out folder")
    other = {r.get("planner", "paper") for r in done.values()} - {planner}
    if other:
        raise UserError(f"{path} holds records of the {', '.join(sorted(other))} planner; "
                        f"use a new --out folder for --planner {planner}")
    over = settings.overrides()
    if any(r.get("settings", {}) != over for r in done.values()):
        raise UserError(f"{path} holds records of other --set settings than {over or 'the defaults'}; "
                        "use a new --out folder")
    return done


def _run_todo(todo: list[Job], backend: str, workers: int, address: str | None, model_factory, configs: dict,
              write, deadline: float | None, planner: str, settings: DriveSettings, record_dir: Path | None,
              profiles: list, kept) -> tuple[int, object]:
    """Run `todo` on the backend, `write(record)` each; (the workers that had a profile, what lost
    Ray workers cost or None). A worker killed from outside, or every Ray worker gone, is a
    UserError that ends with `kept()`: what the records file holds and how to resume."""
    if backend == "ray" and todo:
        from llmnav_local.bench.ray_backend import run_ray
        from llmnav_local.bench.ray_pool import WorkersLost

        try:
            recovery = run_ray(todo, workers, model_factory, configs, write, deadline, planner, address, settings,
                               record_dir)
        except WorkersLost as exc:
            raise UserError(f"{exc}; {kept()}") from None
        return 1, recovery
    if workers == 1 or len(todo) <= 1:
        run_in_process(todo, model_factory, configs, write, deadline, planner, settings, record_dir, profiles)
        return 1, None
    try:
        run_parallel(todo, workers, model_factory, configs, write, deadline, planner, settings, record_dir, profiles)
    except WorkerKilled as exc:
        raise UserError(f"{exc}; {kept()}") from None
    return min(workers, len(todo)), None


def _last_profile(out: Path) -> dict | None:
    """The profile in `out`'s bench.json, if there is a readable one."""
    try:
        return (read_manifest(out) or {}).get("profile")
    except UserError:
        return None
