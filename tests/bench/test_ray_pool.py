"""`ray_pool.TrialPool` on a fake Ray: which trials run again when a worker is lost, what is counted,
and when the run gives up. (The real thing, a cluster that loses a node: test_ray_node_loss.py.)"""
from __future__ import annotations

import types

import pytest

from llmnav_local.bench import ray_pool
from llmnav_local.bench.ray_pool import TrialPool, WorkersLost
from llmnav_local.bench.run_trial import Job


class RayError(Exception):
    pass


class RayTaskError(RayError):
    pass


class RayActorError(RayError):
    def __init__(self, msg="", actor_init_failed=False, preempted=False):
        super().__init__(msg)
        self.actor_init_failed, self.preempted = actor_init_failed, preempted


class ActorDiedError(RayActorError):
    pass


class ActorUnavailableError(RayActorError):
    pass


class ObjectLostError(RayError):
    pass


class Ref:
    def __init__(self, outcome, quick: bool):
        self.outcome = outcome  # a thunk: the task's value, or it raises
        self.quick = quick  # a ready(): answered before any trial ends


class Method:
    def __init__(self, fn, quick: bool = False):
        self.fn, self.quick = fn, quick

    def remote(self, *args):
        return Ref(lambda: self.fn(*args), self.quick)


class Actor:
    """`fates`: what the n-th run does ("ok", or an exception to raise); `answers`: what the n-th ready() does."""

    def __init__(self, name, fates=(), answers=()):
        self.name, self.fates, self.answers, self.ran = name, list(fates), list(answers), []
        self.run, self.ready = Method(self._run), Method(self._ready, quick=True)

    def _run(self, job):
        fate = self.fates.pop(0) if self.fates else "ok"
        if fate != "ok":
            raise fate
        self.ran.append(job.key)
        return "record", {"key": job.key, "by": self.name}

    def _ready(self):
        answer = self.answers.pop(0) if self.answers else True
        if answer is not True:
            raise answer
        return True


class FakeRay:
    exceptions = types.SimpleNamespace(RayError=RayError, RayTaskError=RayTaskError, RayActorError=RayActorError,
                                       ActorDiedError=ActorDiedError, ActorUnavailableError=ActorUnavailableError,
                                       ObjectLostError=ObjectLostError)

    def __init__(self, cpus: float = 2):
        self.cpus = cpus

    def wait(self, refs, num_returns=1, timeout=None):
        first = next((r for r in refs if r.quick), refs[0])  # a question, else the oldest trial
        return [first], [r for r in refs if r is not first]

    def get(self, ref):
        return ref.outcome()

    def cluster_resources(self):
        return {"CPU": self.cpus}


def jobs(n: int) -> list[Job]:
    return [Job(f"conventional/-/t{i}", "conventional", None, None) for i in range(n)]


@pytest.fixture(autouse=True)
def no_waiting(monkeypatch):
    monkeypatch.setattr(ray_pool, "PROBE_EVERY_S", 0.0)


def run(actors, n=4, cpus=2):
    written = []
    recovery = TrialPool(FakeRay(cpus), actors, jobs(n), written.append).run()
    return written, recovery


def test_a_lost_trial_is_redone_on_the_live_worker_and_written_once(capsys):
    a = Actor("a")
    b = Actor("b", fates=["ok", ActorDiedError("The actor died unexpectedly before finishing this task.")])
    written, recovery = run([a, b], n=5)
    # t0 a, t1 b, t2 a, t3 b, t4 a; b is lost under t3 (for good), so t3 runs next, on a
    assert [(r["key"][-2:], r["by"]) for r in written] == [("t0", "a"), ("t1", "b"), ("t2", "a"), ("t4", "a"),
                                                           ("t3", "a")]
    assert (recovery.redone, recovery.back) == (1, 0) and recovery.lost_s >= 0
    err = capsys.readouterr().err.splitlines()
    assert err == [("warning: a Ray worker died (its node was lost, or its process killed); its trial "
                    "conventional/-/t3 is redone on another worker")]


def test_a_restarted_worker_is_asked_and_takes_trials_again():
    a = Actor("a", fates=["ok", "ok", "ok"])
    b = Actor("b", fates=[ActorUnavailableError("The actor was restarted.")],
              answers=[ActorUnavailableError("The actor is restarting."), True])
    written, recovery = run([a, b], n=6)
    assert sorted(r["key"] for r in written) == sorted(j.key for j in jobs(6))
    assert len(written) == 6 and recovery.redone == 1 and recovery.back == 1
    assert b.ran  # back at work after its second answer
    assert recovery.as_dict() == {"trials_redone": 1, "work_lost_s": round(recovery.lost_s, 1), "workers_back": 1}


def test_a_trial_that_keeps_killing_its_worker_stops_the_run():
    lost = [ActorUnavailableError("restarted")] * ray_pool.RETRY_LIMIT
    with pytest.raises(WorkersLost, match=f"trial conventional/-/t0 lost its Ray worker {ray_pool.RETRY_LIMIT} times"):
        run([Actor("a", fates=lost)], n=2)


def test_every_worker_dead_stops_the_run_with_the_records_so_far():
    died = ActorDiedError("died")
    written = []
    pool = TrialPool(FakeRay(), [Actor("a", fates=["ok", died]), Actor("b", fates=[died])], jobs(4), written.append)
    with pytest.raises(WorkersLost, match="^every Ray worker of this run died"):
        pool.run()
    assert [r["key"] for r in written] == ["conventional/-/t0"]


def test_no_cpu_left_in_the_cluster_stops_the_run_at_once():
    restarting = ActorUnavailableError("The actor is restarting.")
    actors = [Actor("a", fates=[restarting], answers=[restarting] * 1000)]
    with pytest.raises(WorkersLost, match="no node of the cluster has a CPU left to restart one"):
        run(actors, n=2, cpus=0)


def test_an_actor_that_cannot_start_is_a_bug_not_a_lost_node():
    with pytest.raises(RuntimeError, match="a bench actor failed to start"):
        run([Actor("a", fates=[ActorDiedError("init failed", actor_init_failed=True)])], n=1)
