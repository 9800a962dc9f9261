"""`clao tune`: the most accurate settings of a graph whose device time fits a budget.

The search is optuna's (TPE with a constraint, and pruning of trials that blow the budget on
their first camera); nothing here searches by itself. What is searched comes from the stages'
own models (`tuning_space`: declared ranges and choices; never the AO radius, which defines
what is estimated, nor a seed), narrowed by the graph's optional `tune:` section.

Each trial renders the graph's `ao` on the tuning cameras and compares it with the cached
ray-traced reference of the same view and radius (`clao.evidence.reference`): the objective
is the mean error over those cameras, the constraint the slowest camera's median device time
(every node after the G-buffer). Cameras come from the scene's `cameras:` list, or, for a
scene with one camera, from a seeded orbit around its look-at point; some are held out and
only scored at the end, beside the default settings' error on the same cameras. The winner's
time is measured again after the search (timings vary by about ±30 %), and a winner that no
longer fits gives way to the next best that does.

Writes `DIR/best.yaml`, `DIR/trials.csv`, `DIR/tune.json`; optuna's journal `DIR/tune.journal`
lets an interrupted run resume.
"""
from __future__ import annotations

import copy
import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import GraphError, UserError
from ..stages.base import ROLE_AO_RADIUS, ROLE_SEED, param_roles, tuning_space

ORBIT_CAMERAS = 4          # a one-camera scene is tuned on 2 orbit views, held out on 2
PRUNE_FACTOR = 1.25        # a trial over budget by this much on its first camera is pruned
REMEASURE_RUNS = 7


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
        value = getattr(params[node], name)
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

@dataclass
class Evaluation:
    error: float                    # mean over views of the per-view error
    time_ms: float                  # the slowest view's median device time
    per_view: list = field(default_factory=list)     # [(error, time_ms)]
    pruned: bool = False


class Evaluator:
    """Renders a graph with given overrides on views and scores it against references."""

    def __init__(self, graph, device, size, *, runs: int, reference_samples: int,
                 metric: str = "mae", seed: int = 0, cache=None, progress: bool = False):
        from ..device import get_device
        from .reference import ReferenceCache
        self.graph = graph
        self.device = get_device(device)
        self.size = size
        self.runs = max(1, int(runs))
        self.reference_samples = int(reference_samples)
        self.metric = metric
        self.seed = int(seed)
        self.cache = cache or ReferenceCache()
        self.progress = progress
        self.reference_ms = 0.0
        self._refs: dict = {}

    def reference(self, view_index: int, scene, radius: float):
        from .reference import ReferenceRequest, gbuffer_node, get_reference
        key = (view_index, radius)
        if key not in self._refs:
            gnode = gbuffer_node(self.graph)
            gspec = self.graph.nodes[gnode]
            req = ReferenceRequest(scene=str(scene.path or scene.name), camera=view_index,
                                   size=tuple(self.size), gbuffer_stage=gspec.stage,
                                   gbuffer_params=tuple(sorted(gspec.params.items())),
                                   max_distance=radius, samples=self.reference_samples)
            req = req.with_key(scene)
            t0 = time.perf_counter()
            ref, _hit = get_reference(req, self.cache, scene=scene, progress=self.progress)
            self.reference_ms += (time.perf_counter() - t0) * 1e3
            self._refs[key] = ref
        return self._refs[key]

    def evaluate(self, overrides: dict, views: list, *, runs: int | None = None,
                 budget_ms: float | None = None, first_view: int = 0) -> Evaluation:
        from ..api import render
        from .metrics import compare
        from .reference import ao_radius, gbuffer_node
        gnode = gbuffer_node(self.graph)
        runs = runs or self.runs
        per_view = []
        for i, scene in enumerate(views):
            # each scene's own ao_radius (if it gives one) sets what is estimated
            _, _, radius = ao_radius(self.graph, self.graph.validated_params(overrides,
                                                                             scene=scene))
            ref = self.reference(first_view + i, scene, radius)
            kwargs = dict(device=self.device, size=self.size, overrides=overrides,
                          outputs=["ao"], seed=self.seed)
            result = render(scene, self.graph, **kwargs)       # warm-up: kernel builds
            times = []
            for _ in range(runs):
                result = render(scene, self.graph, **kwargs)
                times.append(sum(
                    (s["device_ms"] if s["device_ms"] is not None else s["host_ms"])
                    for s in result.report["stages"] if s["node"] != gnode))
            m = compare(result.outputs["ao"], ref.ao, ref.mask)
            per_view.append((float(m[self.metric]), float(np.median(times))))
            if budget_ms is not None and i == 0 and per_view[0][1] > PRUNE_FACTOR * budget_ms:
                return Evaluation(per_view[0][0], per_view[0][1], per_view, pruned=True)
        return Evaluation(float(np.mean([e for e, _ in per_view])),
                          float(max(t for _, t in per_view)), per_view)


# ---------------------------------------------------------------------------------------------
# the run

def _study_name(graph, scenes: list[str], size, budget_ms: float, metric: str) -> str:
    text = json.dumps({"graph": graph.file, "nodes": sorted(graph.nodes), "scenes": scenes,
                       "size": list(size), "budget": budget_ms, "metric": metric})
    return "clao-tune-" + hashlib.sha256(text.encode()).hexdigest()[:12]


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def best_graph_yaml(graph, best: dict[str, Any]) -> str:
    """The graph's YAML with the best parameters written into its nodes."""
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
    data["description"] = (str(data.get("description") or "") +
                           " (parameters tuned by clao tune)").strip()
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


def tune(graph: str, scenes: list[str] | None = None, *, budget_ms: float,
         device: str | None = None, trials: int = 30, out_dir: str | Path = "out",
         size=(320, 180), runs: int = 3, reference_samples: int = 256, metric: str = "mae",
         seed: int = 0, progress: bool = False, echo=print) -> dict:
    """Search `graph`'s parameters for the lowest error within `budget_ms`; returns the
    summary written to `tune.json`."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from ..api import check_seed, parse_size
    from ..graph.spec import load_graph
    from ..scene import load_scene

    # optuna's sampler takes a 32-bit seed
    seed = check_seed(seed, "--seed", maximum=2**32 - 1)
    # "default": the budget is the default settings' own device time, measured first
    budget_is_default = isinstance(budget_ms, str) and budget_ms.strip().lower() == "default"
    budget = math.inf if budget_is_default else check_budget(budget_ms)
    if int(trials) < 1:
        raise UserError(f"--trials {trials} must be at least 1", fix="e.g. --trials 30")
    if metric not in ("mae", "rmse"):
        raise UserError(f"--metric {metric!r}: one of mae, rmse", fix="e.g. --metric mae")
    g = load_graph(graph)
    dims = search_space(g)
    if not dims:
        raise GraphError(f"graph {g.name!r} has nothing to tune: none of its stages declares "
                         "a tuning range outside its AO radius and seeds", file=g.file,
                         fix="tune a graph whose stages declare tune ranges (e.g. ssao)")
    size = parse_size(size) if not isinstance(size, tuple) else size
    scene_names = list(scenes or ["demo"])
    tune_views, held_views, labels = [], [], []
    loaded = [load_scene(s) for s in scene_names]
    for name, scene in zip(scene_names, loaded):
        views = scene_views(scene)
        t, h = split_views(views)
        tune_views += [(name, i * 2, v) for i, v in enumerate(t)]
        held_views += [(name, i * 2 + 1, v) for i, v in enumerate(h)]
    # the device is chosen (and a bad --device refused) before --out is created
    ev = Evaluator(g, device, size, runs=runs, reference_samples=reference_samples,
                   metric=metric, seed=seed, progress=progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    def score(overrides, views, **kw) -> Evaluation:
        # views from several scenes: one evaluation per scene (its own view numbering)
        parts = []
        for name in scene_names:
            vs = [(k, v) for n, k, v in views if n == name]
            for k, v in vs:
                parts.append(ev.evaluate(overrides, [v], first_view=k + 1000 *
                                         scene_names.index(name), **kw))
                if kw.get("budget_ms") is not None and parts[-1].pruned:
                    return parts[-1]
        return Evaluation(float(np.mean([p.error for p in parts])),
                          float(max(p.time_ms for p in parts)),
                          [pv for p in parts for pv in p.per_view])

    t_start = time.perf_counter()
    default = score({}, tune_views)
    if budget_is_default:
        budget = default.time_ms
    echo(f"default settings: {metric.upper()} {default.error:.4f} at {default.time_ms:.3f} ms "
         f"(budget {budget:g} ms)")

    storage = JournalStorage(JournalFileBackend(str(out / "tune.journal")))
    name = _study_name(g, scene_names, size, "default" if budget_is_default else budget,
                       metric)

    # the budget is a constraint (feasible where time − budget ≤ 0), not a penalty
    sampler = optuna.samplers.TPESampler(seed=seed,
                                         n_startup_trials=min(8, max(2, trials // 3)))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name=name, storage=storage, direction="minimize",
                                sampler=sampler, load_if_exists=True)
    done = [t for t in study.trials if t.state in (optuna.trial.TrialState.COMPLETE,
                                                   optuna.trial.TrialState.PRUNED)]
    remaining = max(0, int(trials) - len(done))
    if not study.trials:
        # the default settings are trial 0 (where the space holds them): the search then
        # never reports a winner worse than what the user already has within the budget
        start = default_point(g, dims)
        if start:
            study.enqueue_trial(start, skip_if_exists=True)

    def objective(trial):
        overrides = suggest(trial, dims)
        result = score(overrides, tune_views, budget_ms=budget)
        trial.set_user_attr("time_ms", result.time_ms)
        trial.set_user_attr("per_view", result.per_view)
        trial.set_constraint("time_over_budget_ms", result.time_ms - budget)
        if result.pruned:
            raise optuna.TrialPruned(f"{result.time_ms:.3f} ms on the first view, over "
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

    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    feasible = sorted((t for t in complete if t.user_attrs.get("time_ms", math.inf) <= budget),
                      key=lambda t: t.value)
    winner, remeasured = None, None
    for t in feasible[:5]:                   # re-measure: the winner must still fit
        overrides = {d.key: t.params[d.key] for d in dims}
        again = score(overrides, tune_views, runs=max(REMEASURE_RUNS, runs))
        if again.time_ms <= budget:
            winner, remeasured = t, again
            break
        echo(f"trial {t.number}: re-measured {again.time_ms:.3f} ms, over the budget; "
             "trying the next best")
    summary: dict[str, Any] = {
        "graph": g.name, "graph_file": g.file, "scenes": scene_names,
        "size": list(size), "budget_ms": budget, "budget_from_default": budget_is_default,
        "metric": metric, "device": ev.device.name,
        "driver": ev.device.info()["driver"], "trials": len(study.trials),
        "space": [dataclasses.asdict(d) for d in dims],
        "tune_views": [[n, k] for n, k, _ in tune_views],
        "held_out_views": [[n, k] for n, k, _ in held_views],
        "default": {"error_tuned_views": default.error, "time_ms": default.time_ms},
        "reference_samples": reference_samples,
    }
    held_default = score({}, held_views)
    summary["default"]["error_held_out"] = held_default.error
    if winner is None:
        summary["best"] = None
        summary["note"] = ("no trial stayed within the budget after re-measuring; "
                           "raise --budget-ms or --trials")
        echo(f"clao tune: {summary['note']}")
    else:
        best = {d.key: winner.params[d.key] for d in dims}
        held_best = score(best, held_views)
        summary["best"] = {
            "trial": winner.number, "params": best,
            "error_tuned_views": remeasured.error, "time_ms": remeasured.time_ms,
            "time_ms_in_search": winner.user_attrs.get("time_ms"),
            "error_held_out": held_best.error, "time_ms_held_out": held_best.time_ms,
        }
        if default.error <= remeasured.error:
            # nothing the search found beats what the user has: say so, never hand back a
            # worse graph (the default may itself miss a budget set to its own noisy time)
            summary["best"]["beats_default"] = False
            summary["note"] = ("no setting found beats the default settings on the tuning "
                               f"views ({default.error:.4f} against the best trial's "
                               f"{remeasured.error:.4f}); best.yaml is the default graph")
            best = default_point(g, dims) or {}
            echo(f"clao tune: {summary['note']}")
        else:
            summary["best"]["beats_default"] = True
            echo(f"best (trial {winner.number}): {metric.upper()} {remeasured.error:.4f} on "
                 f"the tuning views, {held_best.error:.4f} held out (default "
                 f"{held_default.error:.4f}), {remeasured.time_ms:.3f} ms re-measured")
        _atomic_write(out / "best.yaml", best_graph_yaml(g, best))
    summary["reference_ms"] = ev.reference_ms
    summary["wall_ms"] = (time.perf_counter() - t_start) * 1e3
    _atomic_write(out / "trials.csv", trials_csv(study, dims, budget))
    _atomic_write(out / "tune.json", json.dumps(summary, indent=2, default=_json_default))
    echo(f"wrote {out / 'best.yaml'}, {out / 'trials.csv'} and {out / 'tune.json'}")
    return summary


def _json_default(v):
    if hasattr(v, "item"):
        return v.item()
    return str(v)


def trials_csv(study, dims: list[Dimension], budget: float) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["trial", "state", *[d.key for d in dims], "error", "time_ms", "within_budget"])
    for t in study.trials:
        time_ms = t.user_attrs.get("time_ms")
        w.writerow([t.number, t.state.name.lower(), *[t.params.get(d.key) for d in dims],
                    "" if t.value is None else f"{t.value:.6g}",
                    "" if time_ms is None else f"{time_ms:.6g}",
                    "" if time_ms is None else int(time_ms <= budget)])
    return buf.getvalue()
