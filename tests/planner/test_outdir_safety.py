"""Result folders never lose a user's file, writers take turns, and the CLI answers in one line.

``--out`` (``run``/``optimize``, ``PlanResult.save``, ``TrajectoryResult.save``,
``write_run_folder``) is a new folder or a result folder of ours; an earlier run is replaced only
with ``--force``/``force=True``; files that no run wrote are never deleted. Every case here fails
on the code before the change (the old code wrote into any folder, had no ``force``, no lock).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from itertools import product

import pytest

from planner.cli import main
from tests.helpers import ROOT, run_bounded, small_two_walls_yaml

SMALL = small_two_walls_yaml(landmarks=300, max_iterations=40)

#: Files whose names a run writes, with a user's content.
USER_FILES = {"view.html": "<p>my own page</p>", "localization.json": "{\"mine\": 1}",
              "trajectory.csv": "t,x\n0,1\n", "notes.txt": "do not delete"}  # fmt: skip


@pytest.fixture(scope="module")
def small_yaml(tmp_path_factory):
    p = tmp_path_factory.mktemp("scn") / "small.yaml"
    p.write_text(SMALL)
    return p


@pytest.fixture(scope="module")
def results(small_yaml):
    from planner import plan

    return plan(small_yaml, seed=1), plan(small_yaml, seed=2, max_iterations=30)


def _put(folder, files):
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name).write_text(text)


def _contents(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def _cli(capsys, *argv):
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _one_complete_run(folder):
    """The folder holds exactly one run's files, each matching ``result.json``'s digest."""
    import hashlib

    meta = json.loads((folder / "result.json").read_text())
    assert sorted(p.name for p in folder.iterdir()) == sorted({*meta["files"], "result.json"})
    for name, digest in meta["files"].items():
        assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == digest, name
    return meta


# ----------------------------------------------------------------------------- which folders
def test_empty_out_is_refused_and_the_current_folders_files_are_untouched(small_yaml, results, tmp_path,
                                                                             monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _put(tmp_path, USER_FILES)
    before = _contents(tmp_path)
    t0 = time.perf_counter()
    code, out, err = _cli(capsys, "run", small_yaml, "--out", "", "--quiet")
    assert (code, out) == (1, "")
    assert err == "error: --out: must name a folder for the run, got '' (an empty name would write into the " \
                  "current folder)\n"
    assert time.perf_counter() - t0 < 5.0  # refused before planning
    for out_dir in (".", str(tmp_path)):
        code, out, err = _cli(capsys, "run", small_yaml, "--out", out_dir, "--quiet", "--force")
        assert code == 1 and err == f"error: --out: {out_dir} is the current folder; give a new folder for the run\n"
    with pytest.raises(ValueError, match=r"^--out: must name a folder for the run, got ''"):
        results[0].save("", plot=False, force=True)
    assert _contents(tmp_path) == before


def test_a_foreign_folder_is_refused_even_with_force(small_yaml, results, tmp_path, capsys):
    d = tmp_path / "mine"
    _put(d, {"view.html": USER_FILES["view.html"], "notes.txt": USER_FILES["notes.txt"]})
    before = _contents(d)
    for command, force in product((("run", small_yaml, "--quiet"), ("optimize", "room")), ((), ("--force",))):
        t0 = time.perf_counter()
        code, out, err = _cli(capsys, *command, "--out", d, *force)
        assert code == 1 and err == (f"error: --out: {d} is a folder that is not a result folder of the planner "
                                     "(no result.json); give a new folder for the run\n"), command  # fmt: skip
        assert time.perf_counter() - t0 < 5.0  # before planning / optimizing
    # a result.json that is not our run record (no run_id / files) does not make the folder ours
    (d / "result.json").write_text('{"n_poses": 3}')
    before["result.json"] = b'{"n_poses": 3}'
    with pytest.raises(ValueError, match=r"its result\.json is not a run record of the planner"):
        results[0].save(d, plot=False, force=True)
    assert _contents(d) == before


def test_a_result_folder_with_a_users_file_is_refused_even_with_force(results, tmp_path):
    a, b = results
    d = tmp_path / "res"
    a.save(d, plot=False)
    (d / "notes.txt").write_text("mine")
    (d / "localization.json").write_text(USER_FILES["localization.json"])  # not written by evaluate
    before = _contents(d)
    with pytest.raises(ValueError, match=rf"^--out: {d} is a result folder that also holds files no run wrote "
                                         r"\(localization\.json, notes\.txt\); they are never deleted"):
        b.save(d, plot=False, force=True)
    assert _contents(d) == before


def test_our_result_folder_is_replaced_only_with_force(small_yaml, results, tmp_path, capsys):
    a, b = results
    d = tmp_path / "res"
    a.save(d, plot=False)
    first = json.loads((d / "result.json").read_text())
    # an evaluation of run a (planner evaluate's file) and its 3D view (planner view's) are ours
    (d / "localization.json").write_text(json.dumps({"result_dir": str(d), "run_id": first["run_id"]}, indent=2))
    (d / "view.html").write_text("<html>\n<head><title>small: 3D view</title></head></html>")
    before = _contents(d)
    message = f"--out: {d} already holds run {first['run_id']}; pass --force (force=True) to replace it"
    with pytest.raises(ValueError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
        b.save(d, plot=False)
    for command in (("run", small_yaml, "--quiet", "--no-plot"), ("optimize", "room", "--no-plot")):
        t0 = time.perf_counter()
        code, out, err = _cli(capsys, *command, "--out", d)
        assert code == 1 and err.startswith(f"error: {message}") and err.count("\n") == 1, command
        assert time.perf_counter() - t0 < 5.0  # before planning / optimizing
    assert _contents(d) == before
    code, out, err = _cli(capsys, "run", small_yaml, "--out", d, "--quiet", "--no-plot", "--force", "--seed", "5")
    assert code == 0, err
    meta = _one_complete_run(d)
    assert meta["run_id"] != first["run_id"] and meta["seed"] == 5
    assert not (d / "localization.json").exists() and not (d / "view.html").exists()
    # an empty existing folder (mktemp -d) is as good as a new one
    empty = tmp_path / "empty"
    empty.mkdir()
    b.save(empty, plot=False)
    assert _one_complete_run(empty)["seed"] == 2


# ----------------------------------------------------------------------------- writers take turns
def test_concurrent_writers_are_serialized_and_leave_one_complete_run(results, tmp_path, monkeypatch):
    from planner.results.result import write_run_folder

    d = tmp_path / "out"
    real_replace = os.replace

    def slow_replace(src, dst):  # widen every window between the renames
        time.sleep(0.02)
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", slow_replace)
    n = 4
    barrier = threading.Barrier(n)
    outcome = {}

    def writer(i, force):
        files = {"path.csv": f"run {i}\n".encode() * 50, "scenario.yaml": f"writer: {i}\n".encode(),
                 **({"plan.png": b"png %d" % i} if i % 2 else {})}  # fmt: skip
        barrier.wait()
        try:
            write_run_folder(d, files, {"seed": i}, force=force)
            outcome[i] = "ok"
        except ValueError as exc:
            outcome[i] = str(exc)

    write_run_folder(d, {"path.csv": b"first\n", "plan.png": b"old"}, {"seed": -1})
    threads = [threading.Thread(target=writer, args=(i, True)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert outcome == dict.fromkeys(range(n), "ok")  # each waited for the lock, then replaced the run
    meta = _one_complete_run(d)
    assert meta["seed"] in range(n) and (d / "path.csv").read_bytes() == f"run {meta['seed']}\n".encode() * 50
    # without force into a new folder: the first writer wins, the others are refused with one line
    d = tmp_path / "new"
    barrier = threading.Barrier(n)
    outcome.clear()
    threads = [threading.Thread(target=writer, args=(i, False)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    meta = _one_complete_run(d)
    refused = {i: m for i, m in outcome.items() if m != "ok"}
    assert [i for i, m in outcome.items() if m == "ok"] == [meta["seed"]] and len(refused) == n - 1
    assert all(m.startswith(f"--out: {d} already holds run {meta['run_id']}; pass --force") for m in refused.values())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_writer_refuses_after_waiting_for_a_held_lock(results, tmp_path, monkeypatch):
    import planner.limits
    from planner.results.result import folder_lock

    monkeypatch.setattr(planner.limits, "OUT_LOCK_TIMEOUT_S", 0.3)
    d = tmp_path / "out"
    with folder_lock(d):
        t0 = time.perf_counter()
        with pytest.raises(TimeoutError, match=rf"^--out: {d} is being written by another process \(its lock on "
                                               rf"{tmp_path} was held for more than 0\.3 s\)"):
            results[0].save(d, plot=False)
        assert 0.3 <= time.perf_counter() - t0 < 3.0
    assert not d.exists()
    results[0].save(d, plot=False)
    _one_complete_run(d)


_KILLED_WRITER = r"""
import os, signal, sys
from planner.results.result import write_run_folder
real = os.replace
calls = []
def dying_replace(src, dst):
    calls.append(dst)
    if len(calls) == 3:  # the journal, path.csv: then SIGKILL between the renames
        os.kill(os.getpid(), signal.SIGKILL)
    return real(src, dst)
os.replace = dying_replace
write_run_folder(sys.argv[1], {"path.csv": b"new", "trajectory.csv": b"t", "scenario.yaml": b"y"}, {"seed": 9},
                 force=True)
"""


@pytest.mark.slow
def test_stale_temporaries_of_a_killed_writer_are_cleaned_by_the_next(results, tmp_path):
    a, b = results
    d = tmp_path / "out"
    a.save(d, plot=True)
    code = _KILLED_WRITER.replace("sys.argv[1]", repr(str(d)))
    proc = run_bounded(code)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    left = [p for p in tmp_path.iterdir() if p.name.startswith(".out.") and p.name.endswith(".tmp")]
    assert len(left) == 1 and left[0].is_dir()  # the killed writer's temporary folder
    assert not (d / "result.json").exists()  # the old run was withdrawn, the new one never completed
    # an interrupted atomic write of evaluate's inside the folder; a user's look-alikes next to it stay
    (d / ".localization.json.ab12cd34.tmp").write_text("{")
    _put(tmp_path / ".out.userstuf.tmp", {"thesis.tex": "mine"})  # not only run files: not ours
    _put(tmp_path / ".out.notes.tmp", {"path.csv": "x"})  # not a temporary name of ours
    b.save(d, plot=False)  # no complete run there: no --force needed
    meta = _one_complete_run(d)
    assert meta["seed"] == 2
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == [".out.notes.tmp",
                                                                                  ".out.userstuf.tmp"]


@pytest.mark.slow
def test_evaluate_refuses_to_write_beside_a_newer_run(results, tmp_path, monkeypatch):
    import planner.evaluation.evaluate as ev_mod

    a, b = results
    d = tmp_path / "res"
    a.save(d, plot=False)
    first = json.loads((d / "result.json").read_text())
    real = ev_mod.evaluate_path

    def evaluate_while_a_run_replaces_the_folder(*args, **kwargs):
        out = real(*args, **kwargs)
        b.save(d, plot=False, force=True)  # a `run --force` into the folder while evaluate works
        return out

    monkeypatch.setattr(ev_mod, "evaluate_path", evaluate_while_a_run_replaces_the_folder)
    second = None
    with pytest.raises(ValueError) as info:
        ev_mod.evaluate_result_dir(d)
    second = json.loads((d / "result.json").read_text())["run_id"]
    assert str(info.value) == (f"result_dir: {d} now holds run {second}, not run {first['run_id']} that was "
                               "evaluated (written meanwhile); localization.json not written, evaluate again")
    assert not (d / "localization.json").exists()
    _one_complete_run(d)
    monkeypatch.undo()
    ev_mod.evaluate_result_dir(d)  # the folder's own run: written
    loc = json.loads((d / "localization.json").read_text())
    assert loc["run_id"] == second and loc["result_dir"] == str(d)


# ----------------------------------------------------------------------------- the CLI's one line
@pytest.mark.slow
def test_sigint_while_planning_is_one_line_exit_130(small_yaml, tmp_path):
    out = tmp_path / "r"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # Ctrl-C as in a shell: SIGINT at its default in the child (a test process that ignores it, as
    # a Dask cluster started earlier in this worker may leave it, would hand SIG_IGN down, and Python
    # then never raises KeyboardInterrupt)
    proc = subprocess.Popen([sys.executable, "-m", "planner", "run", str(small_yaml), "--out", str(out),
                             "--time-limit", "60", "--max-iterations", "100000000"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    try:
        first = proc.stderr.readline()  # the first progress line: planning is under way
        if first.startswith("compiling the field kernels once"):  # a cold numba cache announces itself first
            first = proc.stderr.readline()
        assert first.startswith("[planner]"), first
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert stdout == "" and stderr.endswith("interrupted\n") and "Traceback" not in stderr, stderr
    assert [ln for ln in stderr.splitlines() if not ln.startswith("[planner]")] == ["interrupted"]
    assert not out.exists()


def test_deeply_nested_result_json_is_one_line(results, tmp_path, capsys):
    d = tmp_path / "res"
    results[0].save(d, plot=False)
    (d / "result.json").write_text('{"n_poses": 1, "deep": ' + "[" * 200_000 + "]" * 200_000 + "}")
    code, out, err = _cli(capsys, "evaluate", d)
    assert code == 1, err
    assert err == f"error: result_dir: {d / 'result.json'} is nested too deeply to be a result.json written by the planner\n"


def test_long_messages_keep_their_cause():
    from planner.cli import _one_line
    from planner.limits import MAX_ERROR_LINE_CHARS

    short = "field.path: " + "x" * 600 + ": the store was written from every voxel of another scenario"
    assert _one_line(ValueError(short + "\nsecond line")) == short  # the whole first line
    long = "landmarks.path: " + "0123456789" * 500 + " is refused: the cause is here"
    line = _one_line(ValueError(long))
    assert len(line) == MAX_ERROR_LINE_CHARS
    assert line.startswith("landmarks.path: 0123456789") and line.endswith(" is refused: the cause is here")
    import re

    m = re.search(r" \[\.\.\. (\d+) characters left out \.\.\.\] ", line)
    assert m and int(m.group(1)) == len(long) - (len(line) - len(m.group(0)))


# ----------------------------------------------------------------------------- pictures
def test_a_mathtext_name_saves_every_file_and_a_failed_picture_loses_nothing(results, tmp_path, monkeypatch,
                                                                              caplog):
    from planner.results.result import PlanResult

    a, _ = results
    named = dataclasses.replace(a, name=r"$\undefinedmacro{x}$ costs $5 and $2")
    d = named.save(tmp_path / "math")
    meta = _one_complete_run(d)
    assert set(meta["files"]) == {"path.csv", "scenario.yaml", "plan.png"} and "missing_pictures" not in meta
    assert (d / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    def broken(self, dpi=110):
        raise RuntimeError("no font\nsecond line")

    monkeypatch.setattr(PlanResult, "render_png", broken)
    with caplog.at_level(logging.WARNING, logger="planner.results.result"):
        d = a.save(tmp_path / "nopic")
    meta = _one_complete_run(d)
    assert set(meta["files"]) == {"path.csv", "scenario.yaml"}
    assert meta["missing_pictures"] == {"plan.png": "RuntimeError: no font"}
    assert "plan.png: the picture could not be rendered (RuntimeError: no font); the run is saved without it" \
        in caplog.text
