"""One sweep runner for the benchmarks: serial, a local process pool, or a Dask cluster.

A sweep is a dict ``{key: task}`` of pure task descriptions (picklable, e.g. a tuple
``(scenario, setting, planner, seed, ...)``) and a module-level function ``fn(task) -> result``.
:func:`run_sweep` runs ``fn`` on every task and returns ``{key: result}`` in the order of
``tasks``, whichever way they ran:

- serial (``jobs <= 1``, no Dask): in this process, one task after the other;
- a process pool (``jobs > 1``): ``jobs`` spawned processes on this machine;
- Dask: ``scheduler`` (a scheduler address ``tcp://host:8786``, checked by
  :func:`field.tiled._probe_scheduler` like ``build-field --scheduler``: a clear one-line error
  naming the flag and the address, no hang; or a ``distributed.Client``), or ``workers=N``
  (a ``LocalCluster`` of N worker processes, one thread each, started here and closed after).

Results are collected by key: a task that distributed reruns after its worker died (up to
``distributed.scheduler.allowed-failures`` times) gives one result, never two, and a sweep that
ends without a result for every key raises. The tasks must be deterministic for a Dask or pool
sweep to equal the serial one (seeded OMPL: ``RNG.setSeed`` is process-global, hence one thread
per worker process). A progress line (logger ``benchmarks.sweep``, INFO) as each task finishes.
"""

from __future__ import annotations

import logging
import math
import os
import time

log = logging.getLogger("benchmarks.sweep")


class SweepError(RuntimeError):
    """A sweep that could not give one result per key (a task failed, or a key came back twice)."""


def add_arguments(parser, jobs_default=1, jobs_help="parallel processes on this machine"):
    """The sweep options of a benchmark's command line: ``--jobs``, ``--scheduler``, ``--workers``."""
    parser.add_argument("--jobs", type=int, default=jobs_default, help=jobs_help)
    parser.add_argument("--scheduler", default=None, metavar="ADDR",
                        help="run the tasks on this Dask scheduler (tcp://host:8786); its workers must import "
                             "this repository's packages")  # fmt: skip
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="run the tasks on a Dask LocalCluster of N worker processes started here")


def check_arguments(args):
    """Refuse inconsistent sweep options (``ValueError`` naming the flag and the value)."""
    if args.jobs is not None and args.jobs < 1:
        raise ValueError(f"--jobs: must be >= 1, got {args.jobs}")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers: must be >= 1, got {args.workers}")
    if args.scheduler is not None and args.workers is not None:
        raise ValueError(f"--scheduler and --workers: one or the other, got --scheduler {args.scheduler!r} "
                         f"and --workers {args.workers}")  # fmt: skip
    if args.scheduler is not None and (not isinstance(args.scheduler, str) or not args.scheduler.strip()):
        raise ValueError(f"--scheduler: a Dask scheduler address tcp://host:port, got {args.scheduler!r}")


def mode_of(jobs=1, scheduler=None, workers=None):
    """What :func:`run_sweep` will use, for the results' metadata: ``serial``, ``processes:N``,
    ``dask:local:N`` or ``dask:ADDR``."""
    if scheduler is not None:
        return f"dask:{scheduler}" if isinstance(scheduler, str) else "dask:client"
    if workers is not None:
        return f"dask:local:{workers}"
    return "serial" if jobs <= 1 else f"processes:{jobs}"


def _label(key):
    return "/".join(str(k) for k in key) if isinstance(key, tuple) else str(key)


class _Progress:
    """``sweep: 3 of 12 tasks (25 %), room/length_only/rrtstar/0 in 4.1 s; 12 s, about 36 s left``."""

    def __init__(self, total):
        self.total = total
        self.done = 0
        self.t0 = time.perf_counter()

    def __call__(self, key, seconds=None, failed=False):
        self.done += 1
        now = time.perf_counter() - self.t0
        left = now * (self.total - self.done) / max(self.done, 1)
        what = "failed" if failed else ("done" if seconds is None else f"in {seconds:.1f} s")
        eta = "done" if self.done >= self.total else f"about {left:.0f} s left"
        log.info("sweep: %d of %d tasks (%.0f %%), %s %s; %.0f s, %s", self.done, self.total,
                 100.0 * self.done / max(self.total, 1), _label(key), what, now, eta)  # fmt: skip


def _timed(fn, task):
    """``(result, seconds)`` of ``fn(task)`` (runs where the task runs)."""
    t0 = time.perf_counter()
    out = fn(task)
    return out, time.perf_counter() - t0


def run_sweep(fn, tasks, jobs=1, scheduler=None, workers=None, on_result=None, on_error=None, key="--scheduler"):
    """Run ``fn(task)`` for every ``task`` of ``tasks`` (``{key: task}``); returns ``{key: result}``.

    Parameters
    ----------
    fn : callable
        A module-level function (a pool or a Dask worker imports it by name).
    tasks : dict
        Key (hashable, e.g. ``(scenario, setting, seed)``) -> picklable task description.
    jobs : int
        Processes of a local pool (``<= 1``: serial), when neither ``scheduler`` nor ``workers``.
    scheduler : str or distributed.Client, optional
        A Dask scheduler address or client: the tasks run on its workers.
    workers : int, optional
        Start a ``LocalCluster`` of this many worker processes (one thread each) for the sweep.
    on_result : callable, optional
        ``on_result(key, result)`` in this process as each task finishes (e.g. to write partial
        results).
    on_error : callable, optional
        ``on_error(key, exc)`` for a task that raised: the sweep goes on and the key has no
        result. Without it, the first failure cancels the sweep and raises :class:`SweepError`.
    key : str
        How errors about ``scheduler`` name it.

    Raises
    ------
    ValueError, ConnectionError
        A scheduler address that is malformed, not a Dask scheduler or not reachable (one line,
        naming ``key`` and the address).
    SweepError
        A task failed (without ``on_error``), or the results do not match the keys one to one.
    """
    tasks = dict(tasks)
    if workers is not None and int(workers) < 1:
        raise ValueError(f"--workers: must be >= 1, got {workers}")
    progress = _Progress(len(tasks))
    results = {}

    def finished(k, value, seconds):
        if k in results:
            raise SweepError(f"sweep: task {_label(k)} returned twice")
        results[k] = value
        progress(k, seconds)
        if on_result is not None:
            on_result(k, value)

    def failed(k, exc):
        progress(k, failed=True)
        log.error("sweep: task %s failed: %s: %s", _label(k), type(exc).__name__, exc)
        if on_error is None:
            raise SweepError(f"sweep: task {_label(k)} failed: {type(exc).__name__}: {exc}") from exc
        on_error(k, exc)

    if scheduler is not None or workers is not None:
        _run_dask(fn, tasks, scheduler, workers, finished, failed, key)
    elif jobs <= 1 or len(tasks) <= 1:
        for k, task in tasks.items():
            try:
                value, seconds = _timed(fn, task)
            except Exception as exc:
                failed(k, exc)
                continue
            finished(k, value, seconds)
    else:
        _run_pool(fn, tasks, jobs, finished, failed)
    missing = [k for k in tasks if k not in results]
    if missing and on_error is None:
        raise SweepError(f"sweep: no result for {len(missing)} of {len(tasks)} tasks: "
                         f"{', '.join(_label(k) for k in missing[:5])}")  # fmt: skip
    return {k: results[k] for k in tasks if k in results}


def _run_pool(fn, tasks, jobs, finished, failed):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"),
                             initializer=_worker_logging) as pool:  # fmt: skip
        futures = {pool.submit(_timed, fn, task): k for k, task in tasks.items()}
        try:
            for f in as_completed(futures):
                try:
                    value, seconds = f.result()
                except Exception as exc:
                    failed(futures[f], exc)
                    continue
                finished(futures[f], value, seconds)
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def _worker_logging():
    logging.basicConfig(level=logging.INFO, format="%(message)s")


def _run_dask(fn, tasks, scheduler, workers, finished, failed, key):
    from distributed import as_completed

    from field.tiled import _executor

    ex = _executor(scheduler, n_workers=workers, key=key)
    client = ex.client
    try:
        stamp = f"{os.getpid()}-{time.time_ns()}"
        futures = {}
        for i, (k, task) in enumerate(tasks.items()):
            f = client.submit(_timed, fn, task, pure=False, key=f"sweep-{i}-{stamp}")
            futures[f.key] = (k, f)
        try:
            for f in as_completed([f for _, f in futures.values()]):
                k = futures[f.key][0]
                try:
                    value, seconds = f.result()
                except Exception as exc:
                    failed(k, exc)
                    continue
                finished(k, value, seconds)
        except BaseException:
            for _, f in futures.values():
                f.cancel()
            raise
    finally:
        ex.close()


def strip_timing(value, timing_keys):
    """``value`` (nested dicts / lists) without the keys in ``timing_keys``: what two runs of a
    deterministic sweep must agree on (wall-clock times differ from run to run). NaN compares
    equal to NaN here (it is replaced by the string ``"nan"``)."""
    if isinstance(value, dict):
        return {k: strip_timing(v, timing_keys) for k, v in value.items() if k not in timing_keys}
    if isinstance(value, (list, tuple)):
        return [strip_timing(v, timing_keys) for v in value]
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    return value
