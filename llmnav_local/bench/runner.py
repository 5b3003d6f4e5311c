"""Run benchmark trials, stream one JSON line per finished trial, resume a killed run.

    run_bench(out, scenes=["kitchen"], methods=["conventional"], trials=600, workers=2)

Layout of `out`: `trials/trials_<scene>.json` (the seeded trials, written once) and
`records.jsonl` (one record per finished trial, flushed per line). Rerunning the same command
skips every trial whose key is already in `records.jsonl`; a half-written last line (a kill
mid-write) is cut off first. Trials are deterministic (the world is restored to a snapshot before
each one), so a resumed run ends with the same records as an uninterrupted one, timings aside.

Methods: `conventional` drives the ground-truth goal with `Navigator.go` (no language, su None);
`agent` gives the instruction to the LLM loop (`agent.Agent`) with a fresh `tools.Session` on the
trial's start pose, and checks from the goals it planned whether it understood (SU).

With `workers > 1`, trials are dealt round-robin to that many "spawn" processes; each builds its
own Navigator per scene and loads each model once, and sends records back to this process, which
alone writes the file.
"""
from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import queue as queue_mod
import sys
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

from llmnav_local.errors import UserError
from llmnav_local.robotics.grid import DEFAULT_INFLATION_M, build_occupancy
from llmnav_local.robotics.scene import load_scene, scene_files
from llmnav_local.bench.instructions import Family, Task, TaskBuilder, load_families
from llmnav_local.bench.metrics import success as is_success
from llmnav_local.bench.reference import ReferencePlanner
from llmnav_local.bench.trials import load_or_generate

METHODS = ("conventional", "agent")
AGENT_ROUND = 10  # agent tasks per scene and family in one round of the job order
SU_MARGIN_M = 0.5  # a planned point within this of the true point counts as understood [m]
TRAJECTORY_EVERY = 5  # keep every 5th trajectory point in a record (for pictures)
RECORDS_FILE = "records.jsonl"
TIMING_FIELDS = ("wall_s", "model_s")  # the only fields that differ between identical runs

ModelFactory = Callable[[str], object]  # model name -> an object with the model.Model protocol


@dataclass
class Job:
    key: str
    method: str
    model: str | None
    task: Task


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

    @property
    def complete(self) -> bool:
        return len(self.records) >= self.planned


def record_key(method: str, model: str | None, task_id: str) -> str:
    return f"{method}/{model or '-'}/{task_id}"


# --- what to run ------------------------------------------------------------------------------

def resolve_scenes(spec: str | list[str]) -> list[str]:
    """`all`, a comma list, or a list of names -> scene names; unknown names raise UserError."""
    names = spec.split(",") if isinstance(spec, str) else list(spec)
    names = [n.strip() for n in names if n.strip()]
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
    names = [n.strip() for n in names if n.strip()]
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
        st = load_or_generate(scene, seed, out / "trials", grid=grid, ref=ref)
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


# --- one trial --------------------------------------------------------------------------------

def _downsample(traj, every: int = TRAJECTORY_EVERY) -> list[list[float]]:
    pts = list(traj[::every])
    if traj and (len(traj) - 1) % every:
        pts.append(traj[-1])
    return [[round(float(x), 3), round(float(y), 3)] for x, y in pts]


def _path_length(traj) -> float:
    return sum(math.dist(a, b) for a, b in zip(traj, traj[1:]))


def understood(expected: list[dict], planned: list[dict], margin_m: float = SU_MARGIN_M) -> bool:
    """SU: the agent's last planned goals are the expected ones, in order.

    Repeated consecutive goals (a re-plan to the same goal) count once. An expected object needs
    that object's name; an expected point needs a planned point within `margin_m` of it.
    """
    seq: list[dict] = []
    for g in planned:
        if not seq or not _same_goal(seq[-1], g):
            seq.append(g)
    if len(seq) < len(expected):
        return False
    for want, got in zip(expected, seq[len(seq) - len(expected):]):
        if want["object"] is not None:
            if got.get("object") != want["object"]:
                return False
        elif got.get("object") is not None or not got.get("xy") or math.dist(got["xy"], want["xy"]) > margin_m:
            return False
    return True


def _same_goal(a: dict, b: dict) -> bool:
    if a.get("object") or b.get("object"):
        return a.get("object") == b.get("object")
    return bool(a.get("xy") and b.get("xy")) and math.dist(a["xy"], b["xy"]) < 0.01


def _record(job: Job, final, traj, min_dist, collisions, wall_s, **extra) -> dict:
    t = job.task
    final_dist = math.dist((final.x, final.y), t.goal_xy)
    min_dist = min(min_dist, final_dist)
    rec = {
        "key": job.key, "id": t.id, "trial": t.trial, "scene": t.scene, "method": job.method,
        "model": job.model, "family": t.family, "kind": t.kind, "instruction": t.instruction,
        "start": [round(v, 4) for v in t.start], "target": [round(v, 4) for v in t.goal_xy], "truth": t.goals,
        "reachable": t.reachable, "final": [round(final.x, 4), round(final.y, 4), round(final.yaw, 4)],
        "final_dist_m": round(final_dist, 4), "min_dist_m": round(min_dist, 4),
        "path_length_m": round(_path_length(traj), 4), "shortest_m": t.shortest_m,
        "success": is_success(final_dist), "su": None, "collisions": collisions,
        "steps": None, "tokens": None, "model_s": None, "wall_s": round(wall_s, 3), "stop": None,
        "goals": None, "trajectory": _downsample(traj),
    }
    rec.update(extra)
    return rec


def run_conventional(nav, job: Job) -> dict:
    """The reference workflow on the ground-truth goal(s): Navigator.go, leg by leg."""
    from llmnav_local.robotics.goals import Target

    t0 = time.perf_counter()
    task = job.task
    traj, collisions, min_dist, stops = [], 0, math.inf, []
    for k, goal in enumerate(task.goals):
        target = Target(obj=nav.scene.object(goal["object"])) if goal["object"] else Target(xy=tuple(goal["xy"]))
        res = nav.go(target, start=task.start if k == 0 else None)
        if res.drive is None:
            stops.append(f"no plan: {res.plan.reason}")
            if not traj:
                traj = [res.start[:2]]
            break
        d = res.drive
        traj += d.trajectory if not traj else d.trajectory[1:]
        collisions += d.collisions
        stops.append(d.reason)
        if len(task.goals) == 1:
            min_dist = d.min_goal_dist_m  # the drive tracked the distance to goal_xy itself
    final = nav.world.get_husky_position()
    if len(task.goals) > 1:
        min_dist = min(math.dist(p, task.goal_xy) for p in traj)
    return _record(job, final, traj, min_dist, collisions, time.perf_counter() - t0, stop=",".join(stops))


def run_agent(nav, model, config, job: Job) -> dict:
    """The LLM loop on the instruction, from the trial's start, in a fresh session."""
    from llmnav_local.agent.loop import Agent
    from llmnav_local.agent.session import Session

    t0 = time.perf_counter()
    task = job.task
    nav.world.reset_pose(*task.start)
    session = Session(nav.scene, nav.world)
    res = Agent(model, session, config).run(task.instruction)
    final = nav.world.get_husky_position()
    traj = [tuple(task.start[:2])]
    collisions = 0
    for d in session.drives:
        traj += [tuple(p) for p in d["trajectory"]]
        collisions += d["collisions"]
    traj.append((final.x, final.y))
    min_dist = min(math.dist(p, task.goal_xy) for p in traj)
    goals = [{"object": g.get("object"), "xy": [round(v, 4) for v in g["xy"]] if g.get("xy") else None}
             for g in res.goals]
    return _record(job, final, traj, min_dist, collisions, time.perf_counter() - t0,
                   su=understood(task.goals, goals), steps=len(res.steps), tokens=res.tokens,
                   model_s=round(res.model_s, 3), stop=res.stop, goals=goals, result=res.result)


# --- per-process state ------------------------------------------------------------------------

class DefaultModels:
    """Loads a models.toml model; with several workers each gets its share of the cores."""

    def __init__(self, n_threads: int = 0):
        self.n_threads = n_threads

    def __call__(self, name: str):
        from llmnav_local.llm.config import resolve_model
        from llmnav_local.llm.load import load_model

        spec = resolve_model(name)
        if self.n_threads and not spec.n_threads:
            spec = replace(spec, n_threads=self.n_threads)
        return load_model(spec)


class TrialRunner:
    """One process's Navigators (one per scene) and models (one per name), reused across trials."""

    def __init__(self, model_factory: ModelFactory | None = None, agent_configs: dict | None = None):
        self.model_factory = model_factory or DefaultModels()
        self.agent_configs = agent_configs or {}
        self.navs: dict = {}
        self.models: dict = {}

    def nav(self, scene: str):
        if scene not in self.navs:
            from llmnav_local.sim.navigate import Navigator

            self.navs[scene] = Navigator(load_scene(scene))
        return self.navs[scene]

    def run(self, job: Job) -> dict:
        nav = self.nav(job.task.scene)
        if job.method == "conventional":
            return run_conventional(nav, job)
        if job.model not in self.models:
            self.models[job.model] = self.model_factory(job.model)
        return run_agent(nav, self.models[job.model], self.agent_configs[job.model], job)

    def close(self) -> None:
        for nav in self.navs.values():
            nav.close()
        self.navs.clear()
        for m in self.models.values():
            close = getattr(m, "close", None)
            if close:
                close()
        self.models.clear()


def _worker(jobs: list[Job], results, model_factory, agent_configs, deadline: float | None = None) -> None:
    runner = TrialRunner(model_factory, agent_configs)
    try:
        for job in jobs:
            if deadline is not None and time.time() >= deadline:
                break
            results.put(("record", runner.run(job)))
        results.put(("done", None))
    except BaseException:  # noqa: BLE001 - the parent re-raises it with the traceback
        results.put(("error", traceback.format_exc()))
    finally:
        runner.close()


# --- the records file -------------------------------------------------------------------------

def read_records(path: Path) -> dict[str, dict]:
    """Records by key; a trailing partial line (a kill mid-write) is cut off the file."""
    if not path.exists():
        return {}
    data = path.read_bytes()
    out, good_end, pos = {}, 0, 0
    while pos < len(data):
        nl = data.find(b"\n", pos)
        if nl < 0:
            break  # no newline: the last write did not finish
        line = data[pos:nl]
        try:
            rec = json.loads(line) if line.strip() else None
        except ValueError:
            rec = ...
        if rec is ...:
            if data.find(b"\n", nl + 1) >= 0:
                line_no = data.count(b"\n", 0, pos) + 1
                raise UserError(f"{path}: line {line_no} is not JSON; fix or remove it")
            break  # a garbled last line
        if rec is not None:
            out[rec["key"]] = rec
        pos = good_end = nl + 1
    if good_end < len(data):
        with path.open("r+b") as f:
            f.truncate(good_end)
    return out


class Progress:
    """A one-line progress report on stderr: done/total, rate, ETA."""

    def __init__(self, total: int, resumed: int, enabled: bool = True, label: str = "bench"):
        self.total, self.resumed, self.enabled, self.label = total, resumed, enabled, label
        self.done = resumed
        self.t0 = time.perf_counter()
        self._last = 0.0

    def step(self, rec: dict | None = None) -> None:
        self.done += 1
        now = time.perf_counter()
        if self.enabled and (now - self._last > 0.5 or self.done == self.total):
            self._last = now
            new = self.done - self.resumed
            rate = new / max(now - self.t0, 1e-9)
            eta = (self.total - self.done) / rate if rate > 0 else math.inf
            what = f" last {rec['scene']}/{rec['method']}" if rec else ""
            sys.stderr.write(f"\r[{self.label}] {self.done}/{self.total} trials"
                             f"{f' ({self.resumed} resumed)' if self.resumed else ''}, {rate:.2f}/s, "
                             f"ETA {_fmt_s(eta)}{what}   ")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _fmt_s(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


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


def run_bench(out: str | Path, scenes="all", methods=("conventional",), models=(), trials: int = 600,
              agent_trials: int = 60, families=None, seed: int = 0, workers: int = 1,
              model_factory: ModelFactory | None = None, agent_config=None, progress: bool = True,
              time_limit_s: float | None = None) -> BenchRun:
    """Run (or resume) a benchmark into `out`; see the module docstring.

    `model_factory(name)` replaces loading from models.toml (tests inject a queued fake); it must
    be picklable (a module-level function or class) when `workers > 1`. `agent_config` replaces
    every model's AgentConfig from its models.toml entry. `time_limit_s`: start no trial after
    that many seconds (trials under way finish); the run is then partial (`BenchRun.complete`
    is False) and the same call later resumes it.
    """
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    if trials < 0 or agent_trials < 0:
        raise UserError("--trials and --agent-trials must be >= 0")
    if time_limit_s is not None and time_limit_s <= 0:
        raise UserError(f"--time-limit must be > 0 minutes, got {time_limit_s / 60:g}")
    deadline = None if time_limit_s is None else time.time() + time_limit_s
    scene_names = resolve_scenes(scenes)
    methods = [m.strip() for m in (methods.split(",") if isinstance(methods, str) else methods) if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise UserError(f"unknown method {', '.join(bad) or '(none)'}; available: {', '.join(METHODS)}")
    models = [m.strip() for m in (models.split(",") if isinstance(models, str) else models) if m.strip()]
    models = models if "agent" in methods else []
    fams = resolve_families(families)
    configs = {}
    if "agent" in methods:
        configs = agent_configs_for(models, agent_config)  # unknown model -> ModelError here
        if model_factory is None:
            from llmnav_local.llm.config import resolve_model

            for name in models:
                resolve_model(name).require_path()  # missing file: fail before any work
    jobs, shares = plan_jobs(out, scene_names, methods, models, trials, agent_trials, fams, seed)
    path = out / RECORDS_FILE
    done = read_records(path)
    for job in jobs:
        rec = done.get(job.key)
        if rec is not None and rec.get("instruction") != job.task.instruction:
            raise UserError(f"{path} holds a different trial under {job.key} (instructions changed?); "
                            "use a new --out folder")
    todo = [j for j in jobs if j.key not in done]
    bar = Progress(len(jobs), len(jobs) - len(todo), progress)
    with path.open("a", encoding="utf-8") as f:
        def write(rec: dict) -> None:
            f.write(json.dumps(rec, ensure_ascii=False) + "\n")
            f.flush()
            done[rec["key"]] = rec
            bar.step(rec)

        try:
            if workers == 1 or len(todo) <= 1:
                runner = TrialRunner(model_factory, configs)
                try:
                    for job in todo:
                        if deadline is not None and time.time() >= deadline:
                            break
                        write(runner.run(job))
                finally:
                    runner.close()
            else:
                _run_parallel(todo, workers, model_factory, configs, write, deadline)
        finally:
            bar.close()
    records = [done[j.key] for j in jobs if j.key in done]
    new = len(records) - (len(jobs) - len(todo))
    return BenchRun(out, path, records, new, len(jobs) - len(todo), time.perf_counter() - t0, shares,
                    planned=len(jobs))


def _run_parallel(todo: list[Job], workers: int, model_factory, configs, write, deadline: float | None = None) -> None:
    ctx = mp.get_context("spawn")
    results = ctx.Queue()
    n = min(workers, len(todo))
    factory = model_factory or DefaultModels(max(1, (os.cpu_count() or 1) // n))
    procs = [ctx.Process(target=_worker, args=(todo[w::n], results, factory, configs, deadline), daemon=True)
             for w in range(n)]
    for p in procs:
        p.start()
    running = n
    try:
        while running:
            try:
                kind, payload = results.get(timeout=1.0)
            except queue_mod.Empty:
                dead = [p for p in procs if not p.is_alive() and p.exitcode not in (0, None)]
                if dead:
                    raise RuntimeError(f"a bench worker died (exit code {dead[0].exitcode})")
                continue
            if kind == "record":
                write(payload)
            elif kind == "done":
                running -= 1
            else:
                raise RuntimeError(f"a bench worker failed:\n{payload}")
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)
