"""Every technique chain's device time in two checkouts of clao, side by side in one run.

For a change that means to keep speed (a restructuring, a schedule change), this runs
`bench/bench_techniques.py` of each checkout with its own `clao` in turn, `--rounds` times
in ABBA order (so load on the machine hits both alike), and prints, per chain, the median
over rounds of each side's AO + denoiser device ms and the ratio after/before.

    git worktree add /tmp/before <commit>
    python bench/bench_before_after.py --before /tmp/before [--after .] [--rounds 4]
        [--size 640x360] [--runs 3] [--device cpu] [--only gtao-high,ssao-32] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path


def run_tree(tree: Path, args, out: Path) -> dict[str, float]:
    """{chain: AO + denoise ms} from one run of the tree's bench_techniques.py."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, str(tree / "bench" / "bench_techniques.py"), "--size", args.size,
           "--runs", str(args.runs), "--device", args.device, "--json", str(out)]
    if args.only:
        cmd += ["--only", args.only]
    subprocess.run(cmd, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
    rows = json.loads(out.read_text())["rows"]
    return {r["chain"]: r["ao_ms"] + r["denoise_ms"] for r in rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before", type=Path, required=True)
    ap.add_argument("--after", type=Path, default=Path(__file__).resolve().parents[1])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--size", default="640x360")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--only", default="")
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    sides = {"before": a.before.resolve(), "after": a.after.resolve()}
    times: dict[str, dict[str, list[float]]] = {s: {} for s in sides}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.rounds):
            order = list(sides.items())
            for side, tree in (order if r % 2 == 0 else order[::-1]):   # ABBA: no side
                                                                        # always goes first
                got = run_tree(tree, a, Path(tmp) / f"{side}{r}.json")
                for chain, ms in got.items():
                    times[side].setdefault(chain, []).append(ms)
    print(f"device {a.device}, demo at {a.size}; median over {a.rounds} alternating rounds of "
          f"the median of {a.runs} runs")
    print(f"{'chain':<14} {'before ms':>10} {'after ms':>10} {'after/before':>13}")
    rows = []
    for chain in times["before"]:
        b = statistics.median(times["before"][chain])
        f = statistics.median(times["after"].get(chain, [float("nan")]))
        rows.append({"chain": chain, "before_ms": b, "after_ms": f, "ratio": f / b})
        print(f"{chain:<14} {b:>10.2f} {f:>10.2f} {f / b:>13.3f}")
    if a.json:
        Path(a.json).write_text(json.dumps({"rows": rows, "times": times}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
