"""The copies of a gymnasium domain's env, stepped in this process or in worker processes.

Each copy is a gymnasium env in a :class:`SharedCopy` wrapper, which reads, next to
the simulator, what the black box and the teacher read of it (the driver's wish, the
safety verdict) and returns it as the step's ``info``. :class:`Copies` steps the
copies in this process; :class:`CopyWorkers` splits them over worker processes, each
stepping its share with a :class:`Copies` of its own. Both step only the copies they
are asked to (a copy whose episode has ended need not go on) and return numpy arrays
over all the copies, the same in either.
"""

from __future__ import annotations

import multiprocessing
import signal
import traceback
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import CloudpickleWrapper


class SharedCopy(gym.Wrapper):
    """One copy. ``reset(seed=s, options={"draws": d})`` and ``step((action, d))``
    return as ``info`` exactly what :meth:`read` reads of the simulator (nothing, by
    default). ``d``: the black box's random numbers for the state reached (a row of
    floats, or None), drawn in the main process so that a copy's numbers do not
    depend on where it steps."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.simulator = env.unwrapped  # what read reads, without the walk down the wrappers each step

    def read(self, observation: np.ndarray, draws: np.ndarray | None) -> dict[str, Any]:
        return {}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        observation, _ = self.env.reset(seed=seed)
        return observation, self.read(observation, (options or {}).get("draws"))

    def step(self, action):
        action, draws = action
        observation, reward, terminated, truncated, _ = self.env.step(action)
        return observation, reward, terminated, truncated, self.read(observation, draws)


def _row(values: np.ndarray | None, i: int):
    return None if values is None else values[i]


def _chosen(n: int, which: np.ndarray | None):
    """The indices of the copies of the mask ``which`` (None: all ``n``)."""
    return range(n) if which is None else np.flatnonzero(which).tolist()


class Copies:
    """The copies, stepped one after the other in this process. A copy not stepped
    keeps the values of its last step; a copy stepped after its episode ended starts
    another, as gymnasium's ``SyncVectorEnv`` does with ``AutoresetMode.NEXT_STEP``:
    that step resets it (unseeded) and returns reward 0, neither terminated nor
    truncated. The values are kept in one array per key, written where a copy steps."""

    def __init__(self, makers: Sequence[Callable[[], gym.Env]]):
        self.envs = []
        for make in makers:
            env = make()
            self.envs.append(env if isinstance(env, SharedCopy) else SharedCopy(env))
        self.arrays: dict[str, np.ndarray] = {}
        self.ended = [False] * len(self.envs)  # (a list: read and written a copy at a time)

    def reset(self, seeds: Sequence[int], draws: np.ndarray | None = None,
              which: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Reset the copies of ``which`` (None: all), copy ``i`` with seed ``seeds[i]``:
        ``observation``, ``reward``, ``terminated``, ``truncated`` and ``info``'s keys,
        ``[N, ...]`` each (as every step returns them)."""
        rows = {}
        for i in _chosen(len(self.envs), which):
            observation, info = self.envs[i].reset(seed=int(seeds[i]), options={"draws": _row(draws, i)})
            self.ended[i] = False
            rows[i] = (observation, 0.0, False, False, info)
        return self._written(rows)

    def step(self, actions: np.ndarray, draws: np.ndarray | None = None,
             active: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Step the ``active`` copies (None: all)."""
        if isinstance(actions, np.ndarray) and actions.ndim == 1 and actions.dtype.kind in "iu":
            actions = actions.tolist()  # Python ints, which a gymnasium Discrete space checks fastest
        rows = {}
        for i in _chosen(len(self.envs), active):
            if self.ended[i]:
                observation, info = self.envs[i].reset(options={"draws": _row(draws, i)})
                rows[i] = (observation, 0.0, False, False, info)
            else:
                rows[i] = self.envs[i].step((actions[i], _row(draws, i)))
            self.ended[i] = rows[i][2] or rows[i][3]
        return self._written(rows)

    def _written(self, rows: dict[int, tuple]) -> dict[str, np.ndarray]:
        """The copies' arrays, a copy of each, with the ``rows`` (by copy: observation,
        reward, terminated, truncated, info) written in, a key at a time."""
        if rows:
            observations, rewards, terminated, truncated, infos = zip(*rows.values())
            columns = {"observation": observations, "reward": rewards, "terminated": terminated,
                       "truncated": truncated, **{key: [info[key] for info in infos] for key in infos[0]}}
            if not self.arrays:  # the first reset: an array per key, of its values' type
                self.arrays = {key: np.zeros((len(self.envs), *np.shape(column[0])), dtype=np.asarray(column[0]).dtype)
                               for key, column in columns.items()}
            index = np.fromiter(rows, dtype=np.intp, count=len(rows))  # (an array indexes faster than a list)
            for key, column in columns.items():
                self.arrays[key][index] = column
        return {key: values.copy() for key, values in self.arrays.items()}

    def render(self, i: int):
        return self.envs[i].render()

    def simulators(self) -> list[gym.Env]:
        """The copies' own envs (unwrapped), for tests and notebooks."""
        return [env.unwrapped for env in self.envs]

    def close(self) -> None:
        for env in self.envs:
            env.close()


class CopyWorkerError(RuntimeError):
    """A worker process stepping copies failed (its traceback in the message) or died."""


def _work(pipe, makers: CloudpickleWrapper) -> None:
    """A worker: build its copies, then answer the main process's calls until it says
    ``close`` or goes away."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle: it closes the workers
    copies = None
    try:
        copies = Copies(makers.fn)
        pipe.send((True, None))  # built
        while True:
            command, args = pipe.recv()
            if command == "close":
                break
            pipe.send((True, getattr(copies, command)(*args)))
    except (EOFError, ConnectionError):  # the main process has gone: nothing to answer, nobody to tell
        pass
    except BaseException:
        try:
            pipe.send((False, traceback.format_exc()))
        except ConnectionError:
            pass
    finally:
        if copies is not None:
            copies.close()
        pipe.close()


def _context(preload: Sequence[str]):
    """``forkserver`` where the system has it, else ``spawn``: a fork of this process
    would copy torch's thread pools. The server imports, once, a main script and
    ``preload`` (the copies' modules), so a worker starts as a fork of it instead of
    importing them again; preloading counts only before the server's first start.

    A worker takes on this process's default start method as it starts; one that is
    not the standard library's (``loky`` in a joblib worker: the batched launcher's)
    is known there once the module defining it is imported, so the server imports it too."""
    if multiprocessing.get_start_method(allow_none=True) not in (None, *multiprocessing.get_all_start_methods()):
        preload = (type(multiprocessing.get_context()).__module__, *preload)
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["__main__", *preload])
    return context


class CopyWorkers:
    """The copies split over ``workers`` processes in contiguous shares, each stepped
    there by a :class:`Copies`; the same calls and results as one :class:`Copies`.

    A worker's exception is raised here as :class:`CopyWorkerError` with its
    traceback, after every worker is closed. :meth:`close` ends them (so do garbage
    collection and the end of this process: they are daemons), and a worker whose main
    process died ends by itself."""

    def __init__(self, makers: Sequence[Callable[[], gym.Env]], workers: int, preload: Sequence[str] = ()):
        self.pipes, self.processes = [], []
        context = _context(preload)
        shares = [share for share in np.array_split(np.arange(len(makers)), workers) if len(share)]
        self.shares = [(int(share[0]), int(share[-1]) + 1) for share in shares]
        self.last: list[dict[str, np.ndarray] | None] = [None] * len(self.shares)
        try:
            for k, (start, stop) in enumerate(self.shares):
                pipe, child = context.Pipe()
                process = context.Process(target=_work, args=(child, CloudpickleWrapper(list(makers[start:stop]))),
                                          name=f"tsc-copies-{k}", daemon=True)
                process.start()
                child.close()
                self.pipes.append(pipe)
                self.processes.append(process)
            self._answers("starting", range(len(self.shares)))
        except BaseException:
            self.close()
            raise

    def __len__(self) -> int:
        return self.shares[-1][1]

    def _answers(self, doing: str, asked) -> list:
        """The answers of the workers ``asked``, in order; any failure closes them all and raises."""
        answers, failures = [], []
        for k in asked:
            start, stop = self.shares[k]
            try:
                ok, value = self.pipes[k].recv()
            except (EOFError, OSError):
                self.processes[k].join(timeout=1)
                ok, value = False, f"it exited (exit code {self.processes[k].exitcode})"
            answers.append(value)
            if not ok:
                failures.append(f"copy worker {k} (copies {start}..{stop - 1}) failed {doing}: {value}")
        if failures:
            self.close()
            raise CopyWorkerError("\n".join(failures))
        return answers

    def _call(self, command: str, args: list[tuple], asked) -> list:
        asked = list(asked)
        for k in asked:
            try:
                self.pipes[k].send((command, args[k]))
            except (BrokenPipeError, OSError):
                pass  # _answers reports how it ended
        return self._answers(f"in {command}", asked)

    def _split(self, *values: np.ndarray | None) -> list[tuple]:
        return [tuple(None if v is None else v[start:stop] for v in values) for start, stop in self.shares]

    def _joined(self) -> dict[str, np.ndarray]:
        return {key: np.concatenate([part[key] for part in self.last]) for key in self.last[0]}

    def _each(self, command: str, which: np.ndarray | None, *values: np.ndarray | None) -> dict[str, np.ndarray]:
        """``command`` on the copies of ``which`` (None: all): only the workers holding
        one are asked; the others' copies keep their values."""
        which = np.ones(len(self), dtype=bool) if which is None else np.asarray(which)
        asked = [k for k, (start, stop) in enumerate(self.shares) if which[start:stop].any()]
        for k, answer in zip(asked, self._call(command, self._split(*values, which), asked)):
            self.last[k] = answer
        return self._joined()

    def reset(self, seeds: Sequence[int], draws: np.ndarray | None = None,
              which: np.ndarray | None = None) -> dict[str, np.ndarray]:
        return self._each("reset", which, np.asarray(seeds), draws)

    def step(self, actions: np.ndarray, draws: np.ndarray | None = None,
             active: np.ndarray | None = None) -> dict[str, np.ndarray]:
        return self._each("step", active, actions, draws)

    def render(self, i: int):
        k = next(k for k, (start, stop) in enumerate(self.shares) if start <= i < stop)
        return self._call("render", {k: (i - self.shares[k][0],)}, [k])[0]  # args by worker

    def simulators(self) -> list[gym.Env]:
        raise RuntimeError("the copies step in worker processes (env_workers > 1): their simulators are not here")

    def close(self) -> None:
        """End the workers (at once if one does not stop)."""
        for pipe in self.pipes:
            try:
                pipe.send(("close", ()))
            except (BrokenPipeError, OSError):
                pass
        for process in self.processes:
            process.join(timeout=5)
            if process.is_alive():
                process.terminate()
                process.join()
        for pipe in self.pipes:
            pipe.close()
        self.pipes, self.processes = [], []

    def __del__(self):
        try:
            self.close()
        except Exception:  # at interpreter exit: multiprocessing ends its daemons itself
            pass


def make_copies(makers: Sequence[Callable[[], gym.Env]], workers: int = 1, preload: Sequence[str] = ()):
    """The copies in this process (``workers`` 1) or split over ``workers`` processes."""
    if workers <= 1:
        return Copies(makers)
    return CopyWorkers(makers, workers, preload)
