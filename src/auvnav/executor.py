"""Where the work runs: a local pool of spawned processes (the default) or a Dask cluster, behind one seam.

The pipeline, ``auvnav batch`` and ``auvnav montecarlo`` hand their tasks (camera chunks, the sonar odometry,
kernel warm-ups, figures, whole missions) to a :class:`WorkerPool` and never ask which kind it is. Both kinds
return :class:`concurrent.futures.Future` objects, so ``concurrent.futures.wait`` and ``as_completed`` work on
either. A task's result depends on its inputs alone, never on the worker that ran it, so results are identical
for any executor and any number of workers (``tests/test_executor_dask.py``).

- ``open_pool(workers=n)``: ``n`` spawned processes (:class:`concurrent.futures.ProcessPoolExecutor`), or None
  when ``n <= 1`` or the caller's main script has no ``if __name__ == "__main__":`` guard (a spawned process
  imports ``__main__`` again, and such a script would run itself in every worker; a package's ``__main__.py``,
  ``python -m auvnav``, is never run again and counts as guarded): the caller then runs the same tasks in its own
  process. Spawned, not forked: forking a process that runs OpenCV or BLAS threads can deadlock.
  Each worker takes the parent's glibc heap tuning (the ``auvnav`` program's, :mod:`auvnav._malloc`) from the
  pool's initializer, not from the environment.
- ``open_pool(scheduler="tcp://HOST:8786")``: a client of a running Dask scheduler (``dask scheduler`` and
  ``dask worker`` processes, started by the user or a cluster manager; Dask is BSD-licensed). Its workers must
  import the same auvnav and see the same paths (a shared filesystem): tasks carry bundles and configurations
  by value, and a whole-mission task (``auvnav batch``) reads its bundle from the path it is given. A worker
  that dies mid-task has its task rerun on another by the scheduler.

An unreachable scheduler is a :class:`~auvnav.errors.ConfigError` (one line, exit 2 on the command line).

A task's progress comes back through :func:`progress_channel`, one channel per executor: in the caller's process
the caller's own function; on the local pool a queue of a ``multiprocessing`` manager (a server process of its own,
whose queue proxies the workers can be handed as task arguments) drained by a thread; on Dask the scheduler's
event topics (``Worker.log_event`` on the workers, ``Client.subscribe_topic`` here). Either way the messages of
one task reach the caller in the order they were sent, as they are sent, and all of them before the channel
closes.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ._malloc import Tuning, apply_tuning, worker_tuning
from .errors import ConfigError

__all__ = ["WorkerPool", "cpu_workers", "open_pool", "progress_channel", "worker_init"]


def cpu_workers(requested: int = 0) -> int:
    """``requested`` when positive, else the CPU cores this process may use (``os.cpu_count()`` when unknown)."""
    if requested > 0:
        return int(requested)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def worker_init() -> None:
    """Per-worker set-up: one OpenCV thread (one process or Dask thread per core: no nested threads)."""
    import cv2

    cv2.setNumThreads(1)


def _local_worker_init(malloc: Tuning = ()) -> None:
    """A local pool worker's set-up: :func:`worker_init`, the parent's heap tuning (``malloc``:
    :func:`auvnav._malloc.worker_tuning`, set here by ``mallopt``, so that no environment variable carries it to
    other programs), SIGINT ignored."""
    import signal

    apply_tuning(malloc)
    worker_init()
    # Ctrl-C reaches the whole process group: the main process handles it (and stops the pool), the workers
    # ignore it, so that no worker prints a KeyboardInterrupt traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool: Any) -> None:
    """Cancel what is queued and end the workers now (on an error or Ctrl-C: their results are not wanted)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # no public API before Python 3.14
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(5)
            if p.is_alive():
                p.kill()
                p.join(5)


def _spawn_is_safe() -> bool:
    """Whether spawned workers can import the caller's main module without re-running the caller's work.

    Safe: no main file (interactive, ``python -c``, stdin); a package's ``__main__.py`` (``python -m auvnav``),
    which a spawned process never runs again (``multiprocessing.spawn`` skips every ``*.__main__`` module); a
    main file with an ``if __name__ == "__main__":`` guard (its text names ``__main__``)."""
    main = sys.modules.get("__main__")
    name = getattr(getattr(main, "__spec__", None), "name", None) or ""
    if name == "__main__" or name.endswith(".__main__"):
        return True
    path = getattr(main, "__file__", None)
    if path is None:  # interactive, ``python -c``, stdin
        return True
    try:
        return "__main__" in Path(path).read_text(encoding="utf-8", errors="ignore")
    except OSError:
        return False


@dataclass(frozen=True, eq=False)
class WorkerPool:
    """An executor and what the callers need to know of it.

    Attributes
    ----------
    executor : concurrent.futures.Executor
        ``submit(fn, *args)`` returns a :class:`concurrent.futures.Future`.
    workers : int
        Tasks that run at once (processes, or the Dask cluster's worker threads when the pool was opened).
    kind : str
        ``"local"`` or ``"dask"``.
    address : str or None
        The Dask scheduler's address.
    dashboard : str or None
        The Dask dashboard's address, when the scheduler serves one.
    client : distributed.Client or None
        The Dask client (:func:`progress_channel` subscribes through it); None for the local pool.
    """

    executor: Any
    workers: int
    kind: str
    address: str | None = None
    dashboard: str | None = None
    client: Any = None

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        """Run ``fn(*args, **kwargs)`` on a worker; a :class:`concurrent.futures.Future` of its result."""
        return self.executor.submit(fn, *args, **kwargs)

    def describe(self) -> dict[str, Any]:
        """``{"kind", "workers", "address", "dashboard"}`` for ``run.json`` and progress lines."""
        return {"kind": self.kind, "workers": self.workers, "address": self.address, "dashboard": self.dashboard}


@contextmanager
def _local(workers: int) -> Iterator[WorkerPool | None]:
    n = cpu_workers(workers)
    if n <= 1 or not _spawn_is_safe():
        yield None
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("spawn")
    ex = ProcessPoolExecutor(n, mp_context=ctx, initializer=_local_worker_init, initargs=(worker_tuning(),))
    try:
        yield WorkerPool(ex, n, "local")
    except BaseException:
        _stop_pool(ex)
        raise
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


@contextmanager
def _dask(address: str, timeout_s: float) -> Iterator[WorkerPool]:
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - dask[distributed] is a dependency
        raise ConfigError(f"scheduler {address}: dask.distributed is not installed ({exc})") from None
    try:
        client = Client(address, timeout=f"{timeout_s}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"scheduler {address}: cannot reach the Dask scheduler ({reason})") from None
    try:
        client.run(worker_init)
        threads = sum(client.nthreads().values())
        try:
            dashboard = client.dashboard_link
        except Exception:  # no dashboard (bokeh absent on the scheduler)
            dashboard = None
        # pure=False: every submit is its own task, even with equal arguments (a rerun must run again)
        yield WorkerPool(client.get_executor(pure=False), max(1, threads), "dask", address, dashboard, client)
    finally:
        client.close()


@contextmanager
def open_pool(
    *, workers: int = 0, scheduler: str | None = None, timeout_s: float = 10.0
) -> Iterator[WorkerPool | None]:
    """Open the executor for a run or a campaign (module docstring); closed on leaving the block.

    Parameters
    ----------
    workers : int
        Local processes (0: one per CPU core; 1: None, everything in the caller's process). Ignored with
        ``scheduler``.
    scheduler : str, optional
        Address of a running Dask scheduler, e.g. ``"tcp://10.0.0.5:8786"``.
    timeout_s : float
        How long to wait for the scheduler.

    Yields
    ------
    WorkerPool or None

    Raises
    ------
    ConfigError
        The scheduler cannot be reached.
    """
    if scheduler:
        with _dask(str(scheduler), float(timeout_s)) as pool:
            yield pool
    else:
        with _local(workers) as pool:
            yield pool


Send = Callable[[Any], None]
"""What a task calls with each progress message (picklable: it travels to the worker with the task)."""

_END = "auvnav-progress-end"
"""The message that closes a channel (sent by this process after the tasks, so it arrives after theirs)."""

_DRAIN_TIMEOUT_S = 30.0
"""How long closing a channel waits for the messages still on their way, at most."""


class _QueueSend:
    """A task's end of a local pool's channel: ``put`` on a manager queue's proxy."""

    def __init__(self, queue: Any) -> None:
        self.queue = queue

    def __call__(self, message: Any) -> None:
        self.queue.put(message)


class _TopicSend:
    """A task's end of a Dask channel: an event on the topic, from the worker that runs the task."""

    def __init__(self, topic: str) -> None:
        self.topic = topic

    def __call__(self, message: Any) -> None:
        from distributed import get_worker

        get_worker().log_event(self.topic, message)


def _deliver(sink: Send, message: Any) -> None:
    """``sink(message)``; a failing sink is logged, not raised: the progress never stops the work."""
    try:
        sink(message)
    except Exception:  # the caller's printing must not kill the channel's thread
        import logging

        logging.getLogger(__name__).exception("progress sink failed on %r", message)


@contextmanager
def progress_channel(pool: WorkerPool | None, sink: Send) -> Iterator[Send]:
    """A channel from the tasks back to this process (module docstring): yields ``send``, which a task run on
    ``pool`` calls with each message (plain data: numbers, strings, lists); ``sink(message)`` gets them here, in
    the order one task sent them, as they arrive, from a thread of this process (the local pool's drain, the Dask
    client's event loop), or directly without a pool. On leaving the block (after the tasks finished) every
    message sent has been delivered, or ``_DRAIN_TIMEOUT_S`` passed.

    Parameters
    ----------
    pool : WorkerPool or None
        Where the tasks run (None: in this process).
    sink : callable
        Called with each message; an exception it raises is logged and the channel goes on.
    """
    if pool is None:
        yield sink
        return
    import threading

    if pool.kind == "dask" and pool.client is not None:
        import uuid

        client, topic, done = pool.client, f"auvnav-progress-{uuid.uuid4().hex}", threading.Event()

        def on_event(event: Any) -> None:
            message = event[1]
            if message == _END:
                done.set()
            else:
                _deliver(sink, message)

        client.subscribe_topic(topic, on_event)
        try:
            yield _TopicSend(topic)
        finally:
            # after the tasks' own events (each worker sent them before its task's result): arrives last
            with contextlib.suppress(Exception):
                client.log_event(topic, _END)
                done.wait(_DRAIN_TIMEOUT_S)
            with contextlib.suppress(Exception):
                client.unsubscribe_topic(topic)
        return
    import multiprocessing

    manager = multiprocessing.get_context("spawn").Manager()
    queue = manager.Queue()

    def drain() -> None:
        while True:
            try:
                message = queue.get()
            except (EOFError, OSError):  # the manager went away
                return
            if message == _END:
                return
            _deliver(sink, message)

    thread = threading.Thread(target=drain, name="auvnav-progress", daemon=True)
    thread.start()
    try:
        yield _QueueSend(queue)
    finally:
        with contextlib.suppress(Exception):
            queue.put(_END)
        thread.join(_DRAIN_TIMEOUT_S)
        manager.shutdown()
