"""docs/ and README against the code: the user's contract lists only what exists, and
everything that exists is listed.

- docs/reference.md is what docs/gen_reference.py makes from the stage registry, graphs/ and
  scenes/, and it names every built-in stage, parameter and packaged graph;
- docs/cli.md's flag tables equal each command's argparse flags;
- docs/scene-format.md, docs/graph-format.md and the sweep-file table name every key of the
  models and key lists that validate those files, and no other; their examples validate;
- docs/outputs.md's report.json and bench.json keys are those of a real run, its sweep.csv
  columns those the code writes; docs/python-api.md's arguments are the signatures';
- what docs/README.md lists as not yet implemented is indeed absent, and no other page names
  a stage, graph or flag that does not exist;
- every relative link resolves, README's architecture table names every module of clao/ and
  every kernel file, and no comment or docstring cites an internal tracker.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import inspect
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def _gen_reference():
    spec = importlib.util.spec_from_file_location("gen_reference", DOCS / "gen_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _section(md: str, heading: str) -> str:
    """The text under the heading whose title is `heading` (a `#`-line's text), up to the
    next heading of the same or a higher level."""
    lines = md.splitlines()
    for i, line in enumerate(lines):
        m = re.match(r"^(#+) (.*)$", line)
        if m and m.group(2).strip() == heading:
            level = len(m.group(1))
            body = []
            for nxt in lines[i + 1:]:
                n = re.match(r"^(#+) ", nxt)
                if n and len(n.group(1)) <= level:
                    break
                body.append(nxt)
            return "\n".join(body)
    raise AssertionError(f"no heading {heading!r}")


def _tables(text: str) -> list[list[str]]:
    """The first cells of each markdown table's body rows, table by table."""
    tables, current = [], None
    for line in text.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            if current is None:
                current = {"head": cells, "rows": []}
            elif set("".join(cells)) <= set("-: "):
                continue
            else:
                current["rows"].append(cells[0])
        elif current is not None:
            tables.append(current["rows"])
            current = None
    if current is not None:
        tables.append(current["rows"])
    return tables


def _ticked(cell: str) -> list[str]:
    return re.findall(r"`([^`]+)`", cell)


def _table_keys(text: str, index: int = 0) -> set[str]:
    """The backticked names in the first column of the `index`-th table of `text`."""
    return {name for cell in _tables(text)[index] for name in _ticked(cell)}


def _code_blocks(md: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", md, flags=re.S)


# ---- docs/reference.md: generated from the registry ----------------------------------------
def test_reference_is_what_the_generator_makes():
    assert _text(DOCS / "reference.md") == _gen_reference().render(), \
        "docs/reference.md is out of date: run `python docs/gen_reference.py`"


def test_generated_blocks_are_what_the_generator_makes():
    """README's tables of AO techniques and of stage modules, and hard_cases.md's table of
    the suite's techniques, are generated from the registry and the packaged graphs: a new
    stage or graph fails here, naming the file, until the generator runs."""
    gen = _gen_reference()
    for path, text in gen.outputs().items():
        assert _text(path) == text, \
            f"{path.relative_to(ROOT)} is out of date: run `python docs/gen_reference.py`"


def test_reference_names_every_stage_parameter_and_graph():
    """Parsed back from the page, independently of the generator: the stage headings, each
    stage's parameter table and the packaged graphs are exactly the registry's."""
    from clao.resources import packaged_names
    from clao.stages import get_stage, stage_names, stage_owner
    md = _text(DOCS / "reference.md")
    builtin = {n for n in stage_names() if stage_owner(n) == "clao"}
    stages_md = _section(md, "Stages")
    documented = set(re.findall(r"^### `([a-z]+\.[a-z_0-9]+)`$", stages_md, flags=re.M))
    assert documented == builtin, (f"undocumented: {sorted(builtin - documented)}; "
                                   f"not stages: {sorted(documented - builtin)}")
    for name in builtin:
        section = _section(stages_md, f"`{name}`")
        tables = _tables(section)
        heads = re.findall(r"^\| (input|output|parameter) \|", section, flags=re.M)
        by_head = dict(zip(heads, tables))
        cls = get_stage(name)
        assert {k for c in by_head.get("parameter", []) for k in _ticked(c)} == \
            set(cls.Params.model_fields), name
        assert {k for c in by_head.get("input", []) for k in _ticked(c)} == set(cls.inputs), name
        assert {k for c in by_head["output"] for k in _ticked(c)} == set(cls.outputs), name
    graphs = set(re.findall(r"^### `([a-z_0-9]+)`$", _section(md, "Packaged graphs"),
                            flags=re.M))
    assert graphs == set(packaged_names("graphs"))
    scenes = _table_keys(_section(md, "Packaged scenes"))
    assert scenes == set(packaged_names("scenes"))


def test_every_builtin_parameter_and_port_says_what_it_is():
    """The reference prints each parameter's and port's own description: none is empty."""
    from clao.stages import get_stage, stage_names, stage_owner
    missing = []
    for name in stage_names():
        if stage_owner(name) != "clao":
            continue
        cls = get_stage(name)
        missing += [f"{name} param {p}" for p, f in cls.Params.model_fields.items()
                    if not f.description]
        missing += [f"{name} port {p}" for p, port in {**cls.inputs, **cls.outputs}.items()
                    if not port.doc]
        if not cls.doc:
            missing.append(f"{name} doc")
    assert not missing, missing


# ---- docs/cli.md: every command's flags ---------------------------------------------------------
def _parsers():
    """{"clao render": parser, ..., "clao graph show": parser, "clao": the top parser}."""
    from clao.cli import build_parser
    found = {}

    def walk(prefix, p):
        found[prefix] = p
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    walk(f"{prefix} {name}", child)
    walk("clao", build_parser())
    return found


def _flags(parser) -> set[str]:
    return {s for a in parser._actions for s in a.option_strings
            if s.startswith("--") and s != "--help"}


def _all_flags() -> set[str]:
    return set().union(*(_flags(p) for p in _parsers().values())) | _worker_flags()


def _worker_flags() -> set[str]:
    import contextlib
    import io

    from clao.evidence.cluster import worker_main
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        worker_main(["--help"])
    return set(re.findall(r"(--[a-z][a-z-]*)", out.getvalue())) - {"--help"}


def _documented_flags(section: str) -> set[str]:
    return {f for cell in _tables(section)[0] for f in re.findall(r"--[a-z][a-z-]*", cell)}


def test_cli_documents_every_command_with_exactly_its_flags():
    cli = _text(DOCS / "cli.md")
    commands = {k: p for k, p in _parsers().items()
                if k != "clao" and not any(isinstance(a, argparse._SubParsersAction)
                                           for a in p._actions)}
    for command, parser in commands.items():
        documented = _documented_flags(_section(cli, f"`{command}`"))
        assert documented == _flags(parser), (
            f"{command}: undocumented {sorted(_flags(parser) - documented)}, "
            f"documented but absent {sorted(documented - _flags(parser))}")
    assert _documented_flags(_section(cli, "Global options")) == _flags(_parsers()["clao"])
    assert _documented_flags(_section(cli, "`clao-worker`")) == _worker_flags()
    usage = _code_blocks(cli, "")[0]
    for command in commands:
        assert re.search(rf"^{command}\b", usage, flags=re.M), f"{command} not in the synopsis"


def test_cli_documents_every_environment_variable_clao_reads():
    """Every `CLAO_*` variable the package reads (os.environ) is in cli.md's table."""
    read = set()
    for path in (ROOT / "clao").rglob("*.py"):
        read |= set(re.findall(r"environ(?:\.get)?\(\s*[\"'](CLAO_[A-Z_]+)", _text(path)))
        read |= set(re.findall(r"environ\[[\"'](CLAO_[A-Z_]+)", _text(path)))
    table = _table_keys(_section(_text(DOCS / "cli.md"), "Environment variables"))
    assert read and read <= table, sorted(read - table)


# ---- file formats --------------------------------------------------------------------------
def _models_under(model) -> set:
    """Every pydantic model reachable from `model`'s fields (itself included)."""
    import typing

    from pydantic import BaseModel
    seen = {model}

    def visit(ann):
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            if ann not in seen:
                seen.add(ann)
                for f in ann.model_fields.values():
                    visit(f.annotation)
            return
        for arg in typing.get_args(ann):
            visit(arg)
    for f in model.model_fields.values():
        visit(f.annotation)
    return seen


def test_scene_format_names_every_key_of_every_scene_model():
    from clao import scene
    md = _text(DOCS / "scene-format.md")
    sections = {"Top-level keys": scene.SceneSpec, "`camera:`": scene.CameraSpec,
                "`image:`": scene.ImageSpec, "`objects:`": scene.ObjectSpec,
                "`transform:`": scene.TransformSpec, "`material:`": scene.MaterialSpec,
                "`lights:`": scene.LightSpec, "`effects:`": scene.EffectsSpec}
    assert set(sections.values()) == _models_under(scene.SceneSpec), \
        "a scene model without a section in docs/scene-format.md"
    for heading, model in sections.items():
        assert _table_keys(_section(md, heading)) == set(model.model_fields), heading


def test_graph_format_and_sweep_files_name_every_key():
    from clao.evidence.sweep import SWEEP_KEYS
    from clao.graph.spec import GRAPH_KEYS, NODE_KEYS
    md = _text(DOCS / "graph-format.md")
    assert _table_keys(_section(md, "Top-level keys")) == set(GRAPH_KEYS)
    assert _table_keys(_section(md, "Nodes")) == set(NODE_KEYS)
    sweep = _section(_text(DOCS / "cli.md"), "Sweep files")
    assert _table_keys(sweep) == set(SWEEP_KEYS)


def test_the_examples_of_the_formats_are_valid(tmp_path, capsys):
    import trimesh

    from clao.cli import main
    scene_text = _code_blocks(_text(DOCS / "scene-format.md"), "yaml")[0]
    graph_text = _code_blocks(_text(DOCS / "graph-format.md"), "yaml")[0]
    sweep_text = _code_blocks(_section(_text(DOCS / "cli.md"), "Sweep files"), "yaml")[0]
    trimesh.creation.box().export(tmp_path / "box.obj")
    (tmp_path / "my_scene.yaml").write_text(scene_text.replace("models/bunny.obj", "box.obj"))
    (tmp_path / "my_graph.yaml").write_text(graph_text)
    (tmp_path / "sweep.yaml").write_text(sweep_text)
    files = [str(tmp_path / f) for f in ("my_scene.yaml", "my_graph.yaml", "sweep.yaml")]
    assert main(["validate", *files]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "valid scene" in out and "valid graph" in out and "valid sweep file" in out


def test_errors_point_at_pages_that_exist(tmp_path, capsys):
    """A fix that says where to read a file format names a page of docs/ (and a heading of
    it, after a comma) that exists; no message points outside the repository."""
    from clao import errors
    from clao.cli import main
    for name in ("SCENE_FORMAT", "GRAPH_FORMAT", "SWEEP_FORMAT", "FILE_FORMATS"):
        where = getattr(errors, name)
        m = re.fullmatch(r"see (docs/[\w-]+\.md)(?:, (.+))?", where)
        assert m and (ROOT / m.group(1)).is_file(), where
        if m.group(2):
            _section(_text(ROOT / m.group(1)), m.group(2))
    for path in (ROOT / "clao").rglob("*.py"):
        assert "SPEC.md" not in _text(path) and "../shared" not in _text(path), path
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert main(["validate", str(empty)]) == 2
    assert "docs/scene-format.md" in capsys.readouterr().err


# ---- docs/outputs.md against real runs -----------------------------------------------------------
OPTIONAL_REPORT_KEYS = {"extra_files"}          # only for a bare mesh
OPTIONAL_STAGE_KEYS: set[str] = set()


def test_report_json_keys_are_those_a_render_writes(tmp_path):
    import json

    import clao
    clao.render("demo", size=(16, 8), outputs=["gbuffer.depth"], device="cpu",
                out_dir=tmp_path)
    report = json.loads((tmp_path / "report.json").read_text())
    section = _section(_text(DOCS / "outputs.md"), "`report.json`")
    top, stage = _table_keys(section, 0), _table_keys(section, 1)
    assert set(report) <= top and top - set(report) == OPTIONAL_REPORT_KEYS, \
        (sorted(set(report) - top), sorted(top - set(report)))
    entry = report["stages"][0]
    assert set(entry) <= stage and stage - set(entry) <= OPTIONAL_STAGE_KEYS, \
        (sorted(set(entry) - stage), sorted(stage - set(entry)))
    device = _section(_text(DOCS / "outputs.md"), "`report.json`").split("| `device` |")[1]
    for key in report["device"]:
        assert f"`{key}`" in device.split("\n", 1)[0], f"device.{key}"


def test_bench_json_keys_are_those_a_bench_writes(tmp_path):
    from clao.benchmark import run_bench
    graph = tmp_path / "gbuffer_only.yaml"
    graph.write_text("nodes: {gbuffer: {stage: gbuffer.embree}}\n"
                     "outputs: {depth: gbuffer.depth}\n")
    rows = run_bench(["demo"], [str(graph)], devices="cpu", sizes=["8x4"], runs=1,
                     out_dir=tmp_path / "bench", echo=lambda *a: None, plot=False)
    documented = _table_keys(_section(_text(DOCS / "outputs.md"), "`clao bench`"), 1)
    assert set(rows[0]) == documented, (sorted(set(rows[0]) - documented),
                                        sorted(documented - set(rows[0])))


def test_sweep_csv_columns_are_those_the_code_writes():
    from clao.evidence.sweep import CSV_COLUMNS
    text = _section(_text(DOCS / "outputs.md"), "`clao sweep`")
    paragraph = text.split("Columns of `sweep.csv`, in order:", 1)[1].split("\n\n", 1)[0]
    columns = [c for c in _ticked(paragraph) if c not in ("ssao.samples", "ms:NODE")]
    assert columns == list(CSV_COLUMNS)


# ---- docs/python-api.md against the signatures ------------------------------------------------
def test_python_api_documents_exactly_the_arguments():
    import clao
    md = _text(DOCS / "python-api.md")
    for name, fn in (("clao.render", clao.render), ("clao.sweep", clao.sweep)):
        documented = _table_keys(_section(md, f"`{name}`" if name == "clao.render" else
                                          "`clao.sweep` and `clao.load_sweep`"))
        assert documented == set(inspect.signature(fn).parameters), name
        signature = re.sub(r"\s+", " ", md.split(f"`{name}(", 1)[1].split("`", 1)[0])
        for param in inspect.signature(fn).parameters:
            assert re.search(rf"\b{param}\b", signature), f"{name}: {param} not in its synopsis"
    fields = {f.name for f in dataclasses.fields(clao.Result)}
    assert _table_keys(_section(md, "`clao.Result`")) == fields
    for name in clao.__all__:
        assert f"clao.{name}" in md or f"`{name}`" in md, name


# ---- what is not there yet, and nothing else that is not there ----------------------------------
def _not_yet(md: str | None = None) -> str:
    return _section(md or _text(DOCS / "README.md"), "Not yet implemented")


def test_what_is_listed_as_not_yet_implemented_is_absent():
    """If one of these lands, move it from the list into the page that documents it."""
    from clao import scene
    from clao.resources import packaged_names
    from clao.stages import get_stage, has_stage
    text = _not_yet()
    parsers = _parsers()
    pairs = re.findall(r"`(clao [a-z]+(?: show)?) (--[a-z][a-z-]*)`", text)
    assert pairs or not re.search(r"`clao [a-z]+ --", text)    # the pattern finds them all
    for command, flag in pairs:
        assert flag not in _flags(parsers[command]), f"{command} {flag} exists now"
    stages = _ticked(re.search(r"^- Stages: (.*)$", text, flags=re.M).group(1))
    assert stages and not [s for s in stages if has_stage(s)]
    graphs_line = re.search(r"^- Packaged graphs: (.*)$", text, flags=re.M).group(1)
    graphs = _ticked(graphs_line)
    assert graphs and not set(graphs) & set(packaged_names("graphs"))
    # the parameters, ports and keys named
    with pytest.raises(ValueError):
        get_stage("filter.sao_blur").Params(radius=0)
    assert "motion" not in get_stage("gbuffer.embree").outputs
    assert "camera_path" not in scene.SceneSpec.model_fields
    assert not {"projection", "jitter", "matrix"} & set(scene.CameraSpec.model_fields)
    assert "--metric" in _flags(parsers["clao tune"])       # tune has it, without flip


def _docs_pages() -> list[Path]:
    return [README, *sorted(DOCS.glob("*.md"))]


def _outside_not_yet(path: Path) -> str:
    text = _text(path)
    if path == DOCS / "README.md":
        text = text.replace(_not_yet(text), "")
    return text


def test_the_docs_name_only_flags_that_exist():
    known = _all_flags() | {"--help", "--port", "--nthreads"}   # and dask's own two
    for path in _docs_pages():
        named = set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", _outside_not_yet(path)))
        assert named <= known, f"{path.name}: {sorted(named - known)}"


def test_the_docs_name_only_stages_and_graphs_that_exist():
    from clao.graph.spec import load_graph
    from clao.resources import packaged_names
    from clao.stages import stage_names
    graphs = set(packaged_names("graphs"))
    node_ports = {f"{n}.{p}" for g in graphs for n, s in load_graph(g).nodes.items()
                  for p in s.stage_cls.outputs}
    allowed = set(stage_names()) | node_ports | {"ao.crease"}   # the example plugin's stage
    files = (".npy", ".png", ".npz", ".json", ".yaml", ".csv", ".md", ".cl", ".h")
    for path in _docs_pages():
        text = _outside_not_yet(path)
        named = {t for t in re.findall(r"`((?:ao|filter|gbuffer|shade)\.[a-z_0-9]+)`", text)
                 if not t.endswith(files)}
        named |= set(re.findall(r"stage: ((?:ao|filter|gbuffer|shade)\.[a-z_0-9]+)", text))
        assert named <= allowed, f"{path.name}: {sorted(named - allowed)}"
        for graph in re.findall(r"--graph ([a-z][a-z_0-9]*)\b(?![./])", text):
            assert graph in graphs, f"{path.name}: --graph {graph}"


# ---- links and the index -------------------------------------------------------------------------
def _slug(heading: str) -> str:
    """GitHub's anchor for a heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _anchors(md: str) -> set[str]:
    out, seen = set(), {}
    for heading in re.findall(r"^#+ (.*)$", re.sub(r"```.*?```", "", md, flags=re.S),
                              flags=re.M):
        s = _slug(heading)
        n = seen.get(s, 0)
        seen[s] = n + 1
        out.add(s if n == 0 else f"{s}-{n}")
    return out


def test_every_relative_link_resolves():
    broken = []
    for path in _docs_pages():
        text = re.sub(r"```.*?```", "", _text(path), flags=re.S)
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+:", target):
                continue
            file, _, anchor = target.partition("#")
            dest = (path.parent / file).resolve() if file else path
            if not dest.exists():
                broken.append(f"{path.name}: {target}")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(_text(dest)):
                broken.append(f"{path.name}: {target} (no such heading)")
    assert not broken, broken


def test_the_index_links_every_page_and_readme_links_the_index():
    index = _text(DOCS / "README.md")
    for page in DOCS.glob("*.md"):
        if page.name != "README.md":
            assert f"]({page.name})" in index, page.name
    readme = _text(README)
    assert "](docs/README.md)" in readme
    assert "SPEC.md" not in readme
    assert "../shared/" not in readme.replace(_section(readme, "Set-up: two commands"), ""), \
        "README may name ../shared/ only for the tests' meshes, in its set-up section"
    for command in ("clao render", "clao devices", "clao graph show", "clao validate",
                    "clao bench", "clao sweep", "clao report", "clao tune"):
        assert command in readme, command


# ---- README's architecture table ---------------------------------------------------------------
def _cells(text: str) -> list[str]:
    """Every cell of every markdown table's body rows in `text`."""
    cells = []
    for line in text.splitlines():
        if line.startswith("|"):
            row = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            if not set("".join(row)) <= set("-: "):
                cells += row
    return cells


def _architecture_paths() -> set[str]:
    """Paths the section's tables name (the hand-written one, and the generated one of stage
    modules, kernels and twins): a backticked path with a `/` sets the folder for the bare
    file names after it in the same cell (`clao/graph/spec.py`, `plan.py` →
    clao/graph/plan.py)."""
    section = _section(_text(README), "Architecture")
    named = set()
    for cell in _cells(section):
        folder = None
        for token in _ticked(cell):
            if "/" in token:
                named.add(token.rstrip("/"))
                folder = token if token.endswith("/") else token.rsplit("/", 1)[0] + "/"
            elif folder:
                named.add(folder + token)
    return named


def test_readme_architecture_names_every_module_and_kernel():
    named = _architecture_paths()
    missing_files = sorted(p for p in named if not (ROOT / p).exists())
    assert not missing_files, f"named in README's architecture table but absent: {missing_files}"
    modules = {p.relative_to(ROOT).as_posix() for p in (ROOT / "clao").rglob("*.py")
               if "__pycache__" not in p.parts}
    kernels = {p.relative_to(ROOT).as_posix() for p in (ROOT / "kernels").iterdir()
               if p.suffix in (".cl", ".h")}
    unnamed = sorted((modules | kernels) - named)
    assert not unnamed, f"not named in README's architecture table: {unnamed}"


# ---- no internal tracker citations ---------------------------------------------------------------
# built from pieces so that this file does not match itself
_TRACKER = re.compile("|".join([r"\biss" + r"ues? #?\d", r"(?<![\w-])it" + r"em \d",
                                r"\biss" + r"ue's\b", r"\bthe iss" + r"ue\b"]), re.I)


def test_no_comment_or_docstring_cites_an_internal_tracker():
    """Code says the reason itself (a paper, an equation, a measurement), not a tracker's
    item number, which a reader of the repository cannot open."""
    hits = []
    for folder in ("clao", "kernels", "tests", "graphs", "scenes", "examples", "docs"):
        for path in (ROOT / folder).rglob("*"):
            if path.suffix not in (".py", ".cl", ".h", ".yaml", ".md", ".toml", ".sh") or \
                    "__pycache__" in path.parts:
                continue
            for k, line in enumerate(_text(path).splitlines(), 1):
                if _TRACKER.search(line):
                    hits.append(f"{path.relative_to(ROOT)}:{k}: {line.strip()}")
    for k, line in enumerate(_text(README).splitlines(), 1):
        if _TRACKER.search(line):
            hits.append(f"README.md:{k}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_the_tracker_pattern_catches_what_it_should():
    for cited in ("(iss" "ue 9 it" "em 8)", "iss" "ue 7", "the iss" "ue's flat-floor tolerance",
                  "It" "em 14: stderr.png", "see the iss" "ue"):
        assert _TRACKER.search(cited), cited
    for fine in ("--pixels-per-item 1,8", "SSAO_PIXELS_PER_ITEM 8", "an issue with PoCL"):
        assert not _TRACKER.search(fine), fine
