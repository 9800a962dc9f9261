"""Shared pieces of bench_techniques.py and bench_accuracy.py: a G-buffer rendered once, each
technique's stage chain as in its packaged graph (AO node + packaged denoiser), timed per
stage by profiling events through `run_stage`."""
from __future__ import annotations

import dataclasses
import statistics

import numpy as np

import clao
from clao.scene import load_scene
from clao.stages import run_stage

GBUFFER = ("position", "normal", "depth", "mask", "albedo")

# (label, AO stage, AO params, [(denoiser stage, params), ...]) as the packaged graphs chain
# them; the AO radius is set by the caller.
def chains(ssao_bias: float = 0.025):
    out = [("ssao-32", "ao.ssao", {"samples": 32, "bias": ssao_bias},
            [("filter.bilateral", {"axis": "x", "radius": 4, "sigma": 2.0,
                                   "depth_threshold": 0.05}),
             ("filter.bilateral", {"axis": "y", "radius": 4, "sigma": 2.0,
                                   "depth_threshold": 0.05})])]
    for q in ("low", "medium", "high", "ultra"):
        out.append((f"hbao-{q}", "ao.hbao", {"quality": q},
                    [("filter.hbao_blur", {"axis": "x"}), ("filter.hbao_blur", {"axis": "y"})]))
    for q in ("low", "medium", "high", "ultra"):
        out.append((f"gtao-{q}", "ao.gtao", {"quality": q},
                    [("filter.xegtao_denoise", {})]))
    for q in ("low", "medium", "high"):          # the hard cut that rtao's max_distance is
        out.append((f"gtao-{q}-cut", "ao.gtao", {"quality": q, "falloff": False},
                    [("filter.xegtao_denoise", {})]))
    for q in ("low", "medium", "high", "ultra"):
        out.append((f"vbao-{q}", "ao.vbao", {"quality": q},
                    [("filter.xegtao_denoise", {})]))
    return out


def gbuffer(scene_path, size, device):
    """(Scene at `size`, its View, {port: array}) from one Embree render."""
    scene = scene_path if hasattr(scene_path, "camera") else load_scene(scene_path)
    if size:
        scene = dataclasses.replace(scene, width=size[0], height=size[1])
    res = clao.render(scene, "ssao", device=device,
                      outputs=[f"gbuffer.{p}" for p in GBUFFER], seed=0)
    gb = {p: res.outputs[f"gbuffer.{p}"] for p in GBUFFER}
    return scene, scene.view, gb


def run_chain(chain, gb, view, device, radius, seed=0):
    """(final AO, raw AO, {stage label: device ms}) of one chain."""
    label, stage, params, post = chain
    inputs = {k: gb[k] for k in ("position", "normal", "depth")}
    out = run_stage(stage, inputs, view, device, radius=radius, seed=seed, **params)
    raw = out["ao"]
    times = {stage: out["_device_ms"]}
    ao = raw
    for i, (fstage, fparams) in enumerate(post):
        o = run_stage(fstage, {"src": ao, "depth": gb["depth"]}, view, device, **fparams)
        ao = o["out"]
        times[f"{fstage}#{i}"] = o["_device_ms"]
    return ao, raw, times


def metrics(ao, ref, mask):
    m = mask > 0.5
    e = ao[m].astype(np.float64) - ref[m].astype(np.float64)
    return {"mae": float(np.abs(e).mean()), "bias": float(e.mean())}


def median(xs):
    return statistics.median(xs)
