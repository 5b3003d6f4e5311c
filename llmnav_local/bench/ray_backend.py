"""`bench --backend ray`: the same trials as `--workers`, run by Ray actors.

One actor per worker (`TrialActor`, one CPU each) holds a `TrialRunner`: a Navigator per scene and
each model loaded once, as a worker process does. The driver hands the jobs out (`ray_pool.TrialPool`:
the next job to the first actor that is free, job order) and writes every record that
comes back itself, to the same resumable `records.jsonl`, so resume works as with `--workers`.
A worker lost with its node (or its process) has its trial redone on another, and Ray restarts it
where a CPU is free (`ray_pool.py`); a record is never lost nor written twice.

* No `address`: this call starts a local Ray (`ray.init(address="local")`, `num_cpus=workers`, no
  dashboard, nothing but 127.0.0.1, usage stats off, the workers' output not forwarded) and shuts
  it down at the end, interrupted or not.
* `address` ("auto", "HOST:PORT", "ray://HOST:PORT"): connect to a cluster someone runs; the actors
  are killed at the end and the cluster keeps running. Its nodes need llmnav-local installed (the
  same version) and the models of the run.

Ray is optional (`pip install 'llmnav-local[ray]'`) and imported only here, lazily.
"""
from __future__ import annotations

import logging
import os
import signal
import threading

from llmnav_local.bench.ray_pool import Recovery, TrialPool
from llmnav_local.bench.run_trial import DefaultModels, Job, TrialRunner
from llmnav_local.errors import LlmnavError, UserError
from llmnav_local.fileio import warn

INSTALL_HINT = "pip install 'llmnav-local[ray]'"
LOCAL_OBJECT_STORE_BYTES = 128 * 1024**2  # records are a few kB; Ray's default takes 30 % of the RAM
MAX_RESTARTS = 4  # of each actor, by Ray, where it finds a CPU (after its node was lost, say)


def require_ray():
    """The `ray` module, or a UserError that says how to install it."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # read by ray at import and init: never phone home
    try:
        import ray
    except ImportError:
        raise UserError(f"--backend ray needs Ray, which is not installed; install it with: {INSTALL_HINT} "
                        "(or pip install 'ray>=2.9' into this environment)") from None
    return ray


def check_address(address: str | None, timeout_s: float = 5.0) -> None:
    """A HOST:PORT (or ray://HOST:PORT) that nothing listens on is a UserError now: Ray itself
    retries such an address for minutes. `auto` is what Ray finds ($RAY_ADDRESS, else the last
    `ray start` on this machine), checked the same way; none found is left to Ray (it fails at once)."""
    if not address:
        return
    import socket

    shown = address
    if address == "auto":
        try:
            from ray._private.services import canonicalize_bootstrap_address

            found = canonicalize_bootstrap_address("auto")
        except Exception:  # noqa: BLE001 - Ray's private helper moved or failed: let ray.init decide
            return
        if not found:
            return
        address, shown = found, f"auto ({found}, from $RAY_ADDRESS or the last `ray start` here)"
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UserError(f"--address {address!r}: give auto, HOST:PORT or ray://HOST:PORT")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise UserError(f"--address {shown}: no Ray cluster answers there ({exc.strerror or exc}); "
                        "start one with `ray start --head`, or leave out --address for a local Ray") from None


class TrialActor:
    """A Ray actor's state: one TrialRunner, kept across its trials (Navigators and models reused)."""

    def __init__(self, model_factory, agent_configs, planner: str, settings=None, record_dir=None):
        self.runner = TrialRunner(model_factory, agent_configs, planner, settings, record_dir)

    def run(self, job: Job) -> tuple[str, object]:
        try:
            return "record", self.runner.run(job)
        except LlmnavError as exc:  # bad input (a model that does not load, a context too small): its message
            return "user_error", str(exc)

    def ready(self) -> bool:
        """Answered once the actor runs (after a restart, too)."""
        return True

    def close(self) -> None:
        self.runner.close()


def _start(ray, workers: int, address: str | None) -> bool:
    """Start a local Ray or connect to `address`; True when this call started it (and must stop it)."""
    if ray.is_initialized():
        return False
    sigterm = signal.getsignal(signal.SIGTERM)
    quiet = dict(logging_level=logging.WARNING, log_to_driver=False, configure_logging=True)
    try:
        if address:
            ray.init(address=address, **quiet)
        else:
            ray.init(address="local", num_cpus=workers, include_dashboard=False, _node_ip_address="127.0.0.1",
                     object_store_memory=LOCAL_OBJECT_STORE_BYTES, **quiet)
    except (ConnectionError, ValueError, RuntimeError) as exc:  # no cluster there, a bad address
        where = f"the Ray cluster at {address}" if address else "a local Ray"
        raise UserError(f"cannot start or reach {where}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    finally:
        # ray.init installs its own SIGTERM handler (sys.exit); keep ours (the CLI's stops the run like Ctrl-C)
        if sigterm is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, sigterm)
    return True


def run_ray(todo: list[Job], workers: int, model_factory, configs, write, deadline: float | None = None,
            planner: str = "robust", address: str | None = None, settings=None,
            record_dir=None) -> Recovery:
    """Run `todo` on `workers` Ray actors; `write(record)` for each, in the order they finish. A
    worker lost with its node has its trial redone on another (ray_pool.TrialPool); what that cost
    is returned, and said on stderr at the end. No worker left: ray_pool.WorkersLost."""
    ray = require_ray()
    n = min(workers, len(todo))
    if model_factory is None:  # local: each actor its share of this machine's cores; a cluster: the node's own default
        model_factory = DefaultModels(0 if address else max(1, (os.cpu_count() or 1) // n))
    started = _start(ray, workers, address)
    actors = []
    try:
        # SPREAD: one node lost takes as few workers as it can with it
        cls = ray.remote(num_cpus=1, max_restarts=MAX_RESTARTS, max_task_retries=0,
                         scheduling_strategy="SPREAD")(TrialActor)
        actors = [cls.remote(model_factory, configs, planner, settings, record_dir) for _ in range(n)]
        pool = TrialPool(ray, list(actors), todo, write, deadline)
        recovery = pool.run()
        if recovery.redone:
            warn(recovery.summary())
        _close(ray, [actors[i] for i in pool.live()])
        return recovery
    finally:
        for a in actors:  # interrupted or failed: a trial under way is not waited for
            ray.kill(a)
        if started:
            ray.shutdown()


def _close(ray, actors: list) -> None:
    """Close the simulators and models of the actors left (all done); one lost just now is let go."""
    try:
        ray.get([a.close.remote() for a in actors], timeout=60)
    except (ray.exceptions.RayActorError, ray.exceptions.GetTimeoutError):
        pass  # killed next in any case
