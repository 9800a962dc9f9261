"""The evidence layer: sweeps, references, metrics, plots, benchmarks' plots, the cluster.

It sits on top of `clao.render` and names no technique: what a parameter means comes from
the roles stages declare (`clao.core.params.param_roles`), never from a stage's name.

- `metrics`: MAE, RMSE, PSNR, SSIM, bias (scikit-image) and FLIP over mask pixels, and the
  table of metrics a sweep, report or tune ranks by.
- `intervals`: 95 % bootstrap intervals, and timing that runs until its interval is narrow.
- `front`: the one reading of a sweep under one metric (front, ties, budget picks, axes)
  that sweep.md, pareto.png and the report all draw.
- `reference`: the ray-traced reference AO, computed once and cached by content.
- `sweep`: a grid → independent pickleable jobs → rows, committed as they complete.
- `cluster`: the one module that knows Dask (a local cluster, or `--scheduler`).
- `plots`: pareto.png (error against device time) and scaling.png (bench).
- `images`: ao_error.png and compare.png for a render against its reference.
- `report`: `clao report`, one self-contained HTML page for a render, bench, sweep or tune.
- `tune`: `clao tune`, optuna's search of a graph's declared parameters under a time budget.
"""
