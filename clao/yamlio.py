"""YAML with line numbers: mappings and lists remember where each entry was written.

Errors in scene and graph files name the line, so the loader keeps `yaml`'s marks on the
containers it builds (`LDict.key_line(key)`, `LList.item_line(i)`, 1-based).
"""
from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any, Iterable

import yaml

from .errors import UserError


class LDict(dict):
    line: int | None = None

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.key_lines: dict[Any, int] = {}
        self.value_lines: dict[Any, int] = {}

    def key_line(self, key) -> int | None:
        return self.key_lines.get(key, self.line)


class LList(list):
    line: int | None = None

    def __init__(self, *a):
        super().__init__(*a)
        self.item_lines: list[int] = []

    def item_line(self, i: int) -> int | None:
        return self.item_lines[i] if 0 <= i < len(self.item_lines) else self.line


class _Loader(yaml.SafeLoader):
    pass


def _construct_mapping(loader: _Loader, node: yaml.MappingNode) -> LDict:
    out = LDict()
    out.line = node.start_mark.line + 1
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, "a mapping key must be a plain value", key_node.start_mark)
        if key in out:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark)
        out[key] = loader.construct_object(value_node, deep=True)
        out.key_lines[key] = key_node.start_mark.line + 1
        out.value_lines[key] = value_node.start_mark.line + 1
    return out


def _construct_sequence(loader: _Loader, node: yaml.SequenceNode) -> LList:
    out = LList(loader.construct_object(child, deep=True) for child in node.value)
    out.line = node.start_mark.line + 1
    out.item_lines = [child.start_mark.line + 1 for child in node.value]
    return out


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)


def load_text(text: str, file: str, error_cls=UserError) -> Any:
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else None
        problem = exc.problem or exc.context or "invalid YAML"
        raise error_cls(f"not valid YAML: {problem}", file=file, line=line,
                        fix="check indentation, colons and brackets on that line") from None
    except yaml.YAMLError as exc:
        raise error_cls(f"not valid YAML: {exc}", file=file,
                        fix="check the file is YAML text") from None


def load_file(path: str | Path, error_cls=UserError) -> Any:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error_cls("file not found", file=str(path), fix="check the path") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error_cls(f"cannot read the file ({exc.__class__.__name__}: {exc})",
                        file=str(path), fix="give a readable UTF-8 YAML file") from None
    return load_text(text, str(path), error_cls)


def parse_value(text: str) -> Any:
    """A `--set` value: YAML scalars and lists, plus `inf`/`-inf`/`nan` spelled plainly."""
    low = text.strip().lower()
    if low in ("inf", "+inf", "infinity"):
        return float("inf")
    if low in ("-inf", "-infinity"):
        return float("-inf")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    match = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.6)
    return f"did you mean {match[0]!r}?" if match else ""


def check_keys(mapping: LDict, allowed: Iterable[str], *, file: str, what: str,
               error_cls=UserError) -> None:
    allowed = list(allowed)
    for key in mapping:
        if key not in allowed:
            hint = did_you_mean(key, allowed)
            fix = hint or f"use one of: {', '.join(allowed)}"
            raise error_cls(f"unknown key {key!r} in {what}", file=file,
                            line=mapping.key_line(key), fix=fix)
