"""Binned-SAH bounding volume hierarchy, built with vectorised numpy.

The builder works breadth first: all nodes of one tree level are split
together, so the Python overhead is per level, not per node.  The triangles
of the level's inner nodes are kept grouped by node (contiguous segments).
Per level:

* nodes with more than ``SWEEP_MAX`` triangles are split with a binned SAH
  (``bins`` bins on each of the 3 axes; per-bin counts and bounds through
  ``np.bincount`` / ``np.minimum.at`` over (bin, segment) ids, prefix/suffix
  scans over the bins);
* smaller nodes are split with an exact SAH sweep over their sorted
  centroids, done on dense (width x nodes) matrices;
* the children's bounds come out of those scans, the partition is a stable
  per-segment counting scatter (cumsum), and leaves are written out;
* a node falls back to an object-median split when SAH finds no split (all
  centroids equal, non-finite data) or when an SAH split could push the tree
  deeper than ``max_depth``: a split is accepted only if its larger child
  can still be finished by median splits within the limit.  So the build
  always terminates and ``depth <= max_depth`` (64 by default, the traversal
  stack of bvh.h).

Every node with more than ``leaf_size`` triangles is split, so leaves hold
1..leaf_size triangles.

Device layout (see also kernels/bvh.h), all arrays C-contiguous:

``nodes_min`` float32 (M,4)
    .xyz = node bounds minimum;
    .w   = int32 bits (``as_int``): inner node: index of the left child (the
    right child is left + 1); leaf: index of its first triangle (leaf order).
``nodes_max`` float32 (M,4)
    .xyz = node bounds maximum;
    .w   = int32 bits: number of triangles of a leaf (>= 1); 0 for an inner
    node.
``tri_v0``, ``tri_e1``, ``tri_e2`` float32 (N,4)
    triangles in leaf order: v0, e1 = v1 - v0, e2 = v2 - v0 (.w = 0, except
    ``tri_v0.w`` = int32 bits of the original triangle id).
``tri_index`` int32 (N,)
    original triangle id of each leaf-order triangle.

Node 0 is the root; nodes are numbered level by level (breadth first) and
the two children of a node are adjacent.  Triangle bounds are padded by
2^-20 (~1e-6) of each triangle's magnitude, so node bounds enclose the float32
triangles the kernel intersects.  An empty input gives one leaf with
one zero-area triangle (``tri_index`` = -1) that no ray can hit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["BVH", "build_bvh", "MAX_DEPTH", "SWEEP_MAX"]

#: Largest tree depth (levels, root = 1) the builder produces by default;
#: equal to the traversal stack size BVH_STACK_SIZE of kernels/bvh.h.
MAX_DEPTH = 64

#: Nodes with at most this many triangles use an exact SAH sweep instead of
#: bins.
SWEEP_MAX = 32

# Chunk size (matrix cells) of the dense sweep, to bound temporary memory.
_SWEEP_CHUNK = 1 << 18

# Relative padding of triangle bounds (about 8 float32 ulps).
_PAD = 2.0 ** -20


@dataclass
class BVH:
    """Flattened BVH ready for upload (layout in the module docstring).

    Attributes: ``nodes_min``, ``nodes_max`` (M,4) float32; ``tri_v0``,
    ``tri_e1``, ``tri_e2`` (N,4) float32 in leaf order; ``tri_index`` (N,)
    int32 leaf order -> original triangle id; ``depth`` = number of levels of
    the tree (root only = 1), at most ``max_depth``; ``leaf_size`` used.
    """

    nodes_min: np.ndarray
    nodes_max: np.ndarray
    tri_v0: np.ndarray
    tri_e1: np.ndarray
    tri_e2: np.ndarray
    tri_index: np.ndarray
    depth: int
    leaf_size: int
    max_depth: int = MAX_DEPTH
    stats: dict = field(default_factory=dict)

    @property
    def num_nodes(self) -> int:
        return int(self.nodes_min.shape[0])

    @property
    def num_triangles(self) -> int:
        return int(self.tri_v0.shape[0])

    @property
    def child_or_first(self) -> np.ndarray:
        """int32 (M,): left child index (inner) or first triangle (leaf)."""
        return self.nodes_min.view(np.int32)[:, 3]

    @property
    def counts(self) -> np.ndarray:
        """int32 (M,): triangle count of leaves, 0 for inner nodes."""
        return self.nodes_max.view(np.int32)[:, 3]

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.nodes_min, self.nodes_max, self.tri_v0,
                                      self.tri_e1, self.tri_e2, self.tri_index))

    def device_arrays(self):
        """(nodes_min, nodes_max, tri_v0, tri_e1, tri_e2): the kernel's buffers."""
        return self.nodes_min, self.nodes_max, self.tri_v0, self.tri_e1, self.tri_e2

    def sah_cost(self, c_trav: float = 1.0, c_isect: float = 1.0) -> float:
        """SAH cost of the tree relative to the root surface area."""
        ext = (self.nodes_max[:, :3] - self.nodes_min[:, :3]).astype(np.float64)
        ext = np.maximum(ext, 0.0)
        area = ext[:, 0] * ext[:, 1] + ext[:, 1] * ext[:, 2] + ext[:, 2] * ext[:, 0]
        root = area[0] if area[0] > 0 else 1.0
        cnt = self.counts.astype(np.float64)
        inner = cnt == 0
        return float((c_trav * area[inner].sum() + c_isect * (area * cnt)[~inner].sum()) / root)


def _levels_needed(n, leaf_size: int):
    """Levels of median splits below a node of n triangles until leaves."""
    n = np.asarray(n, dtype=np.int64)
    q = (n + leaf_size - 1) // leaf_size
    out = np.zeros(n.shape, dtype=np.int64)
    big = q > 1
    if np.any(big):
        out[big] = np.ceil(np.log2(q[big].astype(np.float64))).astype(np.int64)
    return out


def _neg_area(b):
    """Half surface area of boxes stored as (lo xyz, -hi xyz) along axis 1."""
    d = b[:, 0:3] + b[:, 3:6]           # lo - hi = -(extent)
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    return x * y + y * z + z * x


def _prefix_min(a, out):
    """out[j] = min(a[0..j]) along axis 0 (a loop of slab minima: faster
    than ufunc.accumulate for short axes)."""
    out[0] = a[0]
    for j in range(1, out.shape[0]):
        np.minimum(out[j - 1], a[j], out=out[j])
    return out


def _suffix_min(a, out):
    """out[j] = min(a[j+1..end]) along axis 0; out has len(a) - 1 rows."""
    last = out.shape[0] - 1
    out[last] = a[last + 1]
    for j in range(last - 1, -1, -1):
        np.minimum(out[j + 1], a[j + 1], out=out[j])
    return out


def _child_boxes(D, cnt, a_seg, segs, side):
    """(lo, -hi) boxes of both children of the segments ``segs`` (bool mask),
    from the elements' sides; returns (left (m,6), right (m,6))."""
    sel = np.nonzero(segs[a_seg])[0]
    m = int(np.count_nonzero(segs))
    rank = np.cumsum(segs) - 1                     # segment -> row among segs
    key = 2 * rank[a_seg[sel]] + side[sel]
    box = np.full((6, 2 * m), np.inf, np.float32)
    for c in range(6):
        np.minimum.at(box[c], key, D[sel, c])
    box = box.T.reshape(m, 2, 6)
    return box[:, 0], box[:, 1]


def _median_sides(C, cnt, ext, a_seg, segs, side):
    """Object-median split (at cnt // 2, along the largest centroid extent
    ``ext`` (k,3)) of the segments ``segs`` (bool mask); writes ``side``."""
    with np.errstate(invalid="ignore"):
        ax = np.argmax(np.nan_to_num(ext, nan=0.0), axis=1)
    el = np.nonzero(segs[a_seg])[0]
    sseg = a_seg[el]
    v = C[el, ax[sseg]]
    order = np.lexsort((v, sseg))
    sub_start = np.zeros(len(cnt), dtype=np.int64)
    c_sel = cnt[segs]
    sub_start[segs] = np.cumsum(c_sel) - c_sel
    rank = np.empty(len(el), dtype=np.int64)
    rank[order] = np.arange(len(el)) - sub_start[sseg[order]]
    side[el] = rank >= (cnt[sseg] // 2)


def _split_binned(D, cnt, level, bins, leaf_size, max_depth):
    """Binned SAH for the segments (contiguous runs of ``cnt`` rows) of D
    (n,9: lo, -hi, centroid).  Returns (side (n,) bool, True = right child;
    left boxes (k,6); right boxes (k,6)) with boxes as (lo, -hi)."""
    k = len(cnt)
    n = D.shape[0]
    starts = np.cumsum(cnt) - cnt
    C = D[:, 6:9]
    cmin = np.minimum.reduceat(C, starts, axis=0)
    cmax = np.maximum.reduceat(C, starts, axis=0)
    ext = cmax - cmin
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        scale = np.where(ext > 0, np.float32(bins * (1.0 - 2.0 ** -12)) / ext, np.float32(0))
        scale = scale.astype(np.float32)
    a_seg = np.repeat(np.arange(k), cnt)

    # Bin index per element and axis, and per (coord, bin, axis, segment)
    # bounds as minima of (lo, -hi), through np.minimum.at over segment ids.
    k3 = 3 * k
    b = np.empty((3, n), np.intp)
    bb = np.full((6, bins * k3), np.inf, dtype=np.float32)
    cntb = np.zeros(bins * k3, dtype=np.intp)
    for a in range(3):
        with np.errstate(invalid="ignore", over="ignore"):
            if k == 1:
                f = C[:, a] - cmin[0, a]
                f *= scale[0, a]
            else:
                f = C[:, a] - np.repeat(cmin[:, a], cnt)
                f *= np.repeat(scale[:, a], cnt)
            np.fmax(f, 0, out=f)              # NaN (non-finite input) -> 0
            np.fmin(f, bins - 1, out=f)
        ba = b[a]
        ba[:] = f
        key = ba * k3
        key += a_seg
        if a:
            key += a * k
        cntb += np.bincount(key, minlength=bins * k3)
        for c in range(6):
            np.minimum.at(bb[c], key, D[:, c])
    bb = bb.reshape(6, bins, 3, k).transpose(1, 0, 2, 3)     # (bins, 6, 3, k) view
    cntb = cntb.reshape(bins, 3, k)
    L = _prefix_min(bb[:-1], np.empty((bins - 1, 6, 3, k), np.float32))
    R = _suffix_min(bb, np.empty((bins - 1, 6, 3, k), np.float32))
    nl = np.cumsum(cntb, axis=0)[:-1]                  # (bins-1, axis, k)
    nr = cnt - nl
    with np.errstate(invalid="ignore", over="ignore"):
        cost = nl.astype(np.float32) * _neg_area(L) + nr.astype(np.float32) * _neg_area(R)
        cost *= 1.0 + np.float32(1e-5) * (np.abs(nl - nr) / cnt).astype(np.float32)
    valid = (nl > 0) & (nr > 0)
    valid &= level + 2 + _levels_needed(np.maximum(nl, nr), leaf_size) <= max_depth
    cost = np.where(valid, cost, np.float32(np.inf)).reshape(3 * (bins - 1), k)
    best = np.argmin(cost, axis=0)
    ok = np.isfinite(cost[best, np.arange(k)])
    ax = best % 3
    split = best // 3
    flat = np.repeat(ax * n, cnt)
    flat += np.arange(n)
    side = np.take(b.reshape(-1), flat) > np.repeat(split, cnt)
    rk = np.arange(k)
    lbox = L[split, :, ax, rk]
    rbox = R[split, :, ax, rk]
    if not np.all(ok):
        bad = ~ok
        _median_sides(C, cnt, ext, a_seg, bad, side)
        lbox[bad], rbox[bad] = _child_boxes(D, cnt, a_seg, bad, side)
    return side, lbox, rbox


def _split_sweep(D, cnt, level, leaf_size, max_depth):
    """Exact SAH sweep over sorted centroids for small segments (<= SWEEP_MAX
    rows); same arguments and results as :func:`_split_binned`."""
    n = D.shape[0]
    k = len(cnt)
    starts = np.cumsum(cnt) - cnt
    side = np.zeros(n, dtype=bool)
    lbox = np.empty((k, 6), np.float32)
    rbox = np.empty((k, 6), np.float32)
    width = 1 << int(np.ceil(np.log2(max(2, cnt.min()))))
    while True:
        segs = np.nonzero((cnt > width // 2) & (cnt <= width))[0]
        rows_per_chunk = max(1, _SWEEP_CHUNK // width)
        for c0 in range(0, len(segs), rows_per_chunk):
            sg = segs[c0:c0 + rows_per_chunk]
            _sweep_chunk(D, cnt, starts, sg, width, level, leaf_size, max_depth, side, lbox, rbox)
        if width >= cnt.max():
            break
        width *= 2
    return side, lbox, rbox


def _sweep_chunk(D, cnt, starts, sg, W, level, leaf_size, max_depth, side, lbox, rbox):
    """Exact SAH sweep of segments ``sg`` (cnt <= W) on dense (W, 9, rows) matrices."""
    kg = len(sg)
    c_g = cnt[sg]
    rows = np.repeat(np.arange(kg), c_g)
    cols = np.arange(len(rows)) - np.repeat(np.cumsum(c_g) - c_g, c_g)
    el = np.repeat(starts[sg], c_g) + cols
    m = np.full((W, 9, kg), np.inf, dtype=np.float32)   # padding: empty box, sorts last
    m[cols, :, rows] = D[el]
    order = np.argsort(m[:, 6:9], axis=0, kind="stable")     # (W, axis, kg)
    i = np.arange(1, W)[:, None]
    nl = np.broadcast_to(i, (W - 1, kg))
    nr = c_g - nl
    valid = nr > 0
    valid &= level + 2 + _levels_needed(np.maximum(nl, nr), leaf_size) <= max_depth
    bias = 1.0 + np.float32(1e-5) * (np.abs(nl - nr) / c_g).astype(np.float32)
    nlf = nl.astype(np.float32)
    nrf = nr.astype(np.float32)
    costs = np.empty((W - 1, 3, kg), dtype=np.float32)
    L = np.empty((3, W - 1, 6, kg), np.float32)
    R = np.empty((3, W - 1, 6, kg), np.float32)
    for a in range(3):
        s = np.take_along_axis(m[:, 0:6], order[:, a:a + 1], axis=0)    # (W, 6, kg)
        _prefix_min(s, L[a])
        _suffix_min(s, R[a])
        with np.errstate(invalid="ignore", over="ignore"):
            cst = (nlf * _neg_area(L[a]) + nrf * _neg_area(R[a])) * bias
        costs[:, a] = np.where(valid, cst, np.float32(np.inf))
    costs = costs.reshape(3 * (W - 1), kg)
    best = np.argmin(costs, axis=0)
    rk = np.arange(kg)
    ax = best % 3
    split = best // 3 + 1
    # The median split (split = cnt // 2) always satisfies the depth limit, so
    # a non-finite best cost only comes from non-finite data: split by rank.
    bad = ~np.isfinite(costs[best, rk])
    if np.any(bad):
        ax[bad] = 0
        split[bad] = c_g[bad] // 2
    lbox[sg] = L[ax, split - 1, :, rk]
    rbox[sg] = R[ax, split - 1, :, rk]
    rank = np.empty((W, kg), dtype=np.int64)
    np.put_along_axis(rank, order[:, ax, rk], np.broadcast_to(np.arange(W)[:, None], (W, kg)), axis=0)
    side[el] = rank[cols, rows] >= split[rows]


def _empty_bvh(leaf_size: int, max_depth: int) -> BVH:
    nodes_min = np.zeros((1, 4), np.float32)
    nodes_max = np.zeros((1, 4), np.float32)
    nodes_min.view(np.int32)[0, 3] = 0
    nodes_max.view(np.int32)[0, 3] = 1
    z = np.zeros((1, 4), np.float32)
    v0 = z.copy()
    v0.view(np.int32)[0, 3] = -1
    return BVH(nodes_min, nodes_max, v0, z.copy(), z.copy(), np.full(1, -1, np.int32),
               depth=1, leaf_size=leaf_size, max_depth=max_depth, stats={"levels": 1})


def build_bvh(triangles: np.ndarray, leaf_size: int = 4, bins: int = 16,
              max_depth: int = MAX_DEPTH) -> BVH:
    """Build a BVH over ``triangles`` (N,3,3) (vertex, xyz); returns :class:`BVH`.

    ``leaf_size``: most triangles per leaf (every larger node is split).
    ``bins``: SAH bins per axis for nodes with more than ``SWEEP_MAX``
    triangles.  ``max_depth``: most levels of the tree; must be at least
    1 + ceil(log2(ceil(N / leaf_size))).  Triangles must be finite (the
    builder terminates on NaN input, but the tree is then meaningless).
    """
    tri = np.asarray(triangles)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3):
        raise ValueError(f"triangles must have shape (N,3,3), got {tri.shape}")
    leaf_size = int(leaf_size)
    bins = int(bins)
    max_depth = int(max_depth)
    if leaf_size < 1:
        raise ValueError("leaf_size must be >= 1")
    if bins < 2:
        raise ValueError("bins must be >= 2")
    N = int(tri.shape[0])
    if N == 0:
        return _empty_bvh(leaf_size, max_depth)
    if N >= 2 ** 30:
        raise ValueError("too many triangles for int32 node indices")
    need = 1 + int(_levels_needed(N, leaf_size))
    if max_depth < need:
        raise ValueError(f"max_depth {max_depth} < {need} levels needed for {N} triangles")

    # Geometry exactly as the device sees it (float32 v0, e1, e2); edges are
    # computed in the input precision.  Triangle bounds in float32, padded by
    # 2^-20 of the triangle's magnitude (>= 8 ulps, more than the rounding
    # of v0 + e1 here), so they enclose the exact triangle v0 + u e1 + v e2.
    if tri.dtype != np.float64:
        tri = tri.astype(np.float32, copy=False)
    v0 = tri[:, 0].astype(np.float32)
    e1 = (tri[:, 1] - tri[:, 0]).astype(np.float32, copy=False)
    e2 = (tri[:, 2] - tri[:, 0]).astype(np.float32, copy=False)
    with np.errstate(invalid="ignore", over="ignore"):
        w1 = v0 + e1
        w2 = v0 + e2
        lo = np.minimum(np.minimum(v0, w1, out=w1), w2)
        np.maximum(np.maximum(v0, v0 + e1), w2, out=w2)
        hi = w2
        mag = np.maximum(np.abs(lo), np.abs(hi)).max(axis=1)
        mag += (hi - lo).max(axis=1)
        mag *= np.float32(_PAD)
    D0 = np.empty((N, 9), np.float32)          # per triangle: lo, -hi, centroid
    np.subtract(lo, mag[:, None], out=D0[:, 0:3])
    np.add(hi, mag[:, None], out=D0[:, 3:6])
    np.add(D0[:, 0:3], D0[:, 3:6], out=D0[:, 6:9])
    D0[:, 6:9] *= np.float32(0.5)
    np.negative(D0[:, 3:6], out=D0[:, 3:6])
    del w1, w2, lo, hi, mag

    cap = 2 * N - 1
    node_box = np.empty((cap, 6), np.float32)          # (lo, -hi)
    node_first = np.zeros(cap, np.int64)
    node_count = np.zeros(cap, np.int64)
    perm = np.empty(N, np.int64)
    node_box[0] = D0[:, 0:6].min(axis=0)

    a_tri = np.arange(N, dtype=np.int64)   # triangles of the level's inner nodes, grouped by node
    seg_cnt = np.array([N], np.int64)      # per node of the level: triangle count,
    seg_node = np.array([0], np.int64)     # node id,
    seg_off = np.array([0], np.int64)      # first position in the final triangle order
    next_node = 1
    level = 0
    depth = 1
    n_sweep = n_binned = 0
    while True:
        depth = level + 1
        leaf = seg_cnt <= leaf_size
        if np.any(leaf):
            a_seg = np.repeat(np.arange(len(seg_cnt)), seg_cnt)
            starts = np.cumsum(seg_cnt) - seg_cnt
            node_first[seg_node[leaf]] = seg_off[leaf]
            node_count[seg_node[leaf]] = seg_cnt[leaf]
            el_leaf = leaf[a_seg]
            idx = np.nonzero(el_leaf)[0]
            s = a_seg[idx]
            perm[seg_off[s] + idx - starts[s]] = a_tri[idx]
            inner = ~leaf
            if not np.any(inner):
                break
            a_tri = a_tri[~el_leaf]
            seg_cnt = seg_cnt[inner]
            seg_node = seg_node[inner]
            seg_off = seg_off[inner]
        k = len(seg_cnt)
        n = len(a_tri)
        starts = np.cumsum(seg_cnt) - seg_cnt
        a_seg = np.repeat(np.arange(k), seg_cnt)

        side = np.empty(n, dtype=bool)
        lbox = np.empty((k, 6), np.float32)
        rbox = np.empty((k, 6), np.float32)
        small = seg_cnt <= SWEEP_MAX
        for mask, binned in ((~small, True), (small, False)):
            if not np.any(mask):
                continue
            if np.all(mask):
                sel = slice(None)
                D = D0 if level == 0 else np.take(D0, a_tri, axis=0)
            else:
                sel = np.nonzero(mask[a_seg])[0]
                D = np.take(D0, a_tri[sel], axis=0)
            if binned:
                r = _split_binned(D, seg_cnt[mask], level, bins, leaf_size, max_depth)
                n_binned += int(mask.sum())
            else:
                r = _split_sweep(D, seg_cnt[mask], level, leaf_size, max_depth)
                n_sweep += int(mask.sum())
            side[sel], lbox[mask], rbox[mask] = r
            del D, r

        isl = ~side
        nL = np.add.reduceat(isl.astype(np.int64), starts)
        local = np.arange(n) - starts[a_seg]
        bad = (nL == 0) | (nL == seg_cnt)
        if np.any(bad):   # safety net (non-finite data only): split by position
            sel = bad[a_seg]
            side[sel] = local[sel] >= (seg_cnt[a_seg[sel]] // 2)
            isl = ~side
            nL = np.add.reduceat(isl.astype(np.int64), starts)
            lbox[bad], rbox[bad] = _child_boxes(np.take(D0, a_tri, axis=0), seg_cnt, a_seg, bad, side)

        excl = np.cumsum(isl) - isl
        rank_l = excl - excl[starts][a_seg]
        newpos = starts[a_seg] + np.where(isl, rank_l, nL[a_seg] + local - rank_l)
        new_tri = np.empty_like(a_tri)
        new_tri[newpos] = a_tri
        a_tri = new_tri

        children = next_node + 2 * np.arange(k, dtype=np.int64)
        node_first[seg_node] = children
        node_count[seg_node] = 0
        node_box[children] = lbox
        node_box[children + 1] = rbox
        next_node += 2 * k
        seg_cnt = np.stack([nL, seg_cnt - nL], axis=1).ravel()
        seg_off = np.stack([seg_off, seg_off + nL], axis=1).ravel()
        seg_node = np.stack([children, children + 1], axis=1).ravel()
        level += 1

    M = next_node
    nodes_min = np.empty((M, 4), np.float32)
    nodes_max = np.empty((M, 4), np.float32)
    nodes_min[:, :3] = node_box[:M, 0:3]
    nodes_max[:, :3] = -node_box[:M, 3:6]
    nodes_min.view(np.int32)[:, 3] = node_first[:M]
    nodes_max.view(np.int32)[:, 3] = node_count[:M]

    tri_index = perm.astype(np.int32)
    tv0 = np.zeros((N, 4), np.float32)
    te1 = np.zeros((N, 4), np.float32)
    te2 = np.zeros((N, 4), np.float32)
    tv0[:, :3] = v0[perm]
    te1[:, :3] = e1[perm]
    te2[:, :3] = e2[perm]
    tv0.view(np.int32)[:, 3] = tri_index
    return BVH(nodes_min, nodes_max, tv0, te1, te2, tri_index, depth=int(depth),
               leaf_size=leaf_size, max_depth=max_depth,
               stats={"levels": int(level + 1), "binned_splits": n_binned, "sweep_splits": n_sweep})
