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
from ..core.params import tuning_space
from ..yamlio import LDict, LList, did_you_mean, load_file, parse_value
from .front import analyse, parse_budgets, setting_label
from .intervals import MIN_RUNS
from .inputs import load_scene_cached
from .jobs import Job, job_id
from .metrics import DEFAULT_METRIC, METRIC_TABLE, get_metric
from ..graph.roles import ao_node, ao_radius, falloff_definition, gbuffer_node
from .reference import (REFERENCE_SAMPLES, REFERENCE_STAGES, Reference, ReferenceCache,
                        ReferenceRequest)

SWEEP_KEYS = ("scenes", "graphs", "grid", "sizes", "devices", "runs", "reference_samples",
              "seed", "workers", "metric", "budgets", "frames")
AUTO_SETTINGS = 4                  # values an `auto` grid entry (and the default grid) takes
LOG_NAME = "rows.jsonl"
REMEASURED_NAME = "remeasured.json"      # the front's interleaved re-measurement, for --resume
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
    runs: int = MIN_RUNS
    reference_samples: int = REFERENCE_SAMPLES
    seed: int = 0
    workers: int = 1
    metric: str = DEFAULT_METRIC
    budgets: list[float] | None = None       # None: 1, 2, 4, … ms up to the slowest row
    frames: list[int] = field(default_factory=lambda: [1])   # the frames axis (1: a still)
    chunk: int | None = None    # jobs a Dask task (None: `cluster.job_chunks` chooses)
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
    from ..rendering import parse_size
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
    if "frames" in data:
        values = as_list("frames")
        if not values or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1
                                 for v in values):
            raise UserError(f"frames: expected whole numbers ≥ 1, got {data['frames']!r}",
                            file=file, line=line("frames"), fix="write frames: 8 or [1, 8]")
        spec.frames = [int(v) for v in values]
        where["frames"] = (file, line("frames"))
    if "metric" in data:
        try:
            spec.metric = get_metric(data["metric"], source="metric:").name
        except UserError as exc:
            raise UserError(exc.message, file=file, line=line("metric"), fix=exc.fix) from None
        where["metric"] = (file, line("metric"))
    if "budgets" in data:
        value = data["budgets"]
        text = ",".join(str(v) for v in value) if isinstance(value, list) else str(value)
        try:
            spec.budgets = parse_budgets(text, source="budgets:")
        except UserError as exc:
            raise UserError(exc.message, file=file, line=line("budgets"), fix=exc.fix) from None
        where["budgets"] = (file, line("budgets"))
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
    from ..rendering import check_seed
    file, line = spec.source("seed")
    check_seed(spec.seed, "seed", file=file, line=line)
    get_metric(spec.metric)
    if spec.budgets is not None:
        spec.budgets = parse_budgets(",".join(map(str, spec.budgets)))
    from ..frames import check_frames
    file, line = spec.source("frames")
    for f in spec.frames:
        try:
            check_frames(f, "frames")
        except UserError as exc:
            raise UserError(exc.message, file=file, line=line, fix=exc.fix) from None
    for name, lst in (("scenes", spec.scenes), ("sizes", spec.sizes),
                      ("devices", spec.devices), ("frames", spec.frames)):
        if not lst:
            raise UserError(f"the sweep's {name} list is empty", fix="give at least one")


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
                    for combo, frames in itertools.product(
                            itertools.product(*(grid[k] for k in keys)), spec.frames):
                        overrides = tuple(zip(keys, combo))
                        params = g.validated_params(dict(overrides), scene=seen)
                        _, _, radius = ao_radius(g, params)
                        gparams = tuple(sorted(params[gnode].model_dump().items()))
                        # a sequence is compared at its last frame (the others' references
                        # come from the cache as the job runs: `evidence.temporal`)
                        last = seen.with_frame(frames - 1, frames) if frames > 1 else seen
                        req = ReferenceRequest(source, cam, tuple(wh), g.nodes[gnode].stage,
                                               gparams, radius, spec.reference_samples,
                                               falloff_range=falloff_definition(g, params),
                                               frame=max(frames - 1, 0), frames=frames
                                               ).with_key(last)
                        refs.setdefault(req.key, req)
                        jid = job_id(source, cam, wh, g.file, overrides, spec.seed, req.key,
                                     frames)
                        jobs.append(Job(source, cam, tuple(wh), g.file, overrides, spec.runs,
                                        spec.seed, None, req, tuple(grid_keys), jid,
                                        frames=frames))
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
    """Write a row's AO (`images/<id>_ao.png`, grey), its signed error against the
    reference (`images/<id>_error.png`: red too bright, blue too dark, grey background, on a
    symmetric scale given in the row), its FLIP map (`images/<id>_flip.png`, FLIP's magma,
    0 black to 1 white-yellow) and, once per reference, the reference AO
    (`images/reference_<key>.png`); name them in `row["images"]`. The report links each
    point of its Pareto plot to them and shows the winners' in its image grid. Takes the
    arrays out of the row."""
    import imageio.v3 as iio
    import matplotlib

    from ..files import write_atomic
    from ..output import to_png_pixels
    from .images import error_limit

    ao = row.pop("_ao", None)
    flip = row.pop("_flip", None)
    playback = row.pop("_playback", None)
    if ao is None:
        return
    folder = Path(out_dir) / IMAGES_DIR
    folder.mkdir(parents=True, exist_ok=True)

    def png(name: str, pixels) -> str:
        rel = f"{IMAGES_DIR}/{name}"
        write_atomic(Path(out_dir) / rel, lambda p: iio.imwrite(p, pixels, extension=".png"))
        return rel

    images = {"ao": png(f"{row['id']}_ao.png", to_png_pixels(ao, "unit")[0])}
    if reference is not None and reference.ao.shape == ao.shape:
        err = ao.astype(np.float64) - reference.ao
        mask = np.asarray(reference.mask) > 0.5
        lim = error_limit(err, reference.mask)
        rgba = matplotlib.colormaps["RdBu_r"]((np.clip(err / lim, -1, 1) + 1) / 2)
        rgb = (rgba[..., :3] * 255 + 0.5).astype(np.uint8)
        rgb[~mask] = 128
        images["error"] = png(f"{row['id']}_error.png", rgb)
        row["error_image_limit"] = float(lim)
        ref_name = f"reference_{reference.key[:20]}.png"
        if not (folder / ref_name).is_file():
            png(ref_name, to_png_pixels(reference.ao, "unit")[0])
        images["reference"] = f"{IMAGES_DIR}/{ref_name}"
    if flip is not None:
        rgba = matplotlib.colormaps["magma"](np.clip(np.asarray(flip, np.float64), 0, 1))
        images["flip"] = png(f"{row['id']}_flip.png",
                             (rgba[..., :3] * 255 + 0.5).astype(np.uint8))
    if playback is not None:          # a sequence: technique | truth, frame by frame
        rel = f"{IMAGES_DIR}/{row['id']}_playback.gif"
        write_atomic(Path(out_dir) / rel, lambda p: iio.imwrite(
            p, playback, extension=".gif", duration=100, loop=0))
        images["playback"] = rel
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
    """The specs a sweep's workers take, one per OpenCL device: `all` expanded to the
    devices that pass their probe, the others and duplicates noted (`device.choose_devices`;
    exit 2 for a spec that names no device)."""
    from ..rendering import warn
    from ..device import choose_devices
    return [spec for spec, _ in choose_devices(specs, note or warn)]


def run_sweep(spec: SweepSpec, out_dir: str | Path = "out", *, resume: bool = False,
              scheduler: str | None = None, progress: bool | None = None,
              cache: ReferenceCache | None = None, echo=print,
              reference_device: str | None = None) -> list[dict]:
    """Run `spec`, writing `out_dir`; return the rows (those of earlier runs included when
    resuming). `spec.workers == 0` runs every job in this process, without Dask; else a
    local Dask cluster of `spec.workers` single-threaded workers per device, or the
    cluster at `scheduler` (or `$CLAO_DASK_SCHEDULER`).

    Combinations run in a shuffled order (seeded by `spec.seed`), and at the end the rows
    that can make a front (`front_candidates`) are timed again, interleaved
    (`jobs.remeasure`), so that a drift of the machine's speed over the sweep ranks
    nothing."""
    import random
    out = Path(out_dir)
    t_start = time.perf_counter()
    plan = plan_sweep(spec)
    scheduler = scheduler or os.environ.get("CLAO_DASK_SCHEDULER") or None
    devices = plan.devices if scheduler else resolve_devices(plan.devices)
    cache = cache or ReferenceCache()
    order = {j.id: i for i, j in enumerate(plan.jobs)}
    done = {r["id"]: r for r in read_log(out)} if resume else {}
    todo = [j for j in plan.jobs if j.id not in done]
    random.Random(spec.seed).shuffle(todo)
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
    if not resume:
        (out / REMEASURED_NAME).unlink(missing_ok=True)
    rows = [done[j.id] for j in plan.jobs if j.id in done]
    meta = {"devices": devices, "scheduler": scheduler, "workers": spec.workers}
    # references are work too: the bar moves while they are computed, not only after
    bar = _progress(len(missing) + len(todo), "sweep", progress)
    interrupted = False

    def on_reference(ref: Reference):
        cache.put(ref)
        references[ref.key] = ref
        ref_records[ref.key] = {**ref.meta, "cached": False}
        bar.update(1)

    def on_row(row: dict):
        write_row_images(out, row, references.get(row.get("reference_key")))
        with deferred_interrupt():      # a row is in the log and in `rows`, or in neither
            log.commit(row)
            rows.append(row)
        bar.update(1)

    jobs_by_id = {j.id: j for j in plan.jobs}

    def finish(run_groups):
        """Re-measure the front's candidates (or reuse a finished re-measurement of these
        very rows) and apply the new timings to `rows`."""
        timings = remeasure_front(out, rows, jobs_by_id, spec, run_groups, bar)
        meta["remeasured"] = len(timings)
        apply_remeasured(rows, timings)

    try:
        if not todo and saved_remeasurement(out, rows) is not None:
            finish(lambda groups: iter(()))         # nothing to run, on no device
        elif spec.workers == 0 and not scheduler:
            if todo:
                run_inline(todo, missing, references, devices, on_reference, on_row,
                           progress, reference_device)
            finish(lambda groups: inline_groups(groups, devices, spec))
        else:
            from .cluster import remeasure_on_cluster, run_on_cluster
            meta.update(run_on_cluster(
                todo, missing, references, devices, spec.workers, scheduler, on_reference,
                on_row, finish=lambda client: finish(
                    lambda groups: remeasure_on_cluster(client, groups, spec.runs,
                                                        spec.seed)), chunk=spec.chunk))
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
                analysis = write_outputs(out, rows, spec, plan, list(ref_records.values()),
                                         meta)
    echo(f"wrote {', '.join(str(out / f) for f in OUTPUT_FILES)}")
    if rows:
        echo(budget_summary(analysis))
    floor = sum(bool(r.get("floor_warning")) for r in rows)
    if floor:
        print(f"clao: warning: in {floor} of {len(rows)} rows the reference's noise floor "
              "exceeds half the row's RMSE; raise --reference-samples", file=sys.stderr)
    noisy = sum(bool(r.get("time_noisy")) for r in rows)
    if noisy:
        print(f"clao: warning: the timing of {noisy} of {len(rows)} rows stayed noisy "
              "(95 % interval wider than 10 % of the median after up to 30 runs); they are "
              "drawn with their interval and tied with the settings it overlaps, not ranked; "
              "a quieter machine narrows them", file=sys.stderr)
    return rows


def budget_summary(analysis) -> str:
    """The budget list as text: per panel and budget, the best overall setting (or the
    tie)."""
    m = analysis.metric
    lines = [f"best by {m.label} ({m.direction}) within each budget:"]
    for panel in analysis.panels:
        lines.append(f"  {panel.device}, {panel.size}:")
        for p in panel.picks_for("all"):
            lines.append(f"    {p.budget:g} ms: {pick_text(p, m)}")
    return "\n".join(lines)


def pick_text(p, metric) -> str:
    """One budget's pick in words: the setting, a tie, or what fits no budget."""
    from .front import format_value
    if p.best is None:
        return ("no setting fits" + (f" (fastest: {p.fastest.key} at {p.fastest.time_ms:.3g} ms)"
                                     if p.fastest else ""))
    def one(e):
        edge = " (its time straddles the budget)" if e.time_lo <= p.budget < e.time_hi else ""
        return (f"{e.key} ({e.time_ms:.3g} ms, {metric.label} "
                f"{format_value(e.value, metric)}){edge}")
    if p.is_tie:
        return "tied: " + "; ".join(one(e) for e in p.contenders)
    return one(p.best)


def front_candidates(rows: list[dict]) -> set[str]:
    """Ids of the rows that can decide a ranking: those of every entry on a front, overall
    or of its own technique, under any metric."""
    from .front import entries, mark_front
    ids: set[str] = set()
    for metric in METRIC_TABLE.values():
        every = entries(rows, metric)
        for key in sorted({(e.device, e.size) for e in every}):
            mine = [e for e in every if (e.device, e.size) == key]
            groups = [mine] + [[e for e in mine if e.technique == t]
                               for t in sorted({e.technique for e in mine})]
            for group in groups:
                for e in mark_front(group, metric):
                    ids.update(r["id"] for r in e.rows)
    return ids


REMEASURE_PASSES = 3     # re-timing can move the front; new candidates get timed with the rest


def remeasure_front(out: Path, rows: list[dict], jobs_by_id: dict, spec: SweepSpec,
                    run_groups, bar) -> dict:
    """{row id: timing columns} of the interleaved re-measurement: reused from
    `remeasured.json` when it was made for exactly these rows, else run (`run_groups`
    takes {device name: [jobs]}) and stored there. Where the new times bring rows onto a
    front that were not timed again, all the candidates are timed again together, up to
    `REMEASURE_PASSES` passes."""
    from ..files import write_atomic
    saved = saved_remeasurement(out, rows)
    if saved is not None:
        return saved
    ids = sorted(r["id"] for r in rows)
    by_id = {r["id"]: r for r in rows}
    wanted = {i for i in front_candidates(rows) if i in jobs_by_id}
    timings: dict = {}
    passes = 0
    while wanted - set(timings) and passes < REMEASURE_PASSES:
        wanted |= set(timings)
        groups: dict[str, list[Job]] = {}
        for i in sorted(wanted):
            groups.setdefault(by_id[i]["device"], []).append(jobs_by_id[i])
        bar.total = (bar.total or 0) + len(wanted)
        bar.refresh()
        found = {}
        for name, result in run_groups(groups):
            found.update(result)
            bar.update(len(groups[name]))
        if not found:
            break
        timings = found
        passes += 1
        trial = [dict(r) for r in rows]
        apply_remeasured(trial, timings)
        wanted = {i for i in front_candidates(trial) if i in jobs_by_id}
    if timings:
        text = json.dumps(jsonable({"rows": ids, "timings": timings, "passes": passes}))
        write_atomic(out / REMEASURED_NAME, lambda t: Path(t).write_text(text))
    return timings


def saved_remeasurement(out: Path, rows: list[dict]) -> dict | None:
    """The stored re-measurement when it was made for exactly these rows, else None."""
    path = Path(out) / REMEASURED_NAME
    if not path.is_file():
        return None
    try:
        saved = json.loads(path.read_text())
        if saved.get("rows") == sorted(r["id"] for r in rows):
            return dict(saved["timings"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        pass
    return None


REMEASURED_KEYS = ("time_ms", "time_ms_lo", "time_ms_hi", "time_noisy", "runs", "times_ms",
                   "stage_ms", "time_ms_first", "first_pass", "remeasured")
FIRST_PASS_KEYS = ("time_ms", "time_ms_lo", "time_ms_hi", "time_noisy", "runs")


def apply_remeasured(rows: list[dict], timings: dict) -> None:
    """Each re-measured row takes its new timing; its first pass stays in `first_pass`
    (and `time_ms_first`)."""
    for r in rows:
        t = timings.get(r["id"])
        if t is None:
            continue
        first = r["first_pass"] if r.get("remeasured") else \
            {k: r.get(k) for k in FIRST_PASS_KEYS}
        r.update(t)
        r["first_pass"] = first
        r["time_ms_first"] = first["time_ms"]
        r["remeasured"] = True


def inline_groups(groups: dict, devices: list, spec: SweepSpec):
    """Run each device's re-measurement in this process, on the sweep's device of that
    name; yields (device name, {id: timing}). A device no longer present keeps its first
    pass."""
    from ..device import get_device
    from .jobs import remeasure
    by_name = {}
    for d in devices or [None]:
        by_name.setdefault(get_device(d).info()["name"], d)
    for name, jobs in sorted(groups.items()):
        if name not in by_name:
            print(f"clao: warning: device {name!r} of {len(jobs)} rows is not in this sweep; "
                  "their first timing stands", file=sys.stderr)
            continue
        yield name, remeasure(jobs, spec.runs, spec.seed, device=by_name[name])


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
    """Every reference, then every job, in this process; devices taken in turn. The sweep's
    bar counts the references (`on_reference`); a reference's own rays show below it."""
    from .jobs import run_job
    from .reference import compute_reference
    for req in missing.values():
        on_reference(compute_reference(req, device=reference_device, progress=bool(progress)))
    for i, job in enumerate(jobs):
        from dataclasses import replace
        dev = devices[i % len(devices)] if devices else None
        on_row(run_job(replace(job, device=dev), references[job.reference.key]))


# ---- outputs ----------------------------------------------------------------------------
CSV_COLUMNS = ("scene", "camera", "size", "graph", "technique", "ao_stage", "radius",
               "time_ms", "time_ms_lo", "time_ms_hi", "time_noisy", "remeasured",
               "time_ms_first", "gbuffer_ms", "taps_per_pixel", "bytes_per_pixel",
               "mae", "rmse", "rmse_corrected", "noise_floor",
               "floor_warning", "psnr", "ssim", "bias", "flip", "flip_image",
               "screen_ref_mae", "mae_vs_screen_ref", "screen_ref_rmse", "rmse_vs_screen_ref",
               "screen_ref_psnr", "psnr_vs_screen_ref", "screen_ref_ssim", "ssim_vs_screen_ref",
               "screen_ref_flip", "flip_vs_screen_ref", "screen_ref_bias", "bias_vs_screen_ref",
               "reference_definition", "frames", "flicker", "flicker_reference",
               "temporal_instability", "ghosting", "device",
               "driver", "platform", "worker", "worker_pid", "host", "runs", "seed", "wall_ms",
               "reference_samples", "reference_stage", "reference_key", "clao_version",
               "git_commit", "kernel_sources_hash", "cpu_model", "id")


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


def _f(v, fmt="{:.4f}"):
    return "—" if v is None else fmt.format(v)


def _interval(lo, v, hi, metric=None) -> str:
    from .front import format_value
    if v is None:
        return "—"
    if metric is None:
        return f"{v:.3g} [{lo:.3g}–{hi:.3g}]"
    if lo == hi:
        return format_value(v, metric)
    return f"{format_value(v, metric)} [{format_value(lo, metric)}–{format_value(hi, metric)}]"


def analysis_markdown(analysis) -> list[str]:
    """The budget list, the front and every setting, under the analysis's one metric."""
    m = analysis.metric
    lines = [f"Every ranking below is by **{m.label}** ({m.direction}). Times are the median "
             "device ms after the G-buffer with its 95 % interval; errors are means over "
             "scenes and cameras, with a 95 % interval over them where there are several. "
             "Settings whose time and error intervals both overlap are **tied**: noise, not "
             "a ranking, separates them.", ""]
    for panel in analysis.panels:
        techs = panel.techniques
        lines += [f"## Best setting under each time budget — {panel.device}, {panel.size}", "",
                  "| budget | best overall | " + " | ".join(techs) + " |",
                  "|---:|---|" + "---|" * len(techs)]
        for b in analysis.budgets:
            cells = [pick_text(panel.pick_at(b, "all"), m)]
            for t in techs:
                cells.append(pick_text(panel.pick_at(b, t), m))
            lines.append(f"| {b:g} ms | " + " | ".join(c.replace("|", "/") for c in cells) + " |")
        lines += ["", f"## Pareto front by {m.label} — {panel.device}, {panel.size}", "",
                  f"| # | technique | setting | ms [95 %] | {m.label} | tied with | timing |",
                  "|--:|---|---|---:|---:|---|---|"]
        for e in panel.front:
            lines.append(f"| {e.number} | {e.technique} | {e.setting} | "
                         f"{_interval(e.time_lo, e.time_ms, e.time_hi)} | "
                         f"{_interval(e.value_lo, e.value, e.value_hi, m)} | "
                         f"{', '.join(e.tied_with) or '—'} | {'noisy' if e.noisy else 'ok'} |")
        lines.append("")
    return lines


def rows_to_markdown(rows: list[dict], references: list[dict], meta: dict,
                     prov: dict, analysis) -> str:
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
              "median device ms of every node after the G-buffer (at least 5 runs, up to 30 "
              "while its 95 % interval is wider than 10 %; the front's candidates timed again, "
              "interleaved, at the end); errors are of output `ao` against "
              + ("each imported frame's reference (its row's reference_stage)"
                 if meta.get("gbuffer") else "the cosine-weighted ray-traced reference") +
              " over mask pixels; FLIP is NVIDIA's, on the AO and "
              "(flip img) on the shaded image against the reference AO's shading. "
              "rmse* = √(RMSE² − floor²), the reference's noise floor taken out.", ""]
    if meta.get("reference_note"):        # imported frames: what their rows are against
        lines += [f"**Reference:** {meta['reference_note']}", ""]
    warn = [r for r in rows if r.get("floor_warning")]
    if warn:
        lines += [f"**Warning:** in {len(warn)} rows the reference's noise floor exceeds half "
                  "the row's RMSE; raise --reference-samples for those.", ""]
    noisy = [r for r in rows if r.get("time_noisy")]
    if noisy:
        lines += [f"**Noisy timing:** {len(noisy)} rows kept a 95 % interval wider than 10 % "
                  "of their median after 30 runs; they tie with what their interval overlaps.",
                  ""]
    lines += analysis_markdown(analysis)
    lines += ["## Rows", "",
              "| scene | cam | size | technique | setting | ms [95 %] | MAE | RMSE | floor | "
              "rmse* | PSNR | SSIM | FLIP | flip img | bias | worker |",
              "|---|--:|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        ms = _interval(r.get("time_ms_lo", r["time_ms"]), r["time_ms"],
                       r.get("time_ms_hi", r["time_ms"]))
        lines.append(f"| {r['scene']} | {r['camera']} | {r['size']} | {r['technique']} | "
                     f"{setting_label(r)} | {ms}{' noisy' if r.get('time_noisy') else ''} | "
                     f"{_f(r['mae'])} | {_f(r['rmse'])} | {_f(r['noise_floor'])} | "
                     f"{_f(r['rmse_corrected'])} | {_f(r['psnr'], '{:.2f}')} | {_f(r['ssim'])} | "
                     f"{_f(r.get('flip'))} | {_f(r.get('flip_image'))} | "
                     f"{_f(r['bias'], '{:+.4f}')} | {r['worker']} |")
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
    from ..files import write_text_atomic
    write_text_atomic(path, text)


def write_outputs(out_dir: Path, rows: list[dict], spec: SweepSpec, plan: SweepPlan,
                  references: list[dict], meta: dict):
    """sweep.csv, sweep.json, sweep.md and pareto.png from the committed rows (atomic), all
    from one `front.analyse` of them under the sweep's metric; returns that analysis."""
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
    analysis = analyse(rows, spec.metric, spec.budgets)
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
                    "reference_samples": spec.reference_samples, "workers": spec.workers,
                    "metric": spec.metric, "budgets": spec.budgets},
           "run": {**meta, "overhead_ms_per_task": overhead,
                   "reference_ms": float(sum(r.get("ms", 0) for r in references
                                             if not r.get("cached")))},
           "notes": ["time_ms: median over `runs` after a warm-up of the device ms (host ms "
                     "for host stages) of every node after the G-buffer; time_ms_lo, "
                     "time_ms_hi: a 95 % bootstrap interval of that median; time_noisy: the "
                     "interval stayed wider than 10 % of the median after 30 runs; "
                     "remeasured: timed again, interleaved with the other front candidates, "
                     "at the end (time_ms_first: the first pass)",
                     "taps_per_pixel, bytes_per_pixel (and tap_bytes_, flops_per_pixel): "
                     "the work of the timed nodes together, from each stage's stated "
                     "formula (Stage.work), device-independent; null where a node states "
                     "none",
                     "flip: NVIDIA FLIP (LDR, 67 pixels per degree) of the AO, averaged over "
                     "mask pixels; flip_image: of the shaded image against the same shading "
                     "of the reference AO",
                     "analysis: the front and budget picks under spec.metric (front.py)",
                     "psnr: null where the technique equals the reference over the mask "
                     "(infinite PSNR)",
                     "bias = mean(technique - reference): positive is too bright",
                     "rmse_corrected = sqrt(rmse^2 - noise_floor^2); noise_floor = RMS of the "
                     "reference's per-pixel standard error over the mask"],
           "references": refs, "analysis": analysis.to_json(), "rows": rows}
    out_dir.mkdir(parents=True, exist_ok=True)
    _atomic_text(out_dir / "sweep.csv", rows_to_csv(rows, plan.grid_keys))
    _atomic_text(out_dir / "sweep.json", json.dumps(jsonable(doc), indent=1) + "\n")
    _atomic_text(out_dir / "sweep.md", rows_to_markdown(rows, refs, meta, prov, analysis))
    pareto_plot(analysis, out_dir / "pareto.png", scenes=sorted({r["scene"] for r in rows}))
    return analysis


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
