"""A fuzz pass over the two YAML formats: whatever the text, loading ends in success or a
clean `UserError` (exit 2) — never another exception. Mutations of the packaged files
(keys dropped, values swapped for other types, lines cut) and random YAML trees."""
from __future__ import annotations

import string

import yaml
from hypothesis import given
from hypothesis import strategies as st

from clao.errors import UserError
from clao.graph.spec import graph_from_text
from clao.resources import graphs_dir, scenes_dir
from clao.scene import SceneError, load_scene

SCENE_TEXT = (scenes_dir() / "demo.yaml").read_text()
GRAPH_TEXT = (graphs_dir() / "ssao.yaml").read_text()

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True),
                    st.text(string.printable, max_size=12))
trees = st.recursive(scalars, lambda c: st.one_of(
    st.lists(c, max_size=4), st.dictionaries(st.text(string.ascii_lowercase + "_.", max_size=10),
                                             c, max_size=4)), max_leaves=12)


def _mutate(data, path, value):
    """Replace (or, with value=DROP, remove) the element at `path` of a nested structure."""
    if not path or not isinstance(data, (dict, list)) or not data:
        return data if value is DROP else value
    head, rest = path[0], path[1:]
    if isinstance(data, dict):
        key = list(data)[head % len(data)]
        out = dict(data)
        if rest or value is not DROP:
            out[key] = _mutate(data[key], rest, value)
        else:
            del out[key]
        return out
    if isinstance(data, list):
        i = head % len(data)
        out = list(data)
        if rest or value is not DROP:
            out[i] = _mutate(data[i], rest, value)
        else:
            del out[i]
        return out


DROP = object()


def _scene_ok_or_clean(text, tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text(text)
    try:
        load_scene(p)
    except SceneError:
        pass


def _graph_ok_or_clean(text):
    try:
        graph_from_text(text, "g.yaml")
    except UserError:
        pass


@given(path=st.lists(st.integers(0, 50), min_size=1, max_size=4),
       value=st.one_of(st.just(DROP), trees))
def test_scene_mutations(tmp_path_factory, path, value):
    data = _mutate(yaml.safe_load(SCENE_TEXT), path, value)
    _scene_ok_or_clean(yaml.safe_dump(data), tmp_path_factory.mktemp("s"))


@given(path=st.lists(st.integers(0, 50), min_size=1, max_size=4),
       value=st.one_of(st.just(DROP), trees))
def test_graph_mutations(path, value):
    data = _mutate(yaml.safe_load(GRAPH_TEXT), path, value)
    _graph_ok_or_clean(yaml.safe_dump(data))


@given(cut=st.integers(0, len(GRAPH_TEXT)), junk=st.text(string.printable, max_size=8))
def test_graph_text_cuts(cut, junk):
    _graph_ok_or_clean(GRAPH_TEXT[:cut] + junk + GRAPH_TEXT[cut:])


@given(cut=st.integers(0, len(SCENE_TEXT)), junk=st.text(string.printable, max_size=8))
def test_scene_text_cuts(tmp_path_factory, cut, junk):
    _scene_ok_or_clean(SCENE_TEXT[:cut] + junk + SCENE_TEXT[cut:], tmp_path_factory.mktemp("c"))


@given(tree=trees)
def test_random_trees(tmp_path_factory, tree):
    text = yaml.safe_dump(tree)
    _graph_ok_or_clean(text)
    _scene_ok_or_clean(text, tmp_path_factory.mktemp("r"))
