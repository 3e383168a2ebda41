"""benchmarks/_sweep.py: the benchmarks' sweep runner (serial, process pool, Dask)."""

import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from benchmarks._sweep import SweepError, run_sweep, strip_timing

ROOT = Path(__file__).resolve().parents[2]


def seeded_task(task):
    """A deterministic task: ``(seed, pause_s, marks)`` -> three normal draws of ``seed``. With a
    folder ``marks``, an attempt leaves ``<seed>-<pid>.start`` before its pause and ``.end`` after."""
    seed, pause, marks = task
    pid = os.getpid()
    if marks:
        Path(marks, f"{seed}-{pid}.start").touch()
    time.sleep(pause)
    out = {"seed": seed, "draws": np.random.default_rng(seed).standard_normal(3).tolist()}
    if marks:
        Path(marks, f"{seed}-{pid}.end").touch()
    return out


def failing_task(task):
    if task == 2:
        raise ValueError(f"task {task}: refused")
    return task * 10


def _tasks(n, pause=0.0, marks=None):
    return {("s", "k", seed): (seed, pause, str(marks) if marks else None) for seed in range(n)}


def _local_cluster(n):
    import distributed

    cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                       scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
    return cluster, distributed.Client(cluster)


def test_serial_results_by_key_in_task_order(caplog):
    tasks = {("b", 1): (1, 0.0, None), ("a", 0): (0, 0.0, None)}
    with caplog.at_level(logging.INFO, logger="benchmarks.sweep"):
        res = run_sweep(seeded_task, tasks)
    assert list(res) == [("b", 1), ("a", 0)]
    assert res[("a", 0)] == {"seed": 0, "draws": np.random.default_rng(0).standard_normal(3).tolist()}
    lines = [r.getMessage() for r in caplog.records if r.name == "benchmarks.sweep"]
    assert len(lines) == 2 and lines[0].startswith("sweep: 1 of 2 tasks (50 %), b/1 in ")
    assert lines[1].startswith("sweep: 2 of 2 tasks (100 %), a/0 in ") and lines[1].endswith(", done")


def test_failed_task_raises_or_is_reported():
    tasks = {i: i for i in range(4)}
    with pytest.raises(SweepError, match=r"^sweep: task 2 failed: ValueError: task 2: refused$"):
        run_sweep(failing_task, tasks)
    errors = {}
    res = run_sweep(failing_task, tasks, on_error=lambda k, e: errors.setdefault(k, str(e)))
    assert res == {0: 0, 1: 10, 3: 30} and errors == {2: "task 2: refused"}


def test_strip_timing():
    a = {"x": 1.0, "t": 0.3, "rows": [{"y": float("nan"), "t": 9.0}]}
    assert strip_timing(a, {"t"}) == {"x": 1.0, "rows": [{"y": "nan"}]}


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_local_cluster_equals_serial_and_pool():
    tasks = _tasks(6)
    serial = run_sweep(seeded_task, tasks)
    assert run_sweep(seeded_task, tasks, workers=2) == serial
    assert run_sweep(seeded_task, tasks, jobs=2) == serial


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_worker_killed_mid_sweep_retried_once(tmp_path):
    """SIGKILL one of two workers while it runs a task: distributed reruns that task on a worker
    that lives; every key comes back exactly once and equal to the serial run."""
    marks = tmp_path / "marks"
    marks.mkdir()
    tasks = _tasks(10, pause=0.4, marks=marks)
    serial = run_sweep(seeded_task, {k: (s, 0.0, None) for k, (s, _, _) in tasks.items()})
    cluster, client = _local_cluster(2)
    try:
        pids = client.run(os.getpid)
        victim = sorted(pids.values())[0]
        killed = {}

        def kill_when_busy():
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                for start in marks.glob(f"*-{victim}.start"):
                    if not start.with_suffix(".end").exists():
                        os.kill(victim, signal.SIGKILL)
                        killed["seed"] = int(start.name.split("-")[0])
                        return
                time.sleep(0.02)

        killer = threading.Thread(target=kill_when_busy, daemon=True)
        killer.start()
        seen = []
        res = run_sweep(seeded_task, tasks, scheduler=client, on_result=lambda k, v: seen.append(k))
        killer.join(timeout=5)
    finally:
        client.close()
        cluster.close()
    assert "seed" in killed, "the worker was never caught running a task"
    assert sorted(seen) == sorted(tasks) and len(seen) == len(set(seen)) == 10  # each key exactly once
    assert {k: strip_timing(v, ()) for k, v in res.items()} == serial
    s = killed["seed"]
    # the killed attempt never ended; the task ran again on another worker and ended there
    assert not (marks / f"{s}-{victim}.end").exists()
    others = [p for p in marks.glob(f"{s}-*.end")]
    assert len(others) == 1 and others[0].name != f"{s}-{victim}.end"


def _closed_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_one_line_error():
    addr = f"tcp://127.0.0.1:{_closed_port()}"
    t0 = time.monotonic()
    with pytest.raises(ConnectionError, match=rf"^--scheduler: cannot reach the Dask scheduler at '{addr}' within"):
        run_sweep(seeded_task, _tasks(2), scheduler=addr)
    assert time.monotonic() - t0 < 15
    with pytest.raises(ValueError, match=r"^--scheduler: a Dask scheduler address tcp://host:port, got 'tcp://nohost'$"):
        run_sweep(seeded_task, _tasks(2), scheduler="tcp://nohost")
    with pytest.raises(ValueError, match=r"^--workers: must be >= 1, got 0$"):
        run_sweep(seeded_task, _tasks(2), workers=0)


@pytest.mark.slow
@pytest.mark.timeout(120)
@pytest.mark.parametrize("module", ["planning", "trajectory", "localizer"])
def test_benchmark_cli_bad_scheduler(module, tmp_path):
    """Each benchmark's command line: one line on stderr naming the flag and the address, exit 1."""
    addr = f"tcp://127.0.0.1:{_closed_port()}"
    args = ["--quick", "--out", str(tmp_path / "out"), "--scheduler", addr]
    if module == "localizer":
        args[2] = str(tmp_path / "out.json")
    p = subprocess.run([sys.executable, "-m", f"benchmarks.{module}", *args], cwd=ROOT, capture_output=True,
                       text=True, timeout=100)  # fmt: skip
    assert p.returncode == 1, p.stderr
    last = p.stderr.strip().splitlines()
    assert last[-1].startswith(f"--scheduler: cannot reach the Dask scheduler at '{addr}' within"), p.stderr
    assert "Traceback" not in p.stderr
    both = subprocess.run([sys.executable, "-m", f"benchmarks.{module}", *args, "--workers", "2"], cwd=ROOT,
                          capture_output=True, text=True, timeout=100)  # fmt: skip
    assert both.returncode != 0 and "--scheduler and --workers: one or the other" in both.stderr
