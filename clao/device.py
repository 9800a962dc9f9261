"""OpenCL devices: selection, one context and profiling queue each, kernels built once.

A `Device` owns one context and one in-order queue with profiling enabled. Programs are
built from `<file>.cl` with compile-time parameters passed as `-D` defines, cached per (file,
defines, search path), and each kernel object is fetched from its program once. The file is
looked up in the running stage's own kernel folders (a plugin's package, `Stage.kernel_package`)
and then in clao's `kernels/`; every folder of that path is an include path.
"""
from __future__ import annotations

import os
import re
import sys
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import (DeviceMemoryError, DeviceSelectionError, HostMemoryError, InternalError,
                     KernelBuildError, NoOpenCLError, PluginKernelError,
                     UnusableDeviceError)
from .resources import kernels_dir, stage_kernel_dirs
from .runtimes import stderr_to

INSTALL_HINT = ("install an OpenCL driver: `pip install clao[cpu]` (PoCL and Intel's CPU "
                "runtime), or your GPU vendor's OpenCL ICD")

# Fixed launch shape for image kernels: PoCL compiles a kernel per work-group size, so every
# 2-D image kernel uses the same one; 16x8 = 128 work-items also suits NVIDIA's warps.
def _cl():
    from .runtimes import register_pip_runtimes
    register_pip_runtimes()        # before the ICD loader's first call, which reads it once
    try:
        import pyopencl as cl
    except ImportError as exc:  # pragma: no cover - pyopencl is a hard dependency
        raise NoOpenCLError(f"pyopencl cannot be imported ({exc})", fix=INSTALL_HINT) from None
    return cl


def round_up(n: int, m: int) -> int:
    return ((int(n) + m - 1) // m) * m


def all_devices() -> list[tuple[int, int, Any, Any]]:
    """[(platform index, device index, platform, device)] for every OpenCL device."""
    cl = _cl()
    try:
        platforms = cl.get_platforms()
    except cl.Error:
        platforms = []
    found = []
    for pi, platform in enumerate(platforms):
        try:
            devices = platform.get_devices()
        except cl.Error:
            continue
        for di, dev in enumerate(devices):
            found.append((pi, di, platform, dev))
    return found


def device_verdict(platform, dev):
    """Whether `dev` can build and run clao's kernels (`runtimes.Verdict`): probed once
    per driver and CPU, then cached."""
    from .runtimes import verdict
    return verdict(platform, dev)


def usable_devices() -> list[tuple[int, int, Any, Any]]:
    """`all_devices()` less those whose compiler cannot build (see `device_verdict`)."""
    return [d for d in all_devices() if device_verdict(d[2], d[3]).usable]


def unusable_devices() -> list[tuple[str, Any]]:
    """[(`P:D name`, verdict)] of the devices present that cannot build, for the one-line
    notes of commands that go over several devices."""
    out = []
    for pi, di, platform, dev in all_devices():
        v = device_verdict(platform, dev)
        if not v.usable:
            out.append((f"{pi}:{di} {dev.name.strip()} ({platform.name.strip()})", v))
    return out


def choose_devices(specs: list[str | None], note) -> list[tuple[str | None, "Device"]]:
    """[(spec, Device)] for commands that go over several devices (bench, sweep). `all`
    expands to every device that passes its probe, with a one-line `note` for each that
    does not; a named device that cannot build is left out with a `note` too, unless it is
    the only spec (then its error stands), so one broken driver does not sink the rest.
    Specs that resolve to one OpenCL device (`cpu,0:0`) give it once, the first spec kept."""
    chosen: dict[int, tuple[str | None, Device]] = {}
    skipped: list[Exception] = []

    def add(spec, dev):
        first = chosen.setdefault(dev.cl_device.int_ptr, (spec, dev))[0]
        if first != spec:
            note(f"devices {first or '(default)'} and {spec or '(default)'} are the same "
                 f"device, {dev.name}: it is used once")

    for s in specs:
        if s is not None and str(s).strip().lower() == "all":
            for label, verdict in unusable_devices():
                note(f"skipping device {label}: {verdict.reason} (fix: {verdict.fix})")
            for pi, di, _, _ in usable_devices():
                add(f"{pi}:{di}", get_device(f"{pi}:{di}"))
            continue
        try:
            add(s, get_device(s))
        except UnusableDeviceError as exc:
            if len(specs) == 1:
                raise
            skipped.append(exc)
            note(f"skipping device {s}: {exc}")
    if not chosen:
        if skipped:
            raise skipped[0]
        get_device(None)           # raises: no device, or none that can build
    return list(chosen.values())


def _type_name(dev) -> str:
    cl = _cl()
    t = dev.type
    if t & cl.device_type.GPU:
        return "GPU"
    if t & cl.device_type.CPU:
        return "CPU"
    if t & cl.device_type.ACCELERATOR:
        return "ACCELERATOR"
    return "OTHER"


def select_device(spec: str | None = None) -> "Device":
    """`cpu`, `gpu`, `P:D`, or a case-insensitive substring of the device name.

    Default: `$CLAO_DEVICE`, else the first GPU, else the first CPU device.
    """
    from_env = False
    if spec is None or spec == "":
        spec = os.environ.get("CLAO_DEVICE") or None
        from_env = spec is not None
    found = all_devices()
    if not found:
        raise NoOpenCLError("no OpenCL platform or device found", fix=INSTALL_HINT)
    try:
        dev = _pick(found, spec)
    except DeviceSelectionError as exc:
        if from_env:
            exc.message = f"$CLAO_DEVICE={spec}: {exc.message}"
            exc.fix = f"unset CLAO_DEVICE or set it to a present device; {exc.fix}"
        raise
    key = dev.int_ptr
    if key not in _DEVICES:
        _DEVICES[key] = Device(dev)
    return _DEVICES[key]


_DEVICES: dict[int, "Device"] = {}


def _cpu_rank(platform) -> int:
    """Among CPU runtimes that work, PoCL first (clao's numbers are measured on it), then
    the others (Intel's runtime, the fallback where PoCL's LLVM does not know the CPU)."""
    return 0 if "Portable Computing Language" in platform.name else 1


def _pick(found, spec):
    names = [f"{pi}:{di} {dev.name.strip()} ({_type_name(dev)})" for pi, di, _, dev in found]

    def usable(entry):
        return device_verdict(entry[2], entry[3]).usable

    def of_kind(kind):
        got = [e for e in found if _type_name(e[3]) == kind]
        if kind == "CPU":
            got.sort(key=lambda e: _cpu_rank(e[2]))    # stable: platform order otherwise
        return got

    def unusable_error(entry, what):
        v = device_verdict(entry[2], entry[3])
        return UnusableDeviceError(f"{what} ({entry[3].name.strip()} on "
                                   f"{entry[2].name.strip()}) cannot be used: {v.reason}",
                                   fix=v.fix)

    if spec is None:
        for kind in ("GPU", "CPU"):
            for entry in of_kind(kind):
                if usable(entry):
                    return entry[3]
        for entry in found:
            if usable(entry):
                return entry[3]
        raise unusable_error(found[0], f"no OpenCL device can build kernels; device "
                                       f"{found[0][0]}:{found[0][1]}")
    s = str(spec).strip()
    if s.lower() in ("cpu", "gpu"):
        kind = s.upper()
        candidates = of_kind(kind)
        for entry in candidates:
            if usable(entry):
                return entry[3]
        if candidates:
            raise unusable_error(candidates[0], f"no {kind} OpenCL device can build "
                                                f"kernels; {candidates[0][0]}:{candidates[0][1]}")
        raise DeviceSelectionError(f"no {kind} OpenCL device", fix="run `clao devices`; "
                                   f"present: {'; '.join(names)}")
    if ":" in s and all(part.isdigit() for part in s.split(":", 1)):
        p, d = (int(x) for x in s.split(":", 1))
        for entry in found:
            if (entry[0], entry[1]) == (p, d):
                if not usable(entry):
                    raise unusable_error(entry, f"device {s}")
                return entry[3]
        raise DeviceSelectionError(f"no OpenCL device {s}", fix="run `clao devices`; present: "
                                   + "; ".join(names))
    matches = [e for e in found
               if s.lower() in e[3].name.lower() or s.lower() in e[2].name.lower()]
    for entry in matches:
        if usable(entry):
            return entry[3]
    if matches:
        raise unusable_error(matches[0], f"device {s!r}")
    raise DeviceSelectionError(f"no OpenCL device matches {s!r}",
                               fix="use cpu, gpu, P:D or part of a name; present: "
                               + "; ".join(names))


@dataclass
class Device:
    cl_device: Any
    _programs: dict = field(default_factory=dict, repr=False)
    _kernels: dict = field(default_factory=dict, repr=False)
    _work_group_limits: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        cl = _cl()
        self.cl = cl
        self.context = cl.Context([self.cl_device])
        self.queue = cl.CommandQueue(
            self.context, properties=cl.command_queue_properties.PROFILING_ENABLE)

    # ---- description -------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.cl_device.name.strip()

    @property
    def type(self) -> str:
        return _type_name(self.cl_device)

    def info(self) -> dict:
        d = self.cl_device
        return {"platform": d.platform.name.strip(), "name": self.name, "type": self.type,
                "driver": d.driver_version.strip(), "version": d.version.strip(),
                "compute_units": int(d.max_compute_units)}

    def describe(self) -> str:
        i = self.info()
        return f"{i['name']} [{i['type']}] on {i['platform']} (driver {i['driver']})"

    # ---- programs and kernels ----------------------------------------------------------
    @staticmethod
    def kernel_search_path() -> tuple:
        """Where kernel files are looked up now: the running stage's folders, then clao's."""
        return (*stage_kernel_dirs(), kernels_dir())

    def program(self, file: str, defines: dict[str, Any] | None = None, search=None):
        search = tuple(search) if search is not None else self.kernel_search_path()
        key = (file, search, tuple(sorted((defines or {}).items())))
        prog = self._programs.get(key)
        if prog is not None:
            return prog
        path = next((d / file for d in search if (d / file).is_file()), search[0] / file)
        try:
            # named from its first line, so that every diagnostic carries a file name
            source = f'#line 1 "{path.name}"\n' + resolve_includes(path, search=search)
        except OSError as exc:
            raise KernelBuildError(
                f"kernel source missing ({exc}); looked in {', '.join(map(str, search))}",
                file=str(path), fix="reinstall the package of the stage; kernels ship as "
                "package data") from None
        options = []      # includes are resolved on the host: no -I reaches the compiler
        if self.type == "GPU":
            # common.h's CLAO_DEVICE_GPU: native reciprocals (one instruction, within an
            # ulp or so on GPUs; CPU runtimes' can be coarse estimates) and no chains
            # between taps (lanes.h's VSEQ, which steer PoCL's CPU vectoriser)
            options.append("-DCLAO_DEVICE_GPU=1")
        for name, value in sorted((defines or {}).items()):
            options.append(f"-D{name}={_define_value(value)}")
        # with --debug, a fresh cache so that the compiler runs and its warnings are shown
        cache_dir = _debug_cache_dir() if _SHOW_BUILD_LOGS else None
        # Compiler chatter stays off stderr: PyOpenCL's CompilerWarnings, and what some
        # drivers (Intel's CPU runtime) print to file descriptor 2 themselves
        with tempfile.TemporaryFile() as chatter, stderr_to(chatter), \
                warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                prog = self.cl.Program(self.context, source).build(options=options,
                                                                   cache_dir=cache_dir)
                failure = None
            except self.cl.RuntimeError as exc:
                failure = str(exc)
            chatter.seek(0)
            said = chatter.read().decode(errors="replace").strip()
        if failure is not None:
            raise build_error(f"{failure}\n{said}", path, search, self.name,
                              source=source) from None
        if _SHOW_BUILD_LOGS:
            log = prog.get_build_info(self.cl_device, self.cl.program_build_info.LOG).strip()
            log = "\n".join(t for t in (log, said) if t)
            if log:
                print(f"clao: kernel build log for {file} on {self.name}:\n{log}",
                      file=sys.stderr)
        self._programs[key] = prog
        return prog

    def check_work_group(self, kernel, local_size) -> None:
        """Raise `InternalError` (a bug, exit 1) rather than launch `kernel` with a
        work-group this device cannot run it with: more work-items than
        CL_KERNEL_WORK_GROUP_SIZE or the device's per-dimension sizes, or other than the
        kernel's `reqd_work_group_size`."""
        # keyed by the kernel object itself (held here), never by its address: a freed
        # kernel's address is reused by the next one built, with other limits
        key = kernel
        known = self._work_group_limits.get(key)
        if known is None:
            info = self.cl.kernel_work_group_info
            known = (int(kernel.get_work_group_info(info.WORK_GROUP_SIZE, self.cl_device)),
                     tuple(int(n) for n in kernel.get_work_group_info(
                         info.COMPILE_WORK_GROUP_SIZE, self.cl_device)))
            self._work_group_limits[key] = known
        limit, required = known
        local = tuple(int(n) for n in local_size)
        items = int(np.prod(local))
        dims = list(self.cl_device.max_work_item_sizes)
        needed = required[:len(local)] if any(required) else None
        if items > limit or any(n > m for n, m in zip(local, dims)) or \
                (needed is not None and needed != local):
            rule = (f"requires {'x'.join(map(str, needed))}" if needed is not None and
                    needed != local else f"runs it with at most {limit} work-items (at most "
                    f"{'x'.join(map(str, dims))} per dimension)")
            raise InternalError(
                f"kernel {kernel.function_name} would launch work-groups of "
                f"{'x'.join(map(str, local))} = {items} work-items, but {self.name} {rule}",
                fix="this is a bug in clao for this device: please report it with the output "
                    "of `clao devices` and of the command run with --debug")

    def kernel(self, file: str, name: str, defines: dict[str, Any] | None = None):
        search = self.kernel_search_path()
        key = (file, name, search, tuple(sorted((defines or {}).items())))
        k = self._kernels.get(key)
        if k is None:
            k = getattr(self.program(file, defines, search), name)
            self._kernels[key] = k
        return k

    # ---- memory ------------------------------------------------------------------------
    def memory_limits(self) -> tuple[int, int]:
        """(global memory, largest single allocation) in bytes."""
        return int(self.cl_device.global_mem_size), int(self.cl_device.max_mem_alloc_size)

    def check_memory(self, nbytes: int, what: str, largest: int | None = None) -> None:
        """Raise `DeviceMemoryError` (exit 3) before allocating what cannot fit."""
        total, one = self.memory_limits()
        largest = nbytes if largest is None else largest
        if nbytes > total or largest > one:
            raise DeviceMemoryError(
                f"{what} needs {nbytes / 2**20:.0f} MiB of device memory (largest buffer "
                f"{largest / 2**20:.0f} MiB); {self.name} has {total / 2**20:.0f} MiB "
                f"(at most {one / 2**20:.0f} MiB in one buffer)",
                fix="use a smaller --size, or another --device")

    def check_run_memory(self, need, what: str) -> None:
        """Raise (exit 3) before a run whose `MemoryNeed` cannot fit: the device's buffers
        in its memory, and the host's arrays, plus the device's buffers on a CPU device
        (its memory is the host's), in the memory the host has available now."""
        self.check_memory(need.device, what, need.largest)
        host = max(need.host + (need.device if self.type == "CPU" else 0), need.host_after)
        available, source = available_host_memory()
        if available is not None and host > available:
            on_cpu = " (with the CPU device's buffers)" if self.type == "CPU" else ""
            raise HostMemoryError(
                f"{what} needs {host / 2**20:.0f} MiB of host memory{on_cpu}; "
                f"{available / 2**20:.0f} MiB is available ({source})",
                fix="use a smaller --size, fewer --output, or free memory")

    def upload(self, array: np.ndarray):
        """A read-write buffer holding `array` (contiguous) and the copy's event."""
        cl = self.cl
        array = np.ascontiguousarray(array)
        buf = cl.Buffer(self.context, cl.mem_flags.READ_WRITE, size=max(array.nbytes, 4))
        event = cl.enqueue_copy(self.queue, buf, array, is_blocking=False) if array.nbytes else None
        return buf, event

    def empty(self, nbytes: int):
        return self.cl.Buffer(self.context, self.cl.mem_flags.READ_WRITE, size=max(int(nbytes), 4))

    def download(self, buf, shape, dtype=np.float32):
        out = np.empty(shape, dtype)
        event = None
        if out.nbytes:
            event = self.cl.enqueue_copy(self.queue, out, buf, is_blocking=True)
        return out, event


def _read_int(path: str) -> int | None:
    try:
        text = Path(path).read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None     # cgroup v2 "max" means no limit


def available_host_memory() -> tuple[int | None, str]:
    """(bytes this process can still allocate, where that figure comes from): the least
    of MemAvailable and the cgroup's limit less its usage; (None, "") where unknown."""
    found = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                found.append((int(line.split()[1]) * 1024, "MemAvailable"))
    except (OSError, ValueError, IndexError):
        pass
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        limit, usage = _read_int(limit_file), _read_int(usage_file)
        if limit is not None and usage is not None and limit < 1 << 60:
            found.append((max(limit - usage, 0), "the cgroup's memory limit"))
            break
    if not found:
        return None, ""
    return min(found)


# `file:line[:column]: error: message`, as clang-based OpenCL compilers (PoCL, Intel,
# NVIDIA) write their diagnostics
# (PoCL puts `error:` first)
_DIAGNOSTIC = re.compile(r'^\s*(?P<pre>(?:fatal )?error:\s*)?"?(?P<file>[^\s:"]+)"?:(?P<line>\d+):'
                         r'(?:\d+:)?\s*(?P<post>(?:fatal )?error:\s*)?(?P<message>.+?)\s*$',
                         re.MULTILINE)


def build_error(log: str, path: Path, search: tuple, device_name: str,
                source: str | None = None):
    """The error for a kernel that did not build: its first diagnostic as `file:line:
    message` in one line. A kernel of clao's own that a driver rejects is the environment
    (exit 3: use another device or driver); another package's kernel is its author's
    mistake (exit 2: fix the kernel)."""
    if _SHOW_BUILD_LOGS:
        print(f"clao: kernel build log for {path.name} on {device_name}:\n{log}",
              file=sys.stderr)
    found = [(m["file"], m["line"], m["message"]) for m in _DIAGNOSTIC.finditer(log)
             if m["pre"] or m["post"]]
    own = path.parent.resolve() == kernels_dir().resolve()
    if found:
        name, line, message = found[0]
        if name.startswith("<") and source is not None:
            # a compiler that ignores `#line` (NVIDIA's) numbers the lines of the source
            # as handed over, headers written in: map back to the file and its line
            name, line = source_line(source, int(line))
        where = next((str(d / name) for d in (path.parent, *search) if (d / name).is_file()),
                     str(path) if name.startswith("<") else name)
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        what = f"kernel does not compile on {device_name}: {message}{more}"
        file, line_no = where, int(line)
    else:
        from .runtimes import first_error
        what = f"kernel does not build on {device_name}: {first_error(log)}"
        file, line_no = str(path), None
    if own:
        return KernelBuildError(
            what, file=file, line=line_no,
            fix="this device's OpenCL compiler rejects clao's kernel: choose another device "
                "with --device (see `clao devices`) or update its driver; --debug shows the "
                "whole build log")
    return PluginKernelError(what, file=file, line=line_no,
                             fix="fix the kernel of this stage's package; --debug shows the "
                                 "whole build log")


_LINE = re.compile(r'^[ \t]*#[ \t]*line[ \t]+(\d+)[ \t]+"([^"]+)"')


def source_line(source: str, physical: int) -> tuple[str, int]:
    """(file name, line) of line `physical` (1-based) of a source that `resolve_includes`
    wrote, by following its `#line` directives as a preprocessor would."""
    name, line = "<source>", 1
    for k, text in enumerate(source.split("\n"), start=1):
        if k == physical:
            return name, line
        m = _LINE.match(text)
        if m:
            name, line = m.group(2), int(m.group(1))
        else:
            line += 1
    return name, line


_INCLUDE = re.compile(r'^[ \t]*#[ \t]*include[ \t]*"([^"]+)"[^\n]*$', re.MULTILINE)


def resolve_includes(path: Path, depth: int = 0, search: tuple = ()) -> str:
    """The kernel source with its `#include "x.h"` headers (beside the including file, else
    in the stage's kernel search path, which ends with clao's kernels/) written in, so that
    no include path reaches the compiler: a folder name with a space breaks `-I` on some
    drivers. `#line` keeps the compiler's messages pointing at the right file and line."""
    text = path.read_text()
    if depth > 16:
        raise KernelBuildError("#include nesting deeper than 16", file=str(path),
                               fix="a header includes itself")

    def inline(match):
        header = path.parent / match.group(1)
        for folder in (*search, kernels_dir()):  # as `-I` per folder would
            if header.is_file():
                break
            header = Path(folder) / match.group(1)
        after = text.count("\n", 0, match.end()) + 2
        return (f'#line 1 "{match.group(1)}"\n' + resolve_includes(header, depth + 1, search)
                + f'\n#line {after} "{path.name}"')

    return _INCLUDE.sub(inline, text)


_SHOW_BUILD_LOGS = False
_DEBUG_CACHE: list[str] = []


def show_build_logs(on: bool) -> None:
    """Print each kernel's compiler output (warnings) to stderr: the command line's --debug."""
    global _SHOW_BUILD_LOGS
    _SHOW_BUILD_LOGS = bool(on)


def _debug_cache_dir() -> str:
    if not _DEBUG_CACHE:
        import atexit
        import shutil
        import tempfile
        _DEBUG_CACHE.append(tempfile.mkdtemp(prefix="clao-kernels-"))
        atexit.register(shutil.rmtree, _DEBUG_CACHE[0], ignore_errors=True)
    return _DEBUG_CACHE[0]


def _define_value(value) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(float(value)) + "f"
    return str(value)


def get_device(spec: "str | Device | None" = None) -> Device:
    """One `Device` per OpenCL device per process, so kernels are built once."""
    if isinstance(spec, Device):
        return spec
    return select_device(spec)


def event_ms(event) -> float:
    """Kernel or copy time of a finished event, from its profiling counters."""
    event.wait()
    return (event.profile.end - event.profile.start) * 1e-6
