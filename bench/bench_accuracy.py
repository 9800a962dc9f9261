"""Accuracy at equal time: each technique (through its packaged denoiser) against `ao.rtao`
(cosine-weighted, max_distance = the technique's radius), with device times side by side.

Scenes (those the accuracy targets name): the Cornell box (radius 0.5), the dragon (3.0) and Sponza (1.5)
from ../shared/scenes (bench/scenes.py; skipped when absent), and `thin`, a floor with thin
sheets and poles several pixels wide in front of a wall (radius 0.5), where VBAO's default
thickness should do no worse than GTAO. SSAO-32 runs at its best `bias` for each scene
(a sweep over radius x {0, 0.02, 0.05, 0.1, 0.2}), not a strawman. For every chain the table
gives the AO + denoiser device time (median of --runs), its ratio to SSAO-32's, the mean
absolute error and the bias (mean signed error) over the geometry pixels, and MAE / SSAO's.
SSAO and HBAO estimate obscurance, not cosine-weighted visibility, so their bias is part of
what is reported.

    python bench/bench_accuracy.py [--scenes cornell,dragon,sponza,thin] [--size 640x360]
        [--samples 256] [--runs 3] [--device cpu] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scenes import scene_file  # noqa: E402
from slicebench import chains, gbuffer, median, metrics, run_chain  # noqa: E402

from clao.device import get_device  # noqa: E402
from clao.scene import scene_from_dict  # noqa: E402
from clao.stages import run_stage  # noqa: E402

RADII = {"cornell": 0.5, "dragon": 3.0, "sponza": 1.5, "thin": 0.5}
BIAS_FRACTIONS = (0.0, 0.02, 0.05, 0.1, 0.2)


def thin_scene():
    """Sheets (2 cm thick) and poles (3 cm radius) standing on a floor before a wall."""
    objs = [{"primitive": "plane", "size": [20, 20]},
            {"primitive": "plane", "size": [6, 3],
             "transform": {"rotate": [90, 0, 0], "translate": [0, 1.5, -1.2]}}]
    for k, x in enumerate((-1.2, -0.4, 0.4, 1.2)):
        objs.append({"primitive": "box", "extents": [0.5, 1.0, 0.02],
                     "transform": {"rotate": [0, 25 * (k - 1.5), 0],
                                   "translate": [x, 0.5, -0.3 + 0.2 * (k % 2)]}})
        objs.append({"primitive": "cylinder", "radius": 0.03, "height": 1.4, "sections": 12,
                     "transform": {"translate": [x + 0.3, 0.7, 0.3]}})
    return scene_from_dict({"camera": {"position": [0.0, 1.3, 2.8], "look_at": [0, 0.5, -0.3],
                                       "fov_y": 50, "near": 0.01, "far": 100},
                            "image": {"width": 640, "height": 360}, "objects": objs})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="cornell,dragon,sponza,thin")
    ap.add_argument("--size", default="640x360")
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    size = tuple(int(x) for x in a.size.lower().split("x"))
    dev = get_device(a.device)
    print(f"device: {dev.describe()}; size {a.size}; rtao {a.samples} spp cosine")
    report = {"device": dev.info(), "size": a.size, "scenes": {}}
    for name in a.scenes.split(","):
        src = thin_scene() if name == "thin" else scene_file(name)
        if src is None:
            print(f"{name}: skipped (../shared/scenes absent)")
            continue
        radius = RADII[name]
        scene, view, gb = gbuffer(src, size, dev)
        ref = run_stage("ao.rtao", {k: gb[k] for k in ("position", "normal", "depth")}, view,
                        dev, scene=scene, samples=a.samples, max_distance=radius,
                        seed=1)["ao"]
        mask = gb["mask"]
        best = None
        for frac in BIAS_FRACTIONS:          # SSAO at its best bias for this scene
            c = chains(ssao_bias=frac * radius)[0]
            ao, _, _ = run_chain(c, gb, view, dev, radius)
            m = metrics(ao, ref, mask)
            if best is None or m["mae"] < best[1]["mae"]:
                best = (frac * radius, m)
        todo = chains(ssao_bias=best[0])
        times = {c[0]: [] for c in todo}
        errs = {}
        for r in range(a.runs + 1):
            for c in todo:
                ao, _, t = run_chain(c, gb, view, dev, radius)
                if r:
                    times[c[0]].append(sum(t.values()))
                else:
                    errs[c[0]] = metrics(ao, ref, mask)
        rows = []
        t_ssao = median(times["ssao-32"])
        mae_ssao = errs["ssao-32"]["mae"]
        print(f"\n{name} (radius {radius}; SSAO-32 best bias {best[0]:.4g})")
        print(f"{'chain':<12} {'ms':>9} {'ms/ssao':>8} {'MAE':>8} {'bias':>8} {'MAE/ssao':>9}")
        for c in todo:
            ms = median(times[c[0]])
            e = errs[c[0]]
            row = {"chain": c[0], "ms": ms, "time_ratio": ms / t_ssao, **e,
                   "mae_ratio": e["mae"] / mae_ssao}
            rows.append(row)
            print(f"{c[0]:<12} {ms:>9.2f} {row['time_ratio']:>8.2f} {e['mae']:>8.4f} "
                  f"{e['bias']:>+8.4f} {row['mae_ratio']:>9.2f}")
        within = [r for r in rows if r["chain"].startswith("gtao") and r["time_ratio"] <= 1.0]
        if within:
            g = min(within, key=lambda r: r["mae"])
            print(f"target GTAO at <= SSAO-32 time: {g['chain']} MAE/ssao {g['mae_ratio']:.2f} "
                  f"({'met' if g['mae_ratio'] <= 0.5 else 'not met'})")
        else:
            print("target GTAO at <= SSAO-32 time: not met (no GTAO preset that fast here)")
        gh = next(r for r in rows if r["chain"] == "gtao-high")
        vh = next(r for r in rows if r["chain"] == "vbao-high")
        print(f"VBAO-high (thickness default) MAE {vh['mae']:.4f} vs GTAO-high {gh['mae']:.4f}"
              f" ({'<=' if vh['mae'] <= gh['mae'] else '>'})")
        report["scenes"][name] = {"radius": radius, "ssao_bias": best[0], "rows": rows}
    if a.json:
        Path(a.json).write_text(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()
