"""Writes scenes/thin_grass.obj: the grass of the packaged `thin` scene, blades as single thin
triangles (a base 8-12 mm wide, 0.25-0.45 m tall, leaning and turned at random), in tufts
on a strip in front of the fence. One triangle a blade is the hardest case for a depth buffer:
no thickness at all, a few pixels wide at 320x180, so screen-space methods must guess what
lies behind it (`thickness`, the horizon heuristics). Seeded, so the file is reproducible:

    python bench/make_thin_grass.py            # seed 17, 24 tufts of 7 blades
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "scenes" / "thin_grass.obj"


def blades(seed: int = 17, tufts: int = 24, per_tuft: int = 7) -> np.ndarray:
    """(N, 3, 3) float64 triangles, world units (+Y up, ground at y = 0)."""
    rng = np.random.default_rng(seed)
    tris = []
    for _ in range(tufts):
        cx, cz = rng.uniform(-2.2, 2.2), rng.uniform(0.05, 0.9)
        for _ in range(per_tuft):
            x, z = cx + rng.normal(0, 0.05), cz + rng.normal(0, 0.05)
            half = rng.uniform(0.004, 0.006)
            height = rng.uniform(0.25, 0.45)
            turn = rng.uniform(0, math.pi)          # the blade's plane, about +Y
            lean = rng.uniform(-0.35, 0.35)         # the tip's offset along the normal
            t = np.array([math.cos(turn), 0.0, math.sin(turn)])
            n = np.array([-t[2], 0.0, t[0]])
            base = np.array([x, 0.0, z])
            tip = base + np.array([0.0, height, 0.0]) + n * lean * height
            tris.append([base - t * half, base + t * half, tip])
    return np.asarray(tris, np.float64)


def write_obj(tris: np.ndarray, path: Path, seed: int) -> None:
    lines = [f"# clao thin scene: grass blades as single triangles "
             f"(bench/make_thin_grass.py, seed {seed})"]
    for tri in tris:
        for v in tri:
            lines.append(f"v {v[0]:.5f} {v[1]:.5f} {v[2]:.5f}")
    for i in range(len(tris)):
        lines.append(f"f {3 * i + 1} {3 * i + 2} {3 * i + 3}")
    path.write_text("\n".join(lines) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=17)
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args(argv)
    write_obj(blades(a.seed), Path(a.out), a.seed)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
