"""The evidence layer: metrics, references, sweeps, plots, reports and tuning. It sits on
top of `clao.render` and `run_stage` and names no technique."""
