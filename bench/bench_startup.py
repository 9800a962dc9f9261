"""Start-up time of the `clao` command: wall time of whole processes, warm file cache.

Runs `clao --help`, `clao validate <a packaged graph>` and `clao graph show ssao`, each
once to warm the file cache and then --runs times (default 5), and prints the median and
the range with the target beside it. The targets were set on a Zen 5 machine; the CPU
model is printed, since a slower CPU takes longer for the same imports.

    python bench/bench_startup.py [--runs 5] [--graph graphs/gtao.yaml]

`clao` is the console script beside this Python when there is one, else `python -m clao`.
The commands may write bytecode (`__pycache__`, and the stage index there) whatever
$PYTHONDONTWRITEBYTECODE says, so that the warm-up leaves what an installed clao has;
otherwise a fresh checkout would compile clao's modules on every run.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from clao.runtimes import cpu_identity

ROOT = Path(__file__).resolve().parent.parent

# (label, arguments after `clao`, target median in seconds)
COMMANDS = [
    ("clao --help", ["--help"], 0.25),
    ("clao validate {graph}", ["validate", "{graph}"], 0.5),
    ("clao graph show ssao", ["graph", "show", "ssao"], 0.6),
]


def clao_command() -> list[str]:
    script = Path(sys.executable).with_name("clao")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "clao"]


def wall_times(cmd: list[str], runs: int, env: dict) -> list[float]:
    times = []
    for k in range(runs + 1):            # the first run warms the file and bytecode caches
        t0 = time.perf_counter()
        res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
        elapsed = time.perf_counter() - t0
        if res.returncode != 0:
            sys.exit(f"{' '.join(cmd)} failed (exit {res.returncode}): {res.stderr.strip()}")
        if k:
            times.append(elapsed)
    return times


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="timed runs per command (default 5)")
    ap.add_argument("--graph", default="graphs/gtao.yaml",
                    help="the graph file `clao validate` checks (default graphs/gtao.yaml)")
    args = ap.parse_args()
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    clao = clao_command()
    print(f"CPU: {cpu_identity()} (vendor / family / model / name); Python {sys.version.split()[0]}; "
          f"command: {' '.join(clao)}")
    print(f"median of {args.runs} runs after one warm-up, wall time")
    print(f"  {'command':<32} {'median':>8} {'min':>7} {'max':>7}  target")
    for label, argv, target in COMMANDS:
        argv = [a.format(graph=args.graph) for a in argv]
        times = wall_times(clao + argv, args.runs, env)
        median = statistics.median(times)
        verdict = "met" if median < target else "missed"
        print(f"  {label.format(graph=args.graph):<32} {median:7.3f}s {min(times):6.3f}s "
              f"{max(times):6.3f}s  < {target:.2f}s ({verdict})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
