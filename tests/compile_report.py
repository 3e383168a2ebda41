"""Where the test run's numba compile time goes (a pytest plugin, loaded by ``tests/conftest.py``;
off unless ``--compile-report`` is given).

Each test process (each xdist worker, or the one process without ``-n``) records numba's
``numba:compile`` events of the kernels of ``field``, ``scenes`` and ``planner``: the kernel
(``module:qualname``), the signature, the seconds spent compiling it (inclusive of the callees it
compiled, and exclusive of them), and the test that was running (``<collection>`` while modules
are imported). It also times every outermost ``Dispatcher.compile`` call, which is where
``field/_numba_cache.py``'s cross-process compile lock waits and where numba loads a kernel from
its cache: the seconds in it minus the compile seconds are *waits and cache loads*.

The workers hand their records to the controller (``workeroutput``); the terminal summary then
reports, per worker, the compile seconds, the signatures compiled and the wait/load seconds;
the signatures compiled by more than one process and the seconds of those extra compiles
(*duplicated*); and the kernels and tests with the most compile seconds.
``--compile-report-json=PATH`` also writes every record to ``PATH`` (JSON) at the end, and each
process logs its compile records and test durations as it goes to ``PATH.<worker>.jsonl``
(JSON lines: what an interrupted run leaves).

Example (a cold cache, two workers)::

    NUMBA_CACHE_DIR=$(mktemp -d) python -m pytest -q -n 2 --compile-report --durations=40
"""

from __future__ import annotations

import json
import os
import time
from collections import defaultdict

#: The packages whose kernels are recorded.
_PACKAGES = ("field", "scenes", "planner")
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_PACKAGE_DIRS = tuple(os.path.join(_ROOT, pkg) + os.sep for pkg in _PACKAGES)
#: Rows of the kernel and test tables in the summary.
TOP_ROWS = 15


def pytest_addoption(parser):
    group = parser.getgroup("compile-report", "numba compile time of the test run")
    group.addoption("--compile-report", action="store_true", default=False,
                    help="record numba's compile events per test process and summarise them at the end")  # fmt: skip
    group.addoption("--compile-report-json", default=None, metavar="PATH",
                    help="with --compile-report: also write every compile record to PATH (JSON)")  # fmt: skip


class _Recorder:
    """The compile records of this process (see the module docstring); made a
    ``numba.core.event.Listener`` when the report is on (numba is imported only then)."""

    def __init__(self):
        self.records = []  # [kernel, signature, inclusive s, exclusive s, depth, test, inclusive CPU s]
        self.test = "<collection>"
        self.outer_s = 0.0  # seconds in outermost Dispatcher.compile calls
        self.outer_calls = 0
        self._stack = []  # [start, seconds compiled by callees]
        self._outer_depth = 0
        self.log = None

    # numba.core.event.Listener interface
    def on_start(self, event):
        self._stack.append([time.perf_counter(), 0.0, time.process_time()])

    def on_end(self, event):
        if not self._stack:
            return
        start, inner, cpu_start = self._stack.pop()
        seconds = time.perf_counter() - start
        cpu = time.process_time() - cpu_start
        if self._stack:
            self._stack[-1][1] += seconds
        data = event.data or {}
        disp = data.get("dispatcher")
        py_func = getattr(disp, "py_func", None)
        if py_func is None:
            return
        path = os.path.abspath(py_func.__code__.co_filename)
        if not path.startswith(_PACKAGE_DIRS):
            return
        kernel = f"{py_func.__module__}:{py_func.__qualname__}"
        sig = repr(tuple(data.get("args", ())))  # as tests/kernel_signatures.txt writes it
        self.records.append([kernel, sig, seconds, seconds - inner, len(self._stack), self.test, cpu])
        self.write({"compile": self.records[-1]})

    def write(self, obj):
        """One JSON line to the session's log (``--compile-report-json``: ``PATH.<worker>.jsonl``,
        written as the run goes, so that an interrupted run leaves its records)."""
        if self.log is not None:
            self.log.write(json.dumps(obj) + "\n")
            self.log.flush()

    def wrap_compile(self):
        """Time the outermost ``Dispatcher.compile`` calls (outside every wrapper installed so
        far: the compile lock's wait is inside)."""
        from numba.core import dispatcher

        cls = dispatcher.Dispatcher
        inner = cls.compile
        rec = self

        def compile(self, sig):
            if rec._outer_depth:
                return inner(self, sig)
            rec._outer_depth += 1
            t0 = time.perf_counter()
            try:
                return inner(self, sig)
            finally:
                rec._outer_depth -= 1
                rec.outer_s += time.perf_counter() - t0
                rec.outer_calls += 1

        compile._fisher_compile_report = True
        for attr in ("_fisher_locked", "_fisher_notice"):
            if getattr(inner, attr, False):
                setattr(compile, attr, True)
        cls.compile = compile

    def summary(self):
        top = [r for r in self.records if r[4] == 0]
        return {"records": self.records, "compile_s": sum(r[2] for r in top), "compile_cpu_s": sum(r[6] for r in top),
                "outer_s": self.outer_s, "outer_calls": self.outer_calls}


_RECORDER = None
_RESULTS = {}  # worker id -> summary


def pytest_configure(config):
    global _RECORDER
    if not config.getoption("compile_report"):
        return
    if getattr(config.option, "numprocesses", None) and not hasattr(config, "workerinput"):
        return  # the xdist controller runs no tests: it only collects the workers' records
    from numba.core import event

    import field  # noqa: F401 - installs the packages' compile wrappers first (field/_numba_cache.py)

    class Recorder(_Recorder, event.Listener):
        pass

    _RECORDER = Recorder()
    path = config.getoption("compile_report_json")
    if path:
        wid = getattr(config, "workerinput", {}).get("workerid", "main")
        _RECORDER.log = open(f"{path}.{wid}.jsonl", "w", encoding="utf-8")  # noqa: SIM115 - open for the session
    event.register("numba:compile", _RECORDER)
    _RECORDER.wrap_compile()


def pytest_runtest_protocol(item, nextitem):
    if _RECORDER is not None:
        _RECORDER.test = item.nodeid
    return None


def pytest_runtest_logreport(report):
    if _RECORDER is not None and _RECORDER.log is not None:
        _RECORDER.write({"test": report.nodeid, "when": report.when, "seconds": report.duration,
                         "outcome": report.outcome})  # fmt: skip


def pytest_sessionfinish(session, exitstatus):
    if _RECORDER is None:
        return
    config = session.config
    if hasattr(config, "workerinput"):
        config.workeroutput["fisher_compile_report"] = json.dumps(_RECORDER.summary())
    else:
        _RESULTS["main"] = _RECORDER.summary()


def pytest_testnodedown(node, error):
    out = getattr(node, "workeroutput", None) or {}
    if "fisher_compile_report" in out:
        _RESULTS[out.get("workerid", node.gateway.id)] = json.loads(out["fisher_compile_report"])


def summarise(results):
    """The report's numbers from the per-process summaries ``results`` (process id -> summary):
    a dict with ``workers`` (per process: compile_s, signatures, wait_load_s), ``duplicated_s``,
    ``duplicated`` (signature -> processes), ``kernels`` and ``tests`` (seconds, descending)."""
    workers, by_sig, kernels, tests = {}, defaultdict(list), defaultdict(float), defaultdict(float)
    for wid, res in sorted(results.items()):
        recs = res["records"]
        workers[wid] = {
            "compile_s": res["compile_s"],
            "compile_cpu_s": res.get("compile_cpu_s", 0.0),
            "signatures": len(recs),
            "wait_load_s": max(0.0, res["outer_s"] - res["compile_s"]),
        }
        for kernel, sig, _incl, excl, _depth, test, *_ in recs:
            by_sig[(kernel, sig)].append((wid, excl))
            kernels[kernel] += excl
            tests[test] += excl
    duplicated = {k: v for k, v in by_sig.items() if len(v) > 1}
    dup_s = sum(sum(e for _, e in v) - max(e for _, e in v) for v in duplicated.values())
    return {
        "workers": workers,
        "duplicated_s": dup_s,
        "duplicated": duplicated,
        "kernels": sorted(kernels.items(), key=lambda kv: -kv[1]),
        "tests": sorted(tests.items(), key=lambda kv: -kv[1]),
    }


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not config.getoption("compile_report"):
        return
    tr = terminalreporter
    tr.section("numba compile report")
    if not _RESULTS:
        tr.write_line("no compile records (no test process reported)")
        return
    s = summarise(_RESULTS)
    for wid, w in s["workers"].items():
        tr.write_line(f"{wid}: compiled {w['signatures']} signatures in {w['compile_s']:.1f} s "
                      f"({w['compile_cpu_s']:.1f} s CPU); "
                      f"{w['wait_load_s']:.1f} s waiting for another process or loading from the cache")  # fmt: skip
    total = sum(w["compile_s"] for w in s["workers"].values())
    tr.write_line(f"all processes: {total:.1f} s compiling; duplicated (compiled by more than one process): "
                  f"{len(s['duplicated'])} signatures, {s['duplicated_s']:.1f} s")  # fmt: skip
    tr.write_line("kernels with the most compile seconds (exclusive of callees, all processes):")
    for kernel, sec in s["kernels"][:TOP_ROWS]:
        tr.write_line(f"  {sec:7.1f} s  {kernel}")
    tr.write_line("tests whose compiles took the most seconds:")
    for test, sec in s["tests"][:TOP_ROWS]:
        tr.write_line(f"  {sec:7.1f} s  {test}")
    path = config.getoption("compile_report_json")
    if path:
        with open(path, "w", encoding="utf-8") as f:
            json.dump(_RESULTS, f)
        tr.write_line(f"records written to {path}")
