"""The driver's side on Ray: connect, ship the model files, one task per recording, retry the lost ones.

Each recording is one Ray task (``task.run_recording``) asking for ``cpus_per_task`` CPUs, submitted all at once
so Ray's scheduler keeps every worker busy. Ray's own task retries are off (``max_retries=0``): the driver
retries itself, because it must first remove the dead attempt's temporary outputs (their names carry the
attempt's token) and count the attempts in the manifest. What ends an attempt:

- the task returns (``task.Outcome``): exit 0 is done; 3 (the input broke mid-way, the frames before it kept)
  and 1 (a bad input) are failed with hoe-infer's line and not retried (the same input fails the same way);
  2 (an option hoe-infer refuses) stops the whole batch, since every recording would fail alike;
- the worker dies (``ray.exceptions.RayError`` other than a task's own exception: the process was killed or
  crashed, ran out of memory, its machine left the cluster) or the task was interrupted (exit 130): the
  recording is submitted again, up to ``retries`` times, then failed with the reason. The new attempt prefers
  another node than the one named in the dead attempt's claim (``NodeAffinitySchedulingStrategy``, soft: it
  waits for that node's CPUs while the node is alive, and runs anywhere once it is not), since the machine that
  ran out of memory or crashed may do so again;
- the task raised (a bug): failed with the exception's first line, not retried.

Connecting: ``address`` None starts a local Ray runtime for this run (``num_cpus``, default all cores, no
dashboard, workers at the driver's priority: ``RAY_worker_niceness=0`` unless the environment sets it);
otherwise ``ray.init(address=...)`` joins a cluster (``auto``, ``HOST:PORT``, ``ray://HOST:PORT``).
"""
from __future__ import annotations

import logging
import os
import secrets
import signal
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from runtime.batch.task import Job, Outcome, ShippedFile, read_claim, remove_outputs, run_recording
from runtime.errors import (
    EXIT_BROKEN,
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    HoeError,
    UsageError,
    first_line,
)

POLL_S = 0.5  # how often the driver looks at finished tasks and running outputs


def import_ray():
    try:
        import ray
    except ImportError:
        raise HoeError("hoe-batch runs on Ray, which is not installed: pip install 'parthoe-edge[batch]'") from None
    return ray


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """A HOST:PORT address must accept a TCP connection: ray.init would otherwise wait for minutes, deaf to
    Ctrl-C, for a GCS that is not there. (``auto`` and ``ray://`` are left to Ray.)"""
    if address == "auto" or "://" in address:
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise UsageError(f"--address {address}: give auto, ray://HOST:PORT or HOST:PORT (the head's GCS port, "
                         "6379 by default)")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise HoeError(f"cannot start or reach the Ray cluster at {address}: {e.strerror or e} (is 'ray start "
                       "--head' running there, and the port open?)") from None


def check_token(address: str) -> None:
    """Since Ray 2.61 every cluster authenticates with a token (RAY_AUTH_MODE=token by default); a driver with
    none crashes inside Ray with a C++ stack. Where the token is looked for: RAY_AUTH_TOKEN, the file
    RAY_AUTH_TOKEN_PATH names, ~/.ray/auth_token."""
    if os.environ.get("RAY_AUTH_MODE", "token") != "token" or os.environ.get("RAY_AUTH_TOKEN"):
        return
    path = Path(os.environ.get("RAY_AUTH_TOKEN_PATH") or Path.home() / ".ray" / "auth_token")
    if not path.is_file():
        raise HoeError(f"joining the Ray cluster at {address} needs its token: run 'ray get-auth-token' on the "
                       f"head and copy it to {path} here (or set RAY_AUTH_TOKEN)")


def connect(address: str | None, num_cpus: int | None):
    """ray.init for the batch; HoeError when the cluster cannot be reached."""
    ray = import_ray()
    if address:
        check_reachable(address)
        check_token(address)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # a batch run never reports usage anywhere
    kw = {"logging_level": logging.WARNING, "log_to_driver": False}
    try:
        if address and address.startswith("ray://"):
            _init_client(ray, address, kw)
        elif address:
            ray.init(address=address, **kw)
        else:
            # Ray starts its workers 15 steps nicer than the raylet; a local batch's workers run at hoe-batch's
            # own priority instead, as hoe-infer would (the environment can still ask for Ray's 15)
            os.environ.setdefault("RAY_worker_niceness", "0")
            ray.init(address="local", num_cpus=num_cpus or os.cpu_count(), include_dashboard=False, **kw)
    except Exception as e:  # ConnectionError, RuntimeError, ValueError: Ray's own wording, in one line
        where = f"the Ray cluster at {address}" if address else "a local Ray runtime"
        raise HoeError(f"cannot start or reach {where}: {first_line(e)}") from None
    _restore_signal_handlers()
    return ray


def _restore_signal_handlers() -> None:
    """ray.init replaces the process's SIGTERM handler with its own, which prints a stack and aborts (exit 134)
    with no ``finally`` run. Putting Python's handlers back (hoe-batch's: SIGTERM as Ctrl-C, runtime/errors.py)
    lets an interrupted batch cancel its tasks, remove their temporary files and save the manifest."""
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in (signal.SIGTERM, signal.SIGINT):
        handler = signal.getsignal(sig)  # what Python set last, which Ray's C-level handler hides
        if handler is not None:
            signal.signal(sig, handler)


def _init_client(ray, address: str, kw: dict, tries: int = 2) -> None:
    """ray.init through a Ray client server. Its per-client server process once failed to start here, under a
    load of 15 ("Initialization failure from server"); a second try gets a new one."""
    for attempt in range(tries):
        try:
            ray.init(address=address, **kw)
            return
        except ConnectionError:
            if attempt == tries - 1:
                raise
            ray.shutdown()  # the half-made client connection
            time.sleep(2.0)


def ship(ray, files: dict[str, ShippedFile], limit_bytes: float) -> dict[str, ShippedFile]:
    """Put each file up to ``limit_bytes`` into the object store once (the workers read it only when they do not
    have the same bytes at the same path)."""
    out = {}
    for dest, f in files.items():
        if f.size <= limit_bytes:
            with open(f.path, "rb") as fh:
                f = replace(f, ref=ray.put(fh.read()))
        out[dest] = f
    return out


@dataclass
class Attempt:
    job: Job
    number: int  # 1 = the first attempt


@dataclass
class Finished:
    """The end of one recording in this batch."""

    key: str
    state: str  # "done" or "failed"
    outcome: Outcome | None  # the last attempt's, when it returned
    error: str | None
    attempts: int


def crash_reason(ray, e: Exception) -> str:
    ex = ray.exceptions
    if isinstance(e, ex.OutOfMemoryError):
        return "its worker ran out of memory and was killed"
    if isinstance(e, ex.NodeDiedError):
        return "its worker's machine left the cluster"
    if isinstance(e, ex.WorkerCrashedError):
        return "its worker died (killed, or crashed)"
    return first_line(e)


class Scheduler:
    """Runs the jobs to the end. ``on_start(key, attempt)``, ``on_finish(Finished)`` and ``on_poll(live)``
    (``live``: the in-flight attempts) let the caller keep the manifest and the progress line."""

    def __init__(self, ray, jobs: list[Job], cpus_per_task: int, retries: int,
                 on_start: Callable[[str, int, Job], None], on_finish: Callable[[Finished], None],
                 on_poll: Callable[[list[Attempt]], None]):
        self.ray, self.retries, self.cpus_per_task = ray, retries, cpus_per_task
        self.remote = ray.remote(run_recording)
        self.task_options = {"num_cpus": cpus_per_task, "max_retries": 0}
        self.jobs = jobs
        self.on_start, self.on_finish, self.on_poll = on_start, on_finish, on_poll
        self.live: dict = {}  # ObjectRef -> Attempt
        self.usage_error: str | None = None

    def _submit(self, job: Job, number: int, avoid_node: str | None = None) -> None:
        job = replace(job, token=secrets.token_hex(4))
        options = dict(self.task_options)
        other = self._other_node(avoid_node) if avoid_node else None
        if other is not None:  # soft: it waits for that node while the node lives, then goes anywhere
            from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

            options["scheduling_strategy"] = NodeAffinitySchedulingStrategy(other, soft=True)
        self.live[self.remote.options(**options).remote(job)] = Attempt(job, number)
        self.on_start(job.key, number, job)

    def _other_node(self, avoid: str) -> str | None:
        """An alive node other than ``avoid`` with CPUs enough for a task (the first such, by id)."""
        nodes = sorted(n["NodeID"] for n in self.ray.nodes() if n.get("Alive") and n["NodeID"] != avoid
                       and n.get("Resources", {}).get("CPU", 0) >= self.cpus_per_task)
        return nodes[0] if nodes else None

    def run(self) -> None:
        """Until every job has finished. Ctrl-C or SIGTERM only sets a flag (runtime/stream.py's StopSignals),
        looked at every ``POLL_S``: an exception raised inside ``ray.wait`` comes out of Ray as SystemExit(1). Then
        the running attempts are cancelled, their temporary outputs removed, and KeyboardInterrupt raised."""
        from runtime.stream import StopFlag, StopSignals

        for job in self.jobs:
            self._submit(job, 1)
        stop = StopFlag()
        try:
            with StopSignals(stop):
                while self.live and not stop.requested:
                    ready, _ = self.ray.wait(list(self.live), num_returns=len(self.live), timeout=POLL_S)
                    for ref in ready:
                        self._collect(ref, self.live.pop(ref))
                    self.on_poll(list(self.live.values()))
                    if self.usage_error is not None:
                        self.cancel()
        except SystemExit:  # a second signal, raised inside Ray's wait
            self.cancel()
            if stop.requested:
                raise KeyboardInterrupt from None
            raise
        except BaseException:
            self.cancel()
            raise
        if stop.requested:
            self.cancel()
            raise KeyboardInterrupt

    def cancel(self) -> None:
        """Stop every running attempt (its worker is killed) and remove its temporary outputs."""
        for ref, attempt in list(self.live.items()):
            self.ray.cancel(ref, force=True)
        for ref, attempt in list(self.live.items()):
            try:
                self.ray.get(ref, timeout=30)
            except Exception:
                pass
            remove_outputs(attempt.job.leftovers())
        self.live.clear()

    def _collect(self, ref, attempt: Attempt) -> None:
        ex = self.ray.exceptions
        job, n = attempt.job, attempt.number
        try:
            outcome: Outcome = self.ray.get(ref)
        except ex.RayTaskError as e:  # the task's own exception: a bug, retrying will not help
            remove_outputs(job.leftovers())
            self.on_finish(Finished(job.key, "failed", None, f"internal error: {first_line(e.cause or e)}", n))
            return
        except ex.TaskCancelledError:
            remove_outputs(job.leftovers())
            return
        except ex.RayError as e:  # the worker is gone: killed, out of memory, machine lost
            self._retry_or_fail(attempt, crash_reason(self.ray, e))
            return
        if outcome.status == EXIT_OK:
            self.on_finish(Finished(job.key, "done", outcome, None, n))
        elif outcome.status in (EXIT_BROKEN, EXIT_ERROR):
            self.on_finish(Finished(job.key, "failed", outcome, outcome.error, n))
        elif outcome.status == EXIT_USAGE:
            self.usage_error = outcome.error
            self.on_finish(Finished(job.key, "failed", outcome, outcome.error, n))
        else:  # EXIT_INTERRUPTED: its worker was asked to stop (a node draining, a signal)
            self._retry_or_fail(attempt, f"its worker was interrupted (exit {EXIT_INTERRUPTED})")

    def _retry_or_fail(self, attempt: Attempt, reason: str) -> None:
        node = read_claim(attempt.job).get("node_id")  # where it died (None: it never started)
        remove_outputs(attempt.job.leftovers())
        if attempt.number <= self.retries:
            self._submit(attempt.job, attempt.number + 1, avoid_node=node)
        else:
            tries = f"{attempt.number} attempts" if attempt.number > 1 else "1 attempt"
            self.on_finish(Finished(attempt.job.key, "failed", None, f"{reason} ({tries})", attempt.number))
