"""The Python API: `clao.render`, `clao.sweep`, `clao.load_sweep`, `clao.run_stage`. The
command line is a thin layer over this; it sits above the rendering (`clao.rendering`) and the
evidence (`clao.evidence`) layers, and nothing in clao imports it."""
from __future__ import annotations

from pathlib import Path

from .rendering import (PreparedRun, Result, check_seed, parse_size, prepare_run, render,
                     render_prepared, warn)
from .stages import run_stage

__all__ = ["render", "sweep", "load_sweep", "run_stage", "Result", "PreparedRun",
           "prepare_run", "render_prepared", "parse_size", "check_seed", "warn"]


def sweep(scenes=("demo",), graphs=None, *, grid: dict | None = None, sizes=(None,),
          device=None, workers: int = 0, runs: int = 5, reference_samples: int = 1024,
          seed: int = 0, resume: bool = False, out_dir: str | Path = "out",
          scheduler: str | None = None, progress: bool = False, metric: str = "mae",
          budgets: list[float] | None = None) -> list[dict]:
    """Sweep `grid` ({"node.param": [values]}) over scenes × cameras × sizes × graphs, each
    combination against the cached ray-traced reference; write `out_dir`'s sweep.csv,
    sweep.json, sweep.md and pareto.png, and return the rows (dicts, as in sweep.json).

    `device` is a spec, a list of specs, or "all". `workers=0` (the default here) runs in
    this process; `workers=N` starts a local Dask cluster of N workers per device;
    `scheduler` uses an existing cluster. `metric` (mae, rmse, psnr, ssim, flip) is what
    sweep.md and pareto.png rank by, `budgets` (ms) what sweep.md recommends a setting for.
    `clao.load_sweep(folder)` reads rows back.
    """
    from .evidence.sweep import SweepSpec, run_sweep
    devices = device if isinstance(device, (list, tuple)) else [device]
    spec = SweepSpec(scenes=[str(s) for s in scenes],
                     graphs=None if graphs is None else [str(g) for g in
                                                         ([graphs] if isinstance(graphs, str)
                                                          else graphs)],
                     grid={k: (v if v == "auto" else list(v)) for k, v in (grid or {}).items()},
                     sizes=[parse_size(s) for s in sizes], devices=list(devices),
                     runs=runs, reference_samples=reference_samples, seed=seed,
                     workers=workers, metric=metric,
                     budgets=None if budgets is None else [float(b) for b in budgets])
    return run_sweep(spec, out_dir, resume=resume, scheduler=scheduler, progress=progress,
                     echo=lambda *a, **k: None)


def load_sweep(folder: str | Path) -> list[dict]:
    """The rows of a finished (or interrupted) `clao sweep` folder."""
    from .evidence.sweep import load_sweep as _load
    return _load(folder)
