"""`clao tune`: the most accurate settings of a graph whose device time fits a budget.

The search is optuna's (TPE with a constraint, and pruning of trials that blow the budget by
`PRUNE_FACTOR` on a view); nothing here searches by itself. What is searched comes from the
stages' own models (`tuning_space`: declared ranges and choices; never the AO radius, which
defines what is estimated, nor a seed), narrowed by the graph's optional `tune:` section.
Counts are integers searched on a log scale: a slice method's slices (or directions) and
steps in place of its quality preset (`TUNE_SUPERSEDED`: a preset beside them would be ignored
in every trial), SAO's taps and its MIP choice; where a graph leaves a count to its preset,
the preset's value is where the search starts (`effective_value`), so a graph at `high` is
trial 0 as 3x3 and a better count within the budget can win.

Each trial renders the graph's `ao` on the tuning views and compares it with the cached
ray-traced reference of the same view, size and radius (`clao.evidence.reference`): the
objective is the mean `--metric` over those views (minimised, or maximised for PSNR and
SSIM), the constraint the slowest view's median time (every node after the G-buffer,
`budget_time_ms`). Views come from each scene's `cameras:` list, or, for a scene with one
camera, from a seeded orbit around its look-at point; every other view is held out and only
scored at the end. Each scene is rendered at its own image size unless `--size` is given.

The search's times are medians of a few runs and vary by about ±30 % on a busy machine, so
they only nominate. After the search, settings are taken best error first among those whose
search time was within `budget × (1 + REMEASURE_MARGIN)`, and each is measured afresh
(after a warm-up, the median of at least `REMEASURE_RUNS` runs on every view, tuning and
held out, each at its own size); the first whose slowest view meets the budget is the best.
The default settings compete like any trial (they are trial 0 where the space holds them)
and are always re-measured, so the result can say whether they met the budget. When nothing
meets it there is no best: `BudgetNotMet` (exit 4) names the fastest re-measured time.

One result object (`tune.json`) is built first; `trials.csv`, `best.yaml`, the printed lines
and `clao report` are derived from it. optuna's journal `DIR/tune.journal` lets an
interrupted run resume.
"""
from __future__ import annotations

import copy
import csv
import dataclasses
import hashlib
import io
import json
import math
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import BudgetNotMet, GraphError, UserError
from ..core.params import ROLE_AO_RADIUS, ROLE_SEED, param_roles, tuning_space
from ..files import write_text_atomic

ORBIT_CAMERAS = 4          # a one-camera scene is tuned on 2 orbit views, held out on 2
PRUNE_FACTOR = 1.25        # a trial over budget by this much on any view is pruned
# "met the budget": the median of at least this many fresh runs per view, after a warm-up
REMEASURE_RUNS = 10
# search times are medians of few runs (±30 % on a busy machine): a setting up to this much
# over the budget in the search may still meet it when re-measured, so it is tried
REMEASURE_MARGIN = 0.25


# ---------------------------------------------------------------------------------------------
# the search space

@dataclass(frozen=True)
class Dimension:
    """One tuned parameter: `node.param`, a numeric range or a list of choices."""
    key: str
    kind: str                  # "int", "float" or "categorical"
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple = ()


def _annotation_kind(field_info) -> str:
    ann = field_info.annotation
    args = [a for a in typing.get_args(ann) if a is not type(None)]
    if args and len(args) == len(typing.get_args(ann)) - 1 and len(args) == 1:
        ann = args[0]         # `int | None`: None stands for the preset's value (a count)
    if ann is bool:
        return "categorical"
    if ann is int:
        return "int"
    if ann is float:
        return "float"
    return "categorical"


def search_space(graph) -> list[Dimension]:
    """Every tunable `node.param` of the graph, with the graph's `tune:` narrowing applied."""
    narrowing = dict(getattr(graph, "tune", {}) or {})
    dims: list[Dimension] = []
    for name, spec in graph.nodes.items():
        Params = spec.stage_cls.Params
        space = tuning_space(Params)
        for param, decl in space.items():
            key = f"{name}.{param}"
            if param in Params.TUNE_SUPERSEDED and key not in narrowing:
                continue
            kind = _annotation_kind(Params.model_fields[param])
            if "choices" in decl:
                dims.append(Dimension(key, "categorical", choices=tuple(decl["choices"])))
            else:
                dims.append(Dimension(key, kind if kind != "categorical" else "float",
                                      float(decl["low"]), float(decl["high"]),
                                      bool(decl.get("log", False))))
    by_key = {d.key: d for d in dims}
    for key, values in narrowing.items():
        line = getattr(graph, "tune_lines", {}).get(key)
        node, _, param = key.partition(".")
        if node not in graph.nodes or param not in graph.nodes[node].stage_cls.Params.model_fields:
            raise GraphError(f"tune: {key}: no such node parameter", file=graph.file, line=line,
                             fix="name a NODE.PARAM of this graph")
        role = param_roles(graph.nodes[node].stage_cls.Params).get(param)
        if role == ROLE_AO_RADIUS:
            raise GraphError(f"tune: {key} is the AO radius, which defines what is estimated "
                             "(the reference's max_distance), so it is never tuned",
                             file=graph.file, line=line,
                             fix=f"remove {key} from tune: and set it in params")
        if role == ROLE_SEED:
            raise GraphError(f"tune: {key} is a seed; seeds are never tuned", file=graph.file,
                             line=line, fix=f"remove {key} from tune:")
        if key not in by_key:
            raise GraphError(f"tune: {key} declares no tuning range in its stage",
                             file=graph.file, line=line,
                             fix="tune: narrows the parameters the stages declare: "
                                 + (", ".join(by_key) or "this graph has none"))
        base = by_key[key]
        if not isinstance(values, list) or not values:
            raise GraphError(f"tune: {key} must be [low, high] or a list of choices",
                             file=graph.file, line=line, fix=f"e.g. {key}: [8, 32]")
        if base.kind in ("int", "float") and len(values) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            low, high = float(values[0]), float(values[1])
            if not low < high:
                raise GraphError(f"tune: {key}: low {values[0]} is not below high {values[1]}",
                                 file=graph.file, line=line, fix="write [low, high]")
            by_key[key] = dataclasses.replace(base, low=low, high=high,
                                              log=base.log and low > 0)
        else:
            by_key[key] = Dimension(key, "categorical", choices=tuple(values))
    for key, dim in by_key.items():       # every value the search may pick must validate
        node, _, param = key.partition(".")
        probe = [dim.low, dim.high] if dim.kind != "categorical" else list(dim.choices)
        for v in probe:
            v = int(v) if dim.kind == "int" else v
            try:
                graph.validated_params({key: v})
            except GraphError as exc:
                raise GraphError(f"tune: {key}: {v!r} is not a valid value ({exc.message})",
                                 file=graph.file, line=getattr(graph, "tune_lines", {}).get(key),
                                 fix="narrow the range to valid values") from None
    return list(by_key.values())


def default_point(graph, dims: list[Dimension]) -> dict[str, Any]:
    """The graph's own values of the searched parameters, where each lies in the space."""
    params = graph.validated_params()
    point = {}
    for d in dims:
        node, _, name = d.key.partition(".")
        value = params[node].effective_value(name)     # a preset's count where None
        if d.kind == "categorical":
            if value in d.choices:
                point[d.key] = value
        elif isinstance(value, (int, float)) and not isinstance(value, bool) and \
                d.low <= value <= d.high:
            point[d.key] = int(value) if d.kind == "int" else float(value)
    return point if len(point) == len(dims) else {}


def suggest(trial, dims: list[Dimension]) -> dict[str, Any]:
    out = {}
    for d in dims:
        if d.kind == "int":
            out[d.key] = trial.suggest_int(d.key, int(d.low), int(d.high), log=d.log)
        elif d.kind == "float":
            out[d.key] = trial.suggest_float(d.key, d.low, d.high, log=d.log)
        else:
            out[d.key] = trial.suggest_categorical(d.key, list(d.choices))
    return out


# ---------------------------------------------------------------------------------------------
# cameras

def orbit_cameras(scene, count: int = ORBIT_CAMERAS, seed: int = 0) -> list:
    """The scene's camera and `count − 1` more on a seeded orbit about its look-at point:
    the same distance and height, turned 20–60° either way about the up axis."""
    from ..scene import Camera
    cam = scene.camera
    rng = np.random.default_rng(seed)
    up = np.asarray(cam.up, np.float64)
    up = up / np.linalg.norm(up)
    offset = np.asarray(cam.position, np.float64) - np.asarray(cam.look_at, np.float64)
    cams = [cam]
    for k in range(count - 1):
        angle = math.radians(rng.uniform(20.0, 60.0)) * (1 if k % 2 == 0 else -1)
        c, s = math.cos(angle), math.sin(angle)
        # Rodrigues' rotation of the offset about `up`
        rotated = (offset * c + np.cross(up, offset) * s + up * np.dot(up, offset) * (1 - c))
        cams.append(Camera(np.asarray(cam.look_at) + rotated, np.asarray(cam.look_at),
                           np.asarray(cam.up), cam.fov_y, cam.near, cam.far))
    return cams


def scene_views(scene) -> list:
    """(scene seen through camera k) for each camera the scene offers, or the orbit."""
    if len(scene.cameras) > 1:
        return [scene.with_camera(k) for k in range(len(scene.cameras))]
    return [dataclasses.replace(scene, camera=c, cameras=[c], cache=scene.cache)
            for c in orbit_cameras(scene)]


def split_views(views: list) -> tuple[list, list]:
    """(tuning views, held-out views): every other view is held out, at least one each."""
    if len(views) < 2:
        raise UserError("tuning needs at least two views (one to tune on, one held out)",
                        fix="give the scene a cameras: list of two or more")
    return views[0::2], views[1::2]


# ---------------------------------------------------------------------------------------------
# one evaluation

@dataclass(frozen=True)
class View:
    """One view a graph is tuned or judged on: a scene through one camera, at its size."""
    scene_name: str                 # the scene as the user named it
    index: int                      # camera k of its `cameras:` list, or orbit view k
    scene: Any = field(compare=False, repr=False)
    size: tuple = (0, 0)            # (width, height)
    held_out: bool = False


def budget_time_ms(report: dict, gbuffer: str) -> float:
    """What a budget counts in one render's report: every node after the G-buffer, at its
    device time (its host time where it has none)."""
    return float(sum((s["device_ms"] if s["device_ms"] is not None else s["host_ms"])
                     for s in report["stages"] if s["node"] != gbuffer))


@dataclass
class Evaluation:
    error: float                    # mean over views of the per-view error
    time_ms: float                  # the slowest view's median time
    per_view: list = field(default_factory=list)     # one dict per view, see `evaluate`
    pruned: bool = False

    def error_on(self, held_out: bool) -> float:
        errors = [v["error"] for v in self.per_view if v["held_out"] == held_out]
        return float(np.mean(errors)) if errors else math.nan


class Evaluator:
    """Renders a graph with given overrides on views and scores it against references."""

    def __init__(self, graph, device, *, runs: int, reference_samples: int,
                 metric: str = "mae", seed: int = 0, cache=None, progress: bool = False):
        from ..device import get_device
        from .reference import ReferenceCache
        self.graph = graph
        self.device = get_device(device)
        self.runs = max(1, int(runs))
        self.reference_samples = int(reference_samples)
        self.metric = metric
        self.seed = int(seed)
        self.cache = cache or ReferenceCache()
        self.progress = progress
        self.reference_ms = 0.0
        self._refs: dict = {}

    def reference(self, view: View, radius: float):
        from ..graph.roles import gbuffer_node
        from .reference import ReferenceRequest, get_reference
        key = (view.scene_name, view.index, tuple(view.size), radius)
        if key not in self._refs:
            gspec = self.graph.nodes[gbuffer_node(self.graph)]
            scene = view.scene
            req = ReferenceRequest(scene=str(scene.path or scene.name), camera=view.index,
                                   size=tuple(view.size), gbuffer_stage=gspec.stage,
                                   gbuffer_params=tuple(sorted(gspec.params.items())),
                                   max_distance=radius, samples=self.reference_samples)
            req = req.with_key(scene)
            t0 = time.perf_counter()
            ref, _hit = get_reference(req, self.cache, scene=scene, progress=self.progress)
            self.reference_ms += (time.perf_counter() - t0) * 1e3
            self._refs[key] = ref
        return self._refs[key]

    def evaluate(self, overrides: dict, views: list[View], *, runs: int | None = None,
                 budget_ms: float | None = None) -> Evaluation:
        """Each view: one warm-up render, then `runs` timed ones; its median time and its
        error against the reference. With `budget_ms`, stops (pruned) at the first view over
        `PRUNE_FACTOR` times it."""
        from ..rendering import render
        from .metrics import compare
        from ..graph.roles import ao_radius, gbuffer_node
        gnode = gbuffer_node(self.graph)
        runs = max(1, int(runs or self.runs))
        per_view = []
        for view in views:
            # each scene's own ao_radius (if it gives one) sets what is estimated
            _, _, radius = ao_radius(self.graph, self.graph.validated_params(
                overrides, scene=view.scene))
            ref = self.reference(view, radius)
            kwargs = dict(device=self.device, size=tuple(view.size), overrides=overrides,
                          outputs=["ao"], seed=self.seed)
            result = render(view.scene, self.graph, **kwargs)     # warm-up: kernel builds
            times = []
            for _ in range(runs):
                result = render(view.scene, self.graph, **kwargs)
                times.append(budget_time_ms(result.report, gnode))
            m = compare(result.outputs["ao"], ref.ao, ref.mask, with_flip=self.metric == "flip")
            per_view.append({"scene": view.scene_name, "view": view.index,
                             "size": list(view.size), "held_out": view.held_out,
                             "error": float(m[self.metric]),
                             "time_ms": float(np.median(times)), "runs": runs})
            if budget_ms is not None and per_view[-1]["time_ms"] > PRUNE_FACTOR * budget_ms:
                return Evaluation(per_view[-1]["error"], per_view[-1]["time_ms"], per_view,
                                  pruned=True)
        return Evaluation(float(np.mean([v["error"] for v in per_view])),
                          float(max(v["time_ms"] for v in per_view)), per_view)


# ---------------------------------------------------------------------------------------------
# the run

def _study_name(graph, dims: list[Dimension], scenes: list[str], sizes: dict, budget_ms,
                metric: str) -> str:
    # a changed space, size or metric is another study: its trials would not compare
    text = json.dumps({"graph": graph.file, "nodes": sorted(graph.nodes),
                       "space": [dataclasses.asdict(d) for d in dims], "scenes": scenes,
                       "sizes": sizes, "budget": budget_ms, "metric": metric}, default=str)
    return "clao-tune-" + hashlib.sha256(text.encode()).hexdigest()[:12]



def best_graph_yaml(graph, best: dict[str, Any], label: str = "") -> str:
    """The graph's YAML with the best parameters written into its nodes; `label` says which
    setting they are (for the description)."""
    import yaml
    from ..resources import resolve_named
    path = resolve_named("graphs", graph.file) or Path(graph.file)
    data = yaml.safe_load(Path(path).read_text()) if Path(path).is_file() else None
    if not isinstance(data, dict):
        raise UserError(f"cannot re-read the graph file {graph.file}", file=str(graph.file))
    data = copy.deepcopy(data)
    for key, value in best.items():
        node, _, param = key.partition(".")
        data["nodes"][node].setdefault("params", {})
        if data["nodes"][node]["params"] is None:
            data["nodes"][node]["params"] = {}
        data["nodes"][node]["params"][param] = value.item() if hasattr(value, "item") else value
    what = f"clao tune's best: {label}" if label else "parameters tuned by clao tune"
    data["description"] = (str(data.get("description") or "") + f" ({what})").strip()
    return yaml.safe_dump(data, sort_keys=False)


def check_budget(budget_ms: Any) -> float:
    """The budget in ms: a positive, finite number (`tune` also takes "default")."""
    try:
        b = float(budget_ms)
    except (TypeError, ValueError):
        raise UserError(f"--budget-ms {budget_ms!r} is not a number",
                        fix="give the device-time budget in milliseconds, e.g. --budget-ms 2, "
                            "or `default` for the default settings' own time")
    if not math.isfinite(b) or b <= 0:
        raise UserError(f"--budget-ms {budget_ms!r} must be a positive, finite number of "
                        "milliseconds", fix="e.g. --budget-ms 0.5")
    return b

@dataclass
class Candidate:
    """A setting the search measured: a complete optuna trial, or the default settings where
    the search space does not hold them (then `trial` is "default")."""
    trial: int | str
    params: dict                    # the overrides that make it (the default: {} or its point)
    error: float                    # the search's mean error on the tuning views
    time_ms: float                  # the search's median time on its slowest tuning view
    is_default: bool = False

    @property
    def label(self) -> str:
        if self.trial == "default":
            return "the default settings"
        return f"trial {self.trial}" + (" (the default settings)" if self.is_default else "")


def _params_key(params: dict) -> str:
    return json.dumps(params, sort_keys=True, default=_json_default)


def _round_up(x: float) -> str:
    """`x` rounded up to two significant digits, as text: a budget that holds `x`."""
    if not (math.isfinite(x) and x > 0):
        return f"{x:g}"
    exp = math.floor(math.log10(x)) - 1
    value = math.ceil(x / 10.0 ** exp) * 10.0 ** exp
    return f"{value:.{max(0, -exp)}f}"


def choose_best(candidates: list[Candidate], pruned: list[Candidate], default: Candidate,
                remeasure, *, budget: float, metric: str, echo=print):
    """(the best setting that met the budget or None, {trial: its re-measure} for every
    setting measured again). `remeasure(params)` is a fresh measurement on every view.

    The default settings are measured first, whatever their rank, so the result says whether
    they met the budget. Then, best error first (ties: faster first), each setting whose
    search time was within `budget × (1 + REMEASURE_MARGIN)` (or that is measured already) is
    measured; the first to meet the budget is the best. When none does, the fastest in the
    search (pruned trials included) is measured too: the best if it meets the budget, else
    the time the user is told to budget for."""
    from .metrics import rank_key
    considered: dict[Any, Evaluation] = {default.trial: remeasure(default.params)}
    measured = {_params_key(default.params)}
    limit = budget * (1 + REMEASURE_MARGIN)
    for c in sorted(candidates, key=lambda c: (rank_key(metric, c.error), c.time_ms)):
        if c.time_ms > limit and _params_key(c.params) not in measured:
            continue
        again = considered[c.trial] = remeasure(c.params)
        measured.add(_params_key(c.params))
        if again.time_ms <= budget:
            return c, considered
        echo(f"{c.label}: re-measured {again.time_ms:.3f} ms, over the budget")
    fastest = min(candidates + pruned, key=lambda c: c.time_ms)
    again = considered[fastest.trial] = remeasure(fastest.params)
    return (fastest if again.time_ms <= budget else None), considered


def tune(graph: str, scenes: list[str] | None = None, *, budget_ms: float,
         device: str | None = None, trials: int = 30, out_dir: str | Path = "out",
         size=None, runs: int = 3, reference_samples: int = 256, metric: str = "mae",
         seed: int = 0, progress: bool = False, echo=print) -> dict:
    """Search `graph`'s parameters for the best `metric` within `budget_ms` (on every view,
    each scene at `size` or else its own image size); returns the summary written to
    `tune.json`. Raises `BudgetNotMet` (exit 4), after writing trials.csv and tune.json,
    when no setting meets the budget when re-measured."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from ..rendering import check_seed, parse_size
    from ..graph.spec import load_graph
    from ..scene import load_scene
    from .metrics import METRIC_TABLE, check_metric

    # optuna's sampler takes a 32-bit seed
    seed = check_seed(seed, "--seed", maximum=2**32 - 1)
    # "default": the budget is the default settings' own device time, measured first
    budget_is_default = isinstance(budget_ms, str) and budget_ms.strip().lower() == "default"
    budget = math.inf if budget_is_default else check_budget(budget_ms)
    if int(trials) < 1:
        raise UserError(f"--trials {trials} must be at least 1", fix="e.g. --trials 30")
    if int(runs) < 1:
        raise UserError(f"--runs {runs} must be at least 1", fix="e.g. --runs 3")
    metric = check_metric(metric)
    g = load_graph(graph)
    dims = search_space(g)
    if not dims:
        raise GraphError(f"graph {g.name!r} has nothing to tune: none of its stages declares "
                         "a tuning range outside its AO radius and seeds", file=g.file,
                         fix="tune a graph whose stages declare tune ranges (e.g. ssao)")
    size = parse_size(size)                  # None: each scene at its own image size
    scene_names = list(scenes or ["demo"])
    views: list[View] = []
    sizes: dict[str, list[int]] = {}
    for name in scene_names:
        scene = load_scene(name)
        wh = tuple(size) if size else (int(scene.width), int(scene.height))
        sizes[name] = list(wh)
        tuned, held = split_views(scene_views(scene))
        views += [View(name, 2 * i, v, wh, False) for i, v in enumerate(tuned)]
        views += [View(name, 2 * i + 1, v, wh, True) for i, v in enumerate(held)]
    tune_views = [v for v in views if not v.held_out]
    # the device is chosen (and a bad --device refused) before --out is created
    ev = Evaluator(g, device, runs=runs, reference_samples=reference_samples,
                   metric=metric, seed=seed, progress=progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name_of = METRIC_TABLE[metric].label
    remeasure_runs = max(REMEASURE_RUNS, int(runs))
    remeasured: dict[str, Evaluation] = {}

    def remeasure(params: dict) -> Evaluation:
        # a fresh median on every view, tuning and held out, each at its own size
        key = _params_key(params)
        if key not in remeasured:
            remeasured[key] = ev.evaluate(params, views, runs=remeasure_runs)
        return remeasured[key]

    t_start = time.perf_counter()
    start = default_point(g, dims)          # the default settings as a point, or {}
    if budget_is_default:
        # the budget is the default settings' own re-measured time: they meet it by definition
        budget = remeasure(start).time_ms
    default = ev.evaluate(start, tune_views)
    echo(f"default settings: {name_of} {default.error:.4f} at {default.time_ms:.3f} ms in the "
         f"search (budget {budget:g} ms; {_sizes_text(sizes)})")

    storage = JournalStorage(JournalFileBackend(str(out / "tune.journal")))
    study_name = _study_name(g, dims, scene_names, sizes,
                             "default" if budget_is_default else budget, metric)
    # the budget is a constraint (feasible where time − budget ≤ 0), not a penalty
    sampler = optuna.samplers.TPESampler(seed=seed,
                                         n_startup_trials=min(8, max(2, trials // 3)))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name=study_name, storage=storage, sampler=sampler, load_if_exists=True,
        direction="maximize" if METRIC_TABLE[metric].higher_is_better else "minimize")
    done = [t for t in study.trials if t.state in (optuna.trial.TrialState.COMPLETE,
                                                   optuna.trial.TrialState.PRUNED)]
    remaining = max(0, int(trials) - len(done))
    if not study.trials and start:
        # the default settings are trial 0 where the space holds them
        study.enqueue_trial(start, skip_if_exists=True)

    def objective(trial):
        overrides = suggest(trial, dims)
        result = ev.evaluate(overrides, tune_views, budget_ms=budget)
        trial.set_user_attr("time_ms", result.time_ms)
        trial.set_user_attr("per_view", result.per_view)
        trial.set_constraint("time_over_budget_ms", result.time_ms - budget)
        if result.pruned:
            raise optuna.TrialPruned(f"{result.time_ms:.3f} ms on a view, over "
                                     f"{PRUNE_FACTOR}× the budget")
        return result.error

    if remaining:
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=remaining, desc="clao tune", unit="trial", leave=False)
        study.optimize(objective, n_trials=remaining,
                       callbacks=[lambda s, t: bar.update(1)] if bar else None)
        if bar:
            bar.close()

    # -- the choice: best error first, each re-measured, the first that meets the budget -----
    candidates, pruned = [], []
    default_trial = None
    for t in study.trials:
        if t.state not in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED) \
                or not all(d.key in t.params for d in dims):
            continue
        params = {d.key: t.params[d.key] for d in dims}
        is_default = bool(start) and params == start and default_trial is None
        if is_default:
            default_trial = t.number
        if t.state == optuna.trial.TrialState.COMPLETE:
            candidates.append(Candidate(t.number, params, float(t.value),
                                        float(t.user_attrs.get("time_ms", math.inf)),
                                        is_default=is_default))
        elif not is_default:
            # its error is unknown (it stopped at a view over the budget), so it ranks last
            # and is only measured again as the fastest, when nothing else meets the budget
            pruned.append(Candidate(t.number, params, math.nan,
                                    float(t.user_attrs.get("time_ms", math.inf))))
    default_c = next((c for c in candidates if c.is_default), None)
    if default_c is None:
        # not a complete trial: the first measurement of the default settings stands for it
        default_c = Candidate("default" if default_trial is None else default_trial, start,
                              default.error, default.time_ms, True)
        candidates.append(default_c)
    best, considered = choose_best(candidates, pruned, default_c, remeasure, budget=budget,
                                   metric=metric, echo=echo)

    summary = _summary(
        g, dims, ev, study, candidates + pruned, considered, best, default_c, budget=budget,
        budget_is_default=budget_is_default, metric=metric, scene_names=scene_names,
        size=size, sizes=sizes, views=views, remeasure_runs=remeasure_runs,
        reference_samples=reference_samples)
    summary["reference_ms"] = ev.reference_ms
    summary["wall_ms"] = (time.perf_counter() - t_start) * 1e3

    # -- every file from the one summary; nothing is written until all of it is ready ---------
    texts = {}
    if summary["best"] is not None:
        b = summary["best"]
        texts["best.yaml"] = best_graph_yaml(g, best.params, b["label"])
    texts["trials.csv"] = trials_csv(summary)
    texts["tune.json"] = json.dumps(_finite(summary), indent=2, default=_json_default)
    stale = out / "best.yaml"
    removed = summary["best"] is None and stale.exists()
    if removed:
        stale.unlink()             # an earlier run's best.yaml would contradict tune.json
    for name in summary["files"]:
        write_text_atomic(out / name, texts[name])

    if summary["best"] is not None:
        b = summary["best"]
        echo(f"best: {b['label']}, {name_of} {b['error_tuned_views']:.4f} on the tuning views, "
             f"{b['error_held_out']:.4f} held out (default settings "
             f"{summary['default']['error_tuned_views']:.4f}, "
             f"{summary['default']['error_held_out']:.4f}); {b['time_ms']:.3f} ms re-measured "
             f"on its slowest view (median of {remeasure_runs} runs), budget {budget:g} ms")
    if summary.get("note") and summary["best"] is not None:     # else stderr says it
        echo(f"clao tune: {summary['note']}")
    paths = [str(out / n) for n in summary["files"]]
    line = f"wrote {', '.join(paths[:-1])} and {paths[-1]}"
    if summary["best"] is None:
        line += " (no best.yaml: nothing met the budget" + (
            "; the earlier run's best.yaml was removed)" if removed else ")")
    echo(line)
    if summary["best"] is None:
        f = summary["fastest"]
        raise BudgetNotMet(
            f"no setting met the budget of {budget:g} ms when re-measured (median of "
            f"{remeasure_runs} runs on every view): the fastest, {f['label']}, takes "
            f"{f['time_ms']:.3f} ms", summary=summary,
            fix=f"raise --budget-ms to at least {_round_up(f['time_ms'])}")
    return summary


def _sizes_text(sizes: dict) -> str:
    return ", ".join(f"{n} at {w}x{h}" for n, (w, h) in sizes.items())


def _graph_values(graph, dims: list[Dimension]) -> dict:
    """The graph's own values of the searched parameters (in the space or not)."""
    params = graph.validated_params()
    out = {}
    for d in dims:
        node, _, name = d.key.partition(".")
        out[d.key] = params[node].effective_value(name)
    return out


def _setting(c: Candidate, again: Evaluation, budget: float, values: dict) -> dict:
    """One setting as the result records it: what the search measured and the re-measure."""
    return {"trial": c.trial, "label": c.label, "is_default": c.is_default,
            "params": values,
            "error_tuned_views": again.error_on(False), "error_held_out": again.error_on(True),
            "time_ms": again.time_ms, "met_budget": bool(again.time_ms <= budget),
            "error_in_search": c.error, "time_ms_in_search": c.time_ms,
            "per_view": again.per_view}


def _summary(g, dims, ev, study, candidates, considered, best, default_c, *, budget,
             budget_is_default, metric, scene_names, size, sizes, views, remeasure_runs,
             reference_samples) -> dict:
    """The one result of a tune: tune.json as written; trials.csv, best.yaml, the printed
    lines and the report are read from it."""
    from .metrics import METRIC_TABLE, is_better
    default_values = _graph_values(g, dims)

    def values(c: Candidate) -> dict:
        return default_values if c.trial == "default" else dict(c.params)

    summary: dict[str, Any] = {
        "graph": g.name, "graph_file": g.file, "scenes": scene_names,
        "size": f"{size[0]}x{size[1]}" if size else None,
        "size_from": "--size" if size else "scene", "sizes": sizes,
        "budget_ms": budget, "budget_from_default": budget_is_default,
        "metric": metric, "higher_is_better": METRIC_TABLE[metric].higher_is_better,
        "device": ev.device.name, "driver": ev.device.info()["driver"],
        "trials": len(study.trials),
        "space": [dataclasses.asdict(d) for d in dims],
        "tune_views": [[v.scene_name, v.index] for v in views if not v.held_out],
        "held_out_views": [[v.scene_name, v.index] for v in views if v.held_out],
        "reference_samples": reference_samples,
        "remeasure": {"runs": remeasure_runs, "margin": REMEASURE_MARGIN,
                      "rule": "best error first among settings whose search time was within "
                              "budget × (1 + margin); the first whose fresh median on every "
                              "view meets the budget is the best"},
        "default": _setting(default_c, considered[default_c.trial], budget,
                            values(default_c)),
    }
    d = summary["default"]
    if best is None:
        fid, fe = min(considered.items(), key=lambda kv: kv[1].time_ms)
        fc = next(c for c in candidates if c.trial == fid)
        summary["best"] = None
        summary["fastest"] = {"trial": fid, "label": fc.label, "time_ms": fe.time_ms}
        summary["note"] = (f"no setting met the budget when re-measured; the fastest, "
                           f"{fc.label}, takes {fe.time_ms:.3f} ms")
        summary["files"] = ["trials.csv", "tune.json"]
    else:
        b = summary["best"] = _setting(best, considered[best.trial], budget, values(best))
        b["beats_default"] = bool(not best.is_default and is_better(metric, best.error,
                                                                    default_c.error))
        missed = [c for c in candidates if c.trial in considered and c.trial != best.trial
                  and not considered[c.trial].time_ms <= budget]
        if best.is_default:
            summary["note"] = ("the default settings are the best setting that met the "
                               "budget; best.yaml is the default graph")
        elif not d["met_budget"]:
            summary["note"] = (f"the default settings miss the budget: {d['time_ms']:.3f} ms "
                               "re-measured")
        if missed:
            summary["missed_budget_when_remeasured"] = [c.trial for c in missed]
        summary["files"] = ["best.yaml", "trials.csv", "tune.json"]
    # every trial (and the default settings where they are no trial), one record each
    records = []
    best_id = None if best is None else best.trial
    for t in study.trials:
        time_ms = t.user_attrs.get("time_ms")
        again = considered.get(t.number)
        records.append({
            "trial": t.number, "state": t.state.name.lower(),
            "params": {k: t.params.get(k) for k in (dd.key for dd in dims)},
            "error": t.value, "time_ms": time_ms,
            "within_budget": None if time_ms is None else bool(time_ms <= budget),
            "remeasured_ms": None if again is None else again.time_ms,
            "met_budget": None if again is None else bool(again.time_ms <= budget),
            "best": t.number == best_id, "is_default": t.number == default_c.trial})
    if default_c.trial == "default":
        again = considered["default"]
        records.append({
            "trial": "default", "state": "default", "params": default_values,
            "error": default_c.error, "time_ms": default_c.time_ms,
            "within_budget": bool(default_c.time_ms <= budget),
            "remeasured_ms": again.time_ms, "met_budget": bool(again.time_ms <= budget),
            "best": best_id == "default", "is_default": True})
    summary["trial_records"] = records
    return summary


def _finite(v):
    """`v` with every NaN or infinite float as None, so tune.json is standard JSON."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


def _json_default(v):
    if hasattr(v, "item"):
        return v.item()
    return str(v)


def trials_csv(summary: dict) -> str:
    """trials.csv: the summary's trial records, one row each; the error column is named by
    the metric, and `remeasured_ms`/`met_budget` are blank for settings not re-measured."""
    keys = [d["key"] for d in summary["space"]]

    def cell(v):
        if v is None:
            return ""
        if isinstance(v, bool):
            return int(v)
        if isinstance(v, float):
            return f"{v:.6g}"
        return v

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["trial", "state", *keys, summary["metric"], "time_ms", "within_budget",
                "remeasured_ms", "met_budget", "best"])
    for r in summary["trial_records"]:
        w.writerow([r["trial"], r["state"], *[cell(r["params"].get(k)) for k in keys],
                    cell(r["error"]), cell(r["time_ms"]), cell(r["within_budget"]),
                    cell(r["remeasured_ms"]), cell(r["met_budget"]), cell(r["best"])])
    return buf.getvalue()
