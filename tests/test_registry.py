"""The stage registry: clao's own stages through the index read from clao/stages/ (checked
against what importing every module registers), plugins that fail to import or clash, and
the per-stage kernel search path."""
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
from helpers import pythonpath
from clao.errors import EnvironmentProblem, InternalError, KernelBuildError
from clao.stages import GROUP, PluginError, Stage
from clao.stages.index import builtin_index

ROOT = Path(__file__).resolve().parent.parent
# what an older clao's installation metadata declared for its own stages
STALE = EntryPoint("clao", "clao.stages:load_builtins", GROUP)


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
    use()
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
    def test_index_agrees_with_what_importing_every_module_registers(self):
        """Every module of clao/stages/ imported: the classes it registers are exactly
        those the index names, module and class, so the index cannot drift."""
        folder = Path(registry.__file__).parent
        for path in folder.rglob("*.py"):
            parts = path.relative_to(folder).with_suffix("").parts
            importlib.import_module(".".join(["clao.stages", *parts]).removesuffix(".__init__"))
        registered = {cls.name: cls for module, classes in registry._BY_MODULE.items()
                      if module.startswith("clao.stages.") for cls in classes}
        index = builtin_index()
        assert set(index) == set(registered)
        for name, where in index.items():
            cls = registered[name]
            assert (where.module, where.qualname) == (cls.__module__, cls.__qualname__)
            assert registry.get_stage(name) is cls and registry.stage_owner(name) == "clao"
        assert sorted(c.name for c in registry.load_builtins()) == sorted(index)
        for name in ("gbuffer.embree", "gbuffer.load", "ao.ssao", "ao.rtao", "ao.sao",
                     "filter.sao_blur", "filter.bilateral", "shade.blinn_phong"):
            assert name in registry.stage_names()

    def test_a_new_module_needs_no_list(self, tmp_path, monkeypatch, fresh):
        """`load_package` (for a plugin's loader) finds every module of a package."""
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

    def test_builtins_need_no_entry_point(self, fresh):
        fresh()                                            # no entry points at all
        assert {"ao.ssao", "ao.rtao", "gbuffer.embree"} <= set(registry.stage_names())
        assert registry.stage_owner("ao.ssao") == "clao"

    def test_clao_entry_points_of_older_installs_are_ignored(self, fresh):
        fresh(STALE, EntryPoint("clao", "clao.stages:an_old_loader", GROUP))
        assert "ao.ssao" in registry.stage_names()
        assert registry.get_stage("ao.ssao").__module__ == "clao.stages.ssao"
        assert registry.stage_owner("ao.ssao") == "clao"


INDEXED = """\
    from typing import ClassVar
    from clao.stages import Port, Stage, register
    raise ImportError("the index must not import this module")

    @register
    class One(Stage):
        class Params:
            name = "not.a_stage"          # a nested class's attribute, not the stage's
        name = "ao.one"

    @register
    class Two(Stage):
        name: ClassVar[str] = "filter.two"

    class Helper:
        name = "ao.not_registered"
    """


class TestIndex:
    """`builtin_index` on a folder of its own, as it reads clao/stages/."""

    def _folder(self, tmp_path, files: dict) -> Path:
        folder = tmp_path / "stages"
        (folder / "sub").mkdir(parents=True)
        for rel, text in files.items():
            (folder / rel).write_text(textwrap.dedent(text))
        return folder

    def test_reads_names_without_importing(self, tmp_path):
        folder = self._folder(tmp_path, {"a.py": INDEXED, "base.py": "X = 1\n",
                                         "sub/deep.py": STAGE.format(cls="D", name="ao.d")})
        index = builtin_index(folder)
        assert sorted(index) == ["ao.d", "ao.one", "filter.two"]
        assert (index["ao.one"].module, index["ao.one"].qualname) == ("clao.stages.a", "One")
        assert index["ao.d"].module == "clao.stages.sub.deep"
        assert index["filter.two"].line == 12          # the `class` line

    def test_cache_follows_every_file_change(self, tmp_path, monkeypatch):
        monkeypatch.setattr(sys, "dont_write_bytecode", False)
        folder = self._folder(tmp_path, {"a.py": STAGE.format(cls="A", name="ao.a")})
        assert list(builtin_index(folder)) == ["ao.a"]
        assert (folder / "__pycache__" / "stage_index.json").is_file()
        (folder / "a.py").write_text(textwrap.dedent(STAGE.format(cls="A", name="ao.a_renamed")))
        os.utime(folder / "a.py", ns=(1, 1))               # a new mtime whatever the clock
        (folder / "b.py").write_text(textwrap.dedent(STAGE.format(cls="B", name="ao.b")))
        assert sorted(builtin_index(folder)) == ["ao.a_renamed", "ao.b"]
        (folder / "b.py").unlink()
        assert sorted(builtin_index(folder)) == ["ao.a_renamed"]
        (folder / "__pycache__" / "stage_index.json").write_text("{not json")
        assert sorted(builtin_index(folder)) == ["ao.a_renamed"]

    def test_cached_entry_is_used(self, tmp_path, monkeypatch):
        """A file whose modification time and size match is not parsed again."""
        monkeypatch.setattr(sys, "dont_write_bytecode", False)
        folder = self._folder(tmp_path, {"a.py": STAGE.format(cls="A", name="ao.a")})
        builtin_index(folder)
        import clao.stages.index as index_module
        monkeypatch.setattr(index_module, "stages_in_source",
                            lambda *a: pytest.fail("parsed a file whose cache entry matched"))
        assert list(builtin_index(folder)) == ["ao.a"]

    def test_name_that_is_not_a_literal(self, tmp_path):
        folder = self._folder(tmp_path, {"a.py": """\
            from clao.stages import Stage, register
            PREFIX = "ao."

            @register
            class Computed(Stage):
                name = PREFIX + "computed"
            """})
        with pytest.raises(InternalError) as info:
            builtin_index(folder)
        text = str(info.value)
        assert f"{folder / 'a.py'}:5:" in text and "Computed" in text and "literal" in text

    def test_one_name_in_two_modules(self, tmp_path):
        folder = self._folder(tmp_path, {"a.py": STAGE.format(cls="A", name="ao.same"),
                                         "b.py": STAGE.format(cls="B", name="ao.same")})
        with pytest.raises(InternalError, match="'ao.same' is defined twice.*clao.stages.a.A"):
            builtin_index(folder)


class TestPlugins:
    def test_plugin_module_registers(self, tmp_path, monkeypatch, fresh):
        mod = _module(tmp_path, monkeypatch, STAGE.format(cls="Good", name="ao.good_plugin"))
        fresh(EntryPoint("good", mod, GROUP))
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
        fresh(EntryPoint("a", f"{mod}:ByClass", GROUP),
              EntryPoint("b", f"{mod}:load", GROUP))
        assert {"ao.by_class", "ao.by_loader"} <= set(registry.stage_names())

    def test_import_failure_is_one_line_naming_the_plugin(self, tmp_path, monkeypatch,
                                                          fresh):
        mod = _module(tmp_path, monkeypatch, STAGE.format(cls="Half", name="ao.half_loaded")
                      + "\n    import numbax_is_not_installed\n")
        fresh(EntryPoint("broken", mod, GROUP))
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
        fresh(EntryPoint("dup", mod, GROUP))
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
        fresh(EntryPoint("first", a, GROUP), EntryPoint("second", b, GROUP))
        with pytest.raises(PluginError) as info:
            registry.stage_names()
        text = str(info.value)
        assert f"{a}.One" in text and f"{b}.Two" in text
        assert "plugin 'first'" in text and "plugin 'second'" in text

    def test_bad_stage_name_names_the_plugin(self, tmp_path, monkeypatch, fresh):
        mod = _module(tmp_path, monkeypatch, STAGE.format(cls="Bad", name="crease"))
        fresh(EntryPoint("badname", mod, GROUP))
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

    def test_plugin_that_imports_a_builtin_module(self, tmp_path):
        """A plugin that imports one of clao's stage modules while it loads (to subclass
        a stage) does not take that module's stages for its own."""
        site = tmp_path / "site"
        dist = site / "reuser-0.1.dist-info"
        dist.mkdir(parents=True)
        (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: reuser\nVersion: 0.1\n")
        (dist / "entry_points.txt").write_text("[clao.stages]\nreuser = reuser_mod\n")
        (site / "reuser_mod.py").write_text(textwrap.dedent("""\
            from clao.stages import register
            from clao.stages.vbao import VBAO

            @register
            class Reused(VBAO):
                name = "ao.vbao_reused"
            """))
        code = ("from clao.stages import get_stage, stage_owner\n"
                "print(stage_owner('ao.vbao'), stage_owner('ao.gtao'), "
                "get_stage('ao.vbao').__module__)\n"
                "print(stage_owner('ao.vbao_reused'))\n")
        res = subprocess.run([sys.executable, "-c", code], cwd=ROOT,
                             env=dict(os.environ, PYTHONPATH=pythonpath(site)),
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        builtin, plugin = res.stdout.splitlines()
        assert builtin == "clao clao clao.stages.vbao"
        assert plugin.startswith("plugin 'reuser'") and "reuser 0.1" in plugin

    def test_cli_exit_3_one_line(self, tmp_path):
        """A real broken distribution on the path: `clao render` says which, exit 3."""
        site = tmp_path / "site"
        dist = site / "brokenplugin-0.3.dist-info"
        dist.mkdir(parents=True)
        (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: brokenplugin\n"
                                       "Version: 0.3\n")
        (dist / "entry_points.txt").write_text("[clao.stages]\nbroken = brokenplugin_mod\n")
        (site / "brokenplugin_mod.py").write_text("import numbax_is_not_installed\n")
        env = dict(os.environ, PYTHONPATH=pythonpath(site))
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
        from clao.core.context import RunContext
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
