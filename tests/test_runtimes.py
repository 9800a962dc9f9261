"""CPU runtimes from pip on any x86-64, device probes, and what happens when a device's
compiler cannot build: such a device is listed with the reason and the fix, never picked by
`cpu`, `gpu` or the default, skipped by bench and sweep, and a kernel that fails to build
names its file and line.

A machine whose PoCL cannot build (PyPI's PoCL 3.0 on AMD Zen 5) is stood in for by
`POCL_EXTRA_BUILD_FLAGS=-mcpu=znver5`, an option that PoCL 3.0 rejects for every build, and a
machine without a system OpenCL driver by `OCL_ICD_VENDORS` pointing at an empty folder.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from clao import runtimes
from clao.device import all_devices, device_verdict, select_device
from clao.errors import KernelBuildError, PluginKernelError, UnusableDeviceError
from clao.runtimes import Verdict

ROOT = Path(__file__).resolve().parents[1]
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def _need_intel():
    if runtimes.intel_library() is None:
        if IN_CI and sys.platform == "linux" and os.uname().machine == "x86_64":
            pytest.fail("intel-opencl-rt is part of clao[test] on x86-64 Linux but is not "
                        "installed")
        pytest.skip("Intel's CPU runtime (intel-opencl-rt) is not installed")


def _pocl_present():
    return any("Portable Computing Language" in p.name for _, _, p, _ in all_devices())


def _clao(args, tmp_path, **env):
    full = dict(os.environ, CLAO_CACHE=str(tmp_path / "cache"), **env)
    full.pop("CLAO_DEVICE", None)
    return subprocess.run([sys.executable, "-m", "clao", *args], cwd=tmp_path, env=full,
                          capture_output=True, text=True, timeout=600)


# ---- registration -------------------------------------------------------------------
def test_intel_runtime_is_named_to_the_loader(monkeypatch, tmp_path):
    _need_intel()
    monkeypatch.setattr(runtimes, "_REGISTERED", [])
    monkeypatch.setattr(runtimes, "_CHECKED", [])
    monkeypatch.delenv("OCL_ICD_FILENAMES", raising=False)
    monkeypatch.setenv("OCL_ICD_VENDORS", str(tmp_path))            # no system ICDs
    assert runtimes.register_pip_runtimes() == [runtimes.intel_library()]
    assert os.environ["OCL_ICD_FILENAMES"] == str(runtimes.intel_library())
    assert runtimes.register_pip_runtimes() == [runtimes.intel_library()]    # once


def test_a_runtime_the_system_lists_is_not_named_twice(monkeypatch, tmp_path):
    _need_intel()
    (tmp_path / "intel.icd").write_text("/opt/intel/oclcpuexp/x64/libintelocl.so\n")
    monkeypatch.setattr(runtimes, "_REGISTERED", [])
    monkeypatch.setattr(runtimes, "_CHECKED", [])
    monkeypatch.delenv("OCL_ICD_FILENAMES", raising=False)
    monkeypatch.setenv("OCL_ICD_VENDORS", str(tmp_path))
    assert runtimes.register_pip_runtimes() == []
    assert "OCL_ICD_FILENAMES" not in os.environ


def test_registration_keeps_what_the_user_named(monkeypatch, tmp_path):
    _need_intel()
    monkeypatch.setattr(runtimes, "_REGISTERED", [])
    monkeypatch.setattr(runtimes, "_CHECKED", [])
    monkeypatch.setenv("OCL_ICD_FILENAMES", "/somewhere/libother.so")
    monkeypatch.setenv("OCL_ICD_VENDORS", str(tmp_path))
    runtimes.register_pip_runtimes()
    assert os.environ["OCL_ICD_FILENAMES"] == f"/somewhere/libother.so:{runtimes.intel_library()}"


def test_without_system_drivers_pip_alone_gives_a_cpu_device(tmp_path):
    """README's install on a machine with no OpenCL driver of its own: the devices that
    pip installed are found, and the first render prints nothing on stderr."""
    empty = tmp_path / "vendors"
    empty.mkdir()
    listed = _clao(["devices"], tmp_path, OCL_ICD_VENDORS=str(empty))
    assert listed.returncode == 0, listed.stderr
    assert "[CPU]" in listed.stdout and listed.stderr == ""
    out = tmp_path / "out"
    run = _clao(["render", "--size", "64x36", "--out", str(out)], tmp_path,
                OCL_ICD_VENDORS=str(empty))
    assert run.returncode == 0, run.stderr
    assert run.stderr == ""
    assert (out / "ao.png").is_file()


# ---- probes ---------------------------------------------------------------------------
def test_every_device_here_passes_its_probe_or_says_why():
    for _, _, platform, dev in all_devices():
        v = device_verdict(platform, dev)
        assert v.usable or (v.reason and v.fix), (dev.name, v)


def test_a_compiler_that_cannot_build_is_unusable_with_its_first_error(monkeypatch,
                                                                       tmp_path, capfd):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path))
    monkeypatch.setattr(runtimes, "_MEMO", {})
    monkeypatch.setattr(runtimes, "PROBE_SOURCE", "__kernel void clao_probe(__global float* o)"
                                                  " { o[0] = not_declared; }")
    _, _, platform, dev = all_devices()[0]
    v = runtimes.verdict(platform, dev)
    assert not v.usable
    assert "not_declared" in v.reason and v.fix
    assert capfd.readouterr().err == ""          # the driver's own prints are kept off fd 2
    cached = json.loads((tmp_path / "device_probe.json").read_text())
    assert [e["usable"] for e in cached.values()] == [False]
    monkeypatch.setattr(runtimes, "_MEMO", {})
    monkeypatch.setattr(runtimes, "probe", lambda *a: pytest.fail("probed again"))
    assert runtimes.verdict(platform, dev) == v          # from the cache file


def test_a_probe_that_computes_wrongly_is_unusable(monkeypatch, tmp_path):
    monkeypatch.setattr(runtimes, "PROBE_EXPECTED", 7.0)
    _, _, platform, dev = all_devices()[0]
    v = runtimes.probe(platform, dev)
    assert not v.usable and "6.0" in v.reason


def test_the_cache_key_follows_driver_and_cpu(monkeypatch):
    _, _, platform, dev = all_devices()[0]
    key = runtimes.device_key(platform, dev)
    monkeypatch.setattr(runtimes, "cpu_identity", lambda: "AuthenticAMD / 26 / 2 / AMD EPYC")
    assert runtimes.device_key(platform, dev) != key


def test_pocl_advice_names_both_ways_out():
    class P:
        name = "Portable Computing Language"
    fix = runtimes._fix_for(P, "error: unknown target CPU 'generic'")
    assert "does not know this CPU" in fix
    assert runtimes.INTEL_INSTALL in fix and runtimes.DEBIAN_POCL_INSTALL in fix


# ---- selection with a device that cannot build ------------------------------------------
def _break(monkeypatch, broken):
    """Make `broken(platform, dev)` devices fail their probe."""
    real = device_verdict

    def fake(platform, dev):
        if broken(platform, dev):
            return Verdict(False, "its OpenCL compiler cannot build a kernel: error: unknown "
                                  "target CPU 'generic'", "use another runtime")
        return real(platform, dev)
    monkeypatch.setattr("clao.device.device_verdict", fake)


def test_an_unusable_device_is_never_picked(monkeypatch):
    found = all_devices()
    if len(found) < 2:
        pytest.skip("needs two OpenCL devices (PoCL and Intel's CPU runtime)")
    first = found[0][3]
    _break(monkeypatch, lambda p, d: d.int_ptr == first.int_ptr)
    from clao.device import _type_name
    kind = _type_name(first).lower()
    others_of_kind = [d for _, _, _, d in found[1:] if _type_name(d).lower() == kind]
    for spec in (None, kind) if others_of_kind else (None,):
        picked = select_device(spec)
        assert picked.cl_device.int_ptr != first.int_ptr
    with pytest.raises(UnusableDeviceError) as err:
        select_device(f"{found[0][0]}:{found[0][1]}")
    assert err.value.exit_code == 3 and "unknown target CPU" in str(err.value)


def test_no_usable_device_is_an_environment_error(monkeypatch):
    _break(monkeypatch, lambda p, d: True)
    with pytest.raises(UnusableDeviceError) as err:
        select_device(None)
    assert err.value.exit_code == 3 and err.value.fix
    with pytest.raises(UnusableDeviceError):
        select_device("cpu")


def test_cpu_prefers_pocl_where_it_builds():
    if not _pocl_present() or runtimes.intel_library() is None:
        pytest.skip("needs PoCL and Intel's CPU runtime")
    pocl = [d for _, _, p, d in all_devices() if "Portable" in p.name][0]
    if not device_verdict(pocl.platform, pocl).usable:
        pytest.skip("PoCL cannot build on this CPU")
    assert select_device("cpu").cl_device.int_ptr == pocl.int_ptr


def test_devices_lists_the_unusable_with_reason_and_fix(monkeypatch, capsys):
    from clao.cli import main
    _break(monkeypatch, lambda p, d: True)
    assert main(["devices"]) == 0
    out = capsys.readouterr().out
    assert out.count("unusable: its OpenCL compiler cannot build") == len(all_devices())
    assert "fix: use another runtime" in out


def test_the_test_fixture_skips_an_unusable_device(monkeypatch):
    import conftest
    _break(monkeypatch, lambda p, d: True)
    monkeypatch.setattr(conftest, "device_verdict", __import__("clao.device").device
                        .device_verdict)
    pi, di, _, _ = all_devices()[0]
    reason = conftest._unusable_reason(f"{pi}:{di}")
    assert reason and "unknown target CPU" in reason


@pytest.mark.skipif(sys.platform != "linux", reason="PoCL build flags stand-in is Linux")
def test_a_machine_whose_pocl_cannot_build_renders_on_another_runtime(tmp_path):
    """PoCL rejecting every build (as PyPI's PoCL does on Zen 5): `clao devices` says so,
    and the README's render still works, on Intel's runtime, with nothing on stderr."""
    _need_intel()
    if not _pocl_present():
        pytest.skip("PoCL is not installed")
    env = dict(POCL_EXTRA_BUILD_FLAGS="-mcpu=znver5")
    listed = _clao(["devices"], tmp_path, **env)
    assert listed.returncode == 0 and "unusable:" in listed.stdout, listed.stdout
    out = tmp_path / "out"
    run = _clao(["render", "--size", "64x36", "--out", str(out)], tmp_path, **env)
    assert run.returncode == 0, run.stderr
    assert run.stderr == ""
    report = json.loads((out / "report.json").read_text())
    assert report["device"]["platform"].startswith("Intel")
    pocl = next(f"{pi}:{di}" for pi, di, p, _ in all_devices() if "Portable" in p.name)
    named = _clao(["render", "--size", "16x8", "--device", pocl, "--out",
                   str(tmp_path / "o2")], tmp_path, **env)
    assert named.returncode == 3 and named.stderr.count("\n") == 1, named.stderr
    assert "cannot be used" in named.stderr and not (tmp_path / "o2").exists()


# ---- kernels that do not build ------------------------------------------------------------
BROKEN = '#include "common.h"\n__kernel void k(__global float* x)\n{\n' \
         '    x[0] = undefined_thing;\n}\n'


def test_a_plugin_kernel_with_an_error_names_file_and_line(device, tmp_path, capfd):
    from clao.resources import using_kernel_dirs
    (tmp_path / "broken.cl").write_text(BROKEN)
    with using_kernel_dirs([tmp_path]), pytest.raises(PluginKernelError) as err:
        device.program("broken.cl")
    e = err.value
    assert e.exit_code == 2
    assert e.file == str(tmp_path / "broken.cl") and e.line == 4
    assert "undefined_thing" in e.message and "\n" not in str(e)
    assert "fix the kernel" in e.fix
    assert capfd.readouterr().err == ""            # no compiler chatter on stderr


def test_an_error_in_an_included_header_names_the_header(device, tmp_path):
    from clao.resources import using_kernel_dirs
    (tmp_path / "mine.h").write_text("float twice(float v)\n{\n    return v * oops;\n}\n")
    (tmp_path / "uses.cl").write_text('#include "mine.h"\n__kernel void k(__global float* x)'
                                      ' { x[0] = twice(x[0]); }\n')
    with using_kernel_dirs([tmp_path]), pytest.raises(PluginKernelError) as err:
        device.program("uses.cl")
    assert err.value.file == str(tmp_path / "mine.h") and err.value.line == 3


def test_a_compiler_that_ignores_line_directives_still_names_the_header(tmp_path):
    """NVIDIA's OpenCL compiler reports `<kernel>:LINE` with LINE counted in the source as
    handed over (headers written in), ignoring `#line`: mapped back to the header's line."""
    from clao.device import build_error, resolve_includes
    (tmp_path / "mine.h").write_text("float twice(float v)\n{\n    return v * oops;\n}\n")
    (tmp_path / "uses.cl").write_text('#include "mine.h"\n__kernel void k(__global float* x)'
                                      ' { x[0] = twice(x[0]); }\n')
    source = '#line 1 "uses.cl"\n' + resolve_includes(tmp_path / "uses.cl")
    physical = source.split("\n").index("    return v * oops;") + 1
    log = f"<kernel>:{physical}:16: error: use of undeclared identifier 'oops'"
    err = build_error(log, tmp_path / "uses.cl", (tmp_path,), "a GPU", source=source)
    assert err.file == str(tmp_path / "mine.h") and err.line == 3, (err.file, err.line)
    after = source.split("\n").index("__kernel void k(__global float* x) { x[0] = "
                                      "twice(x[0]); }") + 1
    err = build_error(f"<kernel>:{after}:40: error: oops", tmp_path / "uses.cl", (tmp_path,),
                      "a GPU", source=source)
    assert err.file == str(tmp_path / "uses.cl") and err.line == 2, (err.file, err.line)


def test_clao_kernel_rejected_by_a_driver_is_the_environment(device):
    with pytest.raises(KernelBuildError) as err:
        device.program("bilateral.cl", {"RADIUS": "(("})
    e = err.value
    assert e.exit_code == 3 and e.file.endswith("bilateral.cl") and e.line
    assert "--device" in e.fix and "\n" not in str(e)


def test_build_error_reads_pocl_and_clang_log_styles(tmp_path):
    from clao.device import build_error
    path = tmp_path / "x.cl"
    path.write_text("")
    pocl = build_error("clBuildProgram failed\n\nerror: x.cl:7:3: use of undeclared "
                       "identifier 'a'\nerror: x.cl:9:1: expected ';'\n", path, (), "D")
    clang = build_error('x.cl:7:3: error: use of undeclared identifier \'a\'\n'
                        'x.cl:7:3: warning: unused\n', path, (), "D")
    for e in (pocl, clang):
        assert isinstance(e, PluginKernelError) and e.line == 7 and e.file == str(path)
    assert "(and 1 more)" in pocl.message and "more" not in clang.message


# ---- commands over several devices ----------------------------------------------------
def test_bench_skips_a_device_that_cannot_build(monkeypatch, tmp_path, capsys):
    from clao.benchmark import run_bench
    found = all_devices()
    if len(found) < 2:
        pytest.skip("needs two OpenCL devices")
    first = found[0][3]
    _break(monkeypatch, lambda p, d: d.int_ptr == first.int_ptr)
    rows = run_bench(["demo"], ["ssao"], devices="all", sizes=["16x8"], runs=1,
                     out_dir=tmp_path, echo=lambda *_: None, plot=False)
    err = capsys.readouterr().err
    assert err.count("skipping device") == 1 and "unknown target CPU" in err
    timed = {(r["platform"], r["device"]) for r in rows}
    assert timed and (found[0][2].name.strip(), first.name.strip()) not in timed
    assert (tmp_path / "bench.json").is_file()


def test_bench_goes_on_when_a_device_fails_mid_run(monkeypatch, tmp_path, capsys):
    import clao.benchmark as bench
    from clao.device import get_device
    found = all_devices()
    if len(found) < 2:
        pytest.skip("needs two OpenCL devices")
    bad = get_device(f"{found[0][0]}:{found[0][1]}")
    real = bench._bench_device

    def failing(dev, *a):
        if dev is bad:
            raise KernelBuildError("kernel does not compile on it", file="ssao.cl", line=3)
        return real(dev, *a)
    monkeypatch.setattr(bench, "_bench_device", failing)
    rows = bench.run_bench(["demo"], ["ssao"], devices="all", sizes=["16x8"], runs=1,
                           out_dir=tmp_path, echo=lambda *_: None, plot=False)
    assert rows and capsys.readouterr().err.count("skipping device") == 1


def test_sweep_devices_skip_the_unusable_and_name_each_device_once(monkeypatch, capsys):
    from clao.evidence.sweep import resolve_devices
    found = all_devices()
    assert resolve_devices(["cpu", "cpu"]) == ["cpu"]
    if len(found) < 2:
        pytest.skip("needs two OpenCL devices")
    first = found[0][3]
    _break(monkeypatch, lambda p, d: d.int_ptr == first.int_ptr)
    got = resolve_devices(["all"])
    assert f"{found[0][0]}:{found[0][1]}" not in got and got
    assert capsys.readouterr().err.count("skipping device") == 1


def test_opencl_errors_from_a_worker_pickle():
    import pickle

    import pyopencl as cl

    from clao.evidence.jobs import portable_opencl_error
    try:
        cl.Buffer(select_device(None).context, cl.mem_flags.READ_WRITE, size=0)
    except cl.Error as exc:
        raised = exc
    else:
        pytest.skip("this driver accepts a zero-size buffer")
    with pytest.raises(Exception):
        pickle.dumps(raised)
    portable = portable_opencl_error(raised, "0:0")
    back = pickle.loads(pickle.dumps(portable))
    assert back.exit_code in (1, 3) and str(back) == str(portable)


def test_kernels_build_quietly_on_every_device(device, capfd):
    """Normal runs show no compiler chatter (Intel's runtime warns per kernel)."""
    from clao.api import render
    render("demo", device=device, size=(32, 18), outputs=["ao"])
    err = capfd.readouterr().err
    assert err == "", err
    assert np.isfinite(render("demo", device=device, size=(32, 18),
                              outputs=["ao"]).outputs["ao"]).all()


def test_registration_is_checked_once_per_process(monkeypatch):
    """`_cl()` runs before every OpenCL call; the metadata scan behind it runs once."""
    calls = []
    monkeypatch.setattr(runtimes, "_REGISTERED", [])
    monkeypatch.setattr(runtimes, "_CHECKED", [])
    monkeypatch.setattr(runtimes, "intel_library", lambda: calls.append(1))
    for _ in range(3):
        assert runtimes.register_pip_runtimes() == []
    assert calls == [1]
