"""Cold start: the first ``python -m planner run room`` / ``optimize room`` after a fresh install.

For each command, in a fresh temporary ``NUMBA_CACHE_DIR`` (nothing compiled yet, as on a fresh
install), the command runs in a subprocess (``--out`` in a temporary folder) twice: cold (every
kernel compiles) and warm (every kernel loads from the cache). Reported per command:

- ``cold_s``, ``warm_s``: end-to-end wall time of the subprocess (interpreter start included);
  ``cold_cpu_s``, ``warm_cpu_s``: its CPU time (user + system; less sensitive to a busy machine);
- ``compile_share_s = cold_s - warm_s`` and ``compile_share``: its fraction of ``cold_s``;
- ``compile_events_s``: numba's own compile time in the cold child, from its event API
  (``numba.core.event``, ``numba:compile``), and ``kernels``: per dispatcher the time spent in
  its compile *itself* (``self_s``: nested compiles of its callees subtracted, so the entries add
  up to ``compile_events_s``) and inclusive of them (``inclusive_s``), largest first;
- ``target_s`` and ``held``: the issue's targets (``run room`` 10 s, ``optimize room`` 20 s cold).

    python -m benchmarks.cold_start                  # both commands -> benchmarks/results/cold_start.json
    python -m benchmarks.cold_start --quick          # smoke run: ``python -m planner list`` only

Times depend on the machine's load: the result records the load average before and after and
the number of cores; compare runs made under the same load.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

log = logging.getLogger("cold_start")

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "cold_start.json"

#: The measured commands (``python -m planner`` arguments; ``--out`` in a temporary folder is
#: added where the last entry is True) and their cold end-to-end targets (s).
COMMANDS = {"run room": (["run", "room"], 10.0, True), "optimize room": (["optimize", "room"], 20.0, True)}
#: ``--quick``: a command that starts the package without planning.
QUICK_COMMANDS = {"list": (["list"], None, False)}
#: Longest a child may run (s) before it counts as failed.
CHILD_TIMEOUT_S = 900.0
#: Kernels listed per command (the largest ``self_s``).
TOP_KERNELS = 25


# ----------------------------------------------------------------------------------------------
# the child: the command with numba's compile events recorded
# ----------------------------------------------------------------------------------------------


def _dispatcher_name(dispatcher):
    f = getattr(dispatcher, "py_func", None)
    if f is None:
        return repr(dispatcher)
    return f"{f.__module__}.{f.__qualname__}"


def compile_listener():
    """A ``numba.core.event.Listener`` and its record: ``{name: [self_s, inclusive_s, count]}``.

    Compiles nest (a kernel's callees compile inside its compile): a stack of open compiles
    subtracts each nested compile from its parent's ``self_s``, so the ``self_s`` add up to the
    time spent compiling."""
    from numba.core import event

    record = {}

    class Listener(event.Listener):
        def __init__(self):
            self.stack = []  # [start, nested seconds]

        def on_start(self, ev):
            self.stack.append([time.perf_counter(), 0.0])

        def on_end(self, ev):
            if not self.stack:
                return
            start, nested = self.stack.pop()
            total = time.perf_counter() - start
            if self.stack:
                self.stack[-1][1] += total
            entry = record.setdefault(_dispatcher_name(ev.data["dispatcher"]), [0.0, 0.0, 0])
            entry[0] += total - nested
            entry[1] += total
            entry[2] += 1

    return Listener(), record


def child(record_path, argv):
    """Run ``python -m planner argv`` in this process with the compile listener; write the
    record (JSON) to ``record_path``; return the command's exit status."""
    import runpy

    from numba.core import event

    listener, record = compile_listener()
    event.register("numba:compile", listener)
    sys.argv = ["planner"] + list(argv)
    status = 0
    try:
        runpy.run_module("planner", run_name="__main__", alter_sys=True)
    except SystemExit as e:
        status = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        Path(record_path).write_text(json.dumps(record))
    return status


# ----------------------------------------------------------------------------------------------
# the parent
# ----------------------------------------------------------------------------------------------


def _cpu_children():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_once(argv, cache, work, tag, with_out=True):
    """One child run of ``python -m planner argv --out work/tag`` (no ``--out`` unless
    ``with_out``) with ``NUMBA_CACHE_DIR=cache``: ``{wall_s, cpu_s, returncode, compile_record}``."""
    record = work / f"{tag}.compile.json"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    env.pop("NUMBA_DISABLE_JIT", None)
    cmd = [sys.executable, "-m", "benchmarks.cold_start", "--child", str(record), "--", *argv]
    if with_out:
        cmd += ["--out", str(work / tag)]
    cpu0 = _cpu_children()
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=CHILD_TIMEOUT_S)
        rc, err = proc.returncode, proc.stderr
    except subprocess.TimeoutExpired:
        rc, err = None, f"timed out after {CHILD_TIMEOUT_S:.0f} s"
    wall = time.perf_counter() - t0
    cpu = _cpu_children() - cpu0
    try:
        rec = json.loads(record.read_text())
    except (OSError, ValueError):
        rec = {}
    if rc != 0:
        log.warning("%s (%s) exited with %s: %s", " ".join(argv), tag, rc, (err or "").strip()[-500:])
    return {"wall_s": wall, "cpu_s": cpu, "returncode": rc, "compile_record": rec}


def measure(name, argv, target_s, with_out=True):
    """Cold then warm run of one command in a fresh cache folder; the command's result entry."""
    with tempfile.TemporaryDirectory(prefix="cold_start_") as tmp:
        work = Path(tmp)
        cache = work / "numba_cache"
        cache.mkdir()
        cold = run_once(argv, cache, work, "cold", with_out)
        warm = run_once(argv, cache, work, "warm", with_out)
    rec = cold["compile_record"]
    events = sum(v[0] for v in rec.values())
    kernels = sorted(({"kernel": k, "self_s": round(v[0], 3), "inclusive_s": round(v[1], 3), "compiles": v[2]}
                      for k, v in rec.items()), key=lambda e: -e["self_s"])  # fmt: skip
    share = cold["wall_s"] - warm["wall_s"]
    out = {
        "command": "python -m planner " + " ".join(argv) + (" --out DIR" if with_out else ""),
        "cold_s": round(cold["wall_s"], 3), "warm_s": round(warm["wall_s"], 3),
        "cold_cpu_s": round(cold["cpu_s"], 3), "warm_cpu_s": round(warm["cpu_s"], 3),
        "compile_share_s": round(share, 3),
        "compile_share": round(share / cold["wall_s"], 4) if cold["wall_s"] > 0 else None,
        "compile_events_s": round(events, 3),
        "warm_compile_events_s": round(sum(v[0] for v in warm["compile_record"].values()), 3),
        "dispatchers_compiled": len(rec),
        "returncode_cold": cold["returncode"], "returncode_warm": warm["returncode"],
        "target_s": target_s,
        "held": None if target_s is None else bool(cold["returncode"] == 0 and cold["wall_s"] <= target_s),
        "kernels": kernels[:TOP_KERNELS],
    }  # fmt: skip
    log.info("%s: cold %.1f s (cpu %.1f), warm %.1f s (cpu %.1f), compile share %.1f s (%.0f %%), "
             "numba compile events %.1f s in %d dispatchers", name, out["cold_s"], out["cold_cpu_s"], out["warm_s"],
             out["warm_cpu_s"], share, 100 * (out["compile_share"] or 0), events, len(rec))  # fmt: skip
    for k in kernels[:10]:
        log.info("  %7.2f s self, %7.2f s inclusive  %s", k["self_s"], k["inclusive_s"], k["kernel"])
    return out


def versions():
    """:func:`planner.versions` (what a result records) plus llvmlite, numba's compiler."""
    import importlib.metadata as md

    from planner import versions as planner_versions

    res = planner_versions()
    try:
        res["llvmlite"] = md.version("llvmlite")
    except md.PackageNotFoundError:
        res["llvmlite"] = None
    return res


def _git_revision():
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                              cwd=ROOT).stdout.strip() or None  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--child"]:
        if len(argv) < 3 or argv[2] != "--":
            raise SystemExit("usage: python -m benchmarks.cold_start --child RECORD.json -- PLANNER_ARGS...")
        return child(argv[1], argv[3:])
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: `python -m planner list` only")
    ap.add_argument("--commands", nargs="+", choices=sorted(COMMANDS), default=None,
                    help="measure only these commands (default: all)")
    ap.add_argument("--out", default=None, help=f"result JSON (default: {DEFAULT_OUT.relative_to(ROOT)})")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    from field.atomic import atomic_write

    if args.quick:
        commands = QUICK_COMMANDS
    else:
        commands = {k: v for k, v in COMMANDS.items() if args.commands is None or k in args.commands}
    load_before = list(os.getloadavg())
    results = {name: measure(name, cmd, target, with_out) for name, (cmd, target, with_out) in commands.items()}
    res = {
        "benchmark": "cold_start", "quick": bool(args.quick), "revision": _git_revision(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpu_count": os.cpu_count(),
                    "load_average_before": load_before, "load_average_after": list(os.getloadavg())},
        "versions": versions(), "commands": results,
    }  # fmt: skip
    out = Path(args.out) if args.out else DEFAULT_OUT
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(out, json.dumps(res, indent=1) + "\n")
    log.info("wrote %s", out)
    return res


if __name__ == "__main__":
    r = main()
    sys.exit(r if isinstance(r, int) else 0)
