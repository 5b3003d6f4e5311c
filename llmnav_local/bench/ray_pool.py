"""Hand bench jobs to Ray actors, take the records back, and redo the trial of a worker that was lost.

`TrialPool.run` keeps one job in flight on each actor: the next job, in job order, to the first
actor that is free (as Ray's `ActorPool` does). When an actor is lost with its trial (its node died,
a spot instance went, the out-of-memory killer), Ray raises `RayActorError` for that task; the job
goes back to the front of the queue for the next free actor, one warning line says so, and
`Recovery` counts the trial and the seconds of work it had done.

The actors are made with `max_restarts` and `max_task_retries=0`: Ray starts a lost actor again
where a CPU is free (a node that joins, say), but never reruns a task itself, so this pool alone
decides what runs again and each record comes back once. A restarting actor is asked `ready()`
every PROBE_EVERY_S and takes jobs again once it answers. With no actor left working, the run
waits up to RESTART_WAIT_S for one to come back (not at all when the cluster has no CPU left),
then gives up with `WorkersLost`; so does a trial that took its worker down RETRY_LIMIT times.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

from llmnav_local.errors import UserError
from llmnav_local.fileio import warn

PROBE_EVERY_S = 2.0  # how often a restarting actor is asked whether it is back
RESTART_WAIT_S = 60.0  # with no actor working, how long Ray may take to restart one
RETRY_LIMIT = 3  # losses of one trial's worker before the run stops: that trial kills its worker


class WorkersLost(Exception):
    """No Ray worker is left to run the trials, or one trial keeps losing its worker."""


@dataclass
class Recovery:
    """What lost Ray workers cost a run."""

    redone: int = 0  # trials started again because their worker was lost under them
    lost_s: float = 0.0  # [s] how long those trials had run when their worker was lost
    back: int = 0  # lost actors that Ray restarted and that ran trials again

    def as_dict(self) -> dict:
        return {"trials_redone": self.redone, "work_lost_s": round(self.lost_s, 1), "workers_back": self.back}

    def summary(self) -> str:
        s = "" if self.redone == 1 else "s"
        return (f"Ray workers were lost: {self.redone} trial{s} redone, {self.lost_s:.1f} s of work lost"
                + (f", {self.back} worker(s) restarted by Ray" if self.back else ""))


class TrialPool:
    """The jobs of a run on `actors` (TrialActor handles); `write(record)` for each, as they finish."""

    def __init__(self, ray, actors: list, jobs, write, deadline: float | None = None):
        self.ray, self.actors, self.write, self.deadline = ray, actors, write, deadline
        self.queue = deque(jobs)
        self.idle = list(range(len(actors)))  # actor indices free for a job, in order
        self.busy: dict = {}  # ObjectRef of a run -> (actor index, job, start on time.monotonic)
        self.away: dict[int, float] = {}  # a restarting actor -> when to ask it next
        self.probes: dict = {}  # ObjectRef of a ready() -> actor index
        self.tries: dict[str, int] = {}  # job key -> its runs lost with their worker
        self.stuck_since: float | None = None  # since when no actor has been working
        self.recovery = Recovery()

    def run(self) -> Recovery:
        while self.busy or (self.queue and not self._past_deadline()):
            self._hand_out()
            self._check_someone_works()
            self._ask_away()
            refs = [*self.busy, *self.probes]
            if not refs:
                time.sleep(0.2)  # every actor away and asked lately: ask again soon
                continue
            ready, _ = self.ray.wait(refs, num_returns=1, timeout=PROBE_EVERY_S)
            for ref in ready:
                if ref in self.busy:
                    self._finished(ref)
                else:
                    self._answered(ref)
        return self.recovery

    def live(self) -> list[int]:
        """Actors neither lost for good nor restarting: those that can be closed now."""
        return [i for i in range(len(self.actors)) if i not in self.away and self.actors[i] is not None]

    def _past_deadline(self) -> bool:
        return self.deadline is not None and time.time() >= self.deadline

    def _hand_out(self) -> None:
        while self.idle and self.queue and not self._past_deadline():
            i, job = self.idle.pop(0), self.queue.popleft()
            self.busy[self.actors[i].run.remote(job)] = (i, job, time.monotonic())

    def _finished(self, ref) -> None:
        i, job, t0 = self.busy.pop(ref)
        exc = self.ray.exceptions
        try:
            kind, payload = self.ray.get(ref)
        except exc.RayTaskError as e:  # a bug in a trial: its traceback, from the actor
            raise RuntimeError(f"a bench actor failed:\n{e}") from None
        except exc.RayActorError as e:
            if getattr(e, "actor_init_failed", False):  # not a lost node: the actor cannot start (a bug)
                raise RuntimeError(f"a bench actor failed to start:\n{e}") from None
            # `preempted`: a node drained before it went (a spot instance); not every Ray version says so
            self._lost(i, job, t0, gone=isinstance(e, exc.ActorDiedError), preempted=getattr(e, "preempted", False))
            return
        except exc.ObjectLostError:  # the record was on a node that died before it came here
            self._lost(i, job, t0, gone=False, preempted=False)
            return
        if kind == "user_error":
            raise UserError(payload)
        self.write(payload)
        self.idle.append(i)

    def _lost(self, i: int, job, t0: float, gone: bool, preempted: bool) -> None:
        """Actor `i` was lost under `job`: the job goes first in the queue; the actor is dropped
        (`gone`: Ray will not restart it) or asked later whether Ray has restarted it."""
        n = self.tries[job.key] = self.tries.get(job.key, 0) + 1
        if n >= RETRY_LIMIT:
            raise WorkersLost(f"trial {job.key} lost its Ray worker {n} times (it runs out of memory, or crashes "
                              "the simulator?)")
        self.recovery.redone += 1
        self.recovery.lost_s += time.monotonic() - t0
        self.queue.appendleft(job)
        if gone:
            self.actors[i] = None
        else:
            self.away[i] = time.monotonic() + PROBE_EVERY_S
        why = "its node was preempted" if preempted else "its node was lost, or its process killed"
        warn(f"a Ray worker died ({why}); its trial {job.key} is redone on another worker")

    def _ask_away(self) -> None:
        """Send a ready() to each restarting actor that is due and not being asked already."""
        asked = set(self.probes.values())
        now = time.monotonic()
        for i, due in self.away.items():
            if i not in asked and now >= due:
                self.probes[self.actors[i].ready.remote()] = i

    def _answered(self, ref) -> None:
        i = self.probes.pop(ref)
        exc = self.ray.exceptions
        try:
            self.ray.get(ref)
        except exc.ActorDiedError:  # its restarts are used up: gone for good
            del self.away[i]
            self.actors[i] = None
            return
        except exc.RayError:  # still restarting (no CPU for it yet)
            self.away[i] = time.monotonic() + PROBE_EVERY_S
            return
        del self.away[i]
        self.idle.append(i)
        self.recovery.back += 1
        warn("a lost Ray worker is back (Ray restarted it); it runs trials again")

    def _check_someone_works(self) -> None:
        """With jobs waiting and no actor working or free, wait for a restart, within limits."""
        if self.busy or self.idle or not self.queue:
            self.stuck_since = None
            return
        if not self.away:
            raise WorkersLost("every Ray worker of this run died (their nodes were lost?)")
        now = time.monotonic()
        self.stuck_since = self.stuck_since or now
        if self.ray.cluster_resources().get("CPU", 0) < 1:
            raise WorkersLost("every Ray worker of this run was lost and no node of the cluster has a CPU left "
                              "to restart one")
        if now - self.stuck_since > RESTART_WAIT_S:
            raise WorkersLost(f"every Ray worker of this run was lost and Ray restarted none in {RESTART_WAIT_S:.0f} s")
