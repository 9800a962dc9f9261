"""Progress bars for long work, on a terminal only.

One switch for the whole run: `enable(True)` (the command line does it when stderr is a
terminal and `--no-progress` is absent; `clao.render(progress=True)` from Python). Code that
does long work calls `bar(...)` (a tqdm bar it updates) or wraps a step it cannot measure in
`task(...)`, which shows an elapsed-time line only once the step has taken a second.
Both do nothing while progress is off, so they cost nothing in tests and pipes.
"""
from __future__ import annotations

import contextlib
import sys
import threading

_ENABLED = False
SHOW_AFTER_S = 1.0         # work shorter than this never shows a bar


def enable(on: bool) -> None:
    global _ENABLED
    _ENABLED = bool(on)


def enabled() -> bool:
    return _ENABLED


def wanted(flag_off: bool = False, stream=None) -> bool:
    """Whether a command-line run should show progress: stderr is a terminal, no flag."""
    stream = sys.stderr if stream is None else stream
    return not flag_off and bool(getattr(stream, "isatty", lambda: False)())


@contextlib.contextmanager
def enabled_for(on: bool):
    """Progress on or off for the duration of a block (restored afterwards)."""
    before = _ENABLED
    enable(on)
    try:
        yield
    finally:
        enable(before)


class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def bar(total: int | float | None, desc: str, unit: str = "it", enabled: bool | None = None):
    """A tqdm bar (shown after SHOW_AFTER_S) while progress is on (or `enabled`), else a
    do-nothing one. Use as a context manager, or call `close()`."""
    if not (_ENABLED if enabled is None else enabled):
        return _NoBar()
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, leave=False, delay=SHOW_AFTER_S,
                file=sys.stderr, dynamic_ncols=True)


@contextlib.contextmanager
def task(desc: str):
    """Show `desc` and the elapsed time while a step that reports no progress of its own
    (a mesh load, a BVH or Embree build) runs, once it has taken SHOW_AFTER_S."""
    if not _ENABLED:
        yield
        return
    from tqdm import tqdm
    done = threading.Event()

    def tick():
        if done.wait(SHOW_AFTER_S):
            return
        line = tqdm(total=None, desc=desc, bar_format="{desc}: {elapsed}", leave=False,
                    file=sys.stderr)
        try:
            while not done.wait(0.25):
                line.refresh()
        finally:
            line.close()

    thread = threading.Thread(target=tick, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
