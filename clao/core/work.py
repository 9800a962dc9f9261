"""A stage's work per run and the device's peaks: the hardware bound `clao bench` prints.

Every stage with kernels states, from its parameters, what one run at W x H asks of the
device (`Stage.work(params, width, height) -> Work`, its formula beside its kernel, in the
kernel file's header comment):

    bytes_streamed  per-pixel inputs read and outputs written once each (coherent rows)
    taps            scattered reads: loads at a computed address (a sample's depth, a
                    neighbour of a blur), counted per lane whether or not a cache serves it
    tap_bytes       the bytes those taps read
    flops           floating-point operations counted from the kernel's arithmetic (a
                    multiply-add counts 2; a compare or select 1; a reciprocal, rsqrt or
                    division 1), per tap and per pixel

The counts are device-independent (`per_pixel` gives them per pixel, the columns bench and
sweep rows carry, so a cost measured on one device can be carried to another). The bound
on a device is

    bound = max(bytes_streamed / bandwidth, taps / gather_rate, flops / fma_rate)

with the three peaks measured once per device by `measure_peaks` (a streaming copy, a gather
of scattered reads within a tile, an FMA chain: the microbenchmarks in PEAKS_SOURCE), cached
in `$CLAO_CACHE/device_peaks.json` per driver and CPU as the device probe is
(`clao.runtimes.device_key`). `bound_of` says which term sets the bound; the fraction a
stage reaches is bound / measured time.

What the counts leave out, on purpose: tap_bytes beyond the taps' count (the gather
microbenchmark reads one float per tap, so its rate already prices a tap's bytes for
float taps; wider taps are reported in tap_bytes for a reader, not priced twice), caches
that turn taps into streaming, and (ray tracers) BVH traversal, whose node and triangle
fetches depend on the scene, not on the parameters: their `taps` are the rays' first node
fetch only, stated as such in `note`.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field

PEAKS_VERSION = 3
#: each microbenchmark runs until one launch takes at least this long (profiling events)
MIN_LAUNCH_S = 0.005
#: a microbenchmark's work is scaled up at most this many times (doubling)
MAX_DOUBLINGS = 12
GATHER_TAPS = 32
FMA_ITERS = 16


@dataclass(frozen=True)
class Work:
    """What one run of a stage asks of the device (totals over the image)."""
    bytes_streamed: float
    taps: float
    tap_bytes: float
    flops: float
    pixels: int = 1
    note: str = ""

    def per_pixel(self) -> dict:
        p = max(int(self.pixels), 1)
        return {"bytes_per_pixel": self.bytes_streamed / p, "taps_per_pixel": self.taps / p,
                "tap_bytes_per_pixel": self.tap_bytes / p, "flops_per_pixel": self.flops / p}

    def __add__(self, other: "Work") -> "Work":
        return Work(self.bytes_streamed + other.bytes_streamed, self.taps + other.taps,
                    self.tap_bytes + other.tap_bytes, self.flops + other.flops,
                    max(self.pixels, other.pixels),
                    "; ".join(n for n in (self.note, other.note) if n))


def per_pixel_work(width: int, height: int, *, streamed: float, taps: float = 0.0,
                   tap_bytes: float = 4.0, flops_per_tap: float = 0.0,
                   flops_per_pixel: float = 0.0, note: str = "") -> Work:
    """A kernel that does the same per pixel everywhere: `streamed` bytes, `taps` scattered
    reads of `tap_bytes` each with `flops_per_tap`, plus `flops_per_pixel`."""
    n = int(width) * int(height)
    return Work(bytes_streamed=streamed * n, taps=taps * n, tap_bytes=taps * tap_bytes * n,
                flops=(taps * flops_per_tap + flops_per_pixel) * n, pixels=n, note=note)


@dataclass(frozen=True)
class Peaks:
    """A device's measured peaks: bytes/s of a streaming copy, scattered reads/s within a
    tile, FLOP/s of independent FMA chains."""
    bandwidth: float
    gather_rate: float
    fma_rate: float
    seconds: float = 0.0             # what measuring them took
    details: dict = field(default_factory=dict)


def bound_of(work: Work, peaks: Peaks) -> tuple[float, str]:
    """(bound in ms, the term that sets it: bytes, taps or flops)."""
    terms = {"bytes": work.bytes_streamed / peaks.bandwidth,
             "taps": work.taps / peaks.gather_rate,
             "flops": work.flops / peaks.fma_rate}
    which = max(terms, key=terms.get)
    return terms[which] * 1e3, which


PEAKS_SOURCE = r"""
/* Microbenchmarks of clao.core.work: one float per load, float4 stream. */
__kernel void peak_copy(__global const float4* restrict src, __global float4* restrict dst)
{
    const size_t i = get_global_id(0);
    dst[i] = src[i];
}

/* GATHER_TAPS scattered reads per work-item, each within a TILE x TILE tile of a row-major
 * width-wide image around the work-item's pixel (an AO kernel's taps): an xorshift hash
 * picks each offset, the sum is written so that no read is dead. */
__kernel void peak_gather(__global const float* restrict img, __global float* restrict out,
                          int width, int height)
{
    const int x = get_global_id(0), y = get_global_id(1);
    uint h = (uint)(y * width + x) * 2654435761u + 1u;
    float acc = 0.0f;
#pragma unroll
    for (int k = 0; k < GATHER_TAPS; ++k) {
        h ^= h << 13; h ^= h >> 17; h ^= h << 5;
        const int dx = (int)(h & 63u) - 32, dy = (int)((h >> 8) & 63u) - 32;
        int tx = x + dx, ty = y + dy;
        tx = tx < 0 ? 0 : (tx >= width ? width - 1 : tx);
        ty = ty < 0 ? 0 : (ty >= height ? height - 1 : ty);
        acc += img[ty * width + tx];
    }
    out[y * width + x] = acc;
}

/* 8 independent chains of FMA_ITERS x 16 multiply-adds: 2 * 8 * 16 * FMA_ITERS FLOPs an
 * item. Trip counts are compile-time (as clao's unrolled kernels), so that PoCL vectorises
 * across work-items; the work grows with the grid, not the loops. */
__kernel void peak_fma(__global float* restrict out, float a, float b)
{
    const float g = (float)get_global_id(0) * 1e-7f;
    float c0 = g, c1 = g + 1.0f, c2 = g + 2.0f, c3 = g + 3.0f,
          c4 = g + 4.0f, c5 = g + 5.0f, c6 = g + 6.0f, c7 = g + 7.0f;
#pragma unroll
    for (int k = 0; k < FMA_ITERS; ++k) {
#pragma unroll
        for (int u = 0; u < 16; ++u) {
            c0 = c0 * a + b; c1 = c1 * a + b; c2 = c2 * a + b; c3 = c3 * a + b;
            c4 = c4 * a + b; c5 = c5 * a + b; c6 = c6 * a + b; c7 = c7 * a + b;
        }
    }
    out[get_global_id(0)] = ((c0 + c1) + (c2 + c3)) + ((c4 + c5) + (c6 + c7));
}
"""


def _is_cpu(device) -> bool:
    return device.cl_device.type & device.cl.device_type.CPU != 0


def _timed(device, launch) -> float:
    """Seconds of the fastest of three launches (one warm-up first), by profiling events."""
    from ..device import event_ms
    launch().wait()
    best = math.inf
    for _ in range(3):
        ev = launch()
        ev.wait()
        best = min(best, event_ms(ev) / 1e3)
    return best


def measure_peaks(device) -> Peaks:
    """Measure `device`'s three peaks (no cache): each microbenchmark's work doubles until
    one launch takes MIN_LAUNCH_S; about a second on a 2-core CPU, less on a GPU."""
    import numpy as np
    cl = device.cl
    t0 = time.perf_counter()
    prog = cl.Program(device.context, PEAKS_SOURCE).build(
        f"-cl-mad-enable -DGATHER_TAPS={GATHER_TAPS} -DFMA_ITERS={FMA_ITERS}")
    k_copy, k_gather, k_fma = (cl.Kernel(prog, n) for n in ("peak_copy", "peak_gather",
                                                              "peak_fma"))
    q = device.queue
    max_alloc = int(device.cl_device.max_mem_alloc_size)
    details = {}

    # streaming copy: float4 src -> dst, the buffer doubling from 16 MiB (CPUs: beyond the
    # last-level cache from 64 MiB on) up to 512 MiB or the largest allocation / 4
    nbytes = 16 << 20
    limit = min(512 << 20, max_alloc // 4)
    while True:
        src = cl.Buffer(device.context, cl.mem_flags.READ_ONLY, nbytes)
        dst = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, nbytes)
        cl.enqueue_fill_buffer(q, src, np.float32(1.0), 0, nbytes)
        n4 = nbytes // 16
        secs = _timed(device, lambda: k_copy(q, (n4,), None, src, dst))
        src.release(); dst.release()
        if (secs >= MIN_LAUNCH_S and nbytes >= (64 << 20)) or nbytes * 2 > limit:
            break
        nbytes *= 2
    bandwidth = 2 * nbytes / secs
    details["copy"] = {"bytes": 2 * nbytes, "s": secs}

    # gather: GATHER_TAPS taps per work-item, one per pixel of a square float image whose
    # side doubles from 512 (the taps stay within a 64 x 64 tile around the pixel)
    side = 512
    for _ in range(MAX_DOUBLINGS):
        w = h = side
        img = cl.Buffer(device.context, cl.mem_flags.READ_ONLY, w * h * 4)
        cl.enqueue_fill_buffer(q, img, np.float32(0.5), 0, w * h * 4)
        out = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, w * h * 4)
        secs = _timed(device, lambda: k_gather(q, (w, h), None, img, out, np.int32(w),
                                               np.int32(h)))
        img.release(); out.release()
        if secs >= MIN_LAUNCH_S or w * h * 16 > max_alloc:
            break
        side *= 2
    gather_rate = w * h * GATHER_TAPS / secs
    details["gather"] = {"taps": w * h * GATHER_TAPS, "s": secs, "tile": 64}

    # FMA chains: the grid doubles from 16 K work-items
    items = 1 << 14
    for _ in range(2 * MAX_DOUBLINGS):
        out = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, items * 4)
        secs = _timed(device, lambda: k_fma(q, (items,), None, out, np.float32(0.999),
                                            np.float32(1e-3)))
        out.release()
        if secs >= MIN_LAUNCH_S or items * 8 > max_alloc:
            break
        items *= 2
    flops = 2 * 8 * 16 * FMA_ITERS * items
    fma_rate = flops / secs
    details["fma"] = {"flops": flops, "s": secs}
    return Peaks(bandwidth, gather_rate, fma_rate, time.perf_counter() - t0, details)


def _cache_file():
    from ..resources import user_cache_dir
    return user_cache_dir() / "device_peaks.json"


def _key(device) -> str:
    from ..runtimes import device_key
    d = device.cl_device
    return f"{device_key(d.platform, d)}-peaks{PEAKS_VERSION}"


_MEMO: dict = {}


def device_peaks(device, refresh: bool = False) -> tuple[Peaks, bool]:
    """(the device's peaks, whether they came from the cache): measured once per device
    and driver, then read from `$CLAO_CACHE/device_peaks.json`."""
    key = _key(device)
    path = _cache_file()
    if not refresh:
        if key in _MEMO:
            return _MEMO[key], True
        try:
            cached = json.loads(path.read_text()).get(key)
        except (OSError, ValueError, AttributeError):
            cached = None
        if isinstance(cached, dict):
            try:
                peaks = Peaks(**{k: cached[k] for k in ("bandwidth", "gather_rate",
                                                        "fma_rate", "seconds", "details")})
                if all(math.isfinite(v) and v > 0 for v in
                       (peaks.bandwidth, peaks.gather_rate, peaks.fma_rate)):
                    _MEMO[key] = peaks
                    return peaks, True
            except (KeyError, TypeError):
                pass
    peaks = measure_peaks(device)
    _MEMO[key] = peaks
    from ..files import store_json_entry      # a read-only cache: once per process instead
    store_json_entry(path, key, {**asdict(peaks), "device": device.describe()})
    return peaks, False
