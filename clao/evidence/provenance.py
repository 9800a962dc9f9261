"""Where numbers came from: clao's version and git commit, a hash of the kernel sources,
the CPU model, and each device's name and driver."""
from __future__ import annotations

import platform
import subprocess
from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The checkout's commit (with `+dirty` when it has changes), or None outside git."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "-uno"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return (head + ("+dirty" if dirty else "")) or None


@lru_cache(maxsize=1)
def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else what `platform` knows; the one copy, which
    the bench scripts import too."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_record(device) -> dict:
    """Name, platform, type and driver version of a `Device` (recorded with every number)."""
    info = device.info()
    return {k: info[k] for k in ("name", "platform", "type", "driver", "version")}


def provenance(devices=()) -> dict:
    from .._version import __version__
    from .reference import estimator_version, kernel_sources_hash
    return {"clao_version": __version__, "git_commit": git_commit(),
            "kernel_sources_hash": kernel_sources_hash(),
            "reference_estimator": estimator_version(), "cpu_model": cpu_model(),
            "python": platform.python_version(), "host": platform.node(),
            "devices": [device_record(d) for d in devices]}


def row_provenance() -> dict:
    """What every row carries about the code and host that made it."""
    from .._version import __version__
    from .reference import kernel_sources_hash
    return {"clao_version": __version__, "git_commit": git_commit(),
            "kernel_sources_hash": kernel_sources_hash(), "cpu_model": cpu_model()}
