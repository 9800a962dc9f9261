"""The seed pipeline (SSAO-32, bilateral x, bilateral y, Blinn-Phong; after the G-buffer)
against a lean numpy yardstick: the same pipeline in vectorised float32 numpy, written as
a user would who wants it fast (flat indices, in-place arithmetic, one loop over samples or
taps, no float64 and none of the references' mirrored corner cases), not the float64
references of `bench/bench_seed.py`, which are test oracles and slower.

The yardstick computes the same images: its AO and shaded image are checked against the
kernels' (mean absolute difference printed; the Frisvad fallback and non-finite guards of
the kernels are left out, so a few pixels may differ). Times: the kernels' device ms per
stage (OpenCL profiling events, median of --runs after a warm-up render) and the
yardstick's wall ms (median of --ref-runs), on the same G-buffer.

    python bench/bench_seed_lean.py [--scene sponza|demo|PATH] [--size 1280x720]
                                    [--runs 10] [--ref-runs 3] [--devices cpu,...]
                                    [--depth-test nearest|gradient|plane]

The yardstick's occlusion test is the seed's (`nearest`: the tap pixel's centre depth), so
the kernels run with `ssao.depth_test` = --depth-test, `nearest` by default: the same
pipeline on both sides. `--depth-test gradient` times the packaged default (its sub-pixel
depth costs ~11 FLOPs a tap more) against the same yardstick, whose images then differ
from the kernels' by that test.
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
import zlib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from scenes import SCENES, scene_file  # noqa: E402

import clao  # noqa: E402
from clao.device import all_devices, get_device  # noqa: E402
from clao.evidence.provenance import cpu_model  # noqa: E402
from clao.graph.spec import load_graph  # noqa: E402
from clao.rendering import parse_size  # noqa: E402
from clao.scene import load_scene  # noqa: E402
from clao.stages.bilateral import gaussian_weights  # noqa: E402
from clao.stages.blinn_phong import scene_lights  # noqa: E402
from clao.stages.ssao import sample_arrays  # noqa: E402

NODES = ("ssao", "blur_x", "blur_y", "shade")
GBUFFER = [f"gbuffer.{p}" for p in ("position", "normal", "albedo", "depth", "mask")]


def lean_ssao(position, normal, depth, width, height, at, t, kernel, noise, radius, bias):
    """Crytek/Chapman SSAO in float32 numpy: flat arrays, one loop over samples."""
    f32 = np.float32
    p = position.reshape(-1, 3)
    n = normal.reshape(-1, 3)
    d = depth.ravel()
    fg = np.isfinite(d) & (d > 0)
    ns = noise.shape[0]
    ii, jj = np.divmod(np.arange(width * height), width)
    r = noise[ii % ns, jj % ns]
    g = r - n * np.einsum("ij,ij->i", r, n)[:, None]
    g /= np.sqrt(np.maximum(np.einsum("ij,ij->i", g, g), f32(1e-20)))[:, None]
    b = np.cross(n, g)
    g *= radius; b *= radius
    nr = n * f32(radius)
    hx, hy = f32(0.5 * width / at), f32(0.5 * height / t)
    occlusion = np.zeros(d.shape, np.float32)
    wm1, hm1 = width - 1, height - 1
    for kx, ky, kz in kernel:
        s = p + g * kx + b * ky + nr * kz
        w = -s[:, 2]
        iw = 1.0 / w
        x = f32(0.5 * width) + s[:, 0] * iw * hx
        y = f32(0.5 * height) - s[:, 1] * iw * hy
        on = (w > 0) & (x >= 0) & (x < width) & (y >= 0) & (y < height)
        tap = np.minimum(y.astype(np.int32), hm1) * width + np.minimum(x.astype(np.int32), wm1)
        np.clip(tap, 0, d.size - 1, out=tap)
        ds = d[tap]
        occ = on & (ds <= w - bias) & np.isfinite(ds)
        u = np.minimum(f32(radius) / np.abs(d - ds), f32(1.0))
        occlusion += np.where(occ, u * u * (3 - 2 * u), f32(0))
    ao = np.clip(1 - occlusion / len(kernel), 0, 1)
    ao[~fg] = 1
    return ao.reshape(height, width)


def lean_bilateral(src, depth, axis, weights, threshold):
    """One separable depth-aware Gaussian pass in float32 numpy: shifted views of padded
    arrays, one loop over taps."""
    rad = len(weights) - 1
    if axis == "y":
        return lean_bilateral(src.T, depth.T, "x", weights, threshold).T
    fg = np.isfinite(depth) & (depth > 0)
    ps = np.pad(src, ((0, 0), (rad, rad)))
    pd = np.pad(np.where(fg, depth, np.inf), ((0, 0), (rad, rad)), constant_values=np.inf)
    tol = threshold * depth
    num = np.zeros_like(src)
    den = np.zeros_like(src)
    w_ = src.shape[1]
    for k in range(-rad, rad + 1):
        ds = pd[:, rad + k:rad + k + w_]
        keep = np.abs(ds - depth) <= tol
        wk = np.where(keep, np.float32(weights[abs(k)]), np.float32(0))
        num += wk * ps[:, rad + k:rad + k + w_]
        den += wk
    out = np.where(den > 0, num / np.where(den > 0, den, 1), src)
    return np.where(fg, out, src).astype(np.float32)


def lean_blinn_phong(position, normal, albedo, mask, ao, lights, ambient, shininess,
                     ao_power, ao_ambient_only, background):
    """Blinn-Phong with AO in float32 numpy (view-space lights, as the packed table)."""
    f32 = np.float32
    p = position.reshape(-1, 3)
    n = normal.reshape(-1, 3)
    c = albedo.reshape(-1, 3)
    v = -p / np.maximum(np.linalg.norm(p, axis=1), f32(1e-12))[:, None]
    a = np.clip(ao.ravel(), 0, 1) ** f32(ao_power)
    direct = np.zeros_like(c)
    for kind, lx, ly, lz, cr, cg, cb, fall in lights:
        if kind == 0:
            l = np.broadcast_to(np.array([lx, ly, lz], np.float32), p.shape)
            att = f32(1)
        else:
            l = np.array([lx, ly, lz], np.float32) - p
            d2 = np.einsum("ij,ij->i", l, l)
            l = l / np.sqrt(np.maximum(d2, f32(1e-12)))[:, None]
            att = (1 / np.maximum(d2, f32(1e-12)))[:, None] if fall else f32(1)
        h = l + v
        h /= np.maximum(np.linalg.norm(h, axis=1), f32(1e-12))[:, None]
        nl = np.einsum("ij,ij->i", n, l)
        nh = np.maximum(np.einsum("ij,ij->i", n, h), 0)
        spec = np.where(nl > 0, nh ** f32(shininess), 0)
        direct += att * np.array([cr, cg, cb], np.float32) * (
            np.maximum(nl, 0)[:, None] * c + spec[:, None])
    amb = f32(ambient) * c
    col = (amb * a[:, None] + direct) if ao_ambient_only else (amb + direct) * a[:, None]
    col[mask.ravel() <= 0.5] = np.asarray(background, np.float32)
    return col.reshape(position.shape)


def lean_pipeline(gb, params, kernel, noise, lights, view, times=None):
    ss, bx, by, sh = (params[n] for n in NODES)
    h, w = gb["depth"].shape
    t = np.float32(np.tan(np.radians(view.fov_y) / 2))
    at = np.float32(w / h) * t
    stamps = [time.perf_counter()]
    ao = lean_ssao(gb["position"], gb["normal"], gb["depth"], w, h, at, t, kernel, noise,
                   np.float32(ss.radius), np.float32(ss.bias))
    stamps.append(time.perf_counter())
    ax = lean_bilateral(ao, gb["depth"], "x", gaussian_weights(bx.radius, bx.sigma),
                        np.float32(bx.depth_threshold))
    stamps.append(time.perf_counter())
    ay = lean_bilateral(ax, gb["depth"], "y", gaussian_weights(by.radius, by.sigma),
                        np.float32(by.depth_threshold))
    stamps.append(time.perf_counter())
    img = lean_blinn_phong(gb["position"], gb["normal"], gb["albedo"], gb["mask"], ay,
                           lights, sh.ambient, sh.shininess, sh.ao_power, sh.ao_ambient_only,
                           sh.background)
    stamps.append(time.perf_counter())
    if times is not None:
        for node, a, b in zip(NODES, stamps, stamps[1:]):
            times[node].append((b - a) * 1e3)
    return ao, ay, img


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="sponza")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--ref-runs", type=int, default=3)
    ap.add_argument("--devices", default="cpu")
    ap.add_argument("--depth-test", default="nearest", choices=["nearest", "gradient", "plane"],
                    help="the kernels' ssao.depth_test (the yardstick's is nearest)")
    a = ap.parse_args()
    if a.scene in SCENES:
        path = scene_file(a.scene)
        if path is None:
            sys.exit(f"scene {a.scene} needs ../shared/scenes, which is absent")
        scene = load_scene(path)
    else:
        scene = load_scene(a.scene)
    w, h = parse_size(a.size)
    scene = dataclasses.replace(scene, width=w, height=h)
    over = {"ssao.depth_test": a.depth_test}
    r = clao.render(scene, outputs=GBUFFER + ["ssao.ao", "blur_y.out", "image"], device="cpu",
                    overrides=over)
    gb = {k.split(".")[1]: np.ascontiguousarray(v, np.float32) for k, v in r.outputs.items()
          if k.startswith("gbuffer.")}
    params = load_graph("ssao").validated_params(scene=scene)
    seed = zlib.crc32(b"0:ssao") & 0x7FFFFFFF            # the seed `clao render` gives ssao
    kernel, noise = sample_arrays(params["ssao"].samples, params["ssao"].noise_size, seed)
    lights = scene_lights(scene)
    times = {n: [] for n in NODES}
    lean_pipeline(gb, params, kernel, noise, lights, r.view)           # warm-up
    for _ in range(a.ref_runs):
        ao, ay, img = lean_pipeline(gb, params, kernel, noise, lights, r.view, times)
    lean = {n: statistics.median(v) for n, v in times.items()}
    mask = gb["mask"] > 0.5
    print(f"scene {scene.name} {w}x{h}; CPU {cpu_model()}; kernels' ssao.depth_test "
          f"{a.depth_test}")
    print("lean numpy (float32, vectorised): " + ", ".join(f"{n} {lean[n]:.1f}" for n in NODES)
          + f" ms; total {sum(lean.values()):.1f} ms")
    print(f"  agreement with the kernels over the mask: |AO| "
          f"{np.abs(ao - r.outputs['ssao.ao'])[mask].mean():.2e}, |blurred AO| "
          f"{np.abs(ay - r.outputs['blur_y.out'])[mask].mean():.2e}, |image| "
          f"{np.abs(img - r.outputs['image'])[mask].mean():.2e} (mean absolute)")
    specs = [s.strip() for s in a.devices.split(",")] if a.devices != "all" else \
        [f"{p}:{d}" for p, d, _, _ in all_devices()]
    for spec in specs:
        if spec == "cpu":
            devs = [get_device(f"{p}:{d}") for p, d, _, dv in all_devices()
                    if dv.type & 2]          # CL_DEVICE_TYPE_CPU
        else:
            devs = [get_device(spec)]
        for dev in devs:
            clao.render(scene, device=dev, outputs=["image"], overrides=over)  # warm-up
            per = {n: [] for n in NODES}
            for _ in range(a.runs):
                rep = clao.render(scene, device=dev, outputs=["image"], overrides=over).report
                for s in rep["stages"]:
                    if s["node"] in per:
                        per[s["node"]].append(s["device_ms"])
            med = {n: statistics.median(v) for n, v in per.items()}
            total = sum(med.values())
            print(f"{dev.describe()}: " + ", ".join(f"{n} {med[n]:.2f}" for n in NODES)
                  + f" ms; total {total:.2f} ms; lean numpy / kernels "
                  f"{sum(lean.values()) / total:.1f}x (per stage: " +
                  ", ".join(f"{n} {lean[n] / med[n]:.1f}x" for n in NODES) + ")")


if __name__ == "__main__":
    main()
