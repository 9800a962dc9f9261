"""`ao.rtao` (OpenCL, on every `device`) and `ao.rtao_embree` (host) against closed forms.

Each case renders a small scene of primitives through clao itself (G-buffer by
`gbuffer.embree`), maps every pixel back to world space with the inverse view matrix and
compares the estimate with the exact accessibility of that point (cosine-weighted, infinite
`max_distance` unless stated): a floor under a sphere, beside a wall, in a slot, under a
ceiling within max_distance (cosine and uniform), and on the faces of a wedge (Lambert's
polygon formula for the finite faces, within 2e-4 of ½(1 - cos α)).

Tolerances, pooled over the pixels rather than per pixel. With N samples a pixel's estimate
of A has standard error se = sqrt(A(1-A)/N) for independent samples (the closed-form A, not
the estimate: the estimate's own stderr is 0 where every ray agreed); Owen-scrambled Sobol
points do better than that, so se is an upper bound. Checked:
  * the fraction of pixels with |ao - A| > 4 se: at most 1%;
  * the mean signed error over the P pixels, whose standard error is sqrt(sum se^2)/P:
    within 4 of those plus the case's geometric error bound (the tessellated sphere lies
    between its inscribed and circumscribed spheres; walls 1000x their height).
The fast variants (CI: PoCL, 2 cores) use 48x48 images and 512-1024 samples; the slow ones
(`-m slow`, 96x96) use 4096 samples and assert the targets as well: <= 1% of pixels
outside 4 se and |mean signed error| <= 0.002.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

import clao
from clao.graph.spec import graph_from_text
from clao.scene import load_scene, scene_from_dict
from helpers import on_floor, real_scene, slot_scene, wall_scene, world

# ao.rtao once per BVH layout (forced: CI covers the one its CPU would not pick), and the
# Embree reference; "stage:layout" is split by `render`
STAGES = ("ao.rtao:binary", "ao.rtao:wide", "ao.rtao_embree")
FAST = 48          # image side in the fast tests
GBUFFER_OUTPUTS = ["gbuffer.position", "gbuffer.normal", "gbuffer.mask"]


# --------------------------------------------------------------------------------------
# helpers
def ao_graph(stage="ao.rtao", gbuffer="gbuffer.embree", **params):
    """A graph G-buffer → `stage` (node `rtao`), outputs ao and stderr."""
    p = ", ".join(f"{k}: {v}" for k, v in params.items())
    return graph_from_text(f"""
name: rtao_test
nodes:
  gbuffer: {{stage: {gbuffer}}}
  rtao:
    stage: {stage}
    inputs: {{position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}}
    params: {{{p}}}
outputs: {{ao: rtao.ao, stderr: rtao.stderr}}
""", "<test graph>")


def render(scene, device, stage="ao.rtao", size=(FAST, FAST), run_seed=0,
           gbuffer="gbuffer.embree", **params):
    """Outputs ao, stderr and the G-buffer; `params` are the AO node's, `run_seed` the run's.
    `stage` may name a BVH width too: "ao.rtao:wide" (the schedule knob `bvh`)."""
    if ":" in stage:
        stage, params["bvh"] = stage.split(":")
    res = clao.render(scene, ao_graph(stage, gbuffer, **params), device=device, size=size,
                      outputs=["ao", "stderr", *GBUFFER_OUTPUTS], seed=run_seed)
    return res.outputs


def pooled_stats(ao, exact, samples):
    """(fraction of pixels outside 4 se, mean signed error, its standard error, P)."""
    ao = ao.astype(np.float64)
    se = np.sqrt(np.clip(exact * (1 - exact), 0, None) / samples)
    err = ao - exact
    return (float((np.abs(err) > 4 * se).mean()), float(err.mean()),
            float(math.sqrt((se ** 2).sum()) / len(se)), len(se))


def check(ao, exact, samples, what, model_error=0.0, min_pixels=200, slow=False):
    frac, mse, mse_se, n = pooled_stats(ao, exact, samples)
    print(f"{what}: {n} px, {samples} spp: outside 4 se {frac:.4f}, mean signed error "
          f"{mse:+.5f} (pooled se {mse_se:.5f}, model bound {model_error:.5f})")
    assert n >= min_pixels, f"{what}: only {n} pixels to test"
    assert frac <= 0.01, f"{what}: {frac:.2%} of pixels outside 4 standard errors"
    bound = 4 * mse_se + model_error
    assert abs(mse) <= bound, f"{what}: mean signed error {mse:+.5f} beyond {bound:.5f}"
    if slow:
        assert abs(mse) <= 0.002, f"{what}: mean signed error {mse:+.5f} beyond 0.002"
    return frac, mse


# --------------------------------------------------------------------------------------
# scenes with closed forms
def sphere_scene(r=1.0, cy=1.5, subdivisions=5):
    """A floor y = 0 and an icosphere of radius r (circumscribed) centred at height cy > r."""
    return scene_from_dict({
        "camera": {"position": [4.5, 3.5, 0.5], "look_at": [0.5, 0.0, 0.0], "fov_y": 60,
                   "near": 0.01, "far": 100},
        "objects": [
            {"primitive": "plane", "size": [60, 60]},
            {"primitive": "sphere", "radius": r, "subdivisions": subdivisions,
             "transform": {"translate": [0, cy, 0]}}]})


def sphere_radii(r, subdivisions):
    """(inscribed, volume-equivalent) radius of the icosphere with vertices at radius r."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=r)
    r_in = float(np.abs((m.triangles[:, 0] * m.face_normals).sum(1)).min())
    return r_in, float((3 * m.volume / (4 * np.pi)) ** (1 / 3))


def sphere_exact(p, r, cy):
    """A = 1 - (r/d)^2 cos(theta) for a floor point under a sphere fully above its horizon."""
    c = np.array([0.0, cy, 0.0])
    d = np.linalg.norm(p - c, axis=-1)
    return 1.0 - (r / d) ** 2 * (cy / d)


def wall_exact(d, h):
    return 0.5 * (1 + d / np.sqrt(d * d + h * h))


def slot_exact(x, w, h):
    """Inside the slot ½[(w-x)/√((w-x)²+h²) + x/√(x²+h²)]; outside, the nearer wall hides
    the farther one, so the one-wall formula."""
    inside = 0.5 * ((w - x) / np.sqrt((w - x) ** 2 + h * h) + x / np.sqrt(x * x + h * h))
    outside = wall_exact(np.minimum(np.abs(x), np.abs(x - w)), h)
    return np.where((x > 0) & (x < w), inside, outside)


def ceiling_scene(H=1.0, R=3.0):
    """Floor y = 0 seen from below a ceiling y = H; the ceiling reaches past every point a
    ray of length R from a visible floor point can reach, so it is exactly infinite."""
    s = 4 * (R + 2)
    return scene_from_dict({
        "camera": {"position": [0.0, H / 2, 0.0], "look_at": [0.0, 0.0, 0.0],
                   "up": [0, 0, -1], "fov_y": 90, "near": 0.01, "far": 100},
        "objects": [{"primitive": "plane", "size": [s, s]},
                    {"primitive": "plane", "size": [s, s],
                     "transform": {"translate": [0, H, 0]}}]})


def corner_scene(alpha_deg, length=4000.0):
    """Two half-planes meeting at the z axis with opening alpha: y = 0, x > 0, and the same
    rotated by alpha about z. The camera sits inside the wedge on its bisector."""
    a = math.radians(alpha_deg)
    b = a / 2
    cam = [2.5 * math.cos(b), 2.5 * math.sin(b), 2.0]
    look = [0.5 * math.cos(b), 0.5 * math.sin(b), 0.0]
    half = length / 2
    return scene_from_dict({
        "camera": {"position": cam, "look_at": look, "fov_y": 60, "near": 0.01,
                   "far": 1e5},
        "objects": [
            {"primitive": "plane", "size": [length, length],
             "transform": {"translate": [half, 0, 0]}},
            {"primitive": "plane", "size": [length, length],
             "transform": {"rotate": [0, 0, alpha_deg],
                           "translate": [half * math.cos(a), half * math.sin(a), 0]}}]})


# --------------------------------------------------------------------------------------
# the closed-form cases, fast (1024 spp) and slow (4096 spp)
def case_sphere(device, stage, samples, size, slow=False):
    r, cy, sub = 1.0, 1.5, 5
    scene = sphere_scene(r, cy, sub)
    out = render(scene, device, stage, size=size, samples=samples)
    p, n, mask = world(scene, out)
    sel = on_floor(p, n, mask)
    r_in, r_vol = sphere_radii(r, sub)
    # the mesh lies between its inscribed sphere and the circumscribed one, so its A lies
    # between theirs: that bracket bounds the polygonal error of the volume-equivalent sphere
    bracket = sphere_exact(p[sel], r_in, cy) - sphere_exact(p[sel], r, cy)
    assert bracket.max() < 0.002, "tessellation too coarse for the closed form"
    exact = sphere_exact(p[sel], r_vol, cy)
    assert exact.min() < 0.75           # the test covers strongly occluded points too
    return check(out["ao"][sel], exact, samples, f"sphere {stage}",
                 model_error=float(bracket.mean()), slow=slow)


def case_wall(device, stage, samples, size, slow=False):
    h = 1.0
    scene = wall_scene(h)
    out = render(scene, device, stage, size=size, samples=samples)
    p, n, mask = world(scene, out)
    sel = on_floor(p, n, mask) & (np.abs(p[..., 0]) > 1e-3)
    # a wall of length L misses at most the solid angle beyond |z| = L/2: ~ (h / (L/2))^2
    return check(out["ao"][sel], wall_exact(np.abs(p[sel][:, 0]), h), samples,
                 f"wall {stage}", model_error=4e-6, slow=slow)


def case_slot(device, stage, samples, size, slow=False):
    w, h = 1.0, 0.7
    scene = slot_scene(w, h)
    out = render(scene, device, stage, size=size, samples=samples)
    p, n, mask = world(scene, out)
    x = p[..., 0]
    sel = on_floor(p, n, mask) & (np.abs(x) > 1e-3) & (np.abs(x - w) > 1e-3)
    inside = sel & (x > 0) & (x < w)
    assert inside.sum() > 0.3 * sel.sum()
    return check(out["ao"][sel], slot_exact(x[sel], w, h), samples, f"slot {stage}",
                 model_error=4e-6, slow=slow)


def polygon_form_factor(p, n, verts):
    """Lambert's formula: the cosine-weighted fraction (1/π)∫ n·ω dω of the hemisphere of
    points p (P, 3) with normals n (P, 3) covered by the planar polygon `verts` (V, 3),
    exact for a polygon entirely above each point's horizon."""
    r = verts[None, :, :] - p[:, None, :]                      # (P, V, 3)
    r /= np.linalg.norm(r, axis=-1, keepdims=True)
    r1 = np.roll(r, -1, axis=1)
    c = np.cross(r, r1)
    gamma = np.arccos(np.clip((r * r1).sum(-1), -1, 1))
    c /= np.maximum(np.linalg.norm(c, axis=-1, keepdims=True), 1e-300)
    return np.abs((gamma * (c * n[:, None, :]).sum(-1)).sum(1)) / (2 * np.pi)


def corner_faces(alpha_deg, length=4000.0):
    """The corners (float64, world) of the two faces of `corner_scene`."""
    a = math.radians(alpha_deg)
    h = length / 2
    u1, u2 = np.array([1.0, 0, 0]), np.array([math.cos(a), math.sin(a), 0])
    z = np.array([0, 0, 1.0])
    quad = lambda u: np.array([0 * u - h * z, length * u - h * z, length * u + h * z,
                               0 * u + h * z])
    return quad(u1), quad(u2)


def case_corner(device, stage, samples, size, alpha, slow=False):
    L = 4000.0
    scene = corner_scene(alpha, L)
    out = render(scene, device, stage, size=size, samples=samples)
    p, n, mask = world(scene, out)
    p, n = p[mask], n[mask]
    s = np.hypot(p[:, 0], p[:, 1])              # distance from the edge
    sel = (s > 0.01) & (s < 20)
    p, n, s = p[sel], n[sel], s[sel]
    infinite = 0.5 * (1 - math.cos(math.radians(alpha)))
    # The faces are L x L squares from the edge (z in ±L/2), so a point at distance s from
    # the edge misses O(s/L) of the infinite occluder; Lambert's polygon formula gives the
    # exact A of the finite face (each point is occluded by the other face only).
    face1, face2 = corner_faces(alpha, L)
    on1 = np.abs(p[:, 1]) < 1e-6 * np.maximum(s, 1)
    exact = np.where(on1, 1 - polygon_form_factor(p, n, face2),
                     1 - polygon_form_factor(p, n, face1))
    assert np.all(np.abs(exact - infinite) < 1e-3)
    print(f"corner {alpha}: the finite faces raise A by {np.mean(exact - infinite):.6f}")
    return check(out["ao"][mask][sel], exact, samples, f"corner {alpha} deg {stage}",
                 model_error=1e-6, slow=slow)


def case_ceiling(device, stage, samples, size, R, weighting, slow=False):
    H = 1.0
    scene = ceiling_scene(H, R)
    out = render(scene, device, stage, size=size, samples=samples, max_distance=R,
                 weighting=weighting)
    p, n, mask = world(scene, out)
    sel = on_floor(p, n, mask)
    # cosine: P(cos θ < H/R) = (H/R)^2; uniform: cos θ is uniform, so H/R
    a = (H / R) ** 2 if weighting == "cosine" else H / R
    return check(out["ao"][sel], np.full(sel.sum(), a), samples,
                 f"ceiling R={R} {weighting} {stage}", slow=slow)


@pytest.mark.parametrize("stage", STAGES)
def test_sphere_over_floor(device, stage):
    case_sphere(device, stage, 1024, (FAST, FAST))


@pytest.mark.parametrize("stage", STAGES)
def test_wall(device, stage):
    case_wall(device, stage, 1024, (FAST, FAST))


@pytest.mark.parametrize("stage", STAGES)
def test_slot(device, stage):
    case_slot(device, stage, 1024, (FAST, FAST))


@pytest.mark.parametrize("alpha", [60, 90, 120])
@pytest.mark.parametrize("stage", STAGES)
def test_corner(device, stage, alpha):
    case_corner(device, stage, 512, (FAST, FAST), alpha)


@pytest.mark.parametrize("weighting", ["cosine", "uniform"])
@pytest.mark.parametrize("R", [1.5, 3.0])
@pytest.mark.parametrize("stage", STAGES)
def test_ceiling_max_distance(device, stage, R, weighting):
    case_ceiling(device, stage, 512, (FAST, FAST), R, weighting)


SLOW_SIZE = (96, 96)


@pytest.mark.slow
@pytest.mark.parametrize("stage", STAGES)
@pytest.mark.parametrize("case", ["sphere", "wall", "slot", "corner60", "corner90",
                                  "corner120", "ceiling_cosine", "ceiling_uniform"])
def test_closed_forms_4096(device, stage, case):
    """The closed-form targets at 4096 spp: <= 1% of pixels outside 4 se, |mean error| <= 0.002."""
    n = 4096
    if case == "sphere":
        case_sphere(device, stage, n, SLOW_SIZE, slow=True)
    elif case == "wall":
        case_wall(device, stage, n, SLOW_SIZE, slow=True)
    elif case == "slot":
        case_slot(device, stage, n, SLOW_SIZE, slow=True)
    elif case.startswith("corner"):
        case_corner(device, stage, n, SLOW_SIZE, int(case[6:]), slow=True)
    else:
        case_ceiling(device, stage, n, SLOW_SIZE, 2.0, case.split("_")[1], slow=True)


# --------------------------------------------------------------------------------------
# max_distance, exactness, invariants
@pytest.mark.parametrize("stage", STAGES)
def test_max_distance_finite_vs_inf(device, stage):
    """Beyond max_distance of the wall nothing can occlude: exactly 1 there; with inf the
    same pixels are occluded as the closed form says; nearer pixels are not affected more
    by a finite range than by inf (V can only turn 0 → 1)."""
    h = 1.0
    scene = wall_scene(h)
    R = 1.2
    fin = render(scene, device, stage, samples=256, max_distance=R)
    inf = render(scene, device, stage, samples=256, max_distance="inf")
    p, n, mask = world(scene, fin)
    sel = on_floor(p, n, mask)
    d = np.abs(p[..., 0])
    far = sel & (d > R * 1.001)
    assert far.sum() > 100
    assert np.all(fin["ao"][far] == 1.0) and np.all(fin["stderr"][far] == 0.0)
    assert np.all(inf["ao"][far] < 1.0)
    assert np.all(fin["ao"][sel] >= inf["ao"][sel])
    near = sel & (d < R * 0.5) & (d > 1e-3)
    assert np.all(fin["ao"][near] < 1.0)


@pytest.mark.parametrize("stage", STAGES)
def test_batches_equal_single_pass(device, stage):
    scene = load_scene("demo")
    one = render(scene, device, stage, size=(40, 24), samples=100, batch=100)
    many = render(scene, device, stage, size=(40, 24), samples=100, batch=7)
    auto = render(scene, device, stage, size=(40, 24), samples=100)
    for k in ("ao", "stderr"):
        np.testing.assert_array_equal(one[k], many[k])
        np.testing.assert_array_equal(one[k], auto[k])


@pytest.mark.parametrize("stage", STAGES)
def test_background_outputs_range(device, stage):
    """Background pixels exactly AO 1 and stderr 0; every output finite and in [0, 1]."""
    scene = scene_from_dict({
        "camera": {"position": [0, 1.2, 6], "look_at": [0, 1.2, 0], "fov_y": 50},
        "objects": [{"primitive": "plane", "size": [8, 8]},
                    {"primitive": "sphere", "radius": 1, "transform": {"translate": [0, 1, 0]}}]})
    out = render(scene, device, stage, size=(40, 24), samples=64)
    bg = out["gbuffer.mask"] == 0
    assert bg.sum() > 50 and (~bg).sum() > 50
    assert np.all(out["ao"][bg] == 1.0) and np.all(out["stderr"][bg] == 0.0)
    for name in ("ao", "stderr"):
        v = out[name]
        assert v.dtype == np.float32 and v.shape == (24, 40)
        assert np.isfinite(v).all() and v.min() >= 0 and v.max() <= 1
    fg = out["ao"][~bg]
    assert fg.min() < 0.9 and (out["stderr"][~bg] > 0).any()
    # stderr is the binomial sqrt(a(1-a)/(N-1)) of the pixel's estimate
    a = out["ao"].astype(np.float64)
    np.testing.assert_allclose(out["stderr"], np.sqrt(a * (1 - a) / 63), atol=1e-6)
    demo = render(load_scene("demo"), device, stage, size=(32, 18), samples=32)
    for name in ("ao", "stderr"):
        assert np.isfinite(demo[name]).all()
        assert demo[name].min() >= 0 and demo[name].max() <= 1


@pytest.mark.parametrize("stage", STAGES)
def test_seeds(device, stage):
    scene = load_scene("demo")
    a = render(scene, device, stage, size=(32, 18), samples=32, run_seed=3)
    b = render(scene, device, stage, size=(32, 18), samples=32, run_seed=3)
    c = render(scene, device, stage, size=(32, 18), samples=32, run_seed=4)
    np.testing.assert_array_equal(a["ao"], b["ao"])
    np.testing.assert_array_equal(a["stderr"], b["stderr"])
    occluded = (a["ao"] < 1) & (a["ao"] > 0)
    assert (a["ao"] != c["ao"])[occluded].mean() > 0.3
    # a node's own seed overrides the run's
    d = render(scene, device, stage, size=(32, 18), samples=32, run_seed=3, seed=7)
    e = render(scene, device, stage, size=(32, 18), samples=32, run_seed=9, seed=7)
    np.testing.assert_array_equal(d["ao"], e["ao"])
    assert (d["ao"] != a["ao"])[occluded].mean() > 0.3


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
@pytest.mark.parametrize("view", ["oblique", "grazing", "box"])
@pytest.mark.parametrize("gbuffer", ["gbuffer.embree", "gbuffer.raycast"])
@pytest.mark.parametrize("stage", STAGES)
def test_no_self_occlusion(device, stage, gbuffer, view, scale):
    """An open plane is unoccluded: AO exactly 1 on every pixel, at every scene scale and
    also where the camera grazes it (the far end of the grazing view is seen at ~0.1
    degrees). So is a lone box (convex, flat faces), seen on three faces."""
    s = scale
    cam, look = {"oblique": ([1.0, 3.0, 4.0], [0.0, 0.0, 0.0]),
                 "grazing": ([0.3, 0.02, 9.0], [0.0, 0.0, -9.0]),
                 "box": ([1.6, 1.3, 2.4], [0.0, 0.0, 0.0])}[view]
    if view == "box":
        objects = [{"primitive": "box", "extents": [2 * s, 1.5 * s, 1.2 * s],
                    "transform": {"rotate": [10, 35, 5], "translate": [0.1 * s, 0, 0]}}]
    else:
        objects = [{"primitive": "plane", "size": [20 * s, 20 * s]}]
    scene = scene_from_dict({
        "camera": {"position": [c * s for c in cam], "look_at": [c * s for c in look],
                   "fov_y": 60, "near": 0.01 * s, "far": 100 * s},
        "objects": objects})
    out = render(scene, device, stage, size=(40, 24), samples=128, gbuffer=gbuffer)
    fg = out["gbuffer.mask"] > 0
    assert fg.sum() > 100
    bad = out["ao"][fg] != 1.0
    assert not bad.any(), (f"{bad.sum()} of {fg.sum()} pixels self-occluded; min AO "
                           f"{out['ao'][fg].min()}")


# --------------------------------------------------------------------------------------
# sampling.h against its numpy twin
SAMPLING_KERNEL = r"""
#include "common.h"
#include "sampling.h"
__kernel void points(__global const uint* restrict index, uint n_index, uint seed,
                     __global uint* restrict pixel_seed, __global float* restrict u,
                     __global float* restrict cosine, __global float* restrict uniform,
                     __global float* restrict frame)
{
    const uint p = get_global_id(0);                /* pixel */
    const uint ps = hash_combine(hash_u32(seed), p);
    pixel_seed[p] = ps;
    for (uint k = 0; k < n_index; ++k) {
        const uint o = p * n_index + k;
        const float2 x = sobol_owen_2d(index[k], ps);
        vstore2(x, o, u);
        vstore3(hemisphere_cosine(x), o, cosine);
        vstore3(hemisphere_uniform(x), o, uniform);
    }
    float3 n = normalize((float3)(u[2 * p * n_index] - 0.5f, u[2 * p * n_index + 1] - 0.5f,
                                  (p & 1u) ? 0.3f : -0.9f));
    float3 t, b;
    onb_frisvad(n, &t, &b);
    vstore3(n, 3 * p, frame); vstore3(t, 3 * p + 1, frame); vstore3(b, 3 * p + 2, frame);
}
"""


def test_sampling_matches_numpy_twin(device):
    """kernels/sampling.h's points equal clao/reference/sampling.py's bit for bit (the hash,
    the per-pixel seeds, the scrambled Sobol points as float32 bit patterns); the hemisphere
    mappings and the tangent frame agree to float32 rounding."""
    import pyopencl as cl

    from clao.reference import sampling as ref
    from clao.resources import kernels_dir

    prog = cl.Program(device.context, SAMPLING_KERNEL).build(options=[f"-I{kernels_dir()}"])
    idx = np.concatenate([np.arange(300), [1023, 1024, 4095, 4096, 65535, 65536, 1 << 20,
                                           (1 << 31) - 1, 1 << 31, 0xFFFFFFFF]]).astype(np.uint32)
    pixels, seed = 257, 0xC0FFEE
    mf = cl.mem_flags
    ctx, q = device.context, device.queue
    ib = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=idx)
    outs = {"pixel_seed": np.empty(pixels, np.uint32),
            "u": np.empty((pixels, len(idx), 2), np.float32),
            "cosine": np.empty((pixels, len(idx), 3), np.float32),
            "uniform": np.empty((pixels, len(idx), 3), np.float32),
            "frame": np.empty((pixels, 3, 3), np.float32)}
    bufs = {k: cl.Buffer(ctx, mf.WRITE_ONLY, v.nbytes) for k, v in outs.items()}
    prog.points(q, (pixels,), None, ib, np.uint32(len(idx)), np.uint32(seed),
                *bufs.values())
    for k, v in outs.items():
        cl.enqueue_copy(q, v, bufs[k])
    q.finish()

    seeds = ref.pixel_seeds(pixels, seed)
    np.testing.assert_array_equal(outs["pixel_seed"], seeds)
    u = ref.sobol_owen_2d(idx[None, :], seeds[:, None])
    assert u.dtype == np.float64 and u.shape == (pixels, len(idx), 2)
    # the twin returns the float32 values exactly (24-bit fractions), widened to float64
    np.testing.assert_array_equal(u.astype(np.float32).view(np.uint32),
                                  outs["u"].view(np.uint32))
    assert np.all(u.astype(np.float32) == u)
    assert u.min() >= 0 and u.max() < 1
    np.testing.assert_allclose(outs["cosine"], ref.hemisphere_cosine(u), atol=2e-6)
    np.testing.assert_allclose(outs["uniform"], ref.hemisphere_uniform(u), atol=2e-6)
    n = outs["frame"][:, 0].astype(np.float64)
    t, b = ref.onb_frisvad(n)
    np.testing.assert_allclose(outs["frame"][:, 1], t, atol=1e-5)
    np.testing.assert_allclose(outs["frame"][:, 2], b, atol=1e-5)
    # the first 2^k points of every pixel are stratified: one per 2^-k cell of each axis
    first = u[:, :256]
    for axis in (0, 1):
        cells = np.sort(np.floor(first[..., axis] * 256).astype(int), axis=1)
        np.testing.assert_array_equal(cells, np.broadcast_to(np.arange(256), cells.shape))


# --------------------------------------------------------------------------------------
# ao.rtao against ao.rtao_embree on real meshes
@pytest.mark.parametrize("name,size", [("cornell", (48, 48)), ("bunny", (48, 48)),
                                       ("sponza", (64, 36))])
def test_opencl_vs_embree_real_meshes(device, shared_scenes, name, size):
    """Same points, same origins: the two references differ only where float32 triangle
    tests disagree about a ray grazing an edge; pooled, within Monte Carlo error."""
    scene = real_scene(shared_scenes, name)
    n = 256
    a = render(scene, device, "ao.rtao", size=size, samples=n)
    b = render(scene, device, "ao.rtao_embree", size=size, samples=n)
    fg = a["gbuffer.mask"] > 0
    assert fg.mean() > 0.5
    x, y = a["ao"][fg].astype(np.float64), b["ao"][fg].astype(np.float64)
    m = (x + y) / 2
    se = np.sqrt(2 * m * (1 - m) / n)                     # of a difference of two estimates
    diff = x - y
    frac = float((np.abs(diff) > 4 * se).mean())
    pooled = float(np.sqrt((se ** 2).sum()) / len(se))
    print(f"{name}: {fg.sum()} px, identical {np.mean(diff == 0):.3f}, outside 4 se {frac:.4f},"
          f" mean diff {diff.mean():+.6f} (pooled se {pooled:.6f}), max |diff| "
          f"{np.abs(diff).max():.4f}; mean AO {x.mean():.3f}")
    assert x.min() < 0.5                                  # real occlusion in view
    assert frac <= 0.01
    assert abs(diff.mean()) <= 4 * pooled
    assert np.mean(np.abs(diff) <= 2.0 / n) >= 0.99       # almost all within two ray flips
    assert np.all(a["ao"][~fg] == 1) and np.all(b["ao"][~fg] == 1)


# --------------------------------------------------------------------------------------
# rays below the facet (docs/conventions.md: reflected above the hit triangle's plane), BVH layouts
@pytest.mark.parametrize("stage", [s for s in STAGES if s.startswith("ao.rtao:")])
def test_coarse_smooth_sphere_alone_is_unoccluded(device, stage):
    """A subdivision-1 icosphere (80 faces, shading normals up to ~20 degrees off their
    facets) alone in space: every direction is reflected above the hit facet's plane, and a
    convex mesh lies below each of its facets' planes, so AO is exactly 1 everywhere. Without
    the reflection about (1 - cos δ)/2 of the rays would re-enter the sphere."""
    scene = scene_from_dict({
        "camera": {"position": [2.2, 1.5, 2.5], "look_at": [0, 0, 0], "fov_y": 50,
                   "near": 0.01, "far": 100},
        "objects": [{"primitive": "sphere", "radius": 1.0, "subdivisions": 1,
                     "normals": "smooth"}]})
    for weighting in ("cosine", "uniform"):
        out = render(scene, device, stage, size=(40, 40), samples=256, weighting=weighting)
        fg = out["gbuffer.mask"] > 0
        assert fg.sum() > 300
        p, n, _ = world(scene, out)
        # the test bites: shading normals are well off the facets (the sphere's radial
        # direction at p vs the nearest facet normal, which differ by up to ~20 degrees)
        m = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
        cos_dev = (n[fg] @ m.face_normals.T).max(1)
        assert np.median(cos_dev) < math.cos(math.radians(5))
        bad = out["ao"][fg] != 1.0
        assert not bad.any(), f"{weighting}: {bad.sum()} of {fg.sum()} pixels below 1 " \
                              f"(min {out['ao'][fg].min()})"


def test_reflect_below_geometric_twin():
    """The float64 twin: directions below the plane are mirrored into it (unit length kept,
    the in-plane part kept), the others untouched."""
    from clao.reference.sampling import reflect_below_geometric

    rng = np.random.default_rng(5)
    w = rng.normal(size=(2000, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    g = rng.normal(size=(2000, 3))
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    r = reflect_below_geometric(w, g)
    d = (w * g).sum(1)
    below = d < 0
    assert 0.3 < below.mean() < 0.7
    np.testing.assert_array_equal(r[~below], w[~below])
    np.testing.assert_allclose((r * g).sum(1)[below], -d[below], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 1.0, atol=1e-12)
    t_w = w - d[:, None] * g
    t_r = r - (r * g).sum(1)[:, None] * g
    np.testing.assert_allclose(t_r, t_w, atol=1e-12)


def test_layouts_agree_and_choice_is_reported(device):
    """Both BVH layouts trace the same rays to the same answers (float32 triangle tests
    written alike: identical but for rare grazing rays), and report.json records the
    layout each node used and why (its schedule); `auto` follows the device's native float
    vector width. `bvh` is a schedule knob given as a node parameter, its old spelling."""
    from clao.core.schedule import choose_schedule
    from clao.stages.rtao import RTAO, RTAOParams

    scene = load_scene("demo")
    outs, notes = {}, {}
    for layout in ("binary", "wide", "auto"):
        res = clao.render(scene, ao_graph("ao.rtao", "gbuffer.raycast", samples=64,
                                          bvh=layout),
                          device=device, size=(48, 27), outputs=["ao"], seed=0)
        outs[layout] = res.outputs["ao"]
        notes[layout] = {s["node"]: s.get("schedule") for s in res.report["stages"]}
    assert np.mean(outs["binary"] == outs["wide"]) >= 0.99
    assert np.abs(outs["binary"] - outs["wide"]).mean() < 1e-3
    picked = choose_schedule(RTAO, RTAOParams(), device).bvh
    np.testing.assert_array_equal(outs["auto"], outs[picked])
    for layout in ("binary", "wide"):
        assert notes[layout]["rtao"]["bvh"] == layout
        assert "forced" in notes[layout]["rtao"]["why"]["bvh"]
    for layout in ("binary", "wide", "auto"):     # gbuffer.raycast left on auto
        assert notes[layout]["gbuffer"]["bvh"] == picked
        assert "vector width" in notes[layout]["gbuffer"]["why"]["bvh"]
    assert notes["auto"]["rtao"]["bvh"] == picked
    assert "vector width" in notes["auto"]["rtao"]["why"]["bvh"]


def test_auto_layout_reads_properties_not_names():
    from types import SimpleNamespace

    from clao.core.schedule import choose_schedule
    from clao.stages.rtao import RTAO, RTAOParams

    class Dev:
        def __init__(self, width, name):
            self.native_vector_width_float = width
            self.name = name

    def bvh(width, name):
        return choose_schedule(RTAO, RTAOParams(), SimpleNamespace(cl_device=Dev(width, name))).bvh
    assert bvh(1, "pthread-Intel CPU") == "binary"     # name ignored
    assert bvh(8, "NVIDIA H100") == "wide"
    assert bvh(4, "x") == "wide"
    assert bvh(2, "x") == "binary"


def test_work_group_fits_kernel_limit(device):
    """Tracing kernels launch with 16x8 work-groups, or fewer rows / columns where the
    compiled kernel reports a smaller CL_KERNEL_WORK_GROUP_SIZE (GPUs with big stacks)."""
    import pyopencl as cl

    from clao.accel.upload import _local_shape, fit_local_shape

    assert fit_local_shape((16, 8), 1024) == (16, 8)
    assert fit_local_shape((16, 8), 128) == (16, 8)
    assert fit_local_shape((16, 8), 100) == (16, 4)
    assert fit_local_shape((16, 8), 32) == (16, 2)
    assert fit_local_shape((16, 8), 8) == (8, 1)
    assert fit_local_shape((16, 8), 1) == (1, 1)
    for layout in (0, 1):
        k = device.kernel("rtao.cl", "rtao_accumulate", {"BVH_WIDE": layout, "COSINE": 1,
                                                          "ORIGIN_OFFSET": 2.0 ** -20})
        limit = k.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE,
                                      device.cl_device)
        wx, wy = _local_shape(device, k, (16, 8))
        assert wx * wy <= limit
