"""The sweep's two targets, each measured in one command.

    python bench/bench_sweep.py target   [--size 640x360] [--reference-samples 1024]
        3 scenes (demo, and cornell and dragon from ../shared/scenes) × 4 settings (the
        default grid: each AO node's first integer tuning parameter) × every technique
        graph present. First run: the references are computed (their time reported apart);
        second run, references cached: the sweep's wall time (target < 10 min on 2 cores).

    python bench/bench_sweep.py overhead [--tasks 12] [--size 640x360]
        [--chunk before,auto] [--rounds 2]
        Dask's cost per combination with warm kernel and reference caches: a one-worker
        local cluster runs `--tasks` SSAO combinations; overhead = (cluster wall from
        submission to the last row − Σ row walls) / rows, against the median wall time of
        one 640x360 SSAO render measured in the same run (target < 5 %). Each `--chunk`
        setting (jobs a Dask task, a number, or auto: the sweep's default,
        `cluster.job_chunks`; `before`: one job a task and no import of clao's task
        module on the workers while the cluster starts, as before either existed) is
        measured `--rounds` times, the settings taking turns (A B B A ...), each on a
        fresh cluster; the cluster's start-up is reported apart.

Both use `$CLAO_CACHE` (default: the user cache folder) for references, and write their
sweep folders under `--out` (default a temporary folder).
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scenes import scene_file  # noqa: E402

import clao  # noqa: E402
from clao.evidence.sweep import SweepSpec, run_sweep  # noqa: E402


def _scenes() -> list[str]:
    out = ["demo"]
    for name in ("cornell", "dragon"):
        p = scene_file(name)
        if p is None:
            sys.exit("the real meshes in ../shared/scenes are absent ($CLAO_SHARED_SCENES)")
        out.append(str(p))
    return out


def _size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


def target(args) -> None:
    out = Path(args.out)
    spec = SweepSpec(scenes=_scenes(), graphs=None, sizes=[_size(args.size)],
                     reference_samples=args.reference_samples, runs=3, workers=0)
    t0 = time.perf_counter()
    run_sweep(spec, out / "cold", progress=True)
    cold_s = time.perf_counter() - t0
    doc = json.loads((out / "cold" / "sweep.json").read_text())
    refs = doc["references"]
    ref_s = sum(r["ms"] for r in refs if not r["cached"]) / 1e3
    t0 = time.perf_counter()
    rows = run_sweep(spec, out / "warm", progress=True)
    warm_s = time.perf_counter() - t0
    techniques = sorted({r["technique"] for r in rows})
    print(f"scenes {len(spec.scenes)}, techniques {techniques}, rows {len(rows)}, "
          f"size {args.size}, reference samples {args.reference_samples}")
    each = ", ".join(f"{r['stage']} {r['ms'] / 1e3:.1f} s" for r in refs)
    print(f"references: {len(refs)}, {sum(not r['cached'] for r in refs)} computed in "
          f"{ref_s:.1f} s ({each})")
    print(f"first run (references computed): {cold_s:.1f} s")
    print(f"sweep with cached references: {warm_s:.1f} s (target < 600 s: "
          f"{'met' if warm_s < 600 else 'NOT met'})")


def overhead(args) -> None:
    out = Path(args.out)
    wh = _size(args.size)
    # distinct combinations that build no new kernel: bias is a kernel argument, not a define
    biases = [round(0.01 + 0.002 * i, 4) for i in range(args.tasks)]
    grid = {"ssao.bias": biases}
    spec = SweepSpec(scenes=["demo"], graphs=["ssao"], grid=grid, sizes=[wh],
                     reference_samples=args.reference_samples, runs=1, workers=0)
    run_sweep(spec, out / "warmup", progress=False)          # kernels and reference cached
    walls = []
    scene = clao.scene.load_scene("demo")
    for _ in range(5):
        res = clao.render(scene, "ssao", size=wh, outputs=["ao"])
        walls.append(res.report["wall_ms"])
    render_ms = statistics.median(walls[1:])
    spec.workers = 1
    from clao.evidence import cluster
    warm = cluster.warm_workers
    chunks = args.chunk.split(",")
    order = []
    for r in range(args.rounds):                  # A B, B A, A B, ...: drift falls on both
        order += chunks if r % 2 == 0 else chunks[::-1]
    per = {c: [] for c in chunks}
    print(f"{args.tasks} combinations a sweep on a one-worker local cluster; one "
          f"{args.size} SSAO render (clao.render, median of 4 after warm-up): "
          f"{render_ms:.1f} ms wall")
    startup = {c: [] for c in chunks}
    for i, c in enumerate(order):
        spec.chunk = {"before": 1, "auto": None}.get(c) or (int(c) if c.isdigit() else None)
        cluster.warm_workers = (lambda client: None) if c == "before" else warm
        try:
            run_sweep(spec, out / f"dask{i}", progress=False)
        finally:
            cluster.warm_workers = warm
        run = json.loads((out / f"dask{i}" / "sweep.json").read_text())["run"]
        per_task = run["overhead_ms_per_task"]
        per[c].append(per_task)
        startup[c].append(run["cluster_startup_ms"])
        print(f"  {c} ({run['tasks']} tasks of up to {run['jobs_per_task']} jobs): start-up "
              f"{run['cluster_startup_ms']:.0f} ms (not counted), cluster wall "
              f"{run['compute_wall_ms']:.1f} ms, Σ row walls {run['task_wall_ms']:.1f} ms → "
              f"overhead {per_task:.1f} ms a row")
    for c in chunks:
        med = statistics.median(per[c])
        print(f"{c}: overhead {med:.1f} ms a row (median of {len(per[c])}), start-up "
              f"{statistics.median(startup[c]):.0f} ms; overhead / render wall = "
              f"{100 * med / render_ms:.2f} % (target < 5 %: "
              f"{'met' if med < 0.05 * render_ms else 'NOT met'})")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=["target", "overhead"])
    p.add_argument("--size", default="640x360")
    p.add_argument("--reference-samples", type=int, default=1024)
    p.add_argument("--tasks", type=int, default=12)
    p.add_argument("--chunk", default="before,auto",
                   help="jobs a Dask task, comma-separated settings to compare (overhead)")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    args.out = args.out or tempfile.mkdtemp(prefix="clao_bench_sweep_")
    (target if args.what == "target" else overhead)(args)


if __name__ == "__main__":
    main()
