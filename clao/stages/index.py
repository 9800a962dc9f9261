"""The names of clao's own stages, read from the source of `clao/stages/` without importing it.

A built-in stage is a top-level class decorated with `@register` whose body sets
`name = "family.name"` as a string literal. Reading that with `ast` finds every stage of
every module, however it is written, with no list to keep and no convention tying file
names to stage names (`sao.py` holds two stages). It lets the registry list every name
and import only the module of a stage that is used, so a command does not pay for numba,
Embree or the other stages' imports.

Parsing all the modules takes tens of milliseconds, so the result is cached in
`__pycache__/stage_index.json` beside them, per file, keyed by its modification time and
size as Python's own bytecode cache is; a changed, added or removed file is read again.
Where that folder cannot be written (or Python writes no bytecode), every run parses.
`tests/test_registry.py` checks the index against what importing every module registers.
"""
from __future__ import annotations

import ast
import json
import sys
from dataclasses import dataclass
from pathlib import Path

from ..errors import InternalError

PACKAGE = __name__.rsplit(".", 1)[0]                    # clao.stages
FOLDER = Path(__file__).resolve().parent
CACHE_FORMAT = 1


@dataclass(frozen=True)
class BuiltinStage:
    """Where a built-in stage is defined: its module, class name and source line."""
    name: str
    module: str
    qualname: str
    file: str
    line: int

    @property
    def label(self) -> str:
        return f"{self.module}.{self.qualname}"


def stages_in_source(source: bytes, file: str) -> list[tuple[str, str, int]]:
    """(stage name, class name, line) of each top-level `@register` class of a module."""
    found = []
    for node in ast.parse(source, file).body:
        if isinstance(node, ast.ClassDef) and any(_is_register(d) for d in node.decorator_list):
            name = _literal_name(node)
            if name is None:
                raise InternalError(
                    f"@register class {node.name} sets no `name = \"family.name\"` string",
                    file=file, line=node.lineno,
                    fix="give the class its stage name as a string literal in its body, "
                        "where clao finds it without importing the module")
            found.append((name, node.name, node.lineno))
    return found


def _is_register(decorator: ast.expr) -> bool:
    return (isinstance(decorator, ast.Name) and decorator.id == "register") or \
        (isinstance(decorator, ast.Attribute) and decorator.attr == "register")


def _literal_name(cls: ast.ClassDef) -> str | None:
    for stmt in cls.body:
        if isinstance(stmt, ast.Assign):
            targets, value = stmt.targets, stmt.value
        elif isinstance(stmt, ast.AnnAssign) and stmt.value is not None:
            targets, value = [stmt.target], stmt.value
        else:
            continue
        if any(isinstance(t, ast.Name) and t.id == "name" for t in targets):
            if isinstance(value, ast.Constant) and isinstance(value.value, str):
                return value.value
            return None
    return None


def _module_name(relative: Path) -> str:
    parts = list(relative.with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join([PACKAGE, *parts])


def _source_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*.py") if "__pycache__" not in p.parts)


def builtin_index(folder: Path = FOLDER) -> dict[str, BuiltinStage]:
    """{stage name: where it is defined} for every `@register` class under `folder`."""
    cache_file = folder / "__pycache__" / "stage_index.json"
    cached = _read_cache(cache_file)
    entries, changed = {}, False
    for path in _source_files(folder):
        rel = path.relative_to(folder).as_posix()
        st = path.stat()
        key = [st.st_mtime_ns, st.st_size]
        entry = cached.get(rel)
        if entry is None or entry["key"] != key:
            source = path.read_bytes()
            # a module without the word defines no stage: skip parsing it
            stages = stages_in_source(source, str(path)) if b"register" in source else []
            entry = {"key": key, "stages": stages}
            changed = True
        entries[rel] = entry
    if changed or set(entries) != set(cached):
        _write_cache(cache_file, entries)
    index: dict[str, BuiltinStage] = {}
    for rel, entry in entries.items():
        for name, qualname, line in entry["stages"]:
            stage = BuiltinStage(name, _module_name(Path(rel)), qualname, str(folder / rel),
                                 line)
            old = index.get(name)
            if old is not None:
                raise InternalError(f"stage {name!r} is defined twice: by {old.label} "
                                    f"({old.file}:{old.line}) and by {stage.label}",
                                    file=stage.file, line=line, fix="rename one of them")
            index[name] = stage
    return index


def _read_cache(path: Path) -> dict:
    """The cached entries that are well formed; {} if there is no usable cache."""
    try:
        data = json.loads(path.read_text())
        files = data["files"] if data.get("format") == CACHE_FORMAT else {}
        return {rel: e for rel, e in files.items() if _well_formed(e)}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}                      # absent or unreadable: parse again


def _well_formed(entry) -> bool:
    return isinstance(entry, dict) and isinstance(entry.get("key"), list) \
        and isinstance(entry.get("stages"), list) \
        and all(isinstance(s, list) and len(s) == 3 and isinstance(s[0], str)
                and isinstance(s[1], str) and isinstance(s[2], int) for s in entry["stages"])


def _write_cache(path: Path, entries: dict) -> None:
    if sys.dont_write_bytecode:
        return
    from ..files import write_text_atomic
    try:
        path.parent.mkdir(exist_ok=True)
        # written whole, then renamed: a process running beside this one reads the old
        # cache or the new one, never half of one
        write_text_atomic(path, json.dumps({"format": CACHE_FORMAT, "files": entries}))
    except OSError:
        return                         # a read-only installation: parse every run
