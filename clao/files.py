"""Writing a file atomically: under a temporary name beside it, then renamed over it.

A reader (another process, a later run, `clao report`) sees the old file or the new one,
never half of one, and a failure while writing (an exception, a full disk, Ctrl-C) leaves
the old file, or none, and no temporary file behind. Every file clao writes goes through
`write_atomic`: run outputs and report.json, bench.json, sweep files, report.html, tune's
files, the reference cache, the device probe cache and the stage index cache. Standard
library only, so the light modules (the stage index) can use it.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable

# the process's umask, read once (setting it is the only way to read it): what the file's
# mode would be had it been opened with open(), which mkstemp's 0600 is not
_UMASK = os.umask(0)
os.umask(_UMASK)


def write_atomic(path: str | Path, write: Callable[[str], object]) -> Path:
    """Write `path` by calling `write(tmp)` with the name of a new temporary file in the same
    folder, then renaming it to `path` (the folder must exist). The file gets the mode
    open() would give it. On any exception the temporary file is removed and the exception
    raised; `path` is then as it was."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    """`write_atomic` of a UTF-8 text."""
    return write_atomic(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def store_json_entry(path: str | Path, key: str, value) -> None:
    """Set `key` of the JSON object in `path` (a cache file; created, or replaced where it
    is unreadable) and write it back atomically; a read-only cache is left as it is."""
    import json
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        data = data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        data = {}
    data[key] = value
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps(data, indent=1, sort_keys=True))
    except OSError:
        pass
