"""`clao bench`: per-stage time of graphs on devices and how it grows with resolution.

For every device (all present, or those named) × scene × size × graph: one warm-up render
(PoCL compiles each kernel at its first launch; BVHs and Embree scenes are built), then
`runs` timed renders. Each row is device × graph × scene × size × node, with the median
and its 95 % bootstrap interval (`median_ms_lo`, `median_ms_hi`; `noisy` where it is wider
than 10 % of the median), min and max of the node's device ms (host ms for host stages, `clock: host`), throughput
in pixels/s, and for ray-traced stages rays/s (primary rays: one per pixel; AO rays: the
stage's `samples` per geometry pixel). Every row carries the device's name, platform and
driver version. Beside each stage's median a row has the stage's work
(`Stage.work`: bytes streamed, taps, tap bytes and FLOPs per pixel, device-independent) and,
from the device's peaks (`clao.core.work.device_peaks`: measured once per device by three
microbenchmarks and cached), the bound max(bytes / bandwidth, taps / gather rate, flops /
FMA rate), the term that sets it (`bound_by`) and the fraction of it reached
(`fraction_of_bound` = bound / median). Writes `bench.json` (the rows), prints a table, and draws `scaling.png`
(time against pixel count per device and stage, log axes).
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from .rendering import parse_size, render
from .errors import EnvironmentProblem, UserError
from .files import write_text_atomic
from .graph.spec import load_graph
from .scene import load_scene


def bench_devices(spec: str | None, note=None):
    """`all` (or nothing): every OpenCL device present that can build; else comma-separated
    specs (see `device.choose_devices`)."""
    from .rendering import warn
    from .device import choose_devices
    if spec is None or str(spec).strip().lower() in ("", "all"):
        specs = ["all"]
    else:
        specs = [s.strip() for s in str(spec).split(",") if s.strip()]
        if not specs:                          # "--devices ," would time nothing
            raise UserError(f"--devices {spec!r} names no device",
                            fix="give all, or comma-separated cpu, gpu, P:D or parts of "
                                "names")
    return [dev for _, dev in choose_devices(specs, note or warn)]


def check_runs(runs: int) -> int:
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
        raise UserError(f"--runs {runs}: needs at least one timed run",
                        fix="give --runs 1 or more (default 5)")
    return runs


def rays_per_pixel(stage_cls, params) -> float | None:
    """Rays a ray-traced stage casts per pixel it shades: a G-buffer stage that traces the
    scene casts one primary ray per pixel; a stage that traces from the G-buffer casts its
    `samples` per geometry pixel. None for stages that trace nothing."""
    if not stage_cls.needs_scene:
        return None
    if stage_cls.family() == "gbuffer":
        return 1.0
    samples = getattr(params, "samples", None)
    return float(samples) if samples is not None else None


def run_bench(scenes, graphs, devices="all", sizes=(None,), runs=5, out_dir="out",
              overrides=None, echo=print, plot: bool = True,
              schedule: dict | None = None) -> list[dict]:
    """Time every device × scene × size × graph; write bench.json (+ scaling.png); return
    the rows. `schedule` forces schedule knobs on every node that has them (each row says
    the schedule it ran with)."""
    from .rendering import check_schedule
    check_runs(runs)
    schedule = check_schedule(schedule)
    overrides = dict(overrides or {})
    graph_specs = [load_graph(g) for g in graphs]
    for g in graph_specs:         # --set applies to the graphs that have its node
        g.validated_params({k: v for k, v in overrides.items() if k.split(".")[0] in g.nodes})
    unknown = [k for k in overrides
               if not any(k.split(".")[0] in g.nodes for g in graph_specs)]
    if unknown:
        raise UserError(f"--set {unknown[0]}: no graph being benchmarked has node "
                        f"{unknown[0].split('.')[0]!r}", fix="check the node name")
    wh_list = [parse_size(s) for s in sizes]
    base_scenes = [load_scene(s) for s in scenes]
    devs = bench_devices(devices)
    rows = []
    failed = []
    for dev in devs:
        try:
            rows.extend(_bench_device(dev, base_scenes, wh_list, graph_specs, overrides, runs,
                                      schedule))
        except EnvironmentProblem as exc:   # its driver rejects a kernel: time the others
            if len(devs) == 1:
                raise
            failed.append(exc)
            from .rendering import warn
            warn(f"skipping device {dev.describe()}: {exc}")
    if len(failed) == len(devs):
        raise failed[0]
    _write_rows(rows, out_dir, echo, plot)
    return rows


def _bench_device(dev, base_scenes, wh_list, graph_specs, overrides, runs,
                  schedule=None) -> list[dict]:
    """The rows of one device: every scene × size × graph."""
    from .evidence.intervals import is_wide, median_interval, seed_of
    from .evidence.provenance import row_provenance
    from .core.work import device_peaks
    rows = []
    info = dev.info()
    peaks = None             # measured (or read from the cache) at the first stage with work
    for base_scene in base_scenes:
        for wh in wh_list:
            scene = dataclasses.replace(base_scene, width=wh[0], height=wh[1]) if wh \
                else base_scene
            pixels = scene.width * scene.height
            geometry_pixels = None
            for graph in graph_specs:
                mine = {k: v for k, v in overrides.items() if k.split(".")[0] in graph.nodes}
                params = graph.validated_params(mine, scene=scene)
                first = render(scene, graph, device=dev, overrides=mine,   # warm-up
                               schedule=schedule)
                samples: dict[str, list] = {}
                stages: dict[str, tuple] = {}
                for _ in range(runs):
                    rep = render(scene, graph, device=dev, overrides=mine,
                                 schedule=schedule).report
                    for s in rep["stages"]:
                        ms = s["device_ms"] if s["device_ms"] is not None else s["host_ms"]
                        samples.setdefault(s["node"], []).append(ms)
                        stages[s["node"]] = (s["stage"], s["device_ms"] is None)
                for node, vals in samples.items():
                    stage, host = stages[node]
                    cls = graph.nodes[node].stage_cls
                    median, lo, hi = median_interval(vals, seed_of(
                        f"{info['name']}|{graph.name}|{scene.name}|{rep['size']}|{node}"))
                    rpp = rays_per_pixel(cls, params[node])
                    rays = None
                    if rpp is not None:
                        if cls.family() == "gbuffer":
                            rays = rpp * pixels
                        else:
                            if geometry_pixels is None:
                                geometry_pixels = _geometry_pixels(scene, graph, dev)
                            rays = rpp * geometry_pixels
                    secs = median / 1e3
                    work = cls.work(params[node], scene.width, scene.height, scene,
                                    set(graph.nodes[node].inputs)) if not host else None
                    if work is not None and peaks is None:
                        peaks, _ = device_peaks(dev)
                    work_cols = _work_columns(work, peaks, median)
                    rows.append({
                        "device": info["name"], "platform": info["platform"],
                        "driver": info["driver"], "device_type": info["type"],
                        "opencl_version": info["version"],
                        "graph": graph.name, "scene": scene.name, "size": rep["size"],
                        "pixels": pixels, "node": node, "stage": stage,
                        "clock": "host" if host else "device",
                        "median_ms": median, "median_ms_lo": lo, "median_ms_hi": hi,
                        "noisy": is_wide(median, lo, hi),
                        "min_ms": float(np.min(vals)),
                        "max_ms": float(np.max(vals)), "runs": len(vals),
                        "pixels_per_s": pixels / secs if secs > 0 else None,
                        "rays": rays,
                        "rays_per_s": rays / secs if rays is not None and secs > 0
                        else None,
                        **work_cols,
                        "params": {k: v for k, v in rep_params(first.report, node).items()},
                        "schedule": next((s.get("schedule", {}) for s in first.report["stages"]
                                          if s["node"] == node), {}),
                        **row_provenance()})
    return rows


WORK_KEYS = ("bytes_per_pixel", "taps_per_pixel", "tap_bytes_per_pixel", "flops_per_pixel",
             "bound_ms", "bound_by", "fraction_of_bound", "work_note", "peaks")


def _work_columns(work, peaks, median_ms: float) -> dict:
    """A row's work (per pixel) and its bound on the device whose `peaks` are given; all
    null for a stage that states no work (host stages)."""
    from .core.work import bound_of
    if work is None:
        return dict.fromkeys(WORK_KEYS)
    bound_ms, by = bound_of(work, peaks)
    return {**{k: float(v) for k, v in work.per_pixel().items()},
            "bound_ms": bound_ms, "bound_by": by,
            "fraction_of_bound": bound_ms / median_ms if median_ms > 0 else None,
            "work_note": work.note,
            "peaks": {"bandwidth_bytes_per_s": peaks.bandwidth,
                      "gather_taps_per_s": peaks.gather_rate,
                      "fma_flops_per_s": peaks.fma_rate}}


def _write_rows(rows, out_dir, echo, plot) -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "bench.json", json.dumps(rows, indent=2))
    echo(format_rows(rows))
    echo(f"wrote {out / 'bench.json'}")
    if plot and rows:
        from .evidence.plots import scaling_plot
        scaling_plot(rows, out / "scaling.png")
        echo(f"wrote {out / 'scaling.png'}")


def rep_params(report: dict, node: str) -> dict:
    for s in report["stages"]:
        if s["node"] == node:
            return s.get("params", {})
    return {}


def _geometry_pixels(scene, graph, dev) -> int:
    """Pixels where the graph's G-buffer hits geometry (where AO rays are cast)."""
    from .graph.roles import gbuffer_node
    mask = render(scene, graph, device=dev, outputs=[f"{gbuffer_node(graph)}.mask"]).outputs
    return int((next(iter(mask.values())) > 0.5).sum())


def _rate(v: float | None, unit: str) -> str:
    if v is None:
        return "-"
    for scale, prefix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if v >= scale:
            return f"{v / scale:.2f} {prefix}{unit}"
    return f"{v:.0f} {unit}"


def _num(v, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def format_rows(rows: list[dict]) -> str:
    """The bench table: one block per device (its full name and driver version above it)."""
    blocks = []
    devices = []
    for r in rows:
        key = (r["device"], r["platform"], r["driver"])
        if key not in devices:
            devices.append(key)
    head = ("graph", "scene", "size", "node", "median ms", "95 % interval", "min", "max",
            "pixels/s", "rays/s", "taps/px", "B/px", "bound ms", "set by", "of bound")
    for device, platform, driver in devices:
        table = [head]
        for r in rows:
            if (r["device"], r["platform"], r["driver"]) != (device, platform, driver):
                continue
            clock = " (host)" if r["clock"] == "host" else ""
            table.append((r["graph"], r["scene"], "x".join(map(str, r["size"])),
                          r["node"] + clock, f"{r['median_ms']:.3f}",
                          (f"{r['median_ms_lo']:.3f}–{r['median_ms_hi']:.3f}"
                           + (" noisy" if r.get("noisy") else "")) if "median_ms_lo" in r
                          else "-", f"{r['min_ms']:.3f}",
                          f"{r['max_ms']:.3f}", _rate(r.get("pixels_per_s"), "px/s"),
                          _rate(r.get("rays_per_s"), "rays/s"),
                          _num(r.get("taps_per_pixel"), 1), _num(r.get("bytes_per_pixel"), 1),
                          _num(r.get("bound_ms"), 4), r.get("bound_by") or "-",
                          f"{100 * r['fraction_of_bound']:.1f} %"
                          if r.get("fraction_of_bound") is not None else "-"))
        widths = [max(len(str(row[i])) for row in table) for i in range(len(head))]
        lines = [f"device: {device} — {platform}, driver {driver}"]
        peaks = next((r["peaks"] for r in rows if r.get("peaks") and
                      (r["device"], r["platform"], r["driver"]) == (device, platform,
                                                                    driver)), None)
        if peaks:
            lines.append(f"  peaks: {peaks['bandwidth_bytes_per_s'] / 1e9:.1f} GB/s streamed, "
                         f"{peaks['gather_taps_per_s'] / 1e9:.2f} G taps/s gathered, "
                         f"{peaks['fma_flops_per_s'] / 1e9:.1f} GFLOP/s FMA; bound = max("
                         "bytes / bandwidth, taps / gather rate, flops / FMA rate)")
        for k, row in enumerate(table):
            lines.append("  " + "  ".join(str(c).rjust(widths[i]) if i >= 4 else
                                          str(c).ljust(widths[i]) for i, c in enumerate(row)))
            if k == 0:
                lines.append("  " + "  ".join("-" * w for w in widths))
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)
