"""BVH builders (clao.accel.build_bvh, build_wide_bvh) and OpenCL traversal (kernels/bvh.h,
kernels/bvh4.h through kernels/trace.h).

Builders: structural invariants on random soups, degenerate inputs and real meshes, for the
binary tree and for the 4-wide tree collapsed from it.
Traversal: a test-only kernel that includes trace.h casts rays, once per layout
(`tracer` is parametrised over both, so every traversal test covers the binary and the
wide BVH whatever this CPU would pick); results are compared with a float64 brute-force
Moller-Trumbore in numpy (exact bounds, see `_check_against_brute`) and with embreex on
real meshes (statistical agreement, tolerances stated there).
"""
from __future__ import annotations

import numpy as np
import pytest

from clao.accel import LAYOUTS, MAX_DEPTH, SWEEP_MAX, build_bvh, build_wide_bvh
from clao.accel.wide import STACK_SIZE, WIDTH
from clao.resources import kernels_dir

try:
    from hypothesis import given, settings
    from hypothesis import strategies as st
except ImportError:  # pragma: no cover
    given = None

LOCAL = 64          # fixed work-group size (PoCL compiles per size)


# ---------------------------------------------------------------------------------------
# builder invariants

def check_invariants(bvh, tris, leaf_size=None):
    """Assert the structural invariants of `bvh` built over `tris` (N,3,3)."""
    tris = np.asarray(tris, np.float64)
    N = len(tris)
    leaf_size = bvh.leaf_size if leaf_size is None else leaf_size
    M = bvh.num_nodes
    for a, shape in ((bvh.nodes_min, (M, 4)), (bvh.nodes_max, (M, 4)), (bvh.tri_v0, (N, 4)),
                     (bvh.tri_e1, (N, 4)), (bvh.tri_e2, (N, 4))):
        assert a.dtype == np.float32 and a.shape == shape and a.flags.c_contiguous
    assert bvh.tri_index.dtype == np.int32 and bvh.tri_index.shape == (N,)
    first = bvh.child_or_first.astype(np.int64)
    count = bvh.counts.astype(np.int64)
    leaf = count > 0
    inner = ~leaf
    assert M == 2 * leaf.sum() - 1                       # binary tree
    assert np.all(count <= leaf_size) and np.all(count >= 0)

    # every non-root node has exactly one parent; children come after their parent
    left = first[inner]
    assert np.all(left > np.nonzero(inner)[0]) and np.all(left + 1 < M)
    parents = np.zeros(M, np.int64)
    np.add.at(parents, left, 1)
    np.add.at(parents, left + 1, 1)
    assert parents[0] == 0 and np.all(parents[1:] == 1)

    # every triangle in exactly one leaf; tri_index is a permutation
    cover = np.zeros(N, np.int64)
    starts, counts = first[leaf], count[leaf]
    assert np.all(starts >= 0) and np.all(starts + counts <= N)
    idx = np.repeat(starts, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    np.add.at(cover, idx, 1)
    assert np.all(cover == 1)
    assert np.array_equal(np.sort(bvh.tri_index), np.arange(N))
    assert np.array_equal(bvh.tri_v0.view(np.int32)[:, 3], bvh.tri_index)

    # reordered geometry matches the input
    src = tris[bvh.tri_index]
    np.testing.assert_array_equal(bvh.tri_v0[:, :3], src[:, 0].astype(np.float32))
    np.testing.assert_allclose(bvh.tri_e1[:, :3], src[:, 1] - src[:, 0], rtol=1e-6, atol=1e-6 * (1 + np.abs(src).max()))
    np.testing.assert_allclose(bvh.tri_e2[:, :3], src[:, 2] - src[:, 0], rtol=1e-6, atol=1e-6 * (1 + np.abs(src).max()))

    lo = bvh.nodes_min[:, :3].astype(np.float64)
    hi = bvh.nodes_max[:, :3].astype(np.float64)
    # child bounds inside parent bounds
    ip = np.nonzero(inner)[0]
    for c in (left, left + 1):
        assert np.all(lo[c] >= lo[ip]) and np.all(hi[c] <= hi[ip])
    # leaf bounds contain their triangles (the float32 ones the kernel sees, exactly)
    leaf_of = np.repeat(np.nonzero(leaf)[0], counts)   # leaf node of each leaf-order slot
    tri_of = idx
    v0 = bvh.tri_v0[tri_of, :3].astype(np.float64)
    verts = np.stack([v0, v0 + bvh.tri_e1[tri_of, :3], v0 + bvh.tri_e2[tri_of, :3]], 1)
    assert np.all(verts.min(1) >= lo[leaf_of]) and np.all(verts.max(1) <= hi[leaf_of])

    # depth: levels of the tree, recomputed top-down
    level = np.zeros(M, np.int64)
    for n in np.nonzero(inner)[0]:      # children have larger ids, so one pass suffices
        level[first[n]] = level[first[n] + 1] = level[n] + 1
    assert bvh.depth == level.max() + 1
    assert bvh.depth <= bvh.max_depth <= MAX_DEPTH


def random_soup(n, seed=0, scale=1.0, size=0.05):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-scale, scale, (n, 1, 3))
    return c + rng.normal(0, size * scale, (n, 3, 3))


@pytest.mark.parametrize("n", [1, 2, 3, 5, 17, 100, 1000, 5000])
@pytest.mark.parametrize("leaf_size", [1, 4])
def test_random_soup_invariants(n, leaf_size):
    tris = random_soup(n, seed=n)
    bvh = build_bvh(tris, leaf_size=leaf_size)
    check_invariants(bvh, tris)
    assert bvh.depth <= 2 * np.ceil(np.log2(max(2, n))) + 4     # random soups stay shallow


@pytest.mark.parametrize("bins", [2, 3, 8, 32])
def test_bins_and_leaf_sizes(bins):
    tris = random_soup(700, seed=bins)
    for leaf_size in (2, 8, SWEEP_MAX + 3):
        check_invariants(build_bvh(tris, leaf_size=leaf_size, bins=bins), tris)


def test_float32_input_and_exact_containment():
    tris = (random_soup(400, seed=3, scale=1000.0) + 5e4).astype(np.float32)   # far from origin
    bvh = build_bvh(tris)
    check_invariants(bvh, tris)
    np.testing.assert_array_equal(bvh.tri_e1[:, :3], tris[bvh.tri_index, 1] - tris[bvh.tri_index, 0])


def test_single_and_two_triangles():
    one = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float)
    b = build_bvh(one)
    check_invariants(b, one)
    assert b.num_nodes == 1 and b.depth == 1 and b.counts[0] == 1
    two = np.concatenate([one, one + 3.0])
    b = build_bvh(two, leaf_size=1)
    check_invariants(b, two)
    assert b.num_nodes == 3 and b.depth == 2


def test_empty_input():
    b = build_bvh(np.zeros((0, 3, 3)))
    assert b.num_nodes == 1 and b.num_triangles == 1 and b.tri_index[0] == -1
    assert b.counts[0] == 1 and np.all(b.tri_e1 == 0) and np.all(b.tri_e2 == 0)


@pytest.mark.parametrize("n", [5, 33, 1000, 4097])
def test_identical_triangles(n):
    tris = np.repeat(np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float), n, axis=0)
    bvh = build_bvh(tris)
    check_invariants(bvh, tris)
    assert bvh.depth <= 1 + int(np.ceil(np.log2(np.ceil(n / 4)))) + 1   # median fallback is balanced


def test_zero_area_and_duplicates():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, (300, 1, 3)).repeat(3, axis=1)                   # points
    a, b = rng.uniform(-1, 1, (2, 300, 3))
    lines = np.stack([a, b, 0.5 * (a + b)], 1)                                # collinear
    flat = random_soup(300, seed=2)
    flat[:, :, 1] = 0.25                                                       # all in a plane
    tris = np.concatenate([pts, lines, flat, flat[:50], pts[:20]])
    check_invariants(build_bvh(tris), tris)
    same_centroid = np.zeros((200, 3, 3))
    same_centroid[:, 0] = rng.normal(size=(200, 3))
    same_centroid[:, 1] = -same_centroid[:, 0]                                # bbox centre 0
    check_invariants(build_bvh(same_centroid), same_centroid)


def test_depth_limit_enforced():
    # Geometrically spaced triangles make SAH peel one triangle per level.
    i = np.arange(60, dtype=float)
    x = 1.6 ** i
    tris = np.zeros((60, 3, 3))
    tris[:, :, 0] = x[:, None] + np.array([0, 0.1, 0])
    tris[:, 1, 1] = 0.1
    free = build_bvh(tris, leaf_size=1)
    check_invariants(free, tris)
    for limit in (7, 9, 12):
        b = build_bvh(tris, leaf_size=1, max_depth=limit)
        check_invariants(b, tris)
        assert b.depth <= limit
    with pytest.raises(ValueError):
        build_bvh(tris, leaf_size=1, max_depth=6)      # 60 leaves need 7 levels


def test_default_depth_limit_on_deep_input():
    n = 3000
    x = 1.02 ** np.arange(n)
    tris = np.zeros((n, 3, 3))
    tris[:, :, 0] = x[:, None] + np.array([0.0, 1e-3, 0.0]) * x[:, None]
    tris[:, 1, 2] = 1e-3 * x
    bvh = build_bvh(tris, leaf_size=1)
    check_invariants(bvh, tris)
    assert bvh.depth <= MAX_DEPTH


def test_nan_input_terminates():
    tris = random_soup(500, seed=4)
    tris[::7, 1, 0] = np.nan
    tris[3] = np.nan
    with np.errstate(invalid="ignore"):
        bvh = build_bvh(tris)
    cnt = bvh.counts
    assert np.array_equal(np.sort(bvh.tri_index), np.arange(500))
    assert cnt[cnt > 0].sum() == 500 and bvh.depth <= MAX_DEPTH


def test_bad_arguments():
    with pytest.raises(ValueError):
        build_bvh(np.zeros((4, 3)))
    with pytest.raises(ValueError):
        build_bvh(np.zeros((4, 4, 3)))
    with pytest.raises(ValueError):
        build_bvh(random_soup(4), leaf_size=0)
    with pytest.raises(ValueError):
        build_bvh(random_soup(4), bins=1)


if given is not None:
    @settings(max_examples=40, deadline=None)
    @given(st.integers(1, 300), st.integers(1, 9), st.integers(2, 20), st.integers(0, 2 ** 31),
           st.floats(1e-3, 1e3))
    def test_invariants_property(n, leaf_size, bins, seed, scale):
        rng = np.random.default_rng(seed)
        kind = seed % 3
        tris = random_soup(n, seed=seed, scale=scale)
        if kind == 1:      # heavy duplication
            tris = tris[rng.integers(0, max(1, n // 5), n)]
        elif kind == 2:    # quantised to a coarse grid: many equal centroids and flat boxes
            tris = np.round(tris / scale * 2) * scale / 2
        check_invariants(build_bvh(tris, leaf_size=leaf_size, bins=bins), tris)


def _mesh(shared_scenes, name):
    """A mesh of the real test scenes (conftest's `shared_scenes`: $CLAO_SHARED_SCENES,
    else ../shared/scenes; the test skips when they are absent)."""
    import trimesh
    return trimesh.load(str(shared_scenes / name), force="mesh")


def test_real_mesh_invariants(shared_scenes):
    m = _mesh(shared_scenes, "teapot.obj")
    tris = m.triangles
    bvh = build_bvh(tris)
    check_invariants(bvh, tris)
    m = _mesh(shared_scenes, "cornell_box.obj")
    check_invariants(build_bvh(m.triangles, leaf_size=1), m.triangles)


def test_sponza_invariants(shared_scenes):
    tris = _mesh(shared_scenes, "sponza_dabrovic.obj").triangles
    bvh = build_bvh(tris)
    check_invariants(bvh, tris)
    assert bvh.depth <= 40 and bvh.sah_cost() < 200


# ---------------------------------------------------------------------------------------
# 4-wide BVH invariants

def _wide_stack_need_recursive(refs, valid, node=0):
    """Worst-case stack use of bvh4.h's traversal, counted plainly by recursion: a node
    pushes its k children, pops one and recurses, so peak = max(k, k - 1 + deepest)."""
    k = int(np.sum(valid[node]))
    inner = [int(r) for r, v in zip(refs[node], valid[node]) if v and r >= 0]
    below = max((_wide_stack_need_recursive(refs, valid, c) for c in inner), default=0)
    return max(k, k - 1 + below)


def check_wide_invariants(wide, bvh, tris):
    """Assert the structural invariants of `wide`, collapsed from `bvh` over `tris`."""
    tris = np.asarray(tris, np.float64)
    N = len(tris)
    K, B = wide.num_nodes, wide.num_blocks
    assert wide.nodes.dtype == np.float32 and wide.nodes.shape == (8 * K, 4)
    assert wide.tris.dtype == np.float32 and wide.tris.shape == (12 * B, 4)
    assert wide.nodes.flags.c_contiguous and wide.tris.flags.c_contiguous
    refs = wide.child_refs.astype(np.int64)
    boxes = wide.child_boxes.astype(np.float64)           # (K, slot, min/max, xyz)
    valid = ~np.isinf(boxes[:, :, 0, 0])
    # unused slots: the empty box (+inf, -inf) and reference 0; used ones are finite
    assert np.all(boxes[~valid][:, 0] == np.inf) and np.all(boxes[~valid][:, 1] == -np.inf)
    assert np.all(refs[~valid] == 0)
    assert np.all(np.isfinite(boxes[valid])) and np.all(boxes[valid][:, 0] <= boxes[valid][:, 1])
    # slots are filled from the left; every node but a lone-leaf root has >= 2 children
    assert np.all(valid[:, :-1] >= valid[:, 1:])
    nchild = valid.sum(1)
    assert np.all(nchild >= 2) or (K == 1 and nchild[0] == 1)
    # greedy collapse: a node with fewer than 4 children has only leaf children
    inner = valid & (refs >= 0)
    assert not np.any(inner[nchild < WIDTH])
    # every inner node but the root referenced exactly once, from an earlier node
    parents = np.zeros(K, np.int64)
    np.add.at(parents, refs[inner], 1)
    assert parents[0] == 0 and np.all(parents[1:] == 1)
    assert np.all(refs[inner] > np.nonzero(inner)[0])
    # a child's box contains all of its own children's boxes
    for node, slot in zip(*np.nonzero(inner)):
        c = refs[node, slot]
        cb = boxes[c][valid[c]]
        assert np.all(cb[:, 0] >= boxes[node, slot, 0]) and np.all(cb[:, 1] <= boxes[node, slot, 1])
    # leaves: blocks in range, every triangle in exactly one lane, and inside its leaf box
    leaf = valid & (refs < 0)
    enc = ~refs[leaf]
    first, nb = enc >> 3, (enc & 7) + 1
    assert np.all(first >= 0) and np.all(first + nb <= B)
    cover = np.zeros(B, np.int64)
    for f, n in zip(first, nb):
        cover[f:f + n] += 1
    assert np.all(cover == 1)
    ids = wide.tri_index
    assert ids.shape == (4 * B,) and ids.dtype == np.int32
    assert np.array_equal(wide.tris.view(np.int32).reshape(B, 12, 4)[:, 9].reshape(-1), ids)
    real = ids >= 0
    if bvh.tri_index[0] >= 0:
        assert np.array_equal(np.sort(ids[real]), np.arange(N))
    slot_tris = wide.block_triangles().astype(np.float64)
    assert np.all(slot_tris[~real] == 0)                       # padding: zero triangles
    src = np.argsort(bvh.tri_index) if bvh.tri_index[0] >= 0 else None
    if src is not None:    # the geometry equals the binary tree's float32 v0, e1, e2
        rows = src[ids[real]]
        v = np.stack([bvh.tri_v0[rows, :3], bvh.tri_e1[rows, :3], bvh.tri_e2[rows, :3]], 1)
        got = wide.tris.reshape(B, 12, 4)[:, :9].transpose(0, 2, 1).reshape(-1, 3, 3)[real]
        np.testing.assert_array_equal(got, v)
    lo, hi = boxes[..., 0, :], boxes[..., 1, :]
    for (node, slot), f, n in zip(zip(*np.nonzero(leaf)), first, nb):
        t = slot_tris[4 * f:4 * (f + n)][real[4 * f:4 * (f + n)]]
        assert np.all(t.min(1) >= lo[node, slot]) and np.all(t.max(1) <= hi[node, slot])
    # the stack bound the builder computed is the plain recursive count, within the stack
    assert wide.stack_need == _wide_stack_need_recursive(refs, valid)
    assert wide.stack_need <= STACK_SIZE
    assert wide.depth <= bvh.depth


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 17, 100, 1000, 5000])
@pytest.mark.parametrize("leaf_size", [1, 4, 9])
def test_wide_invariants(n, leaf_size):
    tris = random_soup(n, seed=n + 1)
    bvh = build_bvh(tris, leaf_size=leaf_size)
    wide = build_wide_bvh(bvh)
    check_wide_invariants(wide, bvh, tris)
    assert wide.rule == "sah"
    if n >= 100:     # collapsing halves the depth, roughly, and cuts the node count
        assert wide.depth <= (bvh.depth + 1) // 2 + 3
        assert wide.num_nodes <= bvh.num_nodes / 3 + 1


def test_wide_degenerate_inputs():
    empty = build_bvh(np.zeros((0, 3, 3)))
    w = build_wide_bvh(empty)
    assert w.num_nodes == 1 and w.num_blocks == 1 and np.all(w.tri_index == -1)
    tris = np.repeat(np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float), 333, axis=0)
    b = build_bvh(tris)
    check_wide_invariants(build_wide_bvh(b), b, tris)
    with pytest.raises(ValueError):
        build_wide_bvh(build_bvh(random_soup(200), leaf_size=40))   # > 8 blocks a leaf


def test_wide_deep_tree_falls_back_to_height_rule():
    """A tree too deep for the area rule's stack is collapsed by subtree height; one too
    deep for either is refused (the stage then keeps the binary layout)."""
    n = 3000
    x = 1.02 ** np.arange(n)
    tris = np.zeros((n, 3, 3))
    tris[:, :, 0] = x[:, None] + np.array([0.0, 1e-3, 0.0]) * x[:, None]
    tris[:, 1, 2] = 1e-3 * x
    bvh = build_bvh(tris, leaf_size=1)
    w = build_wide_bvh(bvh)                   # the area rule would need 72 entries here
    check_wide_invariants(w, bvh, tris)
    assert w.rule == "height" and w.stack_need <= STACK_SIZE
    assert w.depth <= (bvh.depth + 1) // 2 + 1
    with pytest.raises(ValueError):
        build_wide_bvh(bvh, stack_size=24)


def test_wide_real_meshes(shared_scenes):
    for name in ("teapot.obj", "cornell_box.obj", "sponza_dabrovic.obj"):
        tris = _mesh(shared_scenes, name).triangles
        bvh = build_bvh(tris)
        wide = build_wide_bvh(bvh)
        check_wide_invariants(wide, bvh, tris)
        assert wide.stats["lane_fill"] > 0.5


# ---------------------------------------------------------------------------------------
# OpenCL traversal

TRACE_SRC = r"""
#include "trace.h"
__kernel void trace(BVH_PARAMS,
                    __global const float4* org, __global const float4* dir,
                    __global const float* tmin, __global const float* tmax, const int n,
                    __global float4* hit, __global int* id, __global int* any)
{
    int i = get_global_id(0);
    if (i >= n) return;
    float t, u, v;
    const int s = trace_closest(BVH_ARGS, org[i].xyz, dir[i].xyz, tmin[i], tmax[i],
                                &t, &u, &v);
    id[i] = s >= 0 ? trace_triangle_id(BVH_ARGS, s) : -1;
    hit[i] = (float4)(t, u, v, 0.0f);
    any[i] = trace_any(BVH_ARGS, org[i].xyz, dir[i].xyz, tmin[i], tmax[i]);
}
"""


@pytest.fixture(scope="module", params=LAYOUTS)
def tracer(device, request):
    """trace(bvh, org, dir, tmin, tmax) -> (id in original ids or -1, t, u, v, any) on each
    OpenCL device of the session (conftest's `device`: PoCL on CI), once with the binary
    BVH given and once with the 4-wide BVH collapsed from it."""
    return make_tracer(device.context, device.queue, request.param)


def make_tracer(ctx, queue, layout="binary"):
    import pyopencl as cl
    wide = layout == "wide"
    prog = cl.Program(ctx, TRACE_SRC).build(
        options=[f"-I{kernels_dir()}", f"-DBVH_WIDE={int(wide)}"])
    kern = prog.trace
    mf = cl.mem_flags

    def run(bvh, org, dirs, tmin=0.0, tmax=np.inf, stack_size=STACK_SIZE):
        """`stack_size`: the stack bound the wide collapse must meet (a smaller one forces
        its subtree-height rule)."""
        n = len(org)
        o4 = np.zeros((n, 4), np.float32)
        d4 = np.zeros((n, 4), np.float32)
        o4[:, :3] = org
        d4[:, :3] = dirs
        tmn = np.broadcast_to(np.asarray(tmin, np.float32), (n,)).copy()
        tmx = np.broadcast_to(np.asarray(tmax, np.float32), (n,)).copy()
        arrays = (build_wide_bvh(bvh, stack_size) if wide else bvh).device_arrays()
        ins = [cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a)
               for a in (*arrays, o4, d4, tmn, tmx)]
        hit = np.empty((n, 4), np.float32)
        ids = np.empty(n, np.int32)
        anyh = np.empty(n, np.int32)
        outs = [cl.Buffer(ctx, mf.WRITE_ONLY, a.nbytes) for a in (hit, ids, anyh)]
        gsize = (n + LOCAL - 1) // LOCAL * LOCAL
        kern(queue, (gsize,), (LOCAL,), *ins, np.int32(n), *outs)
        for a, b in zip((hit, ids, anyh), outs):
            cl.enqueue_copy(queue, a, b)
        queue.finish()
        return ids, hit[:, 0], hit[:, 1], hit[:, 2], anyh

    return run


def brute_t(tris, org, dirs, eps):
    """(rays, tris) float64 Moller-Trumbore hit distances (inf = miss), barycentric
    tests widened by eps (eps < 0 shrinks the triangles)."""
    tris = np.asarray(tris, np.float64)
    v0 = tris[None, :, 0]
    e1 = tris[None, :, 1] - tris[None, :, 0]
    e2 = tris[None, :, 2] - tris[None, :, 0]
    d = np.asarray(dirs, np.float64)[:, None]
    o = np.asarray(org, np.float64)[:, None]
    p = np.cross(d, e2)
    det = (e1 * p).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o - v0
        u = (s * p).sum(-1) * inv
        q = np.cross(s, e1)
        v = (d * q).sum(-1) * inv
        t = (e2 * q).sum(-1) * inv
        ok = (det != 0) & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps)
    return np.where(ok, t, np.inf)


def _check_against_brute(tris, org, dirs, tmin, tmax, got_id, got_t, got_any):
    """Exact-bounds comparison with the float64 reference (no statistics).

    must: a triangle shrunk by 1e-4 (barycentric) is hit with t clearly inside
    (tmin, tmax) -> the kernel reports a hit, at t <= the closest such hit (+TOL).
    may: a reported hit must be real: the reported triangle grown by 1e-4 is hit at the
    reported t (+-TOL) inside the window (+-TOL).  TOL = 1e-4 relative (float32
    Moller-Trumbore on grazing rays) + 1e-5 + 1e-6 |org|/|dir| (float32 rounding of the
    origin and of the geometry near it).  any-hit must equal (closest-hit >= 0)."""
    n = len(org)
    tmin = np.broadcast_to(np.asarray(tmin, np.float64), (n,))
    tmax = np.broadcast_to(np.asarray(tmax, np.float64), (n,))
    rel = 1e-4
    ab = 1e-5 + 1e-6 * np.abs(org).max(1) / np.linalg.norm(dirs, axis=1)
    t_in = brute_t(tris, org, dirs, -1e-4)
    t_out = brute_t(tris, org, dirs, 1e-4)
    inside = (t_in > (tmin * (1 + rel) + ab)[:, None]) & (t_in < (tmax * (1 - rel) - ab)[:, None])
    must = np.where(inside, t_in, np.inf).min(1)
    hit = got_id >= 0
    need = np.isfinite(must)
    assert np.all(hit[need]), f"{np.sum(need & ~hit)} rays missed a certain hit"
    assert np.all(got_t[need] <= must[need] * (1 + rel) + ab[need]), "hit is not the closest"
    r = np.nonzero(hit)[0]
    t_rep = t_out[r, got_id[r]]
    assert np.all(np.abs(t_rep - got_t[r]) <= rel * np.abs(t_rep) + ab[r]), "reported hit not real"
    assert np.all(got_t[r] > tmin[r] * (1 - rel) - ab[r])
    assert np.all(got_t[r] < tmax[r] * (1 + rel) + ab[r])
    assert np.array_equal(got_any.astype(bool), hit), "any-hit disagrees with closest-hit"


def test_trace_random_soup_vs_brute(tracer):
    rng = np.random.default_rng(7)
    tris = random_soup(400, seed=11, size=0.3)
    bvh = build_bvh(tris)
    n = 3000
    org = rng.uniform(-2, 2, (n, 3))
    dirs = rng.normal(size=(n, 3))
    dirs[: n // 4] /= np.linalg.norm(dirs[: n // 4], axis=1, keepdims=True)   # unnormalised rest
    tmax = np.where(rng.random(n) < 0.5, np.inf, rng.uniform(0.1, 3, n))
    tmin = np.where(rng.random(n) < 0.7, 0.0, rng.uniform(0, 1, n))
    ids, t, u, v, anyh = tracer(bvh, org, dirs, tmin, tmax)
    assert (ids >= 0).mean() > 0.2       # the test is not vacuous
    _check_against_brute(tris, org, dirs, tmin, tmax, ids, t, anyh)
    # barycentrics reproduce the hit point
    h = ids >= 0
    tri = tris[ids[h]]
    p = tri[:, 0] + u[h, None] * (tri[:, 1] - tri[:, 0]) + v[h, None] * (tri[:, 2] - tri[:, 0])
    np.testing.assert_allclose(p, org[h] + t[h, None] * dirs[h], atol=2e-4)


def test_trace_axis_aligned_rays_and_flat_geometry(tracer):
    # An axis-aligned box made of quads; rays with exactly zero (and -0.0) components.
    import itertools
    quads = []
    for ax in range(3):
        for side in (-1.0, 1.0):
            a, b = [i for i in range(3) if i != ax]
            corners = []
            for s, r in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                c = np.zeros(3)
                c[ax], c[a], c[b] = side, s, r
                corners.append(c)
            quads += [[corners[0], corners[1], corners[2]], [corners[0], corners[2], corners[3]]]
    tris = np.array(quads)
    bvh = build_bvh(tris, leaf_size=1)
    check_invariants(bvh, tris)
    rng = np.random.default_rng(0)
    org, dirs = [], []
    for ax, sgn in itertools.product(range(3), (1.0, -1.0)):
        for _ in range(50):
            o = np.zeros(3)
            o[[i for i in range(3) if i != ax]] = rng.uniform(-0.9, 0.9, 2)
            d = np.zeros(3)
            d[ax] = sgn
            d[[i for i in range(3) if i != ax]] = -0.0 if sgn < 0 else 0.0
            org.append(o)
            dirs.append(d)
    org, dirs = np.array(org), np.array(dirs)
    ids, t, u, v, anyh = tracer(bvh, org, dirs)
    assert np.all(ids >= 0) and np.all(anyh == 1)
    np.testing.assert_allclose(t, 1.0, rtol=1e-6)
    # from outside, along the axes
    o2 = org * 0.5 - dirs * 5.0
    ids, t, u, v, anyh = tracer(bvh, o2, dirs)
    np.testing.assert_allclose(t, 4.0, rtol=1e-6)
    # tmax just short of the face: no hit; tmin beyond the near face: the far face
    ids, t, u, v, anyh = tracer(bvh, o2, dirs, 0.0, 3.99)
    assert np.all(ids < 0) and np.all(anyh == 0)
    ids, t, u, v, anyh = tracer(bvh, o2, dirs, 4.01, np.inf)
    np.testing.assert_allclose(t, 6.0, rtol=1e-6)


def test_trace_degenerate_rays(tracer):
    tris = random_soup(50, seed=5, size=0.3)
    bvh = build_bvh(tris)
    nan = np.nan
    org = np.array([[nan, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [np.inf, 0, 0], [0, 0, 0], [0, 0, 0]])
    dirs = np.array([[1, 0, 0], [nan, 1, 0], [0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1, 0]])
    tmin = np.array([0, 0, 0, nan, 0, 0, 1.0])
    tmax = np.array([np.inf, np.inf, np.inf, np.inf, np.inf, nan, 0.5])     # last: tmin > tmax
    ids, t, u, v, anyh = tracer(bvh, org, dirs, tmin, tmax)
    assert np.all(ids == -1) and np.all(anyh == 0)


def test_trace_small_bvhs(tracer):
    rng = np.random.default_rng(3)
    org = rng.uniform(-1.5, 1.5, (500, 3))
    org[:, 2] = 2.0
    dirs = np.tile([0.0, 0.0, -1.0], (500, 1)) + rng.normal(0, 0.1, (500, 3))
    one = np.array([[[-1, -1, 0], [1, -1, 0], [0, 1.0, 0]]])
    for tris in (one, np.concatenate([one, one * 0.5 + [0, 0, 0.5]]),
                 np.repeat(one, 40, axis=0)):                  # identical triangles
        bvh = build_bvh(tris)
        ids, t, u, v, anyh = tracer(bvh, org, dirs)
        _check_against_brute(tris, org, dirs, 0.0, np.inf, ids, t, anyh)
        assert (ids >= 0).any()
    empty = build_bvh(np.zeros((0, 3, 3)))
    ids, t, u, v, anyh = tracer(empty, org, dirs)
    assert np.all(ids == -1) and np.all(anyh == 0) and np.all(np.isinf(t))


def test_trace_deep_tree(tracer):
    # a depth-limited tree built from the pathological geometric sequence still traces right
    n = 3000
    x = 1.02 ** np.arange(n)
    tris = np.zeros((n, 3, 3))
    tris[:, 0, 0] = x
    tris[:, 1, 0] = x
    tris[:, 1, 1] = 1.0
    tris[:, 2, 0] = x
    tris[:, 2, 2] = 1.0                 # unit triangles in the planes x = 1.02^i
    bvh = build_bvh(tris, leaf_size=1)
    assert bvh.depth > 20
    rng = np.random.default_rng(1)
    org = np.c_[rng.uniform(0, 400, 2000), rng.uniform(0, 0.5, (2000, 2))]
    dirs = np.tile([1.0, 0.0, 0.0], (2000, 1))
    dirs[1000:] *= -1
    ids, t, u, v, anyh = tracer(bvh, org, dirs)
    _check_against_brute(tris, org, dirs, 0.0, np.inf, ids, t, anyh)
    # the wide tree's area rule needs 62 of the 64 stack entries here (the bound is tight
    # and holds); with a 40-entry bound the collapse falls back to the subtree-height rule,
    # whose tree must trace the same
    assert build_wide_bvh(bvh).stack_need == 62
    assert build_wide_bvh(bvh, 40).rule == "height"
    ids, t, u, v, anyh = tracer(bvh, org, dirs, stack_size=40)
    _check_against_brute(tris, org, dirs, 0.0, np.inf, ids, t, anyh)


def pair_t(tris, org, dirs, ids, eps=1e-4):
    """float64 hit distance of ray i with triangle ids[i] (grown by eps; inf = miss)."""
    tris = np.asarray(tris, np.float64)[ids]
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    p = np.cross(dirs, e2)
    det = (e1 * p).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = org - v0
        u = (s * p).sum(-1) / det
        q = np.cross(s, e1)
        v = (dirs * q).sum(-1) / det
        t = (e2 * q).sum(-1) / det
        ok = (det != 0) & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps)
    return np.where(ok, t, np.inf)


def _embree(tris):
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError:
        pytest.skip("embreex not installed")
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(tris, np.float32))
    return scene


def _camera_rays(lo, hi, n, rng):
    c = 0.5 * (lo + hi)
    r = np.linalg.norm(hi - lo)
    eye = c + r * np.array([0.7, 0.4, 0.9])
    target = c + rng.uniform(-0.5, 0.5, (n, 3)) * (hi - lo)
    d = target - eye
    return np.broadcast_to(eye, (n, 3)).copy(), d / np.linalg.norm(d, axis=1, keepdims=True)


def _ao_rays(tris, n, rng, scale):
    """Cosine-hemisphere rays from random surface points, offset along the normal."""
    i = rng.integers(0, len(tris), n)
    t = tris[i]
    a, b = rng.random((2, n, 1))
    fold = (a + b) > 1
    a, b = np.where(fold, 1 - a, a), np.where(fold, 1 - b, b)
    p = t[:, 0] + a * (t[:, 1] - t[:, 0]) + b * (t[:, 2] - t[:, 0])
    nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    ln = np.linalg.norm(nrm, axis=1, keepdims=True)
    ok = ln[:, 0] > 0
    nrm = nrm[ok] / ln[ok]
    p = p[ok]
    m = len(p)
    r1, r2 = rng.random((2, m))
    phi = 2 * np.pi * r1
    local = np.stack([np.cos(phi) * np.sqrt(r2), np.sin(phi) * np.sqrt(r2), np.sqrt(1 - r2)], 1)
    helper = np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    tx = np.cross(helper, nrm)
    tx /= np.linalg.norm(tx, axis=1, keepdims=True)
    ty = np.cross(nrm, tx)
    d = local[:, :1] * tx + local[:, 1:2] * ty + local[:, 2:] * nrm
    side = np.where(rng.random(m) < 0.5, 1.0, -1.0)[:, None]     # both sides of the surface
    return p + side * nrm * 1e-4 * scale, d * side


@pytest.mark.parametrize("name", ["teapot.obj", "cornell_box.obj", "stanford-bunny.obj"])
def test_trace_vs_embree(tracer, shared_scenes, name):
    """Agreement with Embree on camera and AO rays (both float32, so not bit-exact):
    hit/miss differs on <= 0.2% of rays; where both hit, t agrees to 1e-4 relative on
    >= 99.8%, and the triangle ids agree on >= 99.8% once ties are allowed (both
    triangles hit at the same t to 1e-4: shared edges, coplanar overlapping faces)."""
    m = _mesh(shared_scenes, name)
    tris = np.asarray(m.triangles, np.float64)
    bvh = build_bvh(tris)
    scene = _embree(tris)
    rng = np.random.default_rng(0)
    lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
    scale = float(np.linalg.norm(hi - lo))
    o1, d1 = _camera_rays(lo, hi, 4000, rng)
    o2, d2 = _ao_rays(tris, 6000, rng, scale)
    for org, dirs, tmax in ((o1, d1, np.inf), (o2, d2, np.inf), (o2, d2, 0.05 * scale)):
        ids, t, u, v, anyh = tracer(bvh, org, dirs, 0.0, tmax)
        o32, d32 = np.ascontiguousarray(org, np.float32), np.ascontiguousarray(dirs, np.float32)
        dist = np.full(len(org), np.float32(min(tmax, 1e37)))
        res = scene.run(o32, d32, dists=dist.copy(), query="INTERSECT", output=1)
        e_id = res["primID"]
        e_t = res["tfar"]
        occ = scene.run(o32, d32, dists=dist.copy(), query="OCCLUDED")
        e_any = occ != -1                         # embreex: -1 = not occluded
        eh, gh = e_id >= 0, ids >= 0
        assert eh.mean() > 0.05
        assert np.mean(eh != gh) <= 2e-3
        assert np.mean(e_any != (anyh == 1)) <= 2e-3
        both = eh & gh
        rel = np.abs(t[both] - e_t[both]) / np.maximum(np.abs(e_t[both]), 1e-3 * scale)
        assert np.mean(rel <= 1e-4) >= 0.998
        same = ids[both] == e_id[both]
        b = np.nonzero(both)[0][~same]
        ta = pair_t(tris, org[b], dirs[b], ids[b])
        tb = pair_t(tris, org[b], dirs[b], e_id[b])
        tie = np.abs(ta - tb) <= 1e-4 * np.abs(tb) + 1e-6 * scale
        assert (same.sum() + tie.sum()) / both.sum() >= 0.998
