"""Running benchmark trials: one trial, conventional or agent, and the per-process state that runs many of them."""
from __future__ import annotations

import math
import shutil
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from llmnav_local.bench.instructions import Task
from llmnav_local.bench.metrics import goal_points, goals_reached, understood
from llmnav_local.memory import release_free_memory
from llmnav_local.robotics.scene import load_scene
from llmnav_local.sim.drive_settings import DriveSettings

TRAJECTORY_EVERY = 5  # keep every 5th trajectory point in a record (for pictures)

ModelFactory = Callable[[str], object]  # model name -> an object with the llm.base.Model protocol


@dataclass
class Job:
    key: str
    method: str
    model: str | None
    task: Task


def record_key(method: str, model: str | None, task_id: str) -> str:
    return f"{method}/{model or '-'}/{task_id}"


def _downsample(traj, every: int = TRAJECTORY_EVERY) -> list[list[float]]:
    pts = list(traj[::every])
    if traj and (len(traj) - 1) % every:
        pts.append(traj[-1])
    return [[round(float(x), 3), round(float(y), 3)] for x, y in pts]


def _path_length(traj) -> float:
    return sum(math.dist(a, b) for a, b in zip(traj, traj[1:]))


def _record(job: Job, final, traj, min_dist, collisions, wall_s, **extra) -> dict:
    t = job.task
    final_dist = math.dist((final.x, final.y), t.goal_xy)
    min_dist = min(min_dist, final_dist)
    # judged on the full trajectory, before downsampling; one goal: final_dist <= margin
    points = goal_points(t.goals, t.goal_xy)
    reached = goals_reached([*traj, (final.x, final.y)], points)
    rec = {
        "key": job.key, "id": t.id, "trial": t.trial, "scene": t.scene, "method": job.method,
        "model": job.model, "family": t.family, "kind": t.kind, "instruction": t.instruction,
        "start": [round(v, 4) for v in t.start], "target": [round(v, 4) for v in t.goal_xy], "truth": t.goals,
        "reachable": t.reachable, "final": [round(final.x, 4), round(final.y, 4), round(final.yaw, 4)],
        "final_dist_m": round(final_dist, 4), "min_dist_m": round(min_dist, 4),
        "path_length_m": round(_path_length(traj), 4), "shortest_m": t.shortest_m,
        "success": reached == len(points), "goals_reached": reached, "su": None, "collisions": collisions,
        "steps": None, "tokens": None, "model_s": None, "wall_s": round(wall_s, 3), "stop": None,
        "goals": None, "trajectory": _downsample(traj),
    }
    rec.update(extra)
    return rec


def run_conventional(nav, job: Job, rec=None) -> dict:
    """The reference workflow on the ground-truth goal(s): Navigator.go, leg by leg. `rec` (a
    viz.recorder.RunRecorder on nav.world) also gets each leg's start, map and plan."""
    from llmnav_local.robotics.goals import Target

    t0 = time.perf_counter()
    task = job.task
    traj, collisions, min_dist, stops, recoveries = [], 0, math.inf, [], []
    for k, goal in enumerate(task.goals):
        target = Target(obj=nav.scene.object(goal["object"])) if goal["object"] else Target(xy=tuple(goal["xy"]))
        t_leg = rec.now() if rec is not None else 0.0
        res = nav.go(target, start=task.start if k == 0 else None)
        if rec is not None:  # a later leg starts where the last one's steps ended: no second pose
            rec.add_nav_result(res, nav.grid if k == 0 else None, t_leg, start_pose=k == 0)
        if res.drive is None:
            stops.append(f"no plan: {res.plan.reason}")
            if not traj:
                traj = [res.start[:2]]
            break
        d = res.drive
        traj += d.trajectory if not traj else d.trajectory[1:]
        collisions += d.collisions
        recoveries += d.recoveries
        stops.append(d.reason)
        if len(task.goals) == 1:
            min_dist = d.min_goal_dist_m  # the drive tracked the distance to goal_xy itself
    final = nav.world.get_husky_position()
    if len(task.goals) > 1:
        min_dist = min(math.dist(p, task.goal_xy) for p in traj)
    extra = {"planner": nav.planner, **_settings_field(nav)}
    if nav.planner != "paper":  # a paper record holds what it held before planners existed, and its planner
        extra |= {"recoveries": recoveries, "replans": sum(e["kind"] == "replan" for e in recoveries)}
    return _record(job, final, traj, min_dist, collisions, time.perf_counter() - t0, stop=",".join(stops), **extra)


def _settings_field(nav) -> dict:
    """{"settings": the non-default ones} for a record, or nothing: a record of the default
    settings holds what it held before settings could be set."""
    over = nav.settings.overrides()
    return {"settings": over} if over else {}


def run_agent(nav, model, config, job: Job, rec=None) -> dict:
    """The LLM loop on the instruction, from the trial's start, in a fresh session. `rec` (a
    viz.recorder.RunRecorder on nav.world) also gets the start pose, the maps, plans and steps."""
    from llmnav_local.agent.loop import Agent
    from llmnav_local.agent.session import Session
    from llmnav_local.agent.transcript import transcript_header

    t0 = time.perf_counter()
    task = job.task
    nav.world.reset_pose(*task.start)
    session = Session(nav.scene, nav.world)
    if rec is not None:
        rec.sample_pose()
    res = Agent(model, session, config).run(task.instruction, on_event=rec.events(session) if rec else None)
    if rec is not None:
        rec.add_agent_run(transcript_header(res, scene=nav.scene.name, model=job.model, config=config), res.steps, 0.0)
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
    # for the false-success check: what the agent claims, and the robot's final distance to the
    # goal point of its last drive, measured here from the simulator, not taken from the tools
    last = session.paths.get(session.drives[-1]["path_id"]) if session.drives else None
    claim_dist = math.dist((final.x, final.y), last.plan.goal_used) if last else None
    return _record(job, final, traj, min_dist, collisions, time.perf_counter() - t0,
                   su=understood(task.goals, goals), steps=len(res.steps), tokens=res.tokens,
                   model_s=round(res.model_s, 3), stop=res.stop, goals=goals, result=res.result, planner=nav.planner,
                   **_settings_field(nav),
                   claims_arrival=res.arrived, claim_dist_m=None if claim_dist is None else round(claim_dist, 4),
                   unsure=list(res.unsure) if res.unsure else None,  # the run said it was unsure between these
                   **_model_cost(res))


def _model_cost(res) -> dict:
    """Where the trial's model time went: the system prompt's warm-up (kept in the worker's
    context, loaded, or evaluated; how many tokens) and the goal decisions' tokens and seconds."""
    prime = res.prime or {}
    costs = res.decision_costs
    return {"prime": {"source": prime.get("source"), "shared": prime.get("shared_source"),
                      "evaluated": prime.get("evaluated", 0), "seconds": round(prime.get("seconds", 0.0), 3)},
            "decide_tokens": sum(c.get("tokens", 0) for c in costs),
            "decide_s": round(sum(c["seconds"] for c in costs), 3)}


def bag_name(job: Job) -> str:
    """The folder name of a trial's bag: `kitchen-coordinates-000_conventional`, `..._agent_smollm2-135m`."""
    name = f"{job.task.id}_{job.method}" + (f"_{job.model}" if job.model else "")
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)[:200]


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


TRIM_EVERY = 25  # trials between two returns of the freed heap to the OS (memory.release_free_memory)


class TrialRunner:
    """One process's Navigators (one per scene) and models (one per name), reused across trials.
    Every TRIM_EVERY trials it gives the heap it freed back to the OS, so a long run's resident
    memory stays flat instead of climbing to the allocator's high-water mark."""

    def __init__(self, model_factory: ModelFactory | None = None, agent_configs: dict | None = None,
                 planner: str = "robust", settings: DriveSettings | None = None,
                 record_dir: Path | None = None):
        self.planner = planner
        self.settings = settings or DriveSettings()
        self.record_dir = record_dir  # a ROS 2 bag per trial there (bag_name), or none
        self.model_factory = model_factory or DefaultModels()
        self.agent_configs = agent_configs or {}
        self.navs: dict = {}
        self.models: dict = {}
        self.trials = 0

    def nav(self, scene: str):
        if scene not in self.navs:
            from llmnav_local.sim.navigate import Navigator

            self.navs[scene] = Navigator(load_scene(scene), planner=self.planner, settings=self.settings)
        return self.navs[scene]

    def run(self, job: Job) -> dict:
        nav = self.nav(job.task.scene)
        rec = None
        if self.record_dir is not None:
            from llmnav_local.viz.recorder import RunRecorder

            rec = RunRecorder(nav.scene, nav.world)
        try:
            if job.method == "conventional":
                record = run_conventional(nav, job, rec)
            else:
                if job.model not in self.models:
                    self.models[job.model] = self.model_factory(job.model)
                record = run_agent(nav, self.models[job.model], self.agent_configs[job.model], job, rec)
        finally:
            if rec is not None:
                rec.detach()
        if rec is not None:
            from llmnav_local.viz.bag import write_bag

            folder = self.record_dir / bag_name(job)
            if folder.exists():  # a trial run again (killed before its record was written): the same bag
                shutil.rmtree(folder)
            write_bag(rec, folder)
        self.trials += 1
        if self.trials % TRIM_EVERY == 0:
            release_free_memory()
        return record

    def close(self) -> None:
        for nav in self.navs.values():
            nav.close()
        self.navs.clear()
        for m in self.models.values():
            close = getattr(m, "close", None)
            if close:
                close()
        self.models.clear()
