"""`--workers N`: the worker processes of a bench run and the one job queue they share.

`run_in_process` runs the trials in this process, one after another (`--workers 1`).
`run_parallel` starts that many "spawn" processes (`worker_main`), each with its own
`run_trial.TrialRunner` (a Navigator per scene, each model loaded once). They take the trials
from one `JobQueue`: each start pose's trials are one worker's (`home_lists`, so its caches stay
warm), in job order, and a worker whose own are done takes the last of the longest list left, so
no worker idles while a trial is left. Each record comes back over a queue to the parent, which
alone writes it (`write`, in the order they finish). A worker killed from outside is `WorkerKilled`.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import queue as queue_mod
import signal
import time
import traceback
from pathlib import Path

from llmnav_local.bench.run_trial import DefaultModels, Job, TrialRunner
from llmnav_local.errors import LlmnavError, UserError
from llmnav_local.robotics.planners import DEFAULT_PLANNER
from llmnav_local.sim.drive_settings import DriveSettings
from llmnav_local.sim.profile import PROFILE


class WorkerKilled(Exception):
    """A worker process ended by SIGKILL or SIGTERM: not our bug, and the records so far are whole."""


def affinity(job: Job) -> tuple:
    """Jobs that share this share a process's caches: the scene and the start pose (the robust
    drive's escape from a trapped start is searched once per process and pose)."""
    return job.task.scene, tuple(job.task.start)


def home_lists(jobs: list, n: int, key=affinity) -> list[list[int]]:
    """Indices of `jobs` for each of `n` workers, job order kept: all the jobs of one `key` go to
    one worker, each key (in order of first appearance) to the worker with the fewest jobs so far."""
    groups: dict = {}
    for i, job in enumerate(jobs):
        groups.setdefault(key(job), []).append(i)
    load, owner = [0] * n, {}
    for k, idx in groups.items():
        w = min(range(n), key=lambda v: (load[v], v))
        owner[k] = w
        load[w] += len(idx)
    homes: list[list[int]] = [[] for _ in range(n)]
    for k, idx in groups.items():
        homes[owner[k]] += idx
    return [sorted(h) for h in homes]


class JobQueue:
    """The jobs of a parallel run, shared by `n` spawned workers: each takes the next job of its own
    list (`home_lists`: a start pose stays with one worker, so its caches are reused), and when its
    list is done it takes the last job of the longest list left. So no worker sits idle while a
    job is left, and each job runs once. Pass it to the workers as a Process argument."""

    def __init__(self, ctx, jobs: list, n: int, key=affinity):
        self.jobs = jobs
        self.homes = home_lists(jobs, n, key)
        self.head = ctx.Array("l", [0] * n)  # next job of each list; its lock guards both arrays
        self.tail = ctx.Array("l", [len(h) for h in self.homes], lock=False)

    def take(self, w: int, deadline: float | None = None):
        """Worker `w`'s next job, or None when every job is taken or the deadline has passed."""
        if deadline is not None and time.time() >= deadline:
            return None
        head, tail = self.head, self.tail
        with head.get_lock():
            if head[w] < tail[w]:
                head[w] += 1
                return self.jobs[self.homes[w][head[w] - 1]]
            v = max(range(len(self.homes)), key=lambda u: tail[u] - head[u])
            if tail[v] <= head[v]:
                return None
            tail[v] -= 1
            return self.jobs[self.homes[v][tail[v]]]


def worker_main(jobs: JobQueue, w: int, results, model_factory, agent_configs, deadline: float | None = None,
                planner: str = "robust", settings: DriveSettings | None = None,
                record_dir: Path | None = None) -> None:
    """Worker `w`: take jobs from the shared queue (`JobQueue.take`) until none is left, run each,
    send its record back; at the end its profile (sim.profile, from its start), then "done"."""
    PROFILE.reset()
    runner = TrialRunner(model_factory, agent_configs, planner, settings, record_dir)
    try:
        while True:
            prev = PROFILE.switch("queue")
            job = jobs.take(w, deadline)
            PROFILE.switch(prev)
            if job is None:
                break
            rec = runner.run(job)
            prev = PROFILE.switch("queue")
            results.put(("record", rec))
            PROFILE.switch(prev)
        results.put(("profile", PROFILE.snapshot()))
        results.put(("done", None))
    except LlmnavError as exc:  # bad input (a model that does not load, a context too small): its message
        results.put(("user_error", str(exc)))
    except BaseException:  # noqa: BLE001 - the parent re-raises it with the traceback
        results.put(("error", traceback.format_exc()))
    finally:
        runner.close()


def run_in_process(todo: list[Job], model_factory, configs, write, deadline: float | None = None,
                   planner: str = DEFAULT_PLANNER, settings: DriveSettings | None = None,
                   record_dir: Path | None = None, profiles: list | None = None) -> None:
    """Run `todo` here, the one worker: `write(record)` each; this process's profile (from now) is
    appended to `profiles` when given, also when a trial fails."""
    PROFILE.reset()
    runner = TrialRunner(model_factory, configs, planner, settings, record_dir)
    try:
        for job in todo:
            if deadline is not None and time.time() >= deadline:
                break
            rec = runner.run(job)
            with PROFILE.section("queue"):
                write(rec)
    finally:
        runner.close()
        if profiles is not None:
            profiles.append(PROFILE.snapshot())


def run_parallel(todo: list[Job], workers: int, model_factory, configs, write, deadline: float | None = None,
                 planner: str = DEFAULT_PLANNER, settings: DriveSettings | None = None,
                 record_dir: Path | None = None, profiles: list | None = None) -> None:
    """Run `todo` on `workers` spawned processes (at most one per job); `write(record)` each record
    here as it comes back; each worker's profile (sim.profile.Profile.snapshot) is appended to
    `profiles` when given. A worker's UserError is raised here, a worker killed from outside is
    WorkerKilled, any other failure a RuntimeError with the worker's traceback."""
    ctx = mp.get_context("spawn")
    results = ctx.Queue()
    n = min(workers, len(todo))
    jobs = JobQueue(ctx, todo, n)  # shared: no worker idles while a trial is left
    factory = model_factory or DefaultModels(max(1, (os.cpu_count() or 1) // n))
    procs = [ctx.Process(target=worker_main,
                         args=(jobs, w, results, factory, configs, deadline, planner, settings, record_dir),
                         daemon=True)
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
                if dead and -dead[0].exitcode in (signal.SIGKILL, signal.SIGTERM):
                    raise WorkerKilled(f"a bench worker (pid {dead[0].pid}) was killed from outside "
                                       f"({signal.Signals(-dead[0].exitcode).name}: the out-of-memory killer, "
                                       "or someone)")
                if dead:
                    raise RuntimeError(f"a bench worker died (exit code {dead[0].exitcode})")
                continue
            if kind == "record":
                write(payload)
            elif kind == "profile":
                if profiles is not None:
                    profiles.append(payload)
            elif kind == "done":
                running -= 1
            elif kind == "user_error":
                raise UserError(payload)
            else:
                raise RuntimeError(f"a bench worker failed:\n{payload}")
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)
