"""ao.ssrt's accuracy against clao's ray-traced truth, one and two depth layers, per preset.

Truth is clao's `rtao` (ao.rtao on a GPU, ao.rtao_embree on the host: the same estimator)
at --samples rays a pixel (default 1024), cosine-weighted, max_distance = the scene's
radius. Scenes held out from any tuning: Sponza (radius 1.5), the Cornell box (0.5) and
`thin` (sheets and poles on a floor before a wall, 0.5; bench_accuracy.py's) from
../shared/scenes; the dragon on a plane (3.0) is printed too but is a tuning scene, so it
is outside the held-out mean. `--scenes teapot,suzanne` adds two more real meshes nothing
is tuned on (each on a floor; radius 0.5 and 0.3), printed and in a second mean. For each
scene:

- `ssrt` as packaged (graphs/ssrt.yaml: 16 rays, Hi-Z, two depth layers, XeGTAO denoise),
  only the radius given, and the same with `gbuffer.layers=1` (one layer: each texel a
  radius deep), and every preset of both;
- the screen-space reference (ao.ssrt converged: 256 rays, the texel walk, thickness = the
  radius, one layer) and the same with the second layer, i.e. how much of the depth
  buffer's error against truth the second layer removes;
- device ms of the nodes after the G-buffer (median of --runs), and SSAO-32's (packaged
  `ssao` graph) in the same run for scale.

Then the targets: the packaged defaults' held-out mean MAE <= 0.045, and lower with two
layers than with one.

    python bench/bench_ssrt.py [--scenes sponza,cornell,thin,dragon] [--size 320x240]
        [--samples 1024] [--runs 3] [--device cpu] [--json FILE]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import thin_scene  # noqa: E402
from scenes import scene_file  # noqa: E402

import clao  # noqa: E402
from clao.device import get_device  # noqa: E402
from clao.graph.spec import graph_from_text  # noqa: E402
from clao.scene import load_scene  # noqa: E402

RADII = {"sponza": 1.5, "cornell": 0.5, "thin": 0.5, "dragon": 3.0, "teapot": 0.5,
         "suzanne": 0.3}
HELD_OUT = ("sponza", "cornell", "thin")
# two more real meshes of ../shared/scenes that nothing is tuned on, each on a floor
EXTRA = {
    "teapot": """name: teapot
camera: {{position: [5.0, 4.0, 7.0], look_at: [0.2, 1.2, 0.0], fov_y: 45, near: 0.05, far: 200}}
image: {{width: 640, height: 360}}
objects:
  - {{mesh: {dir}/teapot.obj, normals: smooth, material: {{albedo: [0.8, 0.8, 0.8]}}}}
  - {{primitive: plane, size: [40, 40]}}
""",
    "suzanne": """name: suzanne
camera: {{position: [-2.0, 2.2, 8.5], look_at: [-2.5, 1.2, 4.1], fov_y: 45, near: 0.05, far: 200}}
image: {{width: 640, height: 360}}
objects:
  - {{mesh: {dir}/suzanne.obj, normals: smooth, material: {{albedo: [0.8, 0.8, 0.8]}}}}
  - {{primitive: plane, size: [40, 40], transform: {{translate: [-2.5, 0.267, 4.1]}}}}
""",
}
TARGET_MAE = 0.045

TRUTH = """
nodes:
  gbuffer: {{stage: gbuffer.embree, params: {{layers: 2}}}}
  rtao: {{stage: {stage}, inputs: {{position: gbuffer.position, normal: gbuffer.normal,
                                     depth: gbuffer.depth}},
         params: {{samples: {samples}, max_distance: {radius}, seed: 1}}}}
  one: {{stage: ao.ssrt, inputs: {{position: gbuffer.position, normal: gbuffer.normal,
                                   depth: gbuffer.depth}},
        params: {{rays: 256, march: linear, radius: {radius}, thickness: {radius}, seed: 0}}}}
  two: {{stage: ao.ssrt, inputs: {{position: gbuffer.position, normal: gbuffer.normal,
                                   depth: gbuffer.depth, depth2: gbuffer.depth2}},
        params: {{rays: 256, march: linear, radius: {radius}, thickness: {radius}, seed: 0}}}}
outputs: {{truth: rtao.ao, one: one.ao, two: two.ao, mask: gbuffer.mask}}
"""


def scene_of(name: str, size):
    if name == "thin":
        scene = thin_scene()
    elif name in EXTRA:
        from scenes import SHARED
        if not SHARED.is_dir():
            return None
        path = Path(tempfile.gettempdir()) / f"clao_bench_{name}.yaml"
        path.write_text(EXTRA[name].format(dir=SHARED))
        scene = load_scene(path)
    else:
        path = scene_file(name)
        if path is None:
            return None
        scene = load_scene(path)
    return dataclasses.replace(scene, width=size[0], height=size[1])


def after_gbuffer_ms(report: dict, skip=("gbuffer", "shade", "shade_no_ao")) -> float:
    return sum(s["device_ms"] or s["host_ms"] for s in report["stages"]
               if s["node"] not in skip)


def errors(ao, truth, mask) -> dict:
    m = mask > 0.5
    e = ao[m].astype(np.float64) - truth[m].astype(np.float64)
    return {"mae": float(np.abs(e).mean()), "bias": float(e.mean())}


def timed(scene, graph, dev, overrides, runs):
    res = clao.render(scene, graph, device=dev, overrides=overrides, outputs=["ao"], seed=0)
    times = []
    for _ in range(runs):
        times.append(after_gbuffer_ms(clao.render(scene, graph, device=dev,
                                                  overrides=overrides, outputs=["ao"],
                                                  seed=0).report))
    return res.outputs["ao"], statistics.median(times) if times else float("nan")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="sponza,cornell,thin,dragon")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--samples", type=int, default=1024)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    size = tuple(int(x) for x in a.size.lower().split("x"))
    dev = get_device(a.device)
    stage = "ao.rtao" if dev.type == "GPU" else "ao.rtao_embree"
    print(f"device: {dev.describe()}; size {a.size}; truth {stage} {a.samples} spp cosine")
    report = {"device": dev.info(), "size": a.size, "samples": a.samples, "scenes": {}}
    for name in a.scenes.split(","):
        scene = scene_of(name, size)
        if scene is None:
            print(f"{name}: skipped (../shared/scenes absent)")
            continue
        r = RADII[name]
        ref = clao.render(scene, graph_from_text(TRUTH.format(stage=stage, samples=a.samples,
                                                              radius=r), "truth.yaml"),
                          device=dev, outputs=["truth", "one", "two", "mask"], seed=0).outputs
        truth, mask = ref["truth"], ref["mask"]
        rows = {"screen-ref 1 layer": errors(ref["one"], truth, mask),
                "screen-ref 2 layers": errors(ref["two"], truth, mask)}
        _, ssao_ms = timed(scene, "ssao", dev, {"ssao.radius": r}, a.runs)
        for layers in (2, 1):
            for q in ("packaged", "low", "medium", "high", "ultra"):
                over = {"ssrt.radius": r, "gbuffer.layers": layers}
                if q != "packaged":
                    over["ssrt.quality"] = q
                ao, ms = timed(scene, "ssrt", dev, over, a.runs if q == "packaged" else 1)
                rows[f"ssrt {q} {layers}L"] = {**errors(ao, truth, mask), "ms": ms,
                                              "ms_vs_ssao32": ms / ssao_ms}
        report["scenes"][name] = {"radius": r, "ssao32_ms": ssao_ms, "rows": rows}
        print(f"\n{name} (radius {r}; never tuned on: {name in HELD_OUT or name in EXTRA}; "
              f"SSAO-32 {ssao_ms:.2f} ms)")
        print(f"{'setting':<22} {'MAE':>8} {'bias':>8} {'ms':>9} {'ms/ssao':>8}")
        for k, v in rows.items():
            ms = f"{v['ms']:9.2f} {v['ms_vs_ssao32']:8.1f}" if "ms" in v else ""
            print(f"{k:<22} {v['mae']:8.4f} {v['bias']:+8.4f} {ms}")
    held = [report["scenes"][n]["rows"] for n in HELD_OUT if n in report["scenes"]]
    if held:
        def mean(key):
            return float(np.mean([rows[key]["mae"] for rows in held]))
        summary = {k: mean(k) for k in held[0]}
        report["held_out_mean_mae"] = summary
        print(f"\nheld-out mean MAE over {', '.join(n for n in HELD_OUT if n in report['scenes'])}:")
        for k, v in summary.items():
            print(f"  {k:<22} {v:.4f}")
        two, one = summary["ssrt packaged 2L"], summary["ssrt packaged 1L"]
        print(f"target: packaged defaults <= {TARGET_MAE}: two layers {two:.4f} "
              f"({'met' if two <= TARGET_MAE else 'not met'}), one layer {one:.4f} "
              f"({'met' if one <= TARGET_MAE else 'not met'}); two layers lower than one: "
              f"{'yes' if two < one else 'no'}")
        s1, s2 = summary["screen-ref 1 layer"], summary["screen-ref 2 layers"]
        print(f"the second layer removes {100 * (s1 - s2) / s1:.0f} % of the screen-space "
              f"reference's MAE against truth ({s1:.4f} -> {s2:.4f})")
    extra = [n for n in EXTRA if n in report["scenes"]]
    if extra:
        rows = [report["scenes"][n]["rows"] for n in extra]
        print(f"\nmean MAE over {', '.join(extra)} (also never tuned on):")
        for k in rows[0]:
            print(f"  {k:<22} {float(np.mean([r[k]['mae'] for r in rows])):.4f}")
    if a.json:
        Path(a.json).write_text(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()
