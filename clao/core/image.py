"""`Image`: the value that flows between stages, on the host, the device, or both."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .ports import mip_shapes

if TYPE_CHECKING:
    from .context import RunContext


class Image:
    """An H x W (x 3) float32 image, or a MIP chain, on the host, the device, or both.

    A MIP chain (`levels` >= 1; a "mip" port's value) has `shape` = level 0's (H, W) and
    holds its levels packed in one buffer (`level_offsets`); `host` is then that packed
    1-D array, and `value()` / `level_arrays()` give the levels as a list.
    """

    def __init__(self, shape, host: np.ndarray | None = None, buf=None, levels: int = 0):
        self.shape = tuple(int(s) for s in shape)
        self.host = host
        self.buf = buf
        self.levels = int(levels)

    @property
    def is_mip(self) -> bool:
        return self.levels > 0

    @property
    def level_shapes(self) -> list[tuple[int, int]]:
        return mip_shapes(self.shape[0], self.shape[1], self.levels) if self.is_mip else []

    @property
    def level_offsets(self) -> list[int]:
        """Element offset of each level in the packed buffer (level 0 at 0)."""
        sizes = [h * w for h, w in self.level_shapes]
        return [int(x) for x in np.concatenate([[0], np.cumsum(sizes)[:-1]])] if sizes else []

    @property
    def storage_shape(self) -> tuple[int, ...]:
        """Shape of the buffer's contents: the image's, or (total elements,) for a chain."""
        if self.is_mip:
            return (sum(h * w for h, w in self.level_shapes),)
        return self.shape

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.storage_shape)) * 4

    @classmethod
    def from_host(cls, array: np.ndarray) -> "Image":
        a = np.ascontiguousarray(array, dtype=np.float32)
        return cls(a.shape, host=a)

    @classmethod
    def from_levels(cls, levels) -> "Image":
        """A MIP chain from its levels (level 0 first), each (rows, columns); the sizes must
        follow `mip_shapes` of level 0."""
        from ..errors import InputShapeError
        arrays = [np.asarray(a, dtype=np.float32) for a in levels]
        if not arrays:
            raise InputShapeError("a MIP chain needs at least one level",
                                  fix="give level 0 first, then each halved level")
        want = mip_shapes(*arrays[0].shape[:2], len(arrays))
        got = [a.shape for a in arrays]
        if len(want) != len(got) or any(tuple(g) != w for g, w in zip(got, want)):
            raise InputShapeError(f"MIP levels {got} do not halve as {want}",
                                  fix="make each level max(1, H >> k) x max(1, W >> k)")
        packed = np.concatenate([a.ravel() for a in arrays])
        return cls(arrays[0].shape, host=packed, levels=len(arrays))

    @classmethod
    def from_value(cls, value) -> "Image":
        """An array (image) or a list/tuple of arrays (MIP chain)."""
        if isinstance(value, (list, tuple)):
            return cls.from_levels(value)
        return cls.from_host(value)

    def device_buffer(self, ctx: RunContext):
        if self.buf is None:
            self.buf, event = ctx.device.upload(self.host)
            ctx.record_transfer(event)
        return self.buf

    def host_array(self, ctx: "RunContext") -> np.ndarray:
        """What the buffer holds: the image, or a chain's packed 1-D levels."""
        if self.host is None:
            self.host, event = ctx.device.download(self.buf, self.storage_shape)
            ctx.record_transfer(event)
        return self.host

    def level_arrays(self, ctx: "RunContext") -> list[np.ndarray]:
        """A MIP chain's levels, level 0 first, as (rows, columns) views of the host copy."""
        packed = self.host_array(ctx)
        return [packed[o:o + h * w].reshape(h, w)
                for o, (h, w) in zip(self.level_offsets, self.level_shapes)]

    def value(self, ctx: "RunContext"):
        """The host value a graph output holds: an array, or a list of levels for a chain."""
        return self.level_arrays(ctx) if self.is_mip else self.host_array(ctx)

    def release(self) -> None:
        if self.buf is not None:
            self.buf.release()
            self.buf = None
