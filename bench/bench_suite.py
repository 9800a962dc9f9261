"""Presets against their fronts over the named suite (bench/suite.yaml).

For each scene of the suite (at each size asked for): one G-buffer, the ray-traced reference
from clao's reference cache (`clao.evidence.reference`: cosine-weighted, max_distance = the
scene's AO radius, --spp samples; computed once, then read back), and every technique's
grid (slices or directions x steps, sample counts, the MIP choice) run as its packaged graph
chains it (AO node, then its packaged denoiser), timed by the kernels' profiling events:
the grid points round-robin, one warm-up round, then --runs rounds, so load on the machine
hits them alike. Time is AO + denoiser device ms (the median, with its 95 % interval);
error is MAE and bias (mean signed error) over the geometry pixels.

The front is `clao.evidence.front`'s over the tune scenes: an entry is a setting's mean over
those views (time interval: the mean of the views' intervals; error: a bootstrap interval),
and a setting is on its technique's front unless another beats it in both time and error
without being tied with it (times overlap and the paired error difference over the views
holds 0). Each packaged preset is marked on or off it, with what dominates it; `suggest`
names, for each preset, the front's best error at no more than the preset's time (the
setting a preset should become), and `--markdown` writes RESULTS.md's table. Held-out scenes
are only scored afterwards, for the presets and the suggestions. The equal-time line: the
best packaged screen-space preset (and the best grid point) whose time is within SSAO-32's
(SSAO at the bias fraction best on the tune scenes), its MAE / SSAO-32's and its bias.

    python bench/bench_suite.py [--suite bench/suite.yaml] [--size 320x180[,640x360]]
        [--spp 256] [--runs 3] [--device cpu] [--techniques gtao,vbao,hbao,ssao,sao]
        [--scenes ...] [--json FILE] [--markdown FILE]

The reduced run this session used: `--size 320x180 --spp 64 --runs 3` (bench/RESULTS.md).
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from slicebench import gbuffer  # noqa: E402

from clao.device import get_device  # noqa: E402
from clao.evidence.front import entries, mark_front  # noqa: E402
from clao.evidence.intervals import median_interval, seed_of  # noqa: E402
from clao.evidence.metrics import compare, get_metric  # noqa: E402
from clao.evidence.reference import ReferenceCache, ReferenceRequest, get_reference  # noqa: E402
from clao.scene import load_scene  # noqa: E402
from clao.stages import run_stage  # noqa: E402

SHARED = Path(os.environ.get("CLAO_SHARED_SCENES") or HERE.parents[1] / "shared" / "scenes")
SCREEN_SPACE = ("gtao", "vbao", "hbao", "sao")        # compared with SSAO-32 at equal time
MAE = get_metric("mae")


# ---- the suite ---------------------------------------------------------------------------
def load_suite(path: Path) -> dict:
    return yaml.safe_load(Path(path).read_text())


def scene_source(name: str, spec: dict) -> str | None:
    """A scene name or file clao loads, or None when its shared meshes are absent."""
    if "packaged" in spec:
        return spec["packaged"]
    text = spec["yaml"].replace("{shared}", str(SHARED))
    if "{shared}" in spec["yaml"] and not SHARED.is_dir():
        return None
    out = Path(tempfile.gettempdir()) / f"clao_suite_{name}.yaml"
    out.write_text(text)
    return str(out)


def presets_of(tech: str) -> dict[str, dict]:
    """{preset name: the grid point it is}, read from the stages (so a changed preset is
    marked where it now lies); SSAO has none: its packaged graph's setting stands in."""
    from clao.stages import gtao, hbao, sao, vbao
    if tech == "gtao":
        return {q: {"slices": c, "steps": s} for q, (c, s) in gtao.PRESETS.items()}
    if tech == "vbao":
        return {q: {"slices": c, "steps": s} for q, (c, s) in vbao.PRESETS.items()}
    if tech == "hbao":
        return {q: {"directions": c, "steps": s} for q, (c, s) in hbao.PRESETS.items()}
    if tech == "sao":
        return {q: {"samples": n, "max_mip_level": 5} for q, n in sao.PRESETS.items()}
    if tech == "ssao":            # no presets: the packaged graph's setting stands in
        from clao.graph.spec import load_graph
        p = load_graph("ssao").validated_params()["ssao"]
        return {"graph": {"samples": p.samples, "bias_fraction": round(p.bias / p.radius, 4)}}
    return {}


def grid_points(spec: dict, extra: list[dict]) -> list[dict]:
    keys = list(spec["grid"])
    pts = [dict(zip(keys, vals)) for vals in itertools.product(*(spec["grid"][k] for k in keys))]
    for p in extra:                       # presets and suggestions outside the grid
        if p not in pts:
            pts.append(dict(p))
    return pts


def stage_params(spec: dict, point: dict, radius: float) -> dict:
    """The AO stage's keywords: the technique's fixed params, then the grid point; a key
    ending `_fraction` is that fraction of the scene's radius (a length that scales with it)."""
    out = {}
    for k, v in {**spec.get("params", {}), **point}.items():
        if k.endswith("_fraction"):
            out[k.removesuffix("_fraction")] = float(v) * radius
        else:
            out[k] = v
    return out


def label(point: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in point.items())


# ---- one scene ---------------------------------------------------------------------------
class SceneRun:
    def __init__(self, name, spec, size, spp, dev, cache):
        self.name, self.spec, self.size = name, spec, size
        src = scene_source(name, spec)
        self.available = src is not None
        if not self.available:
            return
        self.radius = float(spec["radius"])
        scene = load_scene(src)
        scene = dataclasses.replace(scene, width=size[0], height=size[1])
        self.scene, self.view, self.gb = gbuffer(scene, size, dev)
        req = ReferenceRequest(scene=str(src), camera=0, size=tuple(size),
                               gbuffer_stage="gbuffer.embree", max_distance=self.radius,
                               samples=int(spp)).with_key(scene)
        t0 = time.perf_counter()
        self.ref, self.cached = get_reference(req, cache, scene=scene)
        self.ref_s = time.perf_counter() - t0
        self.mask = self.ref.mask
        self.coverage = float((self.mask > 0.5).mean())

    def run(self, spec, point, dev):
        """(final AO, device ms of AO + denoiser) of one grid point."""
        p = stage_params(spec, point, self.radius)
        inputs = {k: self.gb[k] for k in ("position", "normal", "depth")}
        if spec.get("needs_mip"):
            inputs = {"depth": self.gb["depth"]}
        out = run_stage(spec["stage"], inputs, self.view, dev, radius=self.radius, seed=0, **p)
        ao, ms = out["ao"], out["_device_ms"]
        for fstage, fparams in spec.get("denoise", []):
            o = run_stage(fstage, {"src": ao, "depth": self.gb["depth"]}, self.view, dev,
                          **fparams)
            ao, ms = o["out"], ms + o["_device_ms"]
        return ao, ms


def measure(sr: SceneRun, tech: str, spec: dict, points: list[dict], dev, runs: int,
            size_text: str) -> list[dict]:
    """One row per point on scene `sr`: error from the warm-up round (a render's error does
    not change run to run: seeds are fixed), time from --runs round-robin rounds."""
    times = [[] for _ in points]
    errs = [None] * len(points)
    for r in range(runs + 1):
        for i, p in enumerate(points):
            ao, ms = sr.run(spec, p, dev)
            if r == 0:
                errs[i] = compare(ao, sr.ref.ao, sr.mask)
            else:
                times[i].append(ms)
    rows = []
    for i, p in enumerate(points):
        med, lo, hi = median_interval(times[i], seed_of(f"{tech}|{sr.name}|{label(p)}"))
        rows.append({"device": dev.name, "size": size_text, "technique": tech,
                     "params": dict(p), "scene": sr.name, "camera": 0,
                     "role": sr.spec["role"], "time_ms": med, "time_ms_lo": lo,
                     "time_ms_hi": hi, "mae": errs[i]["mae"], "bias": errs[i]["bias"],
                     "rmse": errs[i]["rmse"]})
    return rows


# ---- reading the rows --------------------------------------------------------------------
def front_of(rows: list[dict], tech: str):
    es = entries([r for r in rows if r["technique"] == tech], MAE)
    front = mark_front(es, MAE)
    return es, front


def entry_for(es, point):
    return next((e for e in es if e.params == point), None)


def dominators(es, e):
    """Entries that beat `e` in both time and error and are not tied with it."""
    from clao.evidence.front import _point_dominates, tied
    return [a for a in es if a is not e and a.value is not None
            and _point_dominates(a, e, MAE) and not tied(a, e)]


def suggestion(es, front, e):
    """The front's best error at no more than `e`'s time (e itself where it is on it)."""
    if e.on_front:
        return e
    fits = [f for f in front if f.time_ms <= e.time_ms]
    return min(fits, key=lambda f: (f.value, f.time_ms)) if fits else min(
        front, key=lambda f: f.time_ms)


def mean_bias(e) -> float:
    return float(np.mean([r["bias"] for r in e.rows]))


def fmt_point(e):
    return f"{e.setting:<28} {e.time_ms:8.2f} [{e.time_lo:7.2f},{e.time_hi:7.2f}] " \
           f"{e.value:.4f} [{e.value_lo:.4f},{e.value_hi:.4f}] {mean_bias(e):+.4f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--suite", default=str(HERE / "suite.yaml"))
    ap.add_argument("--size", default="", help="e.g. 320x180 or 320x180,640x360 "
                    "(default: the suite's sizes)")
    ap.add_argument("--spp", type=int, default=0, help="reference samples (default: suite's)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--techniques", default="gtao,vbao,hbao,ssao,sao")
    ap.add_argument("--scenes", default="", help="a subset of the suite's scenes")
    ap.add_argument("--json", default="", help="write every row and the analysis here")
    ap.add_argument("--from-json", default="", help="measure nothing: read the rows of an "
                    "earlier --json and mark the presets the stages hold now")
    ap.add_argument("--markdown", default="")
    a = ap.parse_args(argv)
    techs = [t for t in a.techniques.split(",") if t]
    if a.from_json:
        report = json.loads(Path(a.from_json).read_text())
        md = []
        for size_text, out in report["sizes"].items():
            techs_here = [t for t in techs if t in out["techniques"]]
            print(f"rows of {a.from_json}: {report['device'].get('name', '')}, {size_text}")
            out.update(analyse(out["rows"], techs_here, out["tune_scenes"],
                               out["holdout_scenes"], size_text))
            md += markdown(out, techs_here, report["device"], size_text, report["spp"],
                           report["runs"])
        if a.markdown:
            Path(a.markdown).write_text("\n".join(md) + "\n")
        return report
    suite = load_suite(Path(a.suite))
    sizes = [tuple(int(x) for x in s.lower().split("x"))
             for s in (a.size.split(",") if a.size else suite["sizes"])]
    spp = a.spp or int(suite["reference_spp"])
    dev = get_device(a.device)
    names = [n for n in suite["scenes"] if not a.scenes or n in a.scenes.split(",")]
    cache = ReferenceCache()
    t_start = time.perf_counter()
    print(f"device: {dev.describe()}; references {spp} spp cosine (clao reference cache); "
          f"{a.runs} timed rounds after a warm-up")
    report = {"device": dev.info(), "spp": spp, "runs": a.runs, "sizes": {}}
    md = []
    for size in sizes:
        size_text = f"{size[0]}x{size[1]}"
        runs_of = {}
        for n in names:
            sr = SceneRun(n, suite["scenes"][n], size, spp, dev, cache)
            if not sr.available:
                print(f"{n}: skipped (its meshes are absent from {SHARED})")
                continue
            runs_of[n] = sr
            print(f"{n} ({sr.spec['role']}, radius {sr.radius:g}, {size_text}): coverage "
                  f"{sr.coverage:.2f}, reference {'cached' if sr.cached else 'computed'} in "
                  f"{sr.ref_s:.1f} s", flush=True)
        tune = [n for n, sr in runs_of.items() if sr.spec["role"] == "tune"]
        held = [n for n, sr in runs_of.items() if sr.spec["role"] == "holdout"]
        rows = []
        for tech in techs:
            spec = suite["techniques"][tech]
            presets = presets_of(tech)
            pts = grid_points(spec, list(presets.values()))
            t0 = time.perf_counter()
            for n in tune:
                rows += measure(runs_of[n], tech, spec, pts, dev, a.runs, size_text)
            # held out: the presets and what the front would make of them, only
            es, front = front_of([r for r in rows if r["role"] == "tune"], tech)
            picks = [suggestion(es, front, entry_for(es, p)).params for p in presets.values()]
            hpts = grid_points({"grid": {}}, list(presets.values()) + picks)
            for n in held:
                rows += measure(runs_of[n], tech, spec, hpts, dev, a.runs, size_text)
            print(f"{tech}: {len(pts)} settings x {len(tune)} tune scenes, {len(hpts)} x "
                  f"{len(held)} held out ({time.perf_counter() - t0:.0f} s)", flush=True)
        out = {"tune_scenes": tune, "holdout_scenes": held, "rows": rows}
        out.update(analyse(rows, techs, tune, held, size_text))
        report["sizes"][size_text] = out
        md += markdown(out, techs, dev.info(), size_text, spp, a.runs)
    print(f"\nwall time {time.perf_counter() - t_start:.0f} s")
    if a.json:
        Path(a.json).write_text(json.dumps(report, indent=1, default=float))
    if a.markdown:
        Path(a.markdown).write_text("\n".join(md) + "\n")
    return report


def held_row(rows, scene, tech, params):
    return next((r for r in rows if r["scene"] == scene and r["technique"] == tech
                 and r["params"] == params), None)


def analyse(rows, techs, tune, held, size_text) -> dict:
    """Print each technique's front over the tune scenes, its presets on or off it, the
    held-out scenes' numbers, and the equal-time comparison; return them."""
    out = {"techniques": {}}
    for tech in techs:
        presets = presets_of(tech)
        es, front = front_of([r for r in rows if r["role"] == "tune"], tech)
        print(f"\n== {tech} at {size_text}: {len(es)} settings x {len(tune)} tune scenes; "
              f"front (time ms [95 %], MAE [95 %], bias), tune-scene means:")
        for f in front:
            print(f"  {f.number:>2} {fmt_point(f)}")
        tinfo = {"front": [f.params for f in front], "presets": {}}
        picks = {}
        for q, p in presets.items():
            e = entry_for(es, p)
            if e is None:
                print(f"  preset {q:<7} {label(p)}: not measured in these rows")
                continue
            s = suggestion(es, front, e)
            picks[q] = s.params
            dom = dominators(es, e)
            print(f"  preset {q:<7} {fmt_point(e)}  {'ON' if e.on_front else 'off'} front"
                  + ("" if e.on_front else
                     f"; dominated by {len(dom)}, e.g. "
                     f"{min(dom, key=lambda d: d.value).setting}; front's best at <= its "
                     f"time: {s.setting} (MAE {s.value:.4f}, {s.time_ms:.2f} ms)"))
            info = {"params": p, "time_ms": e.time_ms, "time_ms_lo": e.time_lo,
                    "time_ms_hi": e.time_hi, "mae": e.value, "mae_lo": e.value_lo,
                    "mae_hi": e.value_hi, "bias": mean_bias(e), "on_front": e.on_front,
                    "dominated_by": [d.setting for d in dom], "suggestion": s.params,
                    "holdout": {}}
            for n in held:
                r = held_row(rows, n, tech, p)
                if r is not None:
                    info["holdout"][n] = {"mae": r["mae"], "bias": r["bias"],
                                          "time_ms": r["time_ms"]}
            tinfo["presets"][q] = info
        if held:
            print(f"  held out ({', '.join(held)}), MAE / bias / ms per scene:")
            for q, p in {**presets, **{f"->{q}": s for q, s in picks.items()}}.items():
                cells = []
                for n in held:
                    r = held_row(rows, n, tech, p)
                    cells.append("—" if r is None else
                                 f"{r['mae']:.4f}/{r['bias']:+.4f}/{r['time_ms']:.2f}")
                print(f"  {q:<9} {label(p):<28} " + "  ".join(cells))
        out["techniques"][tech] = tinfo
    out["equal_time"] = equal_time(rows, tune, held, techs)
    return out


def equal_time(rows, tune, held, techs) -> dict:
    """SSAO-32 (at its best bias fraction on the tune scenes) against the best screen-space
    setting within its time: over the tune scenes' mean, then each held-out scene."""
    if "ssao" not in techs:
        return {}
    es = entries([r for r in rows if r["role"] == "tune"], MAE)
    ssao = [e for e in es if e.technique == "ssao" and e.params.get("samples") == 32]
    if not ssao:
        return {}
    base = min(ssao, key=lambda e: e.value)
    res = {"ssao32": {"params": base.params, "time_ms": base.time_ms, "mae": base.value,
                      "bias": mean_bias(base)}}
    print(f"\n== equal time with SSAO-32 ({base.setting}: {base.time_ms:.2f} ms, MAE "
          f"{base.value:.4f}, bias {mean_bias(base):+.4f}; tune-scene means)")
    for scope in ("presets", "grid"):
        cand = [e for e in es if e.technique in SCREEN_SPACE and e.time_ms <= base.time_ms]
        if scope == "presets":
            cand = [e for e in cand if e.params in presets_of(e.technique).values()]
        if not cand:
            print(f"  {scope}: none within SSAO-32's time")
            continue
        b = min(cand, key=lambda e: e.value)
        ratio = b.value / base.value
        ok = ratio <= 0.4 and abs(mean_bias(b)) <= 0.03
        print(f"  best {scope[:-1] if scope == 'presets' else 'grid point'}: {b.technique} "
              f"{b.setting}: {b.time_ms:.2f} ms, MAE {b.value:.4f} = {ratio:.2f}x SSAO-32's, "
              f"bias {mean_bias(b):+.4f} -> target (<= 0.4x, |bias| <= 0.03) "
              f"{'met' if ok else 'not met'}")
        res[scope] = {"technique": b.technique, "params": b.params, "time_ms": b.time_ms,
                      "mae": b.value, "ratio": ratio, "bias": mean_bias(b), "met": ok}
    for n in held:
        s = next((r for r in rows if r["scene"] == n and r["technique"] == "ssao"
                  and r["params"] == presets_of("ssao")["graph"]), None)
        if s is None:
            continue
        cand = [r for r in rows if r["scene"] == n and r["technique"] in SCREEN_SPACE
                and r["time_ms"] <= s["time_ms"]
                and r["params"] in presets_of(r["technique"]).values()]
        if cand:
            b = min(cand, key=lambda r: r["mae"])
            print(f"  {n} (held out): SSAO-32 (graph) MAE {s['mae']:.4f} {s['time_ms']:.2f} ms;"
                  f" best preset within: {b['technique']} {label(b['params'])} MAE "
                  f"{b['mae']:.4f} = {b['mae'] / s['mae']:.2f}x, bias {b['bias']:+.4f}")
            res.setdefault("holdout", {})[n] = {"ssao_mae": s["mae"], "technique": b["technique"],
                                                "params": b["params"], "mae": b["mae"],
                                                "ratio": b["mae"] / s["mae"], "bias": b["bias"]}
        else:
            print(f"  {n} (held out): no preset within SSAO-32's {s['time_ms']:.2f} ms")
    return res


def markdown(out, techs, dev_info, size_text, spp, runs) -> list[str]:
    held = out["holdout_scenes"]
    lines = [f"Device {dev_info.get('name', '')} ({dev_info.get('platform', '')} "
             f"{dev_info.get('driver', '')}), {size_text}, references "
             f"{spp} spp, {runs} timed rounds; tune scenes {', '.join(out['tune_scenes'])}; "
             f"held out {', '.join(held)}.", "",
             "| technique | preset | setting | device ms [95 %] | MAE [95 %] | bias | front | "
             + " | ".join(f"{n} MAE / bias" for n in held) + " |",
             "|---|---|---|---|---|---|---|" + "---|" * len(held)]
    for tech in techs:
        for q, p in out["techniques"][tech]["presets"].items():
            hv = " | ".join(f"{p['holdout'][n]['mae']:.4f} / {p['holdout'][n]['bias']:+.4f}"
                            if n in p["holdout"] else "—" for n in held)
            lines.append(f"| {tech} | {q} | {label(p['params'])} | {p['time_ms']:.2f} "
                         f"[{p['time_ms_lo']:.2f}, {p['time_ms_hi']:.2f}] | {p['mae']:.4f} "
                         f"[{p['mae_lo']:.4f}, {p['mae_hi']:.4f}] | {p['bias']:+.4f} | "
                         f"{'on' if p['on_front'] else 'off'} |" + (f" {hv} |" if held else ""))
    return lines


if __name__ == "__main__":
    main()
