"""`clao sweep`: scenes × cameras × sizes × graphs × a parameter grid → rows of device time
and error against the ray-traced reference.

The flow: a `SweepSpec` (flags or a sweep file) is checked whole and expanded into
independent, pickleable `Job`s (`plan_sweep`); the references they need are looked up in
the cache and the missing ones computed (in this process, or as Dask tasks); each job runs
(`jobs.run_job`) and its row is committed to `rows.jsonl` the moment it arrives, so
`--resume` after Ctrl-C or a crash skips what is done and loses nothing. At the end (and
after an interruption) `sweep.csv`, `sweep.json`, `sweep.md` and `pareto.png` are written
from the committed rows, each atomically.

Nothing here names a technique. "The technique's radius" is the parameter its stage
declares with role `ao_radius`; default and `auto` grid values come from the stage's
declared tuning range (`tuning_space`).
"""
from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..errors import SWEEP_FORMAT, UserError
from ..stages.base import tuning_space
from ..yamlio import LDict, LList, did_you_mean, load_file, parse_value
from .jobs import Job, job_id, load_graph_cached, load_scene_cached
from .reference import (REFERENCE_SAMPLES, REFERENCE_STAGES, Reference, ReferenceCache,
                        ReferenceRequest, ao_node, ao_radius, gbuffer_node)

SWEEP_KEYS = ("scenes", "graphs", "grid", "sizes", "devices", "runs", "reference_samples",
              "seed", "workers")
AUTO_SETTINGS = 4                  # values an `auto` grid entry (and the default grid) takes
LOG_NAME = "rows.jsonl"
OUTPUT_FILES = ("sweep.csv", "sweep.json", "sweep.md", "pareto.png")


# ---- the spec ---------------------------------------------------------------------------
@dataclass
class SweepSpec:
    """What to sweep. `grid` maps `NODE.PARAM` to its values (or the string "auto");
    `sizes` None entries mean each scene's own size; `devices` are device specs (None: the
    default device). `where` maps each field/grid key to (file, line) for error messages."""
    scenes: list[str] = field(default_factory=lambda: ["demo"])
    graphs: list[str] | None = None         # None: every packaged technique graph
    grid: dict[str, Any] = field(default_factory=dict)
    sizes: list[tuple[int, int] | None] = field(default_factory=lambda: [None])
    devices: list[str | None] = field(default_factory=lambda: [None])
    runs: int = 3
    reference_samples: int = REFERENCE_SAMPLES
    seed: int = 0
    workers: int = 1
    where: dict[str, tuple[str, int | None]] = field(default_factory=dict)

    def source(self, key: str) -> tuple[str, int | None]:
        return self.where.get(key, (f"--grid {key}" if "." in key else f"--{key}", None))


def split_values(text: str) -> list[str]:
    """`8,16,[1,2]` → ["8", "16", "[1,2]"]: commas inside brackets do not split."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    return [p.strip() for p in parts]


def parse_grid_arg(text: str) -> tuple[str, Any]:
    """`--grid NODE.PARAM=V1,V2,...` (values parse as YAML; `auto` takes the declared tuning
    range) → (key, values)."""
    if "=" not in text:
        raise UserError(f"--grid {text!r}: expected NODE.PARAM=V1,V2,...",
                        fix="for example --grid ssao.samples=8,16,32")
    key, rhs = (s.strip() for s in text.split("=", 1))
    if key.count(".") != 1 or not all(key.split(".")):
        raise UserError(f"--grid {text!r}: {key!r} is not NODE.PARAM",
                        fix="for example --grid ssao.samples=8,16,32")
    if rhs.strip().lower() == "auto":
        return key, "auto"
    values = [parse_value(v) for v in split_values(rhs) if v != ""]
    if not values:
        raise UserError(f"--grid {key}: the list of values is empty",
                        fix=f"give at least one value, e.g. --grid {key}=V1,V2")
    return key, values


def parse_size_value(value, file: str, line: int | None):
    from ..api import parse_size
    if value is None:
        return None
    try:
        return parse_size(value if isinstance(value, str) else tuple(value))
    except (UserError, TypeError, ValueError) as exc:
        msg = exc.message if isinstance(exc, UserError) else f"size {value!r}: expected WxH"
        raise UserError(msg, file=file, line=line, fix="write sizes as WxH, e.g. 640x360") \
            from None


def load_sweep_file(path: str | Path) -> SweepSpec:
    """A sweep YAML (`scenes:`, `graphs:`, `grid:`, `sizes:`, `devices:`, `runs:`,
    `reference_samples:`): scene and graph paths are relative to the file."""
    from ..yamlio import check_keys
    path = Path(path)
    file = str(path)
    data = load_file(path)
    if not isinstance(data, dict):
        raise UserError("a sweep file must be a mapping (scenes:, graphs:, grid: ...)",
                        file=file, line=getattr(data, "line", 1), fix=SWEEP_FORMAT)
    check_keys(data, SWEEP_KEYS, file=file, what="the sweep file")
    spec = SweepSpec()
    where = {}

    def line(key):
        return data.key_line(key) if isinstance(data, LDict) else None

    def as_list(key):
        value = data[key]
        if not isinstance(value, list):
            value = [value]
        if not value:
            raise UserError(f"{key}: the list is empty", file=file, line=line(key),
                            fix=f"give at least one entry under {key}:")
        return value

    def relative(name):
        p = Path(str(name))
        cand = p if p.is_absolute() else path.parent / p
        return str(cand.resolve()) if cand.exists() else str(name)

    if "scenes" in data:
        spec.scenes = [relative(s) for s in as_list("scenes")]
        where["scenes"] = (file, line("scenes"))
    if "graphs" in data:
        spec.graphs = [relative(g) for g in as_list("graphs")]
        where["graphs"] = (file, line("graphs"))
    if "sizes" in data:
        raw = as_list("sizes")
        items = data["sizes"] if isinstance(data["sizes"], LList) else None
        spec.sizes = [parse_size_value(s, file, items.item_line(i) if items else line("sizes"))
                      for i, s in enumerate(raw)]
    if "devices" in data:
        spec.devices = [None if d is None else str(d) for d in as_list("devices")]
        where["devices"] = (file, line("devices"))
    for key in ("runs", "reference_samples", "seed", "workers"):
        if key in data:
            value = data[key]
            if not isinstance(value, int) or isinstance(value, bool):
                raise UserError(f"{key}: expected a whole number, got {value!r}", file=file,
                                line=line(key), fix=f"write {key}: N")
            setattr(spec, key, value)
            where[key] = (file, line(key))
    grid = data.get("grid") or {}
    if not isinstance(grid, dict):
        raise UserError("grid: expected a mapping NODE.PARAM: [values]", file=file,
                        line=line("grid"), fix="e.g. grid: {ssao.samples: [8, 16, 32]}")
    for key, values in grid.items():
        kline = grid.key_line(key) if isinstance(grid, LDict) else line("grid")
        where[str(key)] = (file, kline)
        if not isinstance(key, str) or key.count(".") != 1 or not all(key.split(".")):
            raise UserError(f"grid key {key!r} is not NODE.PARAM", file=file, line=kline,
                            fix="e.g. ssao.samples: [8, 16, 32]")
        if isinstance(values, str) and values.lower() == "auto":
            spec.grid[key] = "auto"
            continue
        if not isinstance(values, list):
            values = [values]
        if not values:
            raise UserError(f"grid {key}: the list of values is empty", file=file, line=kline,
                            fix="give at least one value")
        spec.grid[key] = list(values)
    spec.where = where
    return spec


def is_sweep_file(path: str) -> bool:
    """Whether `path` is a sweep file (has sweep keys, not a scene's camera/objects)."""
    p = Path(path)
    if not p.is_file() or p.suffix.lower() not in (".yaml", ".yml"):
        return False
    try:
        data = load_file(p)
    except UserError:
        return False
    return isinstance(data, dict) and bool({"grid", "scenes", "graphs"} & set(data)) and \
        not ({"objects", "camera", "cameras", "nodes"} & set(data))


def check_spec(spec: SweepSpec) -> None:
    for key in ("runs", "reference_samples"):
        value = getattr(spec, key)
        if value < 1:
            file, line = spec.source(key)
            raise UserError(f"{key.replace('_', '-')} must be at least 1, got {value}",
                            file=file, line=line, fix=f"give {key.replace('_', '-')} ≥ 1")
    if spec.workers < 0:
        file, line = spec.source("workers")
        raise UserError(f"workers must be 0 (in this process) or more, got {spec.workers}",
                        file=file, line=line, fix="give --workers 1 or more")
    from ..api import check_seed
    file, line = spec.source("seed")
    check_seed(spec.seed, "seed", file=file, line=line)
    for name, lst in (("scenes", spec.scenes), ("sizes", spec.sizes),
                      ("devices", spec.devices)):
        if not lst:
            raise UserError(f"the sweep's {name} list is empty", fix=f"give at least one")


# ---- the grid ---------------------------------------------------------------------------
def auto_values(params_cls, param: str, n: int = AUTO_SETTINGS) -> list:
    """`n` settings across the parameter's declared tuning range (log-spaced when declared
    so; integers rounded and deduplicated; choices as declared)."""
    space = tuning_space(params_cls).get(param)
    if space is None:
        return []
    if "choices" in space:
        return list(space["choices"])
    lo, hi = space["low"], space["high"]
    pts = np.geomspace(lo, hi, n) if space["log"] and lo > 0 else np.linspace(lo, hi, n)
    if _is_int(params_cls.model_fields[param].annotation) or (isinstance(lo, int) and
                                                               isinstance(hi, int)):
        return sorted({int(round(v)) for v in pts})
    return [float(f"{v:.4g}") for v in pts]


def _is_int(annotation) -> bool:
    """int, or Optional[int] / int | None."""
    import typing
    if annotation is int:
        return True
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    return len(args) == 1 and args[0] is int


def default_grid(graph) -> dict[str, list]:
    """Without a grid: the AO node's first tunable parameter (stage declaration order)
    that is an integer range (over `AUTO_SETTINGS` values of it) or a list of choices other
    than on/off (a quality preset: every choice); nothing when it declares none."""
    node = ao_node(graph)
    cls = graph.nodes[node].stage_cls.Params
    for name, space in tuning_space(cls).items():
        integer_range = "low" in space and _is_int(cls.model_fields[name].annotation)
        presets = "choices" in space and len(space["choices"]) > 1 and \
            not all(isinstance(c, bool) for c in space["choices"])
        if integer_range or presets:
            return {f"{node}.{name}": auto_values(cls, name)}
    return {}


def _technique_graphs() -> list[str]:
    """Every packaged graph with an `ao` output whose AO is not the reference itself."""
    from ..graph.spec import load_graph
    from ..resources import packaged_names
    out = []
    for name in packaged_names("graphs"):
        g = load_graph(name)
        if "ao" not in g.outputs:
            continue
        try:
            node = ao_node(g)
        except UserError:
            continue
        if g.nodes[node].stage not in REFERENCE_STAGES:
            out.append(name)
    return out


def graph_grid(spec: SweepSpec, graph) -> dict[str, list]:
    """The grid entries that apply to `graph` (those whose node it has), `auto` resolved,
    every value checked against the stage's parameter model."""
    from ..errors import GraphError
    applicable = {}
    for key, values in spec.grid.items():
        node, param = key.split(".")
        if node not in graph.nodes:
            continue
        cls = graph.nodes[node].stage_cls.Params
        file, line = spec.source(key)
        if param not in cls.model_fields:
            raise UserError(f"grid {key}: stage {graph.nodes[node].stage} (node {node!r} of "
                            f"graph {graph.name!r}) has no parameter {param!r}", file=file,
                            line=line, fix=did_you_mean(param, cls.model_fields) or
                            f"parameters: {', '.join(cls.model_fields)}")
        if values == "auto":
            values = auto_values(cls, param)
            if not values:
                raise UserError(f"grid {key}=auto: {param!r} declares no tuning range",
                                file=file, line=line, fix="list the values to sweep")
        for v in values:
            try:
                graph.validated_params({key: v})
            except GraphError as exc:
                raise UserError(f"grid {key}: value {v!r} is not valid for graph "
                                f"{graph.name!r}: {exc.message}", file=file, line=line,
                                fix=exc.fix or "give values in the parameter's range") from None
        applicable[key] = list(values)
    return applicable


@dataclass
class SweepPlan:
    jobs: list[Job]
    references: dict[str, ReferenceRequest]      # key → request
    devices: list[str | None]
    grid_keys: list[str]


def plan_sweep(spec: SweepSpec) -> SweepPlan:
    """Check the whole spec (graphs, scenes, grid, values) and expand it into jobs, before
    any device work. Bad input raises `UserError` (exit 2)."""
    from ..graph.spec import load_graph
    check_spec(spec)
    graph_names = spec.graphs if spec.graphs is not None else _technique_graphs()
    if not graph_names:
        raise UserError("no graphs to sweep", fix="give --graph GRAPH")
    graphs = {}
    for name in graph_names:
        g = load_graph(name)
        ao_node(g)                         # the graph must have an AO output with a radius
        graphs[name] = g
    for key in spec.grid:
        node = key.split(".")[0]
        if not any(node in g.nodes for g in graphs.values()):
            file, line = spec.source(key)
            every = sorted({n for g in graphs.values() for n in g.nodes})
            raise UserError(f"grid {key}: no graph being swept has a node {node!r}",
                            file=file, line=line,
                            fix=did_you_mean(node, every) or f"nodes: {', '.join(every)}")
    grids = {}
    for name, g in graphs.items():
        grid = graph_grid(spec, g)
        grids[name] = grid if spec.grid else default_grid(g)
    grid_keys = sorted({k for grid in grids.values() for k in grid})
    scenes = {}
    for s in spec.scenes:
        path = Path(s)
        source = str(path.resolve()) if path.is_file() else s
        scenes[source] = load_scene_cached(source, 0)
    from ..graph.plan import make_plan
    for source, scene in scenes.items():
        for gname, g in graphs.items():
            dropped = make_plan(g, ["ao"], scene.effects).dropped_outputs
            if "ao" in dropped:
                raise UserError(f"scene {scene.name!r} gives graph {gname!r} no AO to "
                                f"compare: {dropped['ao']}", file=scene.path,
                                fix="sweep a scene with effects: {ao: true}")
    jobs, refs = [], {}
    for source, scene in scenes.items():
        for cam in range(len(scene.cameras)):
            seen = load_scene_cached(source, cam)
            for size in spec.sizes:
                wh = size or (scene.width, scene.height)
                for gname, g in graphs.items():
                    grid = grids[gname]
                    keys = sorted(grid)
                    gnode = gbuffer_node(g)
                    for combo in itertools.product(*(grid[k] for k in keys)):
                        overrides = tuple(zip(keys, combo))
                        params = g.validated_params(dict(overrides), scene=seen)
                        _, _, radius = ao_radius(g, params)
                        gparams = tuple(sorted(params[gnode].model_dump().items()))
                        req = ReferenceRequest(source, cam, tuple(wh), g.nodes[gnode].stage,
                                               gparams, radius, spec.reference_samples
                                               ).with_key(seen)
                        refs.setdefault(req.key, req)
                        jid = job_id(source, cam, wh, g.file, overrides, spec.seed, req.key)
                        jobs.append(Job(source, cam, tuple(wh), g.file, overrides, spec.runs,
                                        spec.seed, None, req, tuple(grid_keys), jid))
    return SweepPlan(jobs, refs, list(spec.devices), grid_keys)


# ---- the committed rows ------------------------------------------------------------------
def read_log(out_dir: Path) -> list[dict]:
    """Rows committed to `rows.jsonl`; a torn last line (a crash mid-write) is dropped."""
    p = Path(out_dir) / LOG_NAME
    rows = []
    if not p.is_file():
        return rows
    for line in p.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


IMAGES_DIR = "images"


def write_row_images(out_dir: Path, row: dict, reference: Reference | None) -> None:
    """Write a row's AO (`images/<id>_ao.png`, grey) and its signed error against the
    reference (`images/<id>_error.png`: red too bright, blue too dark, grey background, on a
    symmetric scale given in the row), and name them in `row["images"]`; the report links
    each point of its Pareto plot to them. Takes the AO array out of the row."""
    import imageio.v3 as iio
    import matplotlib

    from ..output import _atomic_write, to_png_pixels
    from .images import error_limit

    ao = row.pop("_ao", None)
    if ao is None:
        return
    folder = Path(out_dir) / IMAGES_DIR
    folder.mkdir(parents=True, exist_ok=True)
    images = {"ao": f"{IMAGES_DIR}/{row['id']}_ao.png"}
    pixels = to_png_pixels(ao, "unit")[0]
    _atomic_write(Path(out_dir) / images["ao"], lambda p: iio.imwrite(p, pixels,
                                                                       extension=".png"))
    if reference is not None and reference.ao.shape == ao.shape:
        err = ao.astype(np.float64) - reference.ao
        mask = np.asarray(reference.mask) > 0.5
        lim = error_limit(err, reference.mask)
        rgba = matplotlib.colormaps["RdBu_r"]((np.clip(err / lim, -1, 1) + 1) / 2)
        rgb = (rgba[..., :3] * 255 + 0.5).astype(np.uint8)
        rgb[~mask] = 128
        images["error"] = f"{IMAGES_DIR}/{row['id']}_error.png"
        _atomic_write(Path(out_dir) / images["error"],
                      lambda p: iio.imwrite(p, rgb, extension=".png"))
        row["error_image_limit"] = float(lim)
    row["images"] = images


class RowLog:
    """Append-only, fsynced row log: a row is committed once its line is on disk."""

    def __init__(self, out_dir: Path, fresh: bool):
        self.path = Path(out_dir) / LOG_NAME
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if fresh and self.path.exists():
            self.path.unlink()
        self._fh = open(self.path, "a", encoding="utf-8")

    def commit(self, row: dict) -> None:
        self._fh.write(json.dumps(jsonable(row)) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def jsonable(value):
    """JSON-safe copy: inf as "inf", NaN as null, numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        if math.isnan(v):
            return None
        return v if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


# ---- running ----------------------------------------------------------------------------
def _progress(total: int, desc: str, enabled: bool | None):
    from tqdm import tqdm
    on = sys.stderr.isatty() if enabled is None else enabled
    return tqdm(total=total, desc=desc, unit="job" if desc == "sweep" else "ref",
                disable=not on, leave=False)


def resolve_devices(specs: list[str | None], note=None) -> list[str | None]:
    """`all` → the `P:D` of every device that can build, with a one-line `note` for each
    that cannot; other specs are checked (exit 2 when absent, exit 3 when the only one named
    cannot build, else a note). Specs that name one device twice (`cpu,0:0`) give it once."""
    from ..device import get_device, unusable_devices, usable_devices
    from ..errors import UnusableDeviceError
    note = note or (lambda m: print(f"clao: warning: {m}", file=sys.stderr))
    chosen: dict[int, str | None] = {}       # OpenCL device → the first spec naming it
    skipped: list[Exception] = []

    def add(spec, dev):
        first = chosen.setdefault(dev.cl_device.int_ptr, spec)
        if first != spec:
            note(f"devices {first or '(default)'} and {spec or '(default)'} are the same "
                 f"device, {dev.name}: one set of workers runs on it")

    for s in specs:
        if s is not None and str(s).strip().lower() == "all":
            for label, verdict in unusable_devices():
                note(f"skipping device {label}: {verdict.reason} (fix: {verdict.fix})")
            for pi, di, _, _ in usable_devices():
                add(f"{pi}:{di}", get_device(f"{pi}:{di}"))
            continue
        try:
            add(s, get_device(s))
        except UnusableDeviceError as exc:
            if len(specs) == 1:
                raise
            skipped.append(exc)
            note(f"skipping device {s}: {exc}")
    if not chosen:
        if skipped:
            raise skipped[0]
        get_device(None)           # raises: no device, or none that can build
    return list(chosen.values())


def run_sweep(spec: SweepSpec, out_dir: str | Path = "out", *, resume: bool = False,
              scheduler: str | None = None, progress: bool | None = None,
              cache: ReferenceCache | None = None, echo=print,
              reference_device: str | None = None) -> list[dict]:
    """Run `spec`, writing `out_dir`; return the rows (those of earlier runs included when
    resuming). `spec.workers == 0` runs every job in this process, without Dask; else a
    local Dask cluster of `spec.workers` single-threaded workers per device, or the
    cluster at `scheduler` (or `$CLAO_DASK_SCHEDULER`)."""
    out = Path(out_dir)
    t_start = time.perf_counter()
    plan = plan_sweep(spec)
    scheduler = scheduler or os.environ.get("CLAO_DASK_SCHEDULER") or None
    devices = plan.devices if scheduler else resolve_devices(plan.devices)
    cache = cache or ReferenceCache()
    order = {j.id: i for i, j in enumerate(plan.jobs)}
    done = {r["id"]: r for r in read_log(out)} if resume else {}
    todo = [j for j in plan.jobs if j.id not in done]
    needed = {j.reference.key for j in todo}
    references: dict[str, Reference] = {}
    ref_records: dict[str, dict] = {}
    for key in sorted(needed):
        hit = cache.get(key)
        if hit is not None:
            references[key] = hit
            ref_records[key] = {**hit.meta, "cached": True}
    missing = {k: plan.references[k] for k in sorted(needed) if k not in references}
    echo(f"sweep: {len(plan.jobs)} combinations ({len(done)} already done), "
         f"{len(needed)} references ({len(missing)} to compute, "
         f"{len(needed) - len(missing)} cached)")
    log = RowLog(out, fresh=not resume)
    rows = [done[j.id] for j in plan.jobs if j.id in done]
    meta = {"devices": devices, "scheduler": scheduler, "workers": spec.workers}
    bar = _progress(len(todo), "sweep", progress)
    interrupted = False

    def on_reference(ref: Reference):
        cache.put(ref)
        references[ref.key] = ref
        ref_records[ref.key] = {**ref.meta, "cached": False}

    def on_row(row: dict):
        write_row_images(out, row, references.get(row.get("reference_key")))
        with deferred_interrupt():      # a row is in the log and in `rows`, or in neither
            log.commit(row)
            rows.append(row)
        bar.update(1)

    try:
        if not todo:
            pass
        elif spec.workers == 0 and not scheduler:
            run_inline(todo, missing, references, devices, on_reference, on_row, progress,
                       reference_device)
        else:
            from .cluster import run_on_cluster
            meta.update(run_on_cluster(todo, missing, references, devices, spec.workers,
                                       scheduler, on_reference, on_row))
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        bar.close()
        log.close()
        rows.sort(key=lambda r: order.get(r["id"], len(order)))
        wall_ms = (time.perf_counter() - t_start) * 1e3
        new_rows = [r for r in rows if r["id"] not in done]
        meta.update(wall_ms=wall_ms, interrupted=interrupted, new_rows=len(new_rows),
                    task_wall_ms=float(sum(r["wall_ms"] for r in new_rows)))
        if rows:
            with deferred_interrupt():
                write_outputs(out, rows, spec, plan, list(ref_records.values()), meta)
    echo(f"wrote {', '.join(str(out / f) for f in OUTPUT_FILES)}")
    noisy = sum(bool(r.get("floor_warning")) for r in rows)
    if noisy:
        print(f"clao: warning: in {noisy} of {len(rows)} rows the reference's noise floor "
              "exceeds half the row's RMSE; raise --reference-samples", file=sys.stderr)
    return rows


class deferred_interrupt:
    """Hold a Ctrl-C that arrives while the outputs are written, then raise it: the four
    files always describe the same rows (each is also written atomically)."""

    def __enter__(self):
        import signal
        import threading
        self.pending = False
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._hold)
        return self

    def _hold(self, signum, frame):
        self.pending = True

    def __exit__(self, *exc):
        import signal
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
        if self.pending and exc[0] is None:
            raise KeyboardInterrupt
        return False


def run_inline(jobs, missing, references, devices, on_reference, on_row, progress,
               reference_device=None) -> None:
    """Every reference, then every job, in this process; devices taken in turn."""
    from .jobs import run_job
    from .reference import compute_reference
    rbar = _progress(len(missing), "references", progress)
    try:
        for req in missing.values():
            on_reference(compute_reference(req, device=reference_device,
                                           progress=bool(progress)))
            rbar.update(1)
    finally:
        rbar.close()
    for i, job in enumerate(jobs):
        from dataclasses import replace
        dev = devices[i % len(devices)] if devices else None
        on_row(run_job(replace(job, device=dev), references[job.reference.key]))


# ---- outputs ----------------------------------------------------------------------------
CSV_COLUMNS = ("scene", "camera", "size", "graph", "technique", "ao_stage", "radius",
               "time_ms", "gbuffer_ms", "mae", "rmse", "rmse_corrected", "noise_floor",
               "floor_warning", "psnr", "ssim", "bias", "device", "driver", "platform",
               "worker", "worker_pid", "host", "runs", "seed", "wall_ms", "reference_samples",
               "reference_stage", "reference_key", "clao_version", "git_commit",
               "kernel_sources_hash", "cpu_model", "id")


def rows_to_csv(rows: list[dict], grid_keys: Iterable[str]) -> str:
    grid_keys = list(grid_keys)
    stage_cols = sorted({f"ms:{n}" for r in rows for n in r.get("stage_ms", {})})
    head = list(CSV_COLUMNS[:7]) + grid_keys + list(CSV_COLUMNS[7:]) + stage_cols
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=head, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        flat = {k: r.get(k) for k in CSV_COLUMNS}
        for k in grid_keys:
            flat[k] = r.get("params", {}).get(k, "")
        for n, ms in r.get("stage_ms", {}).items():
            flat[f"ms:{n}"] = ms
        w.writerow({k: ("" if v is None else v) for k, v in jsonable(flat).items()})
    return buf.getvalue()


def setting_label(row: dict) -> str:
    params = row.get("params") or {}
    return ", ".join(f"{k.split('.', 1)[1]}={v}" for k, v in sorted(params.items())) or "defaults"


def summarise(rows: list[dict]) -> list[dict]:
    """One entry per (device, size, technique, setting): means over scenes and cameras,
    with `pareto` marking those no other entry of the same device and size beats in both
    time and RMSE."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        key = (r["device"], r["size"], r["technique"], setting_label(r))
        groups.setdefault(key, []).append(r)
    out = []
    for (device, size, tech, setting), rs in groups.items():
        def mean(k):
            vals = [x[k] for x in rs if x.get(k) is not None]
            return float(np.mean(vals)) if vals else None
        out.append({"device": device, "size": size, "technique": tech, "setting": setting,
                    "rows": len(rs), "time_ms": mean("time_ms"), "rmse": mean("rmse"),
                    "rmse_corrected": mean("rmse_corrected"), "mae": mean("mae"),
                    "ssim": mean("ssim"), "bias": mean("bias"), "psnr": mean("psnr"),
                    "noise_floor": mean("noise_floor")})
    for e in out:
        peers = [o for o in out if o["device"] == e["device"] and o["size"] == e["size"]]
        e["pareto"] = not any(o is not e and o["time_ms"] <= e["time_ms"] and
                              o["rmse"] <= e["rmse"] and
                              (o["time_ms"] < e["time_ms"] or o["rmse"] < e["rmse"])
                              for o in peers)
    out.sort(key=lambda e: (e["device"], e["size"], e["time_ms"]))
    return out


def _f(v, fmt="{:.4f}"):
    return "—" if v is None else fmt.format(v)


def rows_to_markdown(rows: list[dict], references: list[dict], meta: dict,
                     prov: dict) -> str:
    lines = ["# clao sweep", ""]
    devs = "; ".join(f"{d['name']} ({d['platform']}, driver {d['driver']})"
                     for d in prov.get("devices", [])) or "see rows"
    lines += [f"clao {prov['clao_version']}, commit {prov.get('git_commit') or 'none'}, "
              f"kernels {prov['kernel_sources_hash']}; CPU {prov['cpu_model']}; devices: {devs}.",
              ""]
    ref_ms = sum(r.get("ms", 0.0) for r in references if not r.get("cached"))
    lines += [f"{len(rows)} rows; sweep wall {meta.get('wall_ms', 0) / 1e3:.1f} s, of which "
              f"references computed now {ref_ms / 1e3:.1f} s "
              f"({sum(not r.get('cached') for r in references)} computed, "
              f"{sum(bool(r.get('cached')) for r in references)} from the cache). Time is the "
              "median device ms of every node after the G-buffer; errors are of output `ao` "
              "against the cosine-weighted ray-traced reference over mask pixels. "
              "rmse* = √(RMSE² − floor²), the reference's noise floor taken out.", ""]
    warn = [r for r in rows if r.get("floor_warning")]
    if warn:
        lines += [f"**Warning:** in {len(warn)} rows the reference's noise floor exceeds half "
                  "the row's RMSE; raise --reference-samples for those.", ""]
    lines += ["## Pareto summary (means over scenes and cameras)", "",
              "| device | size | technique | setting | ms | RMSE | rmse* | SSIM | bias | front |",
              "|---|---|---|---|---:|---:|---:|---:|---:|:-:|"]
    for e in summarise(rows):
        lines.append(f"| {e['device']} | {e['size']} | {e['technique']} | {e['setting']} | "
                     f"{_f(e['time_ms'], '{:.3f}')} | {_f(e['rmse'])} | "
                     f"{_f(e['rmse_corrected'])} | {_f(e['ssim'])} | {_f(e['bias'], '{:+.4f}')}"
                     f" | {'★' if e['pareto'] else ''} |")
    lines += ["", "## Rows", "",
              "| scene | cam | size | technique | setting | ms | MAE | RMSE | floor | rmse* | "
              "PSNR | SSIM | bias | worker |",
              "|---|--:|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['camera']} | {r['size']} | {r['technique']} | "
                     f"{setting_label(r)} | {_f(r['time_ms'], '{:.3f}')} | {_f(r['mae'])} | "
                     f"{_f(r['rmse'])} | {_f(r['noise_floor'])} | {_f(r['rmse_corrected'])} | "
                     f"{_f(r['psnr'], '{:.2f}')} | {_f(r['ssim'])} | {_f(r['bias'], '{:+.4f}')}"
                     f" | {r['worker']} |")
    if any(r.get("psnr") is None for r in rows):
        lines += ["", "PSNR — : identical to the reference over the mask (infinite PSNR)."]
    lines += ["", "## References", "", "| scene | cam | size | radius | samples | stage | "
              "device | s | noise floor | cached |", "|---|--:|---|---:|--:|---|---|--:|--:|:-:|"]
    for r in references:
        lines.append(f"| {Path(str(r.get('scene'))).stem} | {r.get('camera')} | "
                     f"{'x'.join(map(str, r.get('size', [])))} | {r.get('max_distance')} | "
                     f"{r.get('samples')} | {r.get('stage')} | {r.get('device')} | "
                     f"{r.get('ms', 0) / 1e3:.1f} | {_f(r.get('noise_floor'), '{:.5f}')} | "
                     f"{'yes' if r.get('cached') else 'no'} |")
    return "\n".join(lines) + "\n"


def _atomic_text(path: Path, text: str) -> None:
    from ..output import _atomic_write
    _atomic_write(path, lambda t: Path(t).write_text(text, encoding="utf-8"))


def write_outputs(out_dir: Path, rows: list[dict], spec: SweepSpec, plan: SweepPlan,
                  references: list[dict], meta: dict) -> None:
    """sweep.csv, sweep.json, sweep.md and pareto.png from the committed rows (atomic)."""
    from ..device import get_device
    from .plots import pareto_plot
    devices = []
    for name in sorted({r["device"] for r in rows}):
        try:
            devices.append(get_device(name))
        except UserError:
            pass
    from .provenance import provenance
    prov = provenance(devices)
    if not devices:
        prov["devices"] = [{"name": n, "platform": p, "driver": d, "type": t}
                           for n, p, d, t in sorted({(r["device"], r["platform"], r["driver"],
                                                      r["device_type"]) for r in rows})]
    refs = sorted(references, key=lambda r: (str(r.get("scene")), r.get("camera", 0)))
    n_new = meta.get("new_rows", 0)
    overhead = None
    if n_new and "compute_wall_ms" in meta:
        # Dask's cost per task: the cluster's busy time (wall from submission to the last
        # result, times its slots) less what the tasks themselves took, per task
        ref_ms = sum(r.get("ms", 0) for r in references if not r.get("cached"))
        overhead = (meta["compute_wall_ms"] * meta["slots"] - meta["task_wall_ms"]
                    - ref_ms) / n_new
    doc = {"provenance": prov,
           "spec": {"scenes": spec.scenes, "graphs": spec.graphs, "grid": spec.grid,
                    "sizes": [None if s is None else list(s) for s in spec.sizes],
                    "devices": spec.devices, "runs": spec.runs, "seed": spec.seed,
                    "reference_samples": spec.reference_samples, "workers": spec.workers},
           "run": {**meta, "overhead_ms_per_task": overhead,
                   "reference_ms": float(sum(r.get("ms", 0) for r in references
                                             if not r.get("cached")))},
           "notes": ["time_ms: median over `runs` after a warm-up of the device ms (host ms "
                     "for host stages) of every node after the G-buffer",
                     "psnr: null where the technique equals the reference over the mask "
                     "(infinite PSNR)",
                     "bias = mean(technique - reference): positive is too bright",
                     "rmse_corrected = sqrt(rmse^2 - noise_floor^2); noise_floor = RMS of the "
                     "reference's per-pixel standard error over the mask"],
           "references": refs, "rows": rows}
    out_dir.mkdir(parents=True, exist_ok=True)
    _atomic_text(out_dir / "sweep.csv", rows_to_csv(rows, plan.grid_keys))
    _atomic_text(out_dir / "sweep.json", json.dumps(jsonable(doc), indent=1) + "\n")
    _atomic_text(out_dir / "sweep.md", rows_to_markdown(rows, refs, meta, prov))
    pareto_plot(rows, out_dir / "pareto.png")


def load_sweep(folder: str | Path) -> list[dict]:
    """The rows of a finished (or interrupted) sweep folder: `sweep.json`'s, else the
    committed `rows.jsonl`."""
    folder = Path(folder)
    p = folder / "sweep.json"
    if p.is_file():
        return json.loads(p.read_text())["rows"]
    rows = read_log(folder)
    if not rows and not (folder / LOG_NAME).is_file():
        raise UserError(f"{folder}: not a sweep folder (no sweep.json or {LOG_NAME})",
                        fix="give the --out folder of a clao sweep")
    return rows
