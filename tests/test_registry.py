"""The stage registry: clao's own stages through its `clao.stages` entry point (and without
it, when installation metadata is stale), plugins that fail to import or clash, and the
per-stage kernel search path."""
from __future__ import annotations

import importlib
import os
import subprocess
import sys
import textwrap
import uuid
from importlib.metadata import EntryPoint
from pathlib import Path

import numpy as np
import pytest

import clao.stages as registry
from clao.errors import EnvironmentProblem, KernelBuildError
from clao.stages import GROUP, PluginError, Stage

ROOT = Path(__file__).resolve().parent.parent
BUILTIN = EntryPoint("clao", registry.BUILTIN_ENTRY_POINT, GROUP)


@pytest.fixture
def fresh(monkeypatch):
    """An empty, not yet loaded registry whose entry points the test chooses; the real
    one is restored afterwards. Returns a setter for the entry-point list."""
    monkeypatch.setattr(registry, "_REGISTRY", {})
    monkeypatch.setattr(registry, "_OWNER", {})
    monkeypatch.setattr(registry, "_DIRECT", [])
    monkeypatch.setattr(registry, "_BY_MODULE",
                        {k: list(v) for k, v in registry._BY_MODULE.items()})
    monkeypatch.setattr(registry, "_LOADED", False)
    monkeypatch.setattr(registry, "_LOAD_ERROR", None)

    def use(*eps):
        monkeypatch.setattr(registry, "entry_points", lambda group: list(eps))
    use(BUILTIN)
    return use


def _module(tmp_path, monkeypatch, body: str, prefix="plug") -> str:
    """A uniquely named importable module with `body`; returns its name."""
    name = f"{prefix}_{uuid.uuid4().hex[:8]}"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(body))
    monkeypatch.syspath_prepend(str(tmp_path))
    return name


STAGE = """\
    from clao.stages import Port, Stage, register

    @register
    class {cls}(Stage):
        name = "{name}"
        outputs = {{"ao": Port("scalar")}}
    """


class TestBuiltins:
    def test_clao_declares_one_entry_point_for_its_own_stages(self):
        try:
            import tomllib
        except ImportError:                     # Python 3.10
            tomllib = pytest.importorskip("tomli")
        project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
        assert project["entry-points"][GROUP] == {"clao": registry.BUILTIN_ENTRY_POINT}

    def test_every_module_of_clao_stages_is_loaded(self):
        names = registry.stage_names()
        modules = registry.stage_modules(registry)
        assert "clao.stages.ssao" in modules and "clao.stages.base" not in modules
        for module in modules:
            assert module in sys.modules, module
            for cls in registry._BY_MODULE.get(module, ()):
                assert registry.get_stage(cls.name) is cls and cls.name in names
                assert registry.stage_owner(cls.name) == "clao"
        for name in ("gbuffer.embree", "gbuffer.load", "ao.ssao", "ao.rtao",
                     "filter.bilateral", "shade.blinn_phong"):
            assert name in names

    def test_a_new_module_needs_no_list(self, tmp_path, monkeypatch, fresh):
        """`load_package` finds every module of a package, as it does for clao/stages/."""
        pkg = f"stagepkg_{uuid.uuid4().hex[:8]}"
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
        (tmp_path / pkg / "base.py").write_text("raise ImportError('base is not a stage')\n")
        (tmp_path / pkg / "_private.py").write_text("raise ImportError('private')\n")
        for mod in ("alpha", "beta"):
            (tmp_path / pkg / f"{mod}.py").write_text(textwrap.dedent(
                STAGE.format(cls=mod.title(), name=f"ao.{pkg}_{mod}")))
        monkeypatch.syspath_prepend(str(tmp_path))
        found = registry.load_package(pkg)
        assert sorted(c.name for c in found) == [f"ao.{pkg}_alpha", f"ao.{pkg}_beta"]

    def test_stale_metadata_without_clao_entry_point(self, fresh):
        fresh()                                            # no entry points at all
        assert {"ao.ssao", "ao.rtao", "gbuffer.embree"} <= set(registry.stage_names())
        assert registry.stage_owner("ao.ssao") == "clao"

    def test_stale_clao_entry_point_value(self, fresh):
        fresh(EntryPoint("clao", "clao.stages:an_old_loader", GROUP))
        assert "ao.ssao" in registry.stage_names()

    def test_no_module_loaded_twice(self, fresh, monkeypatch):
        """clao's entry point listed twice (two metadata copies) and the fallback: each
        stage module is imported once and each class registered once."""
        fresh(BUILTIN, EntryPoint("clao-again", registry.BUILTIN_ENTRY_POINT, GROUP))
        calls = []
        real = importlib.import_module
        monkeypatch.setattr(importlib, "import_module",
                            lambda name, *a: calls.append(name) or real(name, *a))
        registry.stage_names()
        stage_modules = [c for c in calls if c.startswith("clao.stages.")]
        assert stage_modules and len(stage_modules) == len(set(stage_modules))


class TestPlugins:
    def test_plugin_module_registers(self, tmp_path, monkeypatch, fresh):
        mod = _module(tmp_path, monkeypatch, STAGE.format(cls="Good", name="ao.good_plugin"))
        fresh(BUILTIN, EntryPoint("good", mod, GROUP))
        assert registry.get_stage("ao.good_plugin").__module__ == mod
        assert registry.stage_owner("ao.good_plugin").startswith("plugin 'good'")
        assert "ao.ssao" in registry.stage_names()

    def test_plugin_class_and_loader_values(self, tmp_path, monkeypatch, fresh):
        mod = _module(tmp_path, monkeypatch, """\
            from clao.stages import Stage

            class ByClass(Stage):
                name = "ao.by_class"

            class ByLoader(Stage):
                name = "ao.by_loader"

            def load():
                return [ByLoader]
            """)
        fresh(BUILTIN, EntryPoint("a", f"{mod}:ByClass", GROUP),
              EntryPoint("b", f"{mod}:load", GROUP))
        assert {"ao.by_class", "ao.by_loader"} <= set(registry.stage_names())

    def test_import_failure_is_one_line_naming_the_plugin(self, tmp_path, monkeypatch,
                                                          fresh):
        mod = _module(tmp_path, monkeypatch, STAGE.format(cls="Half", name="ao.half_loaded")
                      + "\n    import numbax_is_not_installed\n")
        fresh(BUILTIN, EntryPoint("broken", mod, GROUP))
        with pytest.raises(PluginError) as info:
            registry.stage_names()
        err = info.value
        assert isinstance(err, EnvironmentProblem) and err.exit_code == 3
        text = str(err)
        assert "\n" not in text and "plugin 'broken'" in text and mod in text
        assert "numbax_is_not_installed" in text and "uninstall" in text
        # nothing half-loaded: neither the broken plugin's first stage nor anything else
        assert registry._REGISTRY == {} and not registry._LOADED
        with pytest.raises(PluginError) as again:
            registry.has_stage("ao.ssao")
        assert again.value is err

    def test_duplicate_of_a_builtin_names_both(self, tmp_path, monkeypatch, fresh):
        mod = _module(tmp_path, monkeypatch, STAGE.format(cls="MySSAO", name="ao.ssao"))
        fresh(BUILTIN, EntryPoint("dup", mod, GROUP))
        with pytest.raises(PluginError) as info:
            registry.get_stage("ao.ssao")
        text = str(info.value)
        assert "'ao.ssao' is registered twice" in text and "\n" not in text
        assert "clao (clao.stages.ssao.SSAO)" in text
        assert "plugin 'dup'" in text and f"{mod}.MySSAO" in text
        assert info.value.exit_code == 3 and registry._REGISTRY == {}

    def test_two_plugins_with_one_name(self, tmp_path, monkeypatch, fresh):
        a = _module(tmp_path, monkeypatch, STAGE.format(cls="One", name="ao.clash"))
        b = _module(tmp_path, monkeypatch, STAGE.format(cls="Two", name="ao.clash"))
        fresh(BUILTIN, EntryPoint("first", a, GROUP), EntryPoint("second", b, GROUP))
        with pytest.raises(PluginError) as info:
            registry.stage_names()
        text = str(info.value)
        assert f"{a}.One" in text and f"{b}.Two" in text
        assert "plugin 'first'" in text and "plugin 'second'" in text

    def test_bad_stage_name_names_the_plugin(self, tmp_path, monkeypatch, fresh):
        mod = _module(tmp_path, monkeypatch, STAGE.format(cls="Bad", name="crease"))
        fresh(BUILTIN, EntryPoint("badname", mod, GROUP))
        with pytest.raises(PluginError, match="plugin 'badname'.*must be family.name"):
            registry.stage_names()

    def test_registered_after_loading(self, fresh):
        registry.stage_names()

        @registry.register
        class Late(Stage):
            name = "ao.late_in_a_notebook"
        assert registry.get_stage("ao.late_in_a_notebook") is Late
        with pytest.raises(PluginError, match="registered twice"):
            @registry.register
            class Again(Stage):
                name = "ao.late_in_a_notebook"

    def test_cli_exit_3_one_line(self, tmp_path):
        """A real broken distribution on the path: `clao render` says which, exit 3."""
        site = tmp_path / "site"
        dist = site / "brokenplugin-0.3.dist-info"
        dist.mkdir(parents=True)
        (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: brokenplugin\n"
                                       "Version: 0.3\n")
        (dist / "entry_points.txt").write_text("[clao.stages]\nbroken = brokenplugin_mod\n")
        (site / "brokenplugin_mod.py").write_text("import numbax_is_not_installed\n")
        env = dict(os.environ, PYTHONPATH=str(site))
        res = subprocess.run([sys.executable, "-m", "clao", "render", "--size", "8x8",
                              "--out", str(tmp_path / "out")], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 3, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in res.stderr
        assert "plugin 'broken'" in lines[0] and "brokenplugin 0.3" in lines[0]
        assert "numbax_is_not_installed" in lines[0]
        assert not (tmp_path / "out").exists()


KERNEL = """\
/* k.cl: test kernel of a plugin; uses clao's common.h. Any work-group; float[n]. */
#include "common.h"
__kernel void k(__global float* out, int n) {
    int i = get_global_id(0);
    if (i < n) out[i] = clamp01(MARK + (float)i);
}
"""


class TestKernelSearchPath:
    def _package(self, tmp_path, monkeypatch, files: dict) -> str:
        pkg = f"kernpkg_{uuid.uuid4().hex[:8]}"
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
        for name, text in files.items():
            (tmp_path / pkg / name).write_text(text)
        monkeypatch.syspath_prepend(str(tmp_path))
        return pkg

    def _stage(self, package, file):
        class PluginStage(Stage):
            name = "ao.kernel_path_test"
            kernel_package = package

            def run(self, ctx, inputs, params):
                kern = ctx.device.kernel(file, "k", {"MARK": -0.5})
                buf = ctx.device.empty(4 * 4)
                ctx.launch(kern, (64,), (64,), buf, np.int32(4))
                return {"out": ctx.device.download(buf, (4,))[0]}
        return PluginStage

    def _run(self, cls, device):
        from clao.stages.base import RunContext
        return cls().run(RunContext(device=device), {}, None)["out"]

    def test_plugin_kernel_from_its_package_with_clao_headers(self, tmp_path, monkeypatch,
                                                              device):
        pkg = self._package(tmp_path, monkeypatch, {"k.cl": KERNEL})
        out = self._run(self._stage(pkg, "k.cl"), device)
        assert np.allclose(out, [0.0, 0.5, 1.0, 1.0])
        # outside the stage's run, only clao's kernels/ is searched
        from clao.resources import kernels_dir
        assert device.kernel_search_path() == (kernels_dir(),)

    def test_same_file_name_is_per_stage(self, tmp_path, monkeypatch, device):
        """Two plugins may both ship `k.cl`; each stage builds its own."""
        a = self._package(tmp_path, monkeypatch, {"k.cl": KERNEL})
        b = self._package(tmp_path, monkeypatch, {"k.cl": KERNEL.replace("MARK +", "2 * MARK +")})
        assert np.allclose(self._run(self._stage(a, "k.cl"), device), [0, 0.5, 1, 1])
        assert np.allclose(self._run(self._stage(b, "k.cl"), device), [0, 0, 1, 1])

    def test_missing_kernel_names_where_it_looked(self, tmp_path, monkeypatch, device):
        pkg = self._package(tmp_path, monkeypatch, {})
        with pytest.raises(KernelBuildError) as info:
            self._run(self._stage(pkg, "nowhere.cl"), device)
        text = str(info.value)
        assert info.value.exit_code == 3 and "nowhere.cl" in text and pkg in text

    def test_kernel_package_that_does_not_import(self, device):
        with pytest.raises(EnvironmentProblem, match="no_such_kernel_pkg"):
            self._run(self._stage("no_such_kernel_pkg", "k.cl"), device)
