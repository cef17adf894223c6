"""Where the batched launcher's tasks run: forked local workers, or submitit jobs.

Both run ``(function, args)`` tasks and give one result per task, in order: the
function's value, or the exception it raised, or :class:`LostWorker` when the process
running it ended (killed, out of memory, a lost cluster job). One lost task never
takes the others with it, so batches that finished keep their results.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading
from multiprocessing.connection import wait
from typing import Any, Callable, Sequence

log = logging.getLogger(__name__)

Task = tuple[Callable[..., Any], tuple]


class LostWorker(RuntimeError):
    """The process running a task ended before the task did."""


class ForkPool:
    """Worker processes forked from the launcher: they start at once with everything
    the launcher imported and composed, and each runs one task at a time. A worker
    whose task was lost is replaced; workers exit with the launcher's process and
    leave Ctrl-C to it."""

    def __init__(self, workers: int):
        self.context = multiprocessing.get_context("fork")
        self.workers = [self._start() for _ in range(workers)]

    def _start(self):
        ours, theirs = self.context.Pipe()
        process = self.context.Process(target=_serve, args=(theirs,), daemon=True)
        process.start()
        theirs.close()
        return process, ours

    def map(self, tasks: Sequence[Task], started: Callable[[int, int], None] | None = None) -> list:
        """Each task's result, in order; ``started(task, pid)`` is told where each runs."""
        results: list = [None] * len(tasks)
        todo = list(range(len(tasks)))
        busy: dict[int, int] = {}  # worker index -> task index
        while todo or busy:
            for w in range(len(self.workers)):
                if w not in busy and todo:
                    if not self.workers[w][0].is_alive():  # ended while idle (killed): a fresh one takes the task
                        self.workers[w][0].join()
                        self.workers[w] = self._start()
                    process, conn = self.workers[w]
                    busy[w] = todo.pop(0)
                    conn.send(tasks[busy[w]])
                    if started is not None:
                        started(busy[w], process.pid)
            ready = wait([c for w, (_, c) in enumerate(self.workers) if w in busy]
                         + [p.sentinel for w, (p, _) in enumerate(self.workers) if w in busy])
            for w in list(busy):
                process, conn = self.workers[w]
                if conn in ready or process.sentinel in ready:
                    results[busy.pop(w)] = self._result(w)
        return results

    def _result(self, w: int) -> Any:
        process, conn = self.workers[w]
        try:
            return conn.recv()
        except (EOFError, OSError):
            process.join()
            self.workers[w] = self._start()
            how = f"killed by signal {-process.exitcode}" if process.exitcode < 0 else f"exit code {process.exitcode}"
            return LostWorker(f"lost: its worker process (pid {process.pid}) ended, {how}")
        except Exception as err:  # noqa: BLE001 - a result that cannot be unpickled
            return RuntimeError(f"its result could not be read back: {err}")

    def close(self) -> None:
        for process, conn in self.workers:
            try:
                conn.send(None)
            except OSError:
                pass
        for process, _ in self.workers:
            process.join(timeout=5)
            if process.is_alive():
                process.terminate()

    def terminate(self) -> None:
        for process, _ in self.workers:
            process.terminate()
        for process, _ in self.workers:
            process.join()


def _serve(conn) -> None:
    """A worker: run the tasks it is sent until told to stop (or the launcher is gone)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the launcher, which ends its workers
    parent = multiprocessing.parent_process()
    threading.Thread(target=_exit_with, args=(parent.sentinel,), daemon=True).start()
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        function, args = task
        try:
            result = function(*args)
        except BaseException as err:  # noqa: BLE001 - sent back as the task's result
            result = err
        try:
            conn.send(result)
        except Exception as err:  # noqa: BLE001 - an exception or value that cannot be pickled
            conn.send(RuntimeError(f"{type(result).__name__}: {result}" if isinstance(result, BaseException)
                                   else f"its result could not be sent back: {err}"))


def _exit_with(parent_sentinel) -> None:
    """End this worker as soon as the launcher's process has ended (killed, say): it
    would go on training and writing into the same folders and log."""
    wait([parent_sentinel])
    os._exit(1)


class SubmititPool:
    """One submitit job per task (on this machine, or on SLURM)."""

    def __init__(self, kind: str, conf):
        import submitit
        from omegaconf import OmegaConf

        cluster = "local" if kind == "submitit_local" else "slurm"
        self.executor = submitit.AutoExecutor(folder=str(conf.folder), cluster=cluster)
        params = {"timeout_min": conf.timeout_min, "cpus_per_task": conf.cpus_per_task, "mem_gb": conf.mem_gb,
                  "name": "tsc_batch"}
        if cluster == "slurm":
            params.update(slurm_partition=conf.partition, slurm_array_parallelism=conf.array_parallelism,
                          slurm_additional_parameters=OmegaConf.to_container(conf.additional_parameters))
        self.executor.update_parameters(**params)

    def map(self, tasks: Sequence[Task], started: Callable[[int, int], None] | None = None) -> list:
        jobs = self.executor.map_array(_call, tasks)
        log.info(f"submitted {len(jobs)} batches: {', '.join(str(j.job_id) for j in jobs)}")
        results = []
        for job in jobs:
            try:
                results.append(job.result())
            except Exception as err:  # noqa: BLE001 - a lost cluster job fails its batch alone
                results.append(LostWorker(f"lost: its submitit job {job.job_id} failed: {' '.join(str(err).split())}"))
        return results

    def close(self) -> None:
        pass

    terminate = close


def _call(task: Task) -> Any:
    function, args = task
    try:
        return function(*args)
    except Exception as err:  # noqa: BLE001 - the task's result, as from a local worker
        return err
