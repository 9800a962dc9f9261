"""Write docs/reference.md, the stage, graph and scene reference, from the code itself.

    python docs/gen_reference.py            # rewrite docs/reference.md
    python docs/gen_reference.py --check    # exit 1 if docs/reference.md is out of date

Everything in that page comes from clao: each stage's name, description, ports and pydantic
parameter model (types, defaults, ranges, tuning ranges, roles, descriptions) from the
registry; each packaged graph from `graphs/*.yaml`; each packaged scene from `scenes/`.
Only clao's own stages are listed (not those of plugins installed beside it).
`tests/test_docs.py` checks that the committed page equals this script's output, so a new
stage, port, parameter or graph fails the tests until the page is regenerated.
"""
from __future__ import annotations

import argparse
import math
import sys
import typing
from pathlib import Path

HERE = Path(__file__).resolve().parent
TARGET = HERE / "reference.md"
ROOT = HERE.parent

KIND_TEXT = {"scalar": "H×W", "vec2": "H×W×2", "vec3": "H×W×3", "mip": "MIP chain"}
PNG_TEXT = {"unit": "grey [0, 1]", "color": "sRGB", "normal": "n/2 + 0.5",
            "range": "normalised over its range",
            "motion": "0.5 + m / (2 max|m|) in red (x) and green (y)"}
ROLE_TEXT = {"ao_radius": "AO radius", "length": "length (world units)", "seed": "seed"}


def _code(value) -> str:
    return f"`{value}`"


def _value(v) -> str:
    """A parameter value as it is written in YAML."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return str(v)


def type_text(annotation) -> str:
    """`int`, `float`, `low | medium`, `int or null`, `list of 3 float`..."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Literal:
        return " | ".join(_value(a) for a in args)
    if args and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return " or ".join(type_text(a) for a in rest) + " or null"
    if origin in (list, tuple):
        return f"list of {type_text(args[0])}" if args else "list"
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation)


def range_text(field) -> str:
    """The checks pydantic applies: bounds, finiteness, lengths."""
    parts = []
    for m in field.metadata:
        for attr, sign in (("ge", "≥"), ("gt", ">"), ("le", "≤"), ("lt", "<")):
            bound = getattr(m, attr, None)
            if bound is not None:
                parts.append(f"{sign} {_value(round(bound, 6) if isinstance(bound, float) else bound)}")
        if getattr(m, "allow_inf_nan", None) is False:
            parts.append("finite")
    low = [m.min_length for m in field.metadata if getattr(m, "min_length", None) is not None]
    high = [m.max_length for m in field.metadata if getattr(m, "max_length", None) is not None]
    if high:
        parts.append(f"{high[0]} items" if low == high else
                     f"{low[0] if low else 0} to {high[0]} items")
    elif low:
        parts.append("not empty" if low[0] == 1 else f"at least {low[0]} items")
    return ", ".join(parts)


def default_text(field) -> str:
    from pydantic_core import PydanticUndefined
    if field.default_factory is not None:
        return _code(_value(field.default_factory()))
    if field.default is PydanticUndefined:
        return "required"
    return _code(_value(field.default))


def tune_text(space: dict | None) -> str:
    if not space:
        return ""
    if "choices" in space:
        return ", ".join(_value(c) for c in space["choices"])
    text = f"{_value(space['low'])} – {_value(space['high'])}"
    return text + " (log)" if space.get("log") else text


def _cell(text: str) -> str:
    return (text or "").replace("|", "\\|").replace("\n", " ")


def builtin_stages() -> list:
    from clao.stages import get_stage, stage_names, stage_owner
    return [get_stage(n) for n in stage_names() if stage_owner(n) == "clao"]


def module_path(cls) -> str:
    return cls.__module__.replace(".", "/") + ".py"


def stage_section(cls) -> list[str]:
    from clao.stages.base import param_roles, tuning_space
    where = "on the host" if cls.on_host else "on the OpenCL device"
    doc = cls.doc[:1].upper() + cls.doc[1:]
    lines = [f"### `{cls.name}`", "", f"{doc}.", "",
             f"Runs {where}" + ("; traces the scene's geometry, so it needs a G-buffer "
                                "rendered from a scene (not `gbuffer.load`)"
                                if cls.needs_scene and cls.family() != "gbuffer" else "")
             + f". Defined in `{module_path(cls)}`.", ""]
    if cls.inputs:
        lines += ["| input | shape | required | what |", "|---|---|---|---|"]
        for name, port in cls.inputs.items():
            size = f" ({port.resolution} resolution)" if port.resolution else ""
            lines.append(f"| `{name}` | {KIND_TEXT[port.kind]}{size} | "
                         f"{'no' if port.optional else 'yes'} | {_cell(port.doc)} |")
        lines.append("")
    lines += ["| output | shape | PNG | what |", "|---|---|---|---|"]
    for name, port in cls.outputs.items():
        doc = port.doc + (" (optional: made only when its parameters or inputs ask)"
                          if port.optional else "")
        lines.append(f"| `{name}` | {KIND_TEXT[port.kind]} | {PNG_TEXT[port.png_encoding]} | "
                     f"{_cell(doc)} |")
    lines.append("")

    fields = cls.Params.model_fields
    if fields:
        roles = param_roles(cls.Params)
        space = tuning_space(cls.Params)
        lines += ["| parameter | type | default | valid | tuned over | role | what |",
                  "|---|---|---|---|---|---|---|"]
        for name, field in fields.items():
            lines.append(f"| `{name}` | {_cell(type_text(field.annotation))} | "
                         f"{default_text(field)} | {_cell(range_text(field))} | "
                         f"{_cell(tune_text(space.get(name)))} | "
                         f"{ROLE_TEXT.get(roles.get(name), '')} | "
                         f"{_cell(field.description or '')} |")
    else:
        lines.append("No parameters.")
    lines.append("")
    if cls.state:          # after the parameters: the tables above keep their order
        lines += ["Keeps across frames (its declared `state`, alive for a whole `--frames` "
                  "sequence):", "", "| state | shape | what |", "|---|---|---|"]
        for name, port in cls.state.items():
            lines.append(f"| `{name}` | {KIND_TEXT[port.kind]} | {_cell(port.doc)} |")
        lines.append("")
    return lines


def graph_section(name: str) -> list[str]:
    from clao.graph.spec import load_graph
    g = load_graph(name)
    about = g.description[:1].upper() + g.description[1:]
    lines = [f"### `{name}`", "", f"{about}. File: `graphs/{name}.yaml`.", "",
             "| node | stage | inputs | parameters set in the graph |", "|---|---|---|---|"]
    for node, spec in g.nodes.items():
        inputs = ", ".join(f"{p} ← {n}.{q}" for p, (n, q) in spec.inputs.items())
        params = ", ".join(f"{k}: {_value(v)}" for k, v in spec.params.items())
        lines.append(f"| `{node}` | `{spec.stage}` | {_cell(inputs)} | {_cell(params)} |")
    lines += ["", "Outputs: " + ", ".join(f"`{o}` ← `{n}.{p}`"
                                         for o, (n, p) in g.outputs.items()) + ".", ""]
    if g.tune:
        lines += ["Tuning narrowed by the graph: " + ", ".join(
            f"`{k}`: {_value(v)}" for k, v in g.tune.items()) + ".", ""]
    return lines


def scene_rows() -> list[str]:
    from clao.resources import packaged_names, resolve_named
    from clao.scene import load_scene
    from clao.yamlio import load_file
    lines = ["| scene | what | image | objects | cameras |", "|---|---|---|---|---|"]
    for name in packaged_names("scenes"):
        data = load_file(resolve_named("scenes", name))      # for its `description:`
        s = load_scene(name)
        lines.append(f"| `{name}` | {_cell(str(data.get('description') or ''))} | "
                     f"{s.width}×{s.height} | {len(s.objects)} | {len(s.cameras)} |")
    return lines


def render() -> str:
    from clao.resources import packaged_names
    stages = builtin_stages()
    families = {}
    for cls in stages:
        families.setdefault(cls.family(), []).append(cls)
    out = ["<!-- Generated by docs/gen_reference.py from clao's stage registry, graphs/ and "
           "scenes/. Do not edit: run `python docs/gen_reference.py`. -->", "",
           "# Stage, graph and scene reference", "",
           "Every stage clao registers, with its ports and parameters; every packaged graph "
           "and scene. A graph node's `params:` and `--set NODE.PARAM=VALUE` take these "
           "parameters (values parse as YAML: `inf`, `null`, `[1, 2]`); anything else is "
           "an error that names the line. *valid* is what the parameter model accepts; "
           "*tuned over* is the range `clao tune` searches and `--grid NODE.PARAM=auto` "
           "samples (never the AO radius or a seed); *role* is what sweeps and tuning "
           "read: the *AO radius* is the distance that defines what the AO estimates (the "
           "reference's `max_distance` is set to it). Shapes are of an H×W image; a MIP "
           "chain is a list of levels, level k of (H>>k)×(W>>k). Conventions (spaces, "
           "units, AO as accessibility) are in [conventions.md](conventions.md).", "",
           "## Stages", ""]
    for family in ("gbuffer", "ao", "filter", "shade"):
        names = ", ".join(f"[`{c.name}`](#{c.name.replace('.', '')})"
                          for c in families.get(family, []))
        out.append(f"- `{family}`: {names}")
    out.append("")
    for family in ("gbuffer", "ao", "filter", "shade"):
        for cls in families.get(family, []):
            out += stage_section(cls)
    out += ["## Packaged graphs", "",
            "`--graph NAME` takes these names (or a path to a graph YAML). Each packaged "
            "graph's G-buffer node is `gbuffer`.", ""]
    for name in packaged_names("graphs"):
        out += graph_section(name)
    out += ["## Packaged scenes", "", "`SCENE` takes these names (or a path).", ""]
    out += scene_rows()
    out.append("")
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--check", action="store_true",
                   help="exit 1 if docs/reference.md differs from what the code says")
    args = p.parse_args(argv)
    text = render()
    if args.check:
        if TARGET.read_text(encoding="utf-8") != text:
            print(f"{TARGET} is out of date: run python docs/gen_reference.py",
                  file=sys.stderr)
            return 1
        return 0
    TARGET.write_text(text, encoding="utf-8")
    print(f"wrote {TARGET}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
