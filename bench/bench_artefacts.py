"""Artefact metrics (tests/test_artefacts.py's scenes) and accuracy against `ao.rtao` on the
demo scene, for the checkout on PYTHONPATH: run it on two checkouts to compare them.

- open floor (plane 200 x 200, camera [0, 1, 0] looking at [0, 0.6, -3], fov 60, 320x180):
  GTAO / VBAO raw AO mean and minimum per preset; SSAO's smallest row mean; SAO's max
  1 - AO, and at bias 0 the banding (std of row means of 1 - AO about their 9-row moving
  average) on the floor and (column means) on a wall turned 60 degrees;
- demo scene at 320x180: MAE and mean signed error of raw and denoised AO against
  `ao.rtao` (cosine, 2048 rays, max_distance = radius 0.5), the mean over seeds 0, 1, 2,
  for GTAO (hard cut, as graphs/gtao.yaml), VBAO per preset, SSAO-32 and SAO-medium.

    python bench/bench_artefacts.py [--device cpu] [--rays 2048]
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

import clao
from clao.scene import load_scene, scene_from_dict
from clao.stages import run_stage

# the scenes are the tests' own (tests/helpers.py), so bench and tests measure one thing
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from helpers import ARTEFACT_SIZE, FLOOR, WALL  # noqa: E402

SIZE = ARTEFACT_SIZE
PRESETS = ("low", "medium", "high", "ultra")


def raw(scene, graph, device, **overrides):
    out = clao.render(scene_from_dict(scene), graph, device=device, overrides=overrides,
                      outputs=["ao_raw", "gbuffer.depth"]).outputs
    return out["ao_raw"].astype(np.float64), np.isfinite(out["gbuffer.depth"])


def profile(a, fg, axis):
    a, fg = (a, fg) if axis == 1 else (a.T, fg.T)
    return np.array([a[i][fg[i]].mean() for i in range(a.shape[0]) if fg[i].any()])


def banding(occ, fg, axis, k=9):
    p = profile(occ, fg, axis)
    return float(np.std(p - np.convolve(np.pad(p, k // 2, mode="edge"), np.ones(k) / k,
                                        mode="valid")))


def artefacts(device):
    for graph in ("gtao", "vbao"):
        for q in PRESETS:
            a, fg = raw(FLOOR, graph, device, **{f"{graph}.quality": q})
            print(f"floor {graph}-{q}: raw AO mean {a[fg].mean():.4f} min {a[fg].min():.4f}")
    a, fg = raw(FLOOR, "ssao", device)
    print(f"floor ssao: smallest row mean {profile(a, fg, 1).min():.4f}, mean {a[fg].mean():.4f}")
    for name, scene, axis in (("floor", FLOOR, 1), ("wall", WALL, 0)):
        a, fg = raw(scene, "sao", device)
        b, _ = raw(scene, "sao", device, **{"sao.bias": 0.0})
        print(f"{name} sao: max 1-AO {(1 - a[fg]).max():.4f}; bias 0: mean 1-AO "
              f"{(1 - b[fg]).mean():.5f}, banding {banding(1 - b, fg, axis):.6f}")


def accuracy(device, rays):
    scene = dataclasses.replace(
        load_scene(Path(__file__).resolve().parents[1] / "scenes" / "demo.yaml"), **SIZE)
    gbp = ("position", "normal", "depth", "mask")
    res = clao.render(scene, "rtao", device=device, seed=3, outputs=["ao"] + [
        f"gbuffer.{p}" for p in gbp], overrides={"rtao.samples": rays,
                                                  "rtao.max_distance": 0.5})
    rt = res.outputs["ao"].astype(np.float64)
    gb = {p: res.outputs[f"gbuffer.{p}"] for p in gbp}
    m = gb["mask"] > 0.5
    inputs = {k: gb[k] for k in ("position", "normal", "depth")}

    def err(a):
        e = a[m].astype(np.float64) - rt[m]
        return np.abs(e).mean(), e.mean()

    def chain(stage, params, post, seed):
        a = run_stage(stage, inputs if stage != "ao.sao" else {"depth": gb["depth"]},
                      scene.view, device, radius=0.5, seed=seed, **params)["ao"]
        b = a
        for fstage, fparams in post:
            b = run_stage(fstage, {"src": b, "depth": gb["depth"]}, scene.view, device,
                          **fparams)["out"]
        return a, b

    xe = [("filter.xegtao_denoise", {"blur_beta": 1.2, "final": True})]
    bil = [("filter.bilateral", {"axis": ax, "radius": 4, "sigma": 2.0,
                                 "depth_threshold": 0.05}) for ax in ("x", "y")]
    rows = [(f"gtao-{q}", "ao.gtao", {"quality": q, "falloff": False}, xe) for q in PRESETS]
    rows += [(f"vbao-{q}", "ao.vbao", {"quality": q}, xe) for q in PRESETS]
    rows += [("ssao-32", "ao.ssao", {"samples": 32, "bias": 0.025}, bil),
             ("sao-medium", "ao.sao", {}, [])]
    for label, stage, params, post in rows:
        e = np.mean([[*err(a), *err(b)] for a, b in
                     (chain(stage, params, post, s) for s in (0, 1, 2))], 0)
        print(f"demo {label}: raw MAE {e[0]:.4f} bias {e[1]:+.4f} | final MAE {e[2]:.4f} "
              f"bias {e[3]:+.4f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--rays", type=int, default=2048)
    a = ap.parse_args(argv)
    print(f"clao from {Path(clao.__file__).parent}")
    artefacts(a.device)
    accuracy(a.device, a.rays)


if __name__ == "__main__":
    main()
