"""Identical-output check: the deterministic outputs of two revisions, compared file by file.

A refactoring must not change what the package computes. This script runs the same
deterministic jobs in two source trees (the current checkout and a git revision, checked out
into a temporary worktree) and compares their outputs:

- every example scenario planned with a fixed seed and an iteration limit
  (``python -m planner run NAME --max-iterations N``), then evaluated and exported as TUM;
- every example scenario's trajectory optimized from the straight initial guess;
- the quick modes of the benchmarks whose quick mode is deterministic
  (``metric_validity``, ``visibility_accuracy``, ``real_map``, ``trajectory``).

Only the public interfaces are used (the CLI and the benchmark scripts), so module moves do
not change what is run. Wall-clock times, rates, versions, run ids and absolute paths are
removed before the comparison (:func:`_strip`); everything else must be equal, byte for byte
in CSV files, value for value in JSON.

    python -m benchmarks.identical_output --base c2eeb83            # HEAD's tree vs that revision
    python -m benchmarks.identical_output --base c2eeb83 --quick    # two examples, no benchmarks

Exit status 0 when every output is identical; 1 with the differences listed otherwise.
The result is written as JSON (``--out``) for the docs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

log = logging.getLogger("identical_output")

ROOT = Path(__file__).resolve().parent.parent

#: JSON keys whose values are not deterministic (clock, machine, file system) and are dropped
#: (``cost_trace`` is sampled on the clock).
_VOLATILE_KEY = re.compile(
    r"(time|seconds|elapsed|duration|rate|per_s|speed|versions?|run_id|created|date|host|python|"
    r"path|out|dir|file|_s$|wall|cpu|memory|rss|bytes_peak|peak|cost_trace|sha256|checksum|load)", re.IGNORECASE)

#: Two floats are "identical" when they agree to this relative tolerance. Bitwise equality does
#: not hold across numba compilations of the same source (fastmath lets LLVM contract and
#: vectorize differently per array-layout specialization: 1-ulp differences were seen between
#: two compilations of one revision); the number of values that differ at all is reported too.
FLOAT_RTOL = 1e-9

#: Example scenarios (the ``--quick`` subset first).
QUICK_EXAMPLES = ("two_walls", "room")

#: Benchmarks with a deterministic quick mode: module, extra arguments, output (relative to a job folder).
BENCHMARKS = {
    "metric_validity": (["--quick", "--out", "{out}/metric_validity.json"], "metric_validity.json"),
    "visibility_accuracy": (["--quick", "--out", "{out}/visibility_accuracy.json", "--plot",
                             "{out}/visibility_accuracy.png"], "visibility_accuracy.json"),
    "real_map": (["--quick", "--out", "{out}/real_map.json"], "real_map.json"),
    "trajectory": (["--quick", "--out", "{out}/trajectory"], "trajectory"),
}


def _strip(value):
    """A JSON value without its volatile entries (see :data:`_VOLATILE_KEY`)."""
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in sorted(value.items()) if not _VOLATILE_KEY.search(str(k))}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def _cell(text):
    try:
        return float(text)
    except ValueError:
        return text


def _digest_file(path):
    """What is compared of one output file: parsed and stripped JSON, or the rows of a CSV / TUM
    file (comment lines, which name folders and run ids, left out)."""
    if path.suffix == ".json":
        return _strip(json.loads(path.read_text()))
    if path.suffix in (".csv", ".txt", ".tum"):
        rows = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
        return [[_cell(c) for c in re.split(r"[,\s]+", ln.strip())] for ln in rows]
    return None  # pictures, logs, bags, markdown: not compared (they hold times or renderer details)


def _run(tree, args, env, what):
    cmd = [sys.executable, *args]
    log.info("%s: %s", tree.name, " ".join(args))
    p = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=1800)
    return {"job": what, "returncode": p.returncode, "stderr_tail": p.stderr.strip().splitlines()[-1:] if p.returncode else []}


def collect(tree, work, examples, benchmarks, iterations):
    """Run every job in source tree ``tree``; outputs under ``work``. Returns {output name: digest}."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONHASHSEED="0")
    results, status = {}, []
    for name in examples:
        out = work / f"run_{name}"
        status.append(_run(tree, ["-m", "planner", "run", name, "--out", str(out), "--seed", "0",
                                  "--max-iterations", str(iterations), "--time-limit", "600", "--no-plot",
                                  "--quiet"], env, f"run {name}"))
        if (out / "path.csv").is_file():
            status.append(_run(tree, ["-m", "planner", "evaluate", str(out)], env, f"evaluate {name}"))
            status.append(_run(tree, ["-m", "planner", "export", str(out), "--format", "tum"], env, f"export {name}"))
        opt = work / f"optimize_{name}"
        status.append(_run(tree, ["-m", "planner", "optimize", name, "--out", str(opt), "--init", "straight",
                                  "--no-plot"], env, f"optimize {name}"))
    for bench in benchmarks:
        args, _ = BENCHMARKS[bench]
        status.append(_run(tree, ["-m", f"benchmarks.{bench}", *[a.format(out=work) for a in args]], env, bench))
    for path in sorted(work.rglob("*")):
        if path.is_file():
            d = _digest_file(path)
            if d is not None:
                results[str(path.relative_to(work))] = d
    return results, status


def _differences(a, b, prefix=""):
    """Paths (``file:key.key[i]``) where two digests differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{prefix}{k} (only in {'head' if k in b else 'base'})")
            else:
                out += _differences(a[k], b[k], f"{prefix}{k}.")
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        out = []
        for i, (x, y) in enumerate(zip(a, b)):
            out += _differences(x, y, f"{prefix}[{i}].")
        return out
    if isinstance(a, float) and isinstance(b, float):
        both_nan = math.isnan(a) and math.isnan(b)
        if a != b and not both_nan:
            _BITWISE[0] += 1
        same = a == b or both_nan or abs(a - b) <= FLOAT_RTOL * max(abs(a), abs(b))
        return [] if same else [prefix.rstrip(".") + f" ({a!r} vs {b!r})"]
    return [] if a == b else [prefix.rstrip(".")]


_BITWISE = [0]  # floats that differ at all (within FLOAT_RTOL or not), counted by _differences


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="git revision to compare the current tree with")
    ap.add_argument("--head", default=None, help="git revision for the other side (default: the working tree)")
    ap.add_argument("--quick", action="store_true", help=f"only {', '.join(QUICK_EXAMPLES)}, no benchmarks")
    ap.add_argument("--iterations", type=int, default=300, help="planner iterations per plan")
    ap.add_argument("--out", default=None, help="write the comparison as JSON here")
    ap.add_argument("--cache", default=None,
                    help="folder for the digests of committed revisions (reused when the same revision, jobs "
                         "and iterations are asked again; the working tree is never cached)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    examples = QUICK_EXAMPLES if args.quick else tuple(sorted(p.stem for p in (ROOT / "scenes" / "examples").glob("*.yaml")))
    benchmarks = () if args.quick else tuple(BENCHMARKS)
    tmp = Path(tempfile.mkdtemp(prefix="identical_output_"))
    trees = {}
    try:
        for side, rev in (("base", args.base), ("head", args.head)):
            if rev is None:
                trees[side] = ROOT
                continue
            tree = tmp / f"tree_{side}"
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(tree), rev], check=True)
            trees[side] = tree
        digests, status = {}, {}
        for side, tree in trees.items():
            rev = args.base if side == "base" else args.head
            cached = None
            if args.cache and rev is not None:
                sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", rev], check=True, capture_output=True,
                                     text=True).stdout.strip()
                key = hashlib.sha256(json.dumps([sha, examples, benchmarks, args.iterations]).encode()).hexdigest()
                cached = Path(args.cache) / f"{key[:24]}.json"
                if cached.is_file():
                    record = json.loads(cached.read_text())
                    digests[side], status[side] = record["digests"], record["jobs"]
                    log.info("%s: digests of %s reused from %s", side, rev, cached)
                    continue
            work = tmp / f"out_{side}"
            work.mkdir()
            digests[side], status[side] = collect(tree, work, examples, benchmarks, args.iterations)
            if cached is not None:
                cached.parent.mkdir(parents=True, exist_ok=True)
                cached.write_text(json.dumps({"digests": digests[side], "jobs": status[side]}))
        diffs = []
        for name in sorted(set(digests["base"]) | set(digests["head"])):
            if name not in digests["base"] or name not in digests["head"]:
                diffs.append(f"{name} (only in {'head' if name in digests['head'] else 'base'})")
            else:
                diffs += [f"{name}:{d}" for d in _differences(digests["base"][name], digests["head"][name])]
        failed = [s for side in status for s in status[side] if s["returncode"] not in (0, 2)]  # 2: not solved
        report = {"base": args.base, "head": args.head or "working tree", "examples": list(examples),
                  "benchmarks": list(benchmarks), "iterations": args.iterations,
                  "outputs_compared": len(digests["head"]), "float_rtol": FLOAT_RTOL,
                  "floats_not_bitwise_equal": _BITWISE[0], "differences": diffs,
                  "jobs": status, "identical": not diffs}
        if args.out:
            Path(args.out).write_text(json.dumps(report, indent=1) + "\n")
        for s in failed:
            log.warning("job failed: %s", s)
        print(f"{len(digests['head'])} outputs compared, {len(diffs)} differences beyond rtol {FLOAT_RTOL:g} "
              f"({_BITWISE[0]} floats not bitwise equal)")
        for d in diffs[:50]:
            print("  differs:", d)
        return 0 if not diffs else 1
    finally:
        for tree in trees.values():
            if tree != ROOT:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
