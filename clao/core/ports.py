"""Ports: what a stage takes and gives, by kind, and the MIP chain's layout."""
from __future__ import annotations

from dataclasses import dataclass

FAMILIES = ("gbuffer", "ao", "filter", "shade")


PORT_KINDS = ("scalar", "vec3", "mip", "vec2")


def mip_shapes(height: int, width: int, levels: int | None = None) -> list[tuple[int, int]]:
    """(rows, columns) of each level of a MIP chain over an H x W image.

    Level k is max(1, H >> k) x max(1, W >> k), OpenGL's sizes; `levels` None gives every
    level down to 1 x 1, which is also the most a chain can have (longer requests stop
    there).
    """
    height, width = int(height), int(width)
    full = max(height, width).bit_length()          # floor(log2(max)) + 1 levels to 1x1
    count = full if levels is None else max(1, min(int(levels), full))
    return [(max(1, height >> k), max(1, width >> k)) for k in range(count)]


@dataclass(frozen=True)
class Port:
    """A stage's input or output. Kinds: "scalar" (H x W float32), "vec3" (H x W x 3),
    "vec2" (H x W x 2, motion vectors) and
    "mip", a scalar MIP chain: level 0 is H x W, level k as `mip_shapes`, held on the
    device as one buffer with the levels packed one after another (level 0 first, each
    row-major). On the host a MIP value is a list of (rows, columns) float32 arrays."""
    kind: str = "scalar"
    optional: bool = False
    doc: str = ""
    encoding: str = ""            # PNG: "unit" (grey, [0,1]), "color" (sRGB), "normal", "range"

    def __post_init__(self):
        if self.kind not in PORT_KINDS:
            raise ValueError(f"unknown port kind {self.kind!r}; one of {PORT_KINDS}")

    @property
    def png_encoding(self) -> str:
        return self.encoding or ("color" if self.kind == "vec3" else "unit")

    @property
    def channels(self) -> int:
        return {"vec3": 3, "vec2": 2}.get(self.kind, 1)

    def nbytes(self, width: int, height: int) -> int:
        """Device bytes of one value of this port for a W x H run. A MIP chain counts every
        level down to 1 x 1 (at most 4/3 of level 0), the most any chain of it can hold."""
        if self.kind == "mip":
            return 4 * sum(h * w for h, w in mip_shapes(height, width))
        return 4 * int(width) * int(height) * self.channels
