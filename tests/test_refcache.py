"""The reference cache: keyed by everything the AO depends on and nothing else."""
from __future__ import annotations

import importlib.util
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from clao.evidence.reference import (REFERENCE_STAGES, ReferenceCache, ReferenceRequest,
                                     cache_dir, estimator_sources, estimator_version,
                                     get_reference, reference_key)
from clao.scene import load_scene

OBJ = """# a tetrahedron
v 0.0 0.0 0.0
v 1.0 0.0 0.0
v 0.0 1.0 0.0
v 0.0 0.0 1.0
f 1 3 2
f 1 2 4
f 1 4 3
f 2 3 4
"""

SCENE = """camera: {position: [2.0, 1.5, 3.0], look_at: [0.2, 0.2, 0.2], up: [0, 1, 0], fov_y: 50,
         near: 0.05, far: 100}
image: {width: 24, height: 16}
objects:
  - mesh: tet.obj
    transform: {translate: [0, 0.01, 0], rotate: [0, 10, 0]}
    material: {albedo: [0.8, 0.2, 0.2]}
  - {primitive: plane, size: [6, 6], material: {albedo: [0.7, 0.7, 0.7]}}
lights:
  - {type: directional, direction: [-0.5, -1.0, -0.6], intensity: 0.8}
"""

# the same scene with every mapping's keys in another order
REORDERED = """lights:
  - {intensity: 0.8, direction: [-0.5, -1.0, -0.6], type: directional}
objects:
  - material: {albedo: [0.8, 0.2, 0.2]}
    transform: {rotate: [0, 10, 0], translate: [0, 0.01, 0]}
    mesh: tet.obj
  - {size: [6, 6], material: {albedo: [0.7, 0.7, 0.7]}, primitive: plane}
image: {height: 16, width: 24}
camera: {far: 100, near: 0.05, fov_y: 50, up: [0, 1, 0], look_at: [0.2, 0.2, 0.2],
         position: [2.0, 1.5, 3.0]}
"""


def _key(tmp_path, scene_text=SCENE, obj_text=OBJ, name="s", size=(24, 16), **req):
    folder = tmp_path / name
    folder.mkdir()
    (folder / "tet.obj").write_text(obj_text)
    (folder / "scene.yaml").write_text(scene_text)
    scene = load_scene(folder / "scene.yaml")
    fields = dict(scene=str(folder / "scene.yaml"), camera=0, size=size,
                  gbuffer_stage="gbuffer.embree", max_distance=0.5, samples=64)
    fields.update(req)
    return reference_key(scene, ReferenceRequest(**fields))


@pytest.fixture
def base(tmp_path):
    return _key(tmp_path, name="base")


def test_same_content_hits(tmp_path, base):
    assert _key(tmp_path, name="again") == base


def test_reordered_yaml_hits(tmp_path, base):
    assert _key(tmp_path, REORDERED, name="reordered") == base


@pytest.mark.parametrize("old,new", [("albedo: [0.8, 0.2, 0.2]", "albedo: [0.1, 0.9, 0.3]"),
                                     ("intensity: 0.8", "intensity: 0.2"),
                                     ("direction: [-0.5, -1.0, -0.6]", "direction: [1, -1, 0]")])
def test_albedo_and_lights_hit(tmp_path, base, old, new):
    assert old in SCENE
    assert _key(tmp_path, SCENE.replace(old, new), name="shading") == base


def test_changed_mesh_byte_misses(tmp_path, base):
    assert _key(tmp_path, obj_text=OBJ.replace("v 1.0 0.0 0.0", "v 1.0 0.0 0.1"),
                name="mesh") != base


@pytest.mark.parametrize("old,new", [
    ("translate: [0, 0.01, 0]", "translate: [0, 0.02, 0]"),       # transform
    ("rotate: [0, 10, 0]", "rotate: [0, 11, 0]"),
    ("mesh: tet.obj\n", "mesh: tet.obj\n    normals: smooth\n"),   # normals mode
    ("position: [2.0, 1.5, 3.0]", "position: [2.0, 1.5, 3.1]"),   # camera
    ("fov_y: 50", "fov_y: 51"),
    ("near: 0.05", "near: 0.5"),
    ("far: 100", "far: 3.5"),
])
def test_geometry_and_camera_changes_miss(tmp_path, base, old, new):
    assert old in SCENE
    assert _key(tmp_path, SCENE.replace(old, new), name="changed") != base


@pytest.mark.parametrize("change", [dict(size=(24, 17)), dict(max_distance=0.6),
                                    dict(max_distance=math.inf), dict(samples=128),
                                    dict(seed=1), dict(gbuffer_stage="gbuffer.raycast"),
                                    dict(weighting="uniform")])
def test_size_and_reference_settings_miss(tmp_path, base, change):
    assert _key(tmp_path, name="settings", **change) != base


def test_cache_folder_override(tmp_path, monkeypatch):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"
    assert ReferenceCache().folder == tmp_path / "c" / "references"
    monkeypatch.delenv("CLAO_CACHE")
    assert "clao" in str(cache_dir())            # the platformdirs user cache folder


def test_get_reference_computes_once_then_hits(tmp_path, monkeypatch):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "scene"
    folder.mkdir()
    (folder / "tet.obj").write_text(OBJ)
    (folder / "scene.yaml").write_text(SCENE)
    req = ReferenceRequest(str(folder / "scene.yaml"), 0, (24, 16), "gbuffer.embree",
                           (), 0.5, 16)
    first, cached = get_reference(req)
    assert not cached
    assert first.ao.shape == (16, 24) and first.mask.any() and (first.ao <= 1).all()
    assert np.all(first.ao[first.mask < 0.5] == 1.0)       # background is AO 1
    assert first.meta["samples"] == 16 and first.meta["noise_floor"] > 0
    files = list((tmp_path / "cache" / "references").rglob("*.npz"))
    assert len(files) == 1
    second, cached = get_reference(req)
    assert cached
    np.testing.assert_array_equal(second.ao, first.ao)
    np.testing.assert_array_equal(second.stderr, first.stderr)
    # a damaged entry is a miss, recomputed
    files[0].write_bytes(b"not a zip")
    third, cached = get_reference(req)
    assert not cached
    np.testing.assert_array_equal(third.ao, first.ao)


# ---- the estimator's sources ------------------------------------------------------------
INCLUDE = re.compile(r'^[ \t]*#[ \t]*include[ \t]*"([^"]+)"', re.MULTILINE)


def _reachable_headers(folder: Path, name: str, seen=None) -> set[str]:
    """Every file `#include "…"` reaches from `name`, followed here independently."""
    seen = set() if seen is None else seen
    for header in INCLUDE.findall((folder / name).read_text()):
        if header not in seen:
            seen.add(header)
            _reachable_headers(folder, header, seen)
    return seen


@pytest.fixture
def fresh_version():
    """Keys computed afresh, not from the process's cached estimator version."""
    estimator_version.cache_clear()
    yield
    estimator_version.cache_clear()


@pytest.fixture
def scene_key(tmp_path):
    folder = tmp_path / "scene"
    folder.mkdir()
    (folder / "tet.obj").write_text(OBJ)
    (folder / "scene.yaml").write_text(SCENE)
    scene = load_scene(folder / "scene.yaml")
    req = ReferenceRequest(str(folder / "scene.yaml"), 0, (24, 16), "gbuffer.embree", (),
                           0.5, 64)

    def key():
        estimator_version.cache_clear()
        return reference_key(scene, req)
    return key


def test_every_header_rtao_includes_is_in_the_key(tmp_path, monkeypatch, scene_key,
                                                  fresh_version):
    """rtao.cl includes trace.h, which includes bvh4.h (the 4-wide traversal) and bvh.h:
    editing any file that a reference kernel's build reads misses the cache."""
    from clao.resources import kernels_dir
    copy = tmp_path / "kernels"
    shutil.copytree(kernels_dir(), copy)
    monkeypatch.setattr("clao.resources.kernels_dir", lambda: copy)
    monkeypatch.setattr("clao.device.kernels_dir", lambda: copy)
    headers = _reachable_headers(copy, "rtao.cl")
    assert {"trace.h", "bvh4.h", "bvh.h", "sampling.h"} <= headers
    for name in sorted(headers | {"rtao.cl"}):
        before = scene_key()
        original = (copy / name).read_text()
        (copy / name).write_text(original + "\n/* edited */\n")
        assert scene_key() != before, f"editing {name} kept the reference key"
        (copy / name).write_text(original)
        assert scene_key() == before


def test_every_module_that_builds_the_reference_is_in_the_key(monkeypatch, scene_key,
                                                             fresh_version):
    """The stage modules, the G-buffer stage that makes their inputs and every clao module
    they import (clao.accel.wide's 4-wide BVH, which rtao uses on PoCL, among them)."""
    import clao.evidence.reference as reference
    modules, kernels = estimator_sources(REFERENCE_STAGES + ("gbuffer.embree",))
    assert {"clao.stages.rtao", "clao.stages.rtao_embree", "clao.stages.gbuffer_embree",
            "clao.accel.wide", "clao.accel.bvh", "clao.accel.upload",
            "clao.reference.sampling", "clao.embree"} <= set(modules)
    assert "rtao.cl" in kernels
    real = reference._read
    for name in sorted(modules):
        path = Path(importlib.util.find_spec(name).origin)
        before = scene_key()
        monkeypatch.setattr(reference, "_read", lambda p, path=path: real(p) + (
            b"\n# edited\n" if Path(p) == path else b""))
        assert scene_key() != before, f"editing {name} kept the reference key"
        monkeypatch.setattr(reference, "_read", real)


def test_the_gbuffer_stage_is_part_of_the_estimator(fresh_version):
    assert "raycast.cl" in estimator_sources(("gbuffer.raycast",))[1]
    assert estimator_version("gbuffer.embree") != estimator_version("gbuffer.raycast")
    assert estimator_version("gbuffer.embree") == estimator_version("gbuffer.embree")
