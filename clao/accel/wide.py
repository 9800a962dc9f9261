"""4-wide BVH collapsed from the binary one (`clao.accel.bvh`), for kernels/bvh4.h.

Collapse (greedy SAH, as Embree's and Wald et al.'s wide builders): a wide node starts
with the two children of a binary inner node; while it has fewer than 4 children, the
inner child with the largest surface area (the one a random ray most likely enters, so
opening it saves the most traversal steps under the SAH) is replaced by its two children.
Binary leaves stay leaves.  Done level by level with numpy, so the Python overhead is per
level of the wide tree, not per node.

The traversal pushes a node's hit children on a fixed private stack of
``STACK_SIZE`` entries.  The builder computes the worst-case stack use of the tree
(``stack_need``, see `_stack_need`); if the area rule exceeds the stack, the tree is
collapsed again opening the child with the tallest subtree instead (wide depth about half
the binary depth); if even that exceeds it, `build_wide_bvh` raises ValueError (the caller
keeps the binary layout).

Device layout (float32, C-contiguous; see kernels/bvh4.h):

``nodes`` float32 (K*8, 4): wide node i is rows 8i .. 8i+7, structure of arrays over its
    4 child slots: min_x, max_x, min_y, max_y, min_z, max_z (one float4 each), then
    row 8i+6 = int32 bits of the child references, row 8i+7 = 0 (padding to 128 bytes).
    A reference r >= 0 is an inner wide node; r < 0 a leaf: ~r = 8 * first_block +
    (blocks - 1).  Unused slots: min = +inf, max = -inf (no ray hits them), r = 0.
    Node 0 is the root.
``tris`` float32 (B*12, 4): block b is rows 12b .. 12b+11, 4 triangles as structure of
    arrays: v0.x, v0.y, v0.z, e1.x, e1.y, e1.z, e2.x, e2.y, e2.z (e = v - v0), then row
    12b+9 = int32 bits of the original triangle ids (-1 for padding lanes: zero
    triangles, never hit), rows 12b+10, 12b+11 = 0 (padding to 192 bytes, 3 cache lines).
    A leaf's triangles are its binary leaf's, in that order; slot s = 4b + lane.
``tri_index`` int32 (B*4,): original triangle id of each slot, -1 for padding.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .bvh import BVH

__all__ = ["WideBVH", "build_wide_bvh", "STACK_SIZE", "WIDTH"]

WIDTH = 4
#: Entries of the traversal stack of kernels/bvh4.h (BVH4_STACK_SIZE).
STACK_SIZE = 64
NODE_ROWS = 8
BLOCK_ROWS = 12
MAX_LEAF_BLOCKS = 8          # encoded in 3 bits of a leaf reference


@dataclass
class WideBVH:
    """Flattened 4-wide BVH (layout in the module docstring)."""

    nodes: np.ndarray
    tris: np.ndarray
    tri_index: np.ndarray
    depth: int
    stack_need: int
    rule: str
    stats: dict = field(default_factory=dict)

    @property
    def num_nodes(self) -> int:
        return self.nodes.shape[0] // NODE_ROWS

    @property
    def num_blocks(self) -> int:
        return self.tris.shape[0] // BLOCK_ROWS

    @property
    def child_refs(self) -> np.ndarray:
        """int32 (K, 4): child references of every node."""
        return self.nodes.view(np.int32).reshape(-1, NODE_ROWS, 4)[:, 6]

    @property
    def child_boxes(self) -> np.ndarray:
        """float32 (K, 4, 2, 3): per child slot (min, max) xyz."""
        b = self.nodes.reshape(-1, NODE_ROWS, 4)[:, :6]           # (K, 6, 4)
        b = b.reshape(-1, 3, 2, 4).transpose(0, 3, 2, 1)           # (K, slot, min/max, axis)
        return b

    @property
    def nbytes(self) -> int:
        return self.nodes.nbytes + self.tris.nbytes + self.tri_index.nbytes

    def device_arrays(self):
        """(nodes, tris): the kernel's buffers."""
        return self.nodes, self.tris

    def block_triangles(self) -> np.ndarray:
        """float32 (B*4, 3, 3): each slot's triangle as (v0, v0 + e1, v0 + e2)."""
        t = self.tris.reshape(-1, BLOCK_ROWS, 4)[:, :9]             # (B, 9, lane)
        t = t.transpose(0, 2, 1).reshape(-1, 3, 3)                  # (slot, v0/e1/e2, xyz)
        return np.stack([t[:, 0], t[:, 0] + t[:, 1], t[:, 0] + t[:, 2]], 1)


def _binary_levels(bvh: BVH):
    """Node ids of each level of the binary tree, root first."""
    first = bvh.child_or_first.astype(np.int64)
    inner = bvh.counts == 0
    levels, frontier = [], np.array([0], np.int64)
    while len(frontier):
        levels.append(frontier)
        f = frontier[inner[frontier]]
        frontier = np.concatenate([first[f], first[f] + 1]) if len(f) else f[:0]
    return levels


def _heights(bvh: BVH, levels) -> np.ndarray:
    first = bvh.child_or_first.astype(np.int64)
    inner = bvh.counts == 0
    h = np.ones(bvh.num_nodes, np.int64)
    for lv in reversed(levels):
        f = lv[inner[lv]]
        h[f] = 1 + np.maximum(h[first[f]], h[first[f] + 1])
    return h


def _collapse(bvh: BVH, key: np.ndarray):
    """Wide levels: list of (binary ids of the level's wide nodes, slots (k,4) of binary
    child ids, -1 empty), opening the inner child with the largest `key`."""
    first = bvh.child_or_first.astype(np.int64)
    inner = bvh.counts == 0
    out = []
    if not inner[0]:                                   # the root is a leaf: one slot
        slots = np.full((1, WIDTH), -1, np.int64)
        slots[0, 0] = 0
        return [(np.array([-1]), slots)]
    frontier = np.array([0], np.int64)
    while len(frontier):
        k = len(frontier)
        slots = np.full((k, WIDTH), -1, np.int64)
        slots[:, 0] = first[frontier]
        slots[:, 1] = first[frontier] + 1
        fill = np.full(k, 2, np.int64)
        rows = np.arange(k)
        for _ in range(WIDTH - 2):
            cand = (slots >= 0) & inner[np.maximum(slots, 0)]
            score = np.where(cand, key[np.maximum(slots, 0)], -np.inf)
            j = np.argmax(score, axis=1)
            ok = np.isfinite(score[rows, j])
            if not np.any(ok):
                break
            r, jj = rows[ok], j[ok]
            b = slots[r, jj]
            slots[r, jj] = first[b]
            slots[r, fill[ok]] = first[b] + 1
            fill[ok] += 1
        out.append((frontier, slots))
        s = slots.reshape(-1)
        frontier = s[(s >= 0) & inner[np.maximum(s, 0)]]
    return out


def _stack_need(levels_children) -> int:
    """Worst-case stack entries of bvh4.h's traversal: at a node with k children it pushes
    all k and pops the nearest, so peak(node) = max(k, k - 1 + max over inner children of
    peak(child)), peak(leaf) = 0; the root's peak is the bound."""
    peak_next = None
    for kids_inner, n_children in reversed(levels_children):
        below = np.zeros(len(n_children), np.int64)
        if peak_next is not None and kids_inner.size:
            vals = np.where(kids_inner >= 0, peak_next[np.maximum(kids_inner, 0)], 0)
            below = vals.max(axis=1)
        peak_next = np.maximum(n_children, n_children - 1 + below)
    return int(peak_next[0]) if peak_next is not None else 0


def _flatten(bvh: BVH, wide_levels, rule: str) -> WideBVH:
    first = bvh.child_or_first.astype(np.int64)
    count = bvh.counts.astype(np.int64)
    inner = count == 0
    lo_all = bvh.nodes_min[:, :3]
    hi_all = bvh.nodes_max[:, :3]
    total = sum(len(f) for f, _ in wide_levels)
    nodes = np.zeros((total, NODE_ROWS, 4), np.float32)
    refs = nodes.view(np.int32)
    # leaves: blocks in the order the leaves appear
    leaf_slots = np.concatenate([s.reshape(-1) for _, s in wide_levels])
    leaf_slots = leaf_slots[(leaf_slots >= 0) & ~inner[np.maximum(leaf_slots, 0)]]
    n_blocks_leaf = (count[leaf_slots] + WIDTH - 1) // WIDTH
    if n_blocks_leaf.size and n_blocks_leaf.max() > MAX_LEAF_BLOCKS:
        raise ValueError(f"leaves of more than {MAX_LEAF_BLOCKS * WIDTH} triangles")
    block_start = np.cumsum(n_blocks_leaf) - n_blocks_leaf
    leaf_block = np.full(bvh.num_nodes, -1, np.int64)
    leaf_block[leaf_slots] = block_start
    n_blocks = int(n_blocks_leaf.sum())

    base = 0
    levels_children = []
    for li, (_, slots) in enumerate(wide_levels):
        k = len(slots)
        ids = slice(base, base + k)
        valid = slots >= 0
        s = np.maximum(slots, 0)
        lo = np.where(valid[..., None], lo_all[s], np.float32(np.inf))      # (k, 4, 3)
        hi = np.where(valid[..., None], hi_all[s], np.float32(-np.inf))
        for a in range(3):
            nodes[ids, 2 * a] = lo[..., a]
            nodes[ids, 2 * a + 1] = hi[..., a]
        is_inner = valid & inner[s]
        # inner children are numbered in the next level in slot order
        nxt = base + k + np.cumsum(is_inner.reshape(-1)).reshape(k, WIDTH) - 1
        leaf = valid & ~inner[s]
        leaf_ref = ~(8 * leaf_block[s] + (count[s] + WIDTH - 1) // WIDTH - 1)
        r = np.where(is_inner, nxt, np.where(leaf, leaf_ref, 0))
        refs[ids, 6] = r.astype(np.int32)
        levels_children.append((np.where(is_inner, nxt - (base + k), -1),
                                valid.sum(axis=1)))
        base += k

    # triangles: block b holds its leaf's triangles in lanes 0.., padding after
    tris = np.zeros((max(n_blocks, 1), BLOCK_ROWS, 4), np.float32)
    tri_index = np.full(max(n_blocks, 1) * WIDTH, -1, np.int32)
    if n_blocks:
        c = count[leaf_slots]
        src = np.repeat(first[leaf_slots], c) + (np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c))
        dst = np.repeat(block_start * WIDTH, c) + (np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c))
        blk, lane = dst // WIDTH, dst % WIDTH
        for row, arr in enumerate((bvh.tri_v0, bvh.tri_e1, bvh.tri_e2)):
            for a in range(3):
                tris[blk, 3 * row + a, lane] = arr[src, a]
        tri_index[dst] = bvh.tri_index[src]
    tris.view(np.int32)[:, 9, :] = tri_index.reshape(-1, WIDTH)
    need = _stack_need(levels_children)
    return WideBVH(nodes.reshape(-1, 4), tris.reshape(-1, 4), tri_index,
                   depth=len(wide_levels), stack_need=need, rule=rule,
                   stats={"leaves": int(len(leaf_slots)), "blocks": n_blocks,
                          "lane_fill": float(count[leaf_slots].sum() / max(n_blocks * WIDTH, 1))})


def build_wide_bvh(bvh: BVH, stack_size: int = STACK_SIZE) -> WideBVH:
    """Collapse the binary `bvh` into a 4-wide one (see the module docstring)."""
    ext = np.maximum(bvh.nodes_max[:, :3].astype(np.float64) - bvh.nodes_min[:, :3], 0.0)
    area = ext[:, 0] * ext[:, 1] + ext[:, 1] * ext[:, 2] + ext[:, 2] * ext[:, 0]
    wide = _flatten(bvh, _collapse(bvh, np.nan_to_num(area)), "sah")
    if wide.stack_need > stack_size:
        levels = _binary_levels(bvh)
        wide = _flatten(bvh, _collapse(bvh, _heights(bvh, levels).astype(np.float64)),
                        "height")
    if wide.stack_need > stack_size:
        raise ValueError(f"the 4-wide BVH needs a traversal stack of {wide.stack_need} "
                         f"entries, more than {stack_size}")
    return wide
