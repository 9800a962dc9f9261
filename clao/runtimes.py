"""OpenCL runtimes: CPU runtimes that pip installs, made visible to the ICD loader, and a
probe build per device that says whether its compiler works on this machine.

Why both. PyPI's PoCL 3.0 carries LLVM 14, which does not know CPUs released after it: on
AMD Zen 5 every build stops with "unknown target CPU 'generic'" (pocl/pocl#1049), although
the platform and device are listed as if they worked. Intel's CPU runtime from PyPI
(`intel-opencl-rt`) runs on any x86-64 CPU, Zen 5 included, but its wheel's `.icd` file names
a placeholder path, so the loader never finds it. clao therefore

- names the installed `libintelocl.so` in `OCL_ICD_FILENAMES` before the loader starts
  (ocl-icd, which PyOpenCL's wheels carry, loads those in addition to the vendors folder), and
- builds and runs one tiny kernel on each device once, caching the verdict per driver and
  CPU, so that a device whose compiler cannot build is listed as unusable with the reason
  and the fix, and is never chosen by `cpu`, `gpu` or the default.

`CLAO_REGISTER_RUNTIMES=0` turns the registration off.
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import re
import sys
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

INTEL_DISTRIBUTION = "intel-opencl-rt"
INTEL_LIBRARY = "libintelocl.so"
INTEL_INSTALL = "pip install intel-opencl-rt intel-cmplr-lib-rt"
DEBIAN_POCL_INSTALL = "apt-get install pocl-opencl-icd"

# A build that uses what clao's kernels use: vector types and their swizzles, builtins
# from the math library (PoCL links SLEEF for them), a loop and a write. It also runs:
# a compiler that builds but computes wrongly is as unusable as one that cannot build.
PROBE_SOURCE = """
__kernel void clao_probe(__global float* out, const int n)
{
    const int i = get_global_id(0);
    float8 v = (float8)(1.0f) * (float)(i + 1);
    float s = dot(v.lo, v.hi) + sqrt(v.s0) + exp(0.0f) + acos(1.0f);
    for (int k = 0; k < n; ++k)
        s += fmax(v.s7 - 1.0f, 0.0f);
    out[i] = s;
}
"""
PROBE_EXPECTED = 6.0     # dot(1,1) over four lanes + sqrt(1) + exp(0) + acos(1), n = 0
PROBE_VERSION = hashlib.sha256(PROBE_SOURCE.encode()).hexdigest()[:12]


# ---- registering pip's CPU runtimes ---------------------------------------------------
def intel_library() -> Path | None:
    """The installed `libintelocl.so` of the `intel-opencl-rt` wheel, or None."""
    from importlib import metadata
    try:
        dist = metadata.distribution(INTEL_DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return None
    for f in dist.files or ():
        if f.name == INTEL_LIBRARY:
            path = Path(dist.locate_file(f)).resolve()
            if path.is_file():
                return path
    return None


def _vendor_files() -> list[Path]:
    """The `.icd` files ocl-icd reads: `$OCL_ICD_VENDORS` (a folder or one file), else
    /etc/OpenCL/vendors."""
    where = Path(os.environ.get("OCL_ICD_VENDORS") or "/etc/OpenCL/vendors")
    if where.is_file():
        return [where]
    try:
        return sorted(where.glob("*.icd"))
    except OSError:
        return []


def _registered_elsewhere(library_name: str) -> bool:
    """Whether a system ICD file or `$OCL_ICD_FILENAMES` already names this runtime (then
    naming it again would list its platform twice)."""
    for entry in os.environ.get("OCL_ICD_FILENAMES", "").split(":"):
        if entry and Path(entry).name.startswith(library_name):
            return True
    for icd in _vendor_files():
        try:
            if library_name in icd.read_text():
                return True
        except OSError:
            continue
    return False


_REGISTERED: list[Path] = []
_CHECKED: list[bool] = []         # the check ran in this process (the loader reads it once)


def register_pip_runtimes() -> list[Path]:
    """Name pip-installed runtimes the loader would miss in `$OCL_ICD_FILENAMES`; call
    before the first OpenCL call of the process (the loader reads it once). Idempotent and
    checked once per process; child processes inherit it."""
    if _REGISTERED or _CHECKED or os.environ.get("CLAO_REGISTER_RUNTIMES", "1") == "0":
        return list(_REGISTERED)
    _CHECKED.append(True)
    lib = intel_library()
    if lib is not None and not _registered_elsewhere(INTEL_LIBRARY):
        current = os.environ.get("OCL_ICD_FILENAMES", "")
        os.environ["OCL_ICD_FILENAMES"] = f"{current}:{lib}" if current else str(lib)
        _REGISTERED.append(lib)
    return list(_REGISTERED)


# ---- probing each device --------------------------------------------------------------
@dataclass(frozen=True)
class Verdict:
    """Whether a device can build and run clao's kernels; if not, why and what to do."""
    usable: bool
    reason: str = ""
    fix: str = ""

    def line(self) -> str:
        return "usable" if self.usable else f"unusable: {self.reason} (fix: {self.fix})"


@functools.lru_cache(maxsize=1)
def cpu_identity() -> str:
    """Vendor, family, model and name of this host's CPU: what a CPU compiler targets (read
    once per process)."""
    fields = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("vendor_id", "cpu family", "model", "model name") and key not in fields:
                fields[key] = value.strip()
            if not line.strip() and fields:
                break
    except OSError:
        pass
    if not fields:
        import platform
        return platform.processor() or platform.machine()
    return " / ".join(fields.get(k, "?") for k in ("vendor_id", "cpu family", "model",
                                                    "model name"))


def _cache_file() -> Path:
    from .resources import user_cache_dir
    return user_cache_dir() / "device_probe.json"


def device_key(platform, device) -> str:
    parts = (platform.name, platform.version, device.name, device.vendor,
             device.driver_version, device.version, cpu_identity(), PROBE_VERSION)
    return hashlib.sha256("\n".join(p.strip() for p in parts).encode()).hexdigest()[:24]


_DISK: dict[Path, dict] = {}       # each cache file, read once per process


def _load_cache() -> dict:
    path = _cache_file()
    if path not in _DISK:
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            data = {}
        _DISK[path] = data if isinstance(data, dict) else {}
    return _DISK[path]


def _store(key: str, verdict: Verdict, label: str) -> None:
    from .files import write_text_atomic
    path = _cache_file()
    _DISK.pop(path, None)         # another process may have added devices since: merge
    data = _load_cache()
    data[key] = {"usable": verdict.usable, "reason": verdict.reason, "fix": verdict.fix,
                 "device": label}
    text = json.dumps(data, indent=1, sort_keys=True)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, text)
    except OSError:
        pass                  # a read-only cache costs one probe per process, nothing else


_MEMO: dict = {}       # by cache key, and by (platform, device) handle


def verdict(platform, device) -> Verdict:
    """The device's probe result: from this process, else the cache, else a fresh probe."""
    known = _MEMO.get((platform.int_ptr, device.int_ptr))
    if known is not None:
        return known
    key = device_key(platform, device)
    known = _MEMO.get(key)
    if known is None:
        cached = _load_cache().get(key)
        if isinstance(cached, dict) and "usable" in cached:
            known = Verdict(bool(cached["usable"]), str(cached.get("reason", "")),
                            str(cached.get("fix", "")))
        else:
            known = probe(platform, device)
            _store(key, known, f"{device.name.strip()} on {platform.name.strip()}")
        _MEMO[key] = known
    _MEMO[(platform.int_ptr, device.int_ptr)] = known
    return known


@contextlib.contextmanager
def stderr_to(sink):
    """Send this process's file descriptor 2 to `sink` within the block: LLVM inside a
    driver prints some diagnostics there directly, past Python."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        yield
        return
    try:
        os.dup2(sink.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def probe(platform, device) -> Verdict:
    """Build and run PROBE_SOURCE on `device` (no cache); the verdict says why not."""
    import numpy as np
    import pyopencl as cl
    with tempfile.TemporaryFile() as chatter, stderr_to(chatter), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            ctx = cl.Context([device])
            queue = cl.CommandQueue(ctx)
            prog = cl.Program(ctx, PROBE_SOURCE).build()
            out = np.zeros(1, np.float32)
            buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, out.nbytes)
            prog.clao_probe(queue, (1,), None, buf, np.int32(0))
            cl.enqueue_copy(queue, out, buf, is_blocking=True)
        except Exception as exc:            # any failure here makes the device unusable
            chatter.seek(0)
            said = chatter.read().decode(errors="replace")
            return _failed(platform, device, f"{exc}\n{said}")
    if not abs(float(out[0]) - PROBE_EXPECTED) <= 1e-4:
        return Verdict(False, f"its probe kernel computed {float(out[0])!r} instead of "
                              f"{PROBE_EXPECTED}", _fix_for(platform, ""))
    return Verdict(True)


def first_error(log: str) -> str:
    """The first line of a build log that says what went wrong, shortened."""
    lines = [ln.strip() for ln in log.splitlines() if ln.strip()]
    for pattern in (r"\berror\b", r"not a recognized processor|unknown target",
                    r"fail|invalid|unsupported"):
        for ln in lines:
            if re.search(pattern, ln, re.IGNORECASE) and "clBuildProgram" not in ln:
                return ln[:200]
    return (lines[0] if lines else "the build failed with no message")[:200]


def _failed(platform, device, log: str) -> Verdict:
    return Verdict(False, f"its OpenCL compiler cannot build a kernel: {first_error(log)}",
                   _fix_for(platform, log))


def _fix_for(platform, log: str) -> str:
    name = platform.name
    if "Portable Computing Language" in name or "pocl" in name.lower():
        if re.search(r"unknown target CPU|not a recognized processor", log):
            why = "this PoCL's LLVM does not know this CPU; "
        else:
            why = ""
        return (f"{why}use Intel's CPU runtime ({INTEL_INSTALL}; clao registers it itself) "
                f"or Debian's PoCL ({DEBIAN_POCL_INSTALL}), and choose it with --device")
    return ("update this device's driver, or choose another device with --device "
            "(see `clao devices`)")
