"""The `clao` command line: a thin layer over `clao.render` and friends.

Every `ClaoError` is printed as one line (file, YAML line, fix) with its exit status:
2 for a user's mistake, 3 for the environment, 4 for a `tune` that found nothing within its
budget. Tracebacks only with --debug.

The parser is built from the standard library alone, so that `clao --help` and a mistyped
argument answer at once; each command imports what it needs (numpy, networkx, pydantic,
OpenCL) in its handler.
"""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from .errors import ClaoError, EnvironmentProblem, UserError
from .evidence.metric_table import METRIC_TABLE

# the metrics --metric takes, known without numpy: the parser is built from the standard
# library alone
METRIC_NAMES = tuple(METRIC_TABLE)


class _Parser(argparse.ArgumentParser):
    # a function whose text ends the help, called only when the help is printed: listing the
    # stages loads the registry and its plugins, which no other use of the parser needs
    help_listing = None

    def error(self, message):           # argparse's own exit 2, but in clao's one-line form
        self.print_usage(sys.stderr)
        print(f"clao: error: {message}", file=sys.stderr)
        sys.exit(2)

    def format_help(self):
        if self.help_listing is not None:
            self.epilog = self.help_listing()
        return super().format_help()


def _packaged_graphs() -> list[str]:
    from .resources import packaged_names         # the standard library alone
    return packaged_names("graphs")


def _wrapped(label: str, names: list[str], indent: str = "  ") -> list[str]:
    import textwrap
    return textwrap.wrap(", ".join(names), width=86, initial_indent=f"{indent}{label}: ",
                         subsequent_indent=indent + "  ")


def stages_and_graphs_help() -> str:
    """The end of `clao render --help`: every stage by family (clao's and plugins') and every
    packaged graph, from the registry and graphs/ as they are now."""
    lines = ["stages (a graph node's `stage:`), from clao and its plugins:"]
    try:
        from .stages import stage_names, stage_owner
        names = stage_names()
        for family in ("gbuffer", "ao", "filter", "shade"):
            of_family = [n for n in names if n.split(".", 1)[0] == family]
            if of_family:
                lines += _wrapped(family, of_family)
        plugins = [n for n in names if stage_owner(n) != "clao"]
        if plugins:
            lines += _wrapped("from plugins", plugins)
    except ClaoError as exc:                  # a broken plugin: the help still prints
        lines.append(f"  (cannot be listed: {exc})")
    lines += _wrapped("packaged graphs (--graph NAME)", _packaged_graphs(), indent="")
    return "\n".join(lines)


def _key_values(pairs: list[str], flag: str, form: str, example: str,
                parse=None) -> dict:
    """`KEY=VALUE` arguments of `flag` as a dict, values through `parse` (YAML scalars by
    default); a missing `=` is the user's mistake, with `example` as the fix."""
    from .yamlio import parse_value
    out = {}
    for item in pairs or []:
        if "=" not in item:
            raise UserError(f"{flag} {item!r}: expected {form}", fix=f"for example {example}")
        key, value = item.split("=", 1)
        out[key.strip()] = (parse or parse_value)(value)
    return out


def _overrides(pairs: list[str]) -> dict:
    return _key_values(pairs, "--set", "NODE.PARAM=VALUE", "--set ssao.samples=64")


def stage_table(stages: list[dict], culled: list[dict]) -> str:
    rows = [("node", "stage", "device ms", "host ms")]
    for s in stages:
        dev = "-" if s["device_ms"] is None else f"{s['device_ms']:.3f}"
        rows.append((s["node"], s["stage"], dev, f"{s['host_ms']:.2f}"))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = []
    for k, r in enumerate(rows):
        lines.append("  " + "  ".join(c.ljust(widths[i]) if i < 2 else c.rjust(widths[i])
                                      for i, c in enumerate(r)))
        if k == 0:
            lines.append("  " + "  ".join("-" * w for w in widths))
    for c in culled:
        lines.append(f"  culled {c['node']}: {c['reason']}")
    return "\n".join(lines)


def cmd_render(args) -> int:
    from . import progress
    from .api import check_seed, prepare_run, render_prepared
    from .device import get_device
    from .graph.spec import load_graph

    progress.enable(progress.wanted(args.no_progress))
    check_seed(args.seed, "--seed")
    if args.conventions and not args.gbuffer:
        raise UserError("--conventions says how a --gbuffer file is stored, and no "
                        "--gbuffer is given", fix="add --gbuffer FILE, or drop --conventions")
    if args.gbuffer:
        return render_imported(args)
    # every file and value is checked before a device is chosen or touched
    overrides = _overrides(args.set)
    if args.frames is not None:
        from .frames import check_frames
        check_frames(args.frames)
        if args.exr:
            raise UserError("--exr writes one frame's outputs.exr; --frames writes a "
                            "folder a frame", fix="drop --exr, or drop --frames")
    graph = load_graph(args.graph)
    outputs, hidden = exr_outputs(args, graph)
    if args.frames is not None and args.reference is not None:
        from .evidence.frames_reference import reference_outputs
        outputs, hidden = reference_outputs(args.output, graph)
    prepared = prepare_run(args.scene, graph, size=args.size, overrides=overrides,
                           outputs=outputs, camera=args.camera)
    check_reference_request(args)
    check_out_dir(args.out)
    dev = get_device(args.device)
    print(f"device: {dev.describe()}")
    if args.frames is not None:
        return _render_frames(args, prepared, dev, hidden, overrides)
    result = render_prepared(prepared, device=dev, seed=args.seed, out_dir=args.out,
                             hidden_outputs=hidden)
    print_render(result, Path(args.out), hidden)
    ref = None
    if args.reference is not None:
        ref = render_against_reference(args, result, prepared.scene, prepared.graph)
    if args.exr:
        write_exr_file(args.out, result, hidden, None if ref is None else ref.ao)
    return 0


def print_render(result, out: Path, hidden=()) -> None:
    from .output import output_files
    rep = result.report
    print(f"scene {rep['scene']}, graph {rep['graph']}, {rep['size'][0]}x{rep['size'][1]}, "
          f"seed {rep['seed']}")
    print(stage_table(rep["stages"], rep["culled"]))
    print(f"  total device {rep['total_device_ms']:.3f} ms, transfers {rep['transfer_ms']:.3f}"
          f" ms, scene load {rep['load_ms']:.1f} ms, wall {rep['wall_ms']:.1f} ms")
    for name, value in result.outputs.items():
        if name in hidden:
            continue
        files = [str(out / f) for f in output_files(name, value)]
        print(f"wrote {', '.join(files[:-1])} and {files[-1]}")
    for item in rep.get("not_written", []):
        print(f"not written: {item['output']} ({item['reason']})")
    for path in rep.get("extra_files", []):
        print(f"wrote {path} (the scene used; edit it and render it again)")
    print(f"wrote {out / 'report.json'}")


def exr_outputs(args, graph, has_motion: bool = False):
    """(outputs to plan, those only --exr needs): with --exr, the G-buffer ports the EXR
    must carry to be read back are added to what was asked for."""
    from .io.export import GBUFFER_EXPORT
    from .graph.imported import gbuffer_node_name
    asked = list(args.output or [])
    if not args.exr:
        return asked or None, ()
    node = gbuffer_node_name(graph)
    ports = graph.nodes[node].stage_cls.outputs
    base = asked or list(graph.outputs)
    hidden = []
    for port in GBUFFER_EXPORT:
        if port not in ports or (ports[port].optional and not
                                 (port == "motion" and has_motion)):
            continue
        name = f"{node}.{port}"
        if name not in base:
            hidden.append(name)
    return base + hidden, tuple(hidden)


def write_exr_file(out, result, hidden, reference=None, quiet: bool = False) -> None:
    """DIR/outputs.exr: the outputs asked for, the G-buffer ports, the reference."""
    from .io.export import GBUFFER_EXPORT, write_outputs_exr
    from .graph.imported import gbuffer_node_name
    plan = result.plan
    gnode = gbuffer_node_name(plan.graph)
    ports, gbuffer, shown = {}, {}, {}
    for name, (nd, port) in plan.outputs.items():
        if name not in result.outputs:
            continue
        ports[name] = plan.graph.nodes[nd].stage_cls.outputs[port]
        if nd == gnode and port in GBUFFER_EXPORT:
            gbuffer[port] = result.outputs[name]
        if name not in hidden:
            shown[name] = result.outputs[name]
    path = write_outputs_exr(out, shown, ports, gbuffer, result.view.fov_y, reference,
                             result.view)
    if not quiet:
        print(f"wrote {path}")


def render_imported(args) -> int:
    """`clao render --gbuffer FILE|PATTERN`: the graph with its G-buffer node replaced by
    gbuffer.load; one frame into --out, several into --out/frames/0000/ …"""
    from .api import prepare_run, render_prepared
    from .device import get_device
    from .graph.spec import load_graph
    from .io.formats import frame_size
    from .graph.imported import (check_motion, check_sequence, frame_has_channel,
                              imported_graph, imported_scene, resolve_conventions_arg,
                              sequence_view_matrices, write_sequence_report)
    if args.reference is not None:
        raise UserError("--reference ray-traces the scene, and a --gbuffer file has no "
                        "geometry", fix="drop --reference; a file's own ray-traced AO is its "
                        "ao_truth channel (clao sweep --gbuffer compares against it)")
    if getattr(args, "frames", None) is not None:
        raise UserError("--frames renders a scene's camera path; with --gbuffer the frames "
                        "are the files the pattern matches", fix="drop --frames")
    if args.size:
        raise UserError(f"--size {args.size}: an imported G-buffer renders at its own size "
                        "(clao does not resample it)", fix="drop --size")
    overrides = _overrides(args.set)
    conventions = resolve_conventions_arg(args.conventions)
    pattern = str(Path(args.gbuffer).expanduser().absolute())
    frames = check_sequence(pattern, conventions)
    graph = load_graph(args.graph)
    has_motion = frame_has_channel(frames[0].path, conventions, "motion")
    outputs, hidden = exr_outputs(args, imported_graph(graph, frames[0].path, conventions),
                                  has_motion)
    explicit_scene = args.scene != "demo"

    def prepare(k, fr):
        g = imported_graph(graph, pattern if len(frames) > 1 else fr.path, conventions,
                           k if len(frames) > 1 else 0)
        scene = args.scene if explicit_scene else imported_scene(fr.path, frame_size(fr.path))
        return prepare_run(scene, g, size=None, overrides=overrides, outputs=outputs)

    first = prepare(0, frames[0])          # every file and value checked before any device
    matrices = sequence_view_matrices(frames, conventions)
    check_motion(first.plan, frames, conventions, matrices)
    check_out_dir(args.out)
    dev = get_device(args.device)
    print(f"device: {dev.describe()}")
    out = Path(args.out)
    if len(frames) == 1:
        result = render_prepared(first, device=dev, seed=args.seed, out_dir=out,
                                 hidden_outputs=hidden)
        print_render(result, out, hidden)
        if args.exr:
            write_exr_file(out, result, hidden)
        return 0
    # a sequence is written into a staging folder beside --out and moved in at the end, so
    # that a frame that fails leaves no partial sequence behind
    import shutil
    import tempfile
    out.absolute().parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".clao-frames-", dir=out.absolute().parent))
    # what stateful stages (temporal accumulation) keep is carried from frame to frame, with
    # the frame index (per-frame noise) and the cameras where the conventions give them, as
    # `--frames` does; a graph without such stages renders each file as it renders alone
    # (and as `sweep --gbuffer` rows it), frame 0's noise
    stateful = any(first.graph.nodes[n].stage_cls.state for n in first.plan.order)
    states: dict = {}
    try:
        reports = []
        for k, fr in enumerate(frames):
            prepared = first if k == 0 else prepare(k, fr)
            dest = staging / "frames" / f"{k:04d}"
            result = render_prepared(
                prepared, device=dev, seed=args.seed, out_dir=dest, hidden_outputs=hidden,
                **({"frame": k, "view_matrix": matrices[k], "states": states,
                    "previous_view_matrix": matrices[k - 1] if k else None}
                   if stateful else {}))
            result.report["gbuffer_file"] = fr.path
            if args.exr:
                write_exr_file(dest, result, hidden, quiet=True)
            print(f"frame {k:04d} ({Path(fr.path).name}): device "
                  f"{result.report['total_device_ms']:.3f} ms, wrote {out / 'frames' / f'{k:04d}'}")
            reports.append(result.report)
            del result
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.json").unlink(missing_ok=True)
        if (out / "frames").exists():
            shutil.rmtree(out / "frames")
        (staging / "frames").rename(out / "frames")
        for k in range(len(frames)):          # the frames' reports name where files are now
            rep = out / "frames" / f"{k:04d}" / "report.json"
            rep.write_text(rep.read_text().replace(str(staging / "frames"),
                                                   str(out / "frames")))
        print(f"wrote {write_sequence_report(out, reports)} ({len(frames)} frames)")
    finally:
        for st in states.values():
            for img in st.values():
                if img is not None:
                    img.release()
        shutil.rmtree(staging, ignore_errors=True)
    return 0


def _render_frames(args, prepared, dev, hidden=(), overrides=None) -> int:
    from .rendering import render_frames_prepared
    against = None
    if args.reference is not None:
        # every frame's reference is looked up (and computed) before the first renders
        from .evidence.frames_reference import FramesAgainstReference
        against = FramesAgainstReference(args.scene, prepared, overrides or {}, args.frames,
                                         args.reference)
        against.prefetch(progress=sys.stderr.isatty())
    result = render_frames_prepared(
        prepared, device=dev, seed=args.seed, out_dir=args.out, frames=args.frames,
        hidden_outputs=hidden, annotate=against.annotate if against else None,
        summarise=against.summarise if against else None)
    rep = result.report
    print(f"scene {rep['scene']}, graph {rep['graph']}, {rep['size'][0]}x{rep['size'][1]}, "
          f"seed {rep['seed']}, {rep['frames']} frames"
          + (" along the scene's camera_path" if rep["camera_path"] else " of a still camera"))
    print(stage_table(result.frames[-1].report["stages"], rep["culled"]))
    print(f"  device per frame: median {rep['median_device_ms']:.3f} ms, mean "
          f"{rep['mean_device_ms']:.3f} ms; total device {rep['total_device_ms']:.3f} ms, "
          f"wall {rep['wall_ms']:.1f} ms")
    out = Path(args.out)
    last = f"{rep['frames'] - 1:04d}"
    print(f"wrote {out / 'frames' / '0000'} ... {out / 'frames' / last}")
    if "preview" in rep:
        print(f"wrote {out / 'contact.png'} and {out / 'preview.gif'} "
              f"(output {rep['preview']['output']})")
    for item in rep.get("not_written", []):
        print(f"not written: {item['output']} ({item['reason']})")
    if against is not None:
        ref = rep["reference"]
        mean = ref["mean"]

        def num(v, fmt=".4f"):
            return "-" if v is None else format(v, fmt)
        temporal = (f"flicker {num(ref['flicker'])} (the references' own "
                    f"{num(ref['flicker_reference'])})" if ref["camera_still"] else
                    f"temporal instability {num(ref['temporal_instability'])}")
        print(f"against each frame's reference ({ref['stage']}, {ref['samples']} spp, radius "
              f"{ref['radius']:g}): mean over {rep['frames']} frames MAE {num(mean['mae'])}, "
              f"RMSE {num(mean['rmse'])}, SSIM {num(mean['ssim'])}, FLIP {num(mean['flip'])}, "
              f"bias {num(mean['bias'], '+.4f')}; last frame MAE "
              f"{num(ref['mae_frames'][-1])}; {temporal}; ghosting {num(ref['ghosting'])}")
        print(f"wrote ao_error.png, compare.png and reference.npy/.png in each of "
              f"{out / 'frames'}/*")
    print(f"wrote {out / 'report.json'}")
    return 0


def check_reference_request(args) -> None:
    """`--reference` needs the AO output and an AO radius; checked before any work."""
    if getattr(args, "reference", None) is None:
        return
    from .graph.roles import ao_radius
    from .graph.spec import load_graph
    if args.reference < 1:
        raise UserError(f"--reference {args.reference}: needs at least one ray per pixel",
                        fix="give --reference N with N ≥ 1 (default 1024)")
    if args.output and "ao" not in args.output:
        raise UserError("--reference compares output `ao`, which --output leaves out",
                        fix="add --output ao")
    graph = load_graph(args.graph)
    ao_radius(graph, graph.validated_params(_overrides(args.set)))


def render_against_reference(args, result, scene=None, graph=None) -> None:
    """`clao render --reference [N]`: the cached ray-traced reference of the same scene,
    camera, size and AO radius; writes ao_error.png, ao_flip_error.png and compare.png and
    prints metrics.
    `scene` and `graph` are the render's (loaded again from `args` when not given)."""
    import dataclasses

    from .evidence.images import write_error_images
    from .evidence.reference import ReferenceRequest, fastest_device_spec, get_reference
    from .graph.roles import ao_radius, falloff_definition, gbuffer_node
    from .graph.spec import load_graph
    from .scene import load_scene
    scene = scene if scene is not None else load_scene(args.scene)
    graph = graph if graph is not None else load_graph(args.graph)
    if "ao" not in result.outputs:
        raise UserError(f"graph {graph.name!r} produced no `ao` output to compare",
                        fix="use a graph with an `ao` output")
    params = graph.validated_params(_overrides(args.set), scene=scene)
    _, _, radius = ao_radius(graph, params)
    gnode = gbuffer_node(graph)
    w, h = result.report["size"]
    camera = int(getattr(args, "camera", 0) or 0)        # the view the render used
    seen = scene.with_camera(camera) if camera else scene
    if (w, h) != (seen.width, seen.height):
        seen = dataclasses.replace(seen, width=w, height=h)
    req = ReferenceRequest(str(args.scene), camera, (w, h),
                           graph.nodes[gnode].stage,
                           tuple(sorted(params[gnode].model_dump().items())), radius,
                           args.reference,
                           falloff_range=falloff_definition(graph, params)).with_key(seen)
    ref, cached = get_reference(req, scene=seen, device=fastest_device_spec(),
                                progress=sys.stderr.isatty())
    metrics = write_error_images(args.out, result.outputs["ao"], ref, label=graph.name)
    _write_reference_arrays(Path(args.out), ref.ao)      # for `clao report`'s flip view
    how = "cached" if cached else f"computed in {ref.meta['ms'] / 1e3:.1f} s"
    psnr = metrics["psnr"]
    print(f"against the reference ({ref.meta['stage']}, {ref.meta['samples']} spp, "
          f"radius {radius:g}, {how}): MAE {metrics['mae']:.4f}, RMSE {metrics['rmse']:.4f} "
          f"(noise floor {metrics['noise_floor']:.4f}), SSIM {metrics['ssim']:.4f}, "
          f"PSNR {'inf' if psnr == float('inf') else f'{psnr:.2f}'}, FLIP {metrics['flip']:.4f}, "
          f"bias {metrics['bias']:+.4f}")
    if ref.screen is not None:
        from .evidence.metrics import compare
        vs = compare(result.outputs["ao"], ref.screen, ref.mask)
        own = compare(ref.screen, ref.ao, ref.mask)
        print(f"against the screen-space reference (ao.ssrt, {ref.meta['screen']['rays']} "
              f"rays, thickness = radius, one layer): MAE {vs['mae']:.4f}, bias "
              f"{vs['bias']:+.4f} (the technique's approximation); the screen-space reference "
              f"against the ray-traced one: MAE {own['mae']:.4f}, bias {own['bias']:+.4f} "
              "(what the depth buffer does not hold); the two need not add up")
        _write_attribution(Path(args.out), metrics, vs, own, ref)
    out = Path(args.out)
    print(f"wrote {out / 'ao_error.png'}, {out / 'compare.png'} and "
          f"{out / 'reference.npy'}/.png")
    return ref


def _write_attribution(out: Path, truth: dict, vs: dict, own: dict, ref) -> None:
    """`error_sources.json` beside a `render --reference`: the AO against the ray-traced
    reference, against the screen-space reference, and that one against the first."""
    import json
    from .evidence.metrics import as_json
    from .files import write_text_atomic
    keys = ("mae", "rmse", "psnr", "ssim", "bias")
    doc = {"vs_reference": {k: as_json(truth.get(k)) for k in keys if k in truth},
           "vs_screen_ref": {k: as_json(vs[k]) for k in keys},
           "screen_ref_vs_reference": {k: as_json(own[k]) for k in keys},
           "screen_ref": ref.meta.get("screen", {}),
           "reference_definition": ref.meta.get("definition", "hard cut at the radius"),
           "note": "the two parts need not add up: errors of opposite sign cancel"}
    write_text_atomic(out / "error_sources.json", json.dumps(doc, indent=1))


def _write_reference_arrays(out: Path, ao) -> None:
    from .evidence.images import write_reference_arrays
    write_reference_arrays(out, ao)


def check_out_dir(out: str) -> None:
    """--out must be a folder or creatable as one; checked before any work, created later."""
    import os
    path = Path(out).absolute()
    if path.exists() and not path.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder", fix="give a folder path")
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise UserError(f"--out {out}: cannot create a folder under {parent}",
                        fix="give a writable folder path")


def cmd_devices(args) -> int:
    from .device import _type_name, all_devices, device_verdict, INSTALL_HINT
    found = all_devices()
    if not found:
        raise EnvironmentProblem("no OpenCL platform or device found", fix=INSTALL_HINT)
    last = None
    for pi, di, platform, dev in found:
        if pi != last:
            print(f"platform {pi}: {platform.name.strip()} ({platform.version.strip()})")
            last = pi
        print(f"  {pi}:{di}  {dev.name.strip()}  [{_type_name(dev)}]  "
              f"{dev.max_compute_units} CUs, {dev.global_mem_size / 2**30:.1f} GiB, "
              f"driver {dev.driver_version.strip()}")
        verdict = device_verdict(platform, dev)
        if not verdict.usable:
            print(f"       {verdict.line()}")
    return 0


def cmd_graph_show(args) -> int:
    from .graph.plan import make_plan
    from .graph.spec import load_graph
    graph = load_graph(args.graph)
    effects = None
    if args.scene:
        from .scene import load_scene
        effects = load_scene(args.scene).effects
    plan = make_plan(graph, args.output or None, effects)
    print(plan.describe())
    if args.dot:
        try:
            Path(args.dot).write_text(plan.to_dot())
        except OSError as exc:
            raise UserError(f"--dot {args.dot}: cannot write ({exc.strerror})",
                            fix="give a path in a writable folder") from None
        print(f"wrote {args.dot}")
    return 0


def cmd_validate(args) -> int:
    """Check every file, printing one line for each, then exit 2 if any was bad."""
    bad = 0
    conventions = None
    if args.conventions:
        from .graph.imported import resolve_conventions_arg
        conventions = resolve_conventions_arg(args.conventions)
    for f in args.files:
        try:
            if conventions or _is_gbuffer_path(f):
                _validate_gbuffer(f, conventions)
            else:
                _validate_one(f)
        except ClaoError as exc:
            if args.debug:
                raise
            print(f"clao: error: {exc}", file=sys.stderr)
            bad += 1
    if bad and len(args.files) > 1:
        print(f"clao: {bad} of {len(args.files)} files are not valid", file=sys.stderr)
    return 2 if bad else 0


def _is_gbuffer_path(f: str) -> bool:
    from .io.sequence import is_sequence
    p = Path(f)
    return p.suffix.lower() in (".exr", ".npz") or p.is_dir() or is_sequence(f)


def _validate_gbuffer(f: str, conventions: str | None) -> None:
    """A G-buffer file, folder or sequence read frame by frame as gbuffer.load would,
    every frame checked against the conventions (one frame in memory at a time)."""
    from .graph.imported import check_sequence
    from .io.conventions import load_conventions
    from .io.sequence import camera_for, load_cameras
    from .stages.gbuffer_load import load_gbuffer, resolve_relative
    frames = check_sequence(f, conventions, where="FILE")
    conv = load_conventions(conventions)
    cams = None
    if conv is not None and conv.conv.cameras is not None:
        cams = load_cameras(resolve_relative(conv.conv.cameras, conv.base_dir))
    size = None
    seen = set()
    centres = set()
    for fr in frames:
        cam = camera_for(cams, fr.number) if cams else None
        gb, view, dropped, extras = load_gbuffer(fr.path, conv, cam)
        if size is not None and (view.width, view.height) != size:
            raise UserError(f"frame {fr.number} is {view.width}x{view.height} but the first "
                            f"is {size[0]}x{size[1]}", file=fr.path,
                            fix="export every frame at the same resolution")
        size = (view.width, view.height)
        seen |= set(extras)
        fov = view.fov_y
        if not view.symmetric:       # an off-centre or jittered camera: say where its axis is
            centres.add(tuple(round(c, 4) for c in view.principal_point))
        del gb, extras
    extra = f"; with {', '.join(sorted(seen))}" if seen else ""
    if len(centres) == 1:
        extra += "; principal point ({:.4g}, {:.4g}) px".format(*next(iter(centres)))
    elif centres:
        extra += f"; {len(centres)} principal points (an off-centre or jittered camera)"
    n = len(frames)
    print(f"{f}: valid G-buffer ({n} frame{'s' if n != 1 else ''}, {size[0]}x{size[1]}, "
          f"fov_y {fov:.4g}{extra})")


def _validate_one(f: str) -> None:
    # each kind of file imports only what checking it needs (a graph: no scene models)
    from .yamlio import load_file
    path = Path(f)
    if path.suffix.lower() not in (".yaml", ".yml") and path.is_file():
        from .scene import is_mesh_file, load_scene
        if is_mesh_file(path):
            s = load_scene(path)
            print(f"{f}: valid mesh ({len(s.objects[0].faces)} triangles; `clao render {f}` "
                  "frames it on a ground plane)")
            return
    from .evidence.sweep import is_sweep_file, load_sweep_file, plan_sweep
    if is_sweep_file(f):
        plan = plan_sweep(load_sweep_file(f))      # scenes, graphs, grid: no device touched
        print(f"{f}: valid sweep file ({len(plan.jobs)} combinations, "
              f"{len(plan.references)} references)")
        return
    data = load_file(f)
    scene_keys = {"camera", "image", "objects", "lights", "effects"}
    is_graph = isinstance(data, dict) and bool({"nodes", "outputs"} & set(data)) \
        and not (scene_keys & set(data))
    if is_graph:
        from .graph.spec import load_graph
        g = load_graph(f)
        print(f"{f}: valid graph {g.name!r} ({len(g.nodes)} nodes, outputs "
              f"{', '.join(g.outputs)})")
    else:
        from .scene import load_scene
        s = load_scene(f)
        print(f"{f}: valid scene {s.name!r} ({len(s.objects)} objects, "
              f"{s.triangle_count} triangles, {s.width}x{s.height})")


def cmd_bench(args) -> int:
    from .benchmark import check_runs, run_bench
    check_runs(args.runs)
    check_out_dir(args.out)
    run_bench(scenes=args.scenes or ["demo"], graphs=args.graph or ["ssao"],
              devices=args.devices, sizes=args.size or [None], runs=args.runs, out_dir=args.out,
              overrides=_overrides(args.set), schedule=_schedule(args.schedule))
    return 0


def _schedule(pairs: list[str]) -> dict:
    from .yamlio import parse_value

    def knob(value: str):            # a shape (8x8) stays text; numbers and words parse
        value = value.strip()
        return value if "x" in value.lower() else parse_value(value)
    return _key_values(pairs, "--schedule", "KNOB=VALUE",
                       "--schedule local=8x8 or --schedule loops=runtime", knob)


def sweep_spec_from_args(args):
    """The sweep's spec from `clao sweep` arguments: a sweep file as the base (if given),
    each flag given on the command line replacing the file's value."""
    from .api import parse_size
    from .evidence.sweep import SweepSpec, is_sweep_file, load_sweep_file, parse_grid_arg
    files = [s for s in args.inputs if is_sweep_file(s)]
    scenes = [s for s in args.inputs if s not in files]
    if len(files) > 1:
        raise UserError(f"give one sweep file, not {len(files)} ({', '.join(files)})",
                        fix="merge them into one sweep file")
    spec = load_sweep_file(files[0]) if files else SweepSpec()
    if scenes:
        spec.scenes = scenes
    if args.graph:
        spec.graphs = args.graph
    for item in args.grid:
        key, values = parse_grid_arg(item)
        spec.grid[key] = values
        spec.where.pop(key, None)
    if args.size:
        spec.sizes = [parse_size(s) for s in args.size]
    if args.device:
        spec.devices = [d.strip() for d in args.device.split(",") if d.strip()] or [None]
    for name in ("workers", "runs", "reference_samples", "seed"):
        value = getattr(args, name)
        if value is not None:
            setattr(spec, name, value)
            spec.where.pop(name, None)
    if args.metric is not None:
        from .evidence.metrics import get_metric
        spec.metric = get_metric(args.metric).name
    if args.budgets is not None:
        from .evidence.front import parse_budgets
        spec.budgets = parse_budgets(args.budgets)
    if args.frames is not None:
        from .frames import check_frames
        spec.frames = [check_frames(args.frames)]
        spec.where["frames"] = ("--frames", None)
    return spec


def cmd_sweep(args) -> int:
    from .evidence.sweep import plan_sweep, run_sweep
    spec = sweep_spec_from_args(args)
    if args.conventions and not args.gbuffer:
        raise UserError("--conventions says how a --gbuffer file is stored, and no "
                        "--gbuffer is given", fix="add --gbuffer PATTERN, or drop --conventions")
    if args.gbuffer:
        from .evidence.imported import run_imported_sweep
        if [s for s in args.inputs if s]:
            raise UserError("with --gbuffer the frames are the combinations; scenes and sweep "
                            "files are not swept alongside", fix="drop the SCENE arguments")
        if args.scheduler or (args.workers not in (None, 0, 1)):
            raise UserError("a --gbuffer sweep runs in this process, one frame at a time",
                            fix="drop --scheduler and --workers")
        check_out_dir(args.out)
        run_imported_sweep(spec, args.gbuffer, args.conventions, args.out, resume=args.resume)
        return 0
    plan_sweep(spec)                       # every file, grid entry and value checked first
    check_out_dir(args.out)
    run_sweep(spec, args.out, resume=args.resume, scheduler=args.scheduler,
              progress=None if not args.no_progress else False)
    return 0


def cmd_report(args) -> int:
    from .evidence.report import build_report
    budgets = None
    if args.budgets is not None:
        from .evidence.front import parse_budgets
        budgets = parse_budgets(args.budgets)
    path = build_report(args.dir, metric=args.metric, budgets=budgets)
    print(f"wrote {path}")
    return 0


def cmd_tune(args) -> int:
    from .evidence.tune import tune
    check_out_dir(args.out)
    tune(args.graph, args.scenes or ["demo"], budget_ms=args.budget_ms, device=args.device,
         trials=args.trials, out_dir=args.out, size=args.size, runs=args.runs,
         reference_samples=args.reference_samples, metric=args.metric, seed=args.seed,
         progress=not args.no_progress and sys.stderr.isatty())
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="clao", description="Ambient occlusion on OpenCL, as a graph of stages.")
    p.add_argument("--debug", action="store_true",
                   help="show tracebacks, library warnings and kernel compiler output")
    from ._version import __version__
    p.add_argument("--version", action="version", version=f"clao {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("render", help="render a scene through a graph",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.help_listing = stages_and_graphs_help
    r.add_argument("scene", nargs="?", default="demo", metavar="SCENE",
                   help="a scene YAML, a packaged scene's name (default demo) or a bare mesh "
                   "file (framed on a ground plane; the scene used is written as scene.yaml)")
    r.add_argument("--graph", default="ssao", metavar="GRAPH",
                   help="a graph YAML or a packaged graph: "
                   + ", ".join(f"{g} (default)" if g == "ssao" else g
                               for g in _packaged_graphs()))
    r.add_argument("--out", default="out", metavar="DIR",
                   help="folder for NAME.npy, NAME.png and report.json (default ./out)")
    r.add_argument("--device", default=None, metavar="SPEC",
                   help="cpu, gpu, P:D or part of a device name (default $CLAO_DEVICE, else "
                   "the first GPU, else the CPU)")
    r.add_argument("--size", default=None, metavar="WxH",
                   help="image size, overriding the scene's (for example 640x360)")
    r.add_argument("--camera", type=int, default=0, metavar="K",
                   help="which view of the scene's `cameras:` list to render (default 0)")
    r.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override a node's parameter; the value parses as YAML (repeatable)")
    r.add_argument("--output", action="append", default=[], metavar="NAME",
                   help="write only this graph output or NODE.PORT; what no requested output "
                   "needs is culled (repeatable)")
    r.add_argument("--seed", type=int, default=0, metavar="N",
                   help="the run's base seed (default 0)")
    r.add_argument("--no-progress", action="store_true",
                   help="no progress bars (they show only when stderr is a terminal)")
    r.add_argument("--reference", type=int, nargs="?", const=1024, default=None, metavar="N",
                   help="also compare output ao with the cached ray-traced reference (N rays "
                   "per pixel, default 1024): writes ao_error.png and compare.png")
    r.add_argument("--gbuffer", default=None, metavar="FILE|PATTERN",
                   help="replace the graph's G-buffer node by gbuffer.load of this .npz, .exr "
                   "or folder of .npy/.pfm channels, or a %%04d pattern / glob of them (one "
                   "per frame, written to DIR/frames/0000/ ...)")
    r.add_argument("--conventions", default=None, metavar="FILE",
                   help="how the --gbuffer file stores its G-buffer: a conventions YAML or a "
                   "preset (blender, plain, clao); default the file's own")
    r.add_argument("--exr", action="store_true",
                   help="also write DIR/outputs.exr: the outputs, the G-buffer ports to read "
                   "it back, and the reference as ao_truth where computed")
    r.add_argument("--frames", type=int, default=None, metavar="N",
                   help="render N frames along the scene's camera_path (or of its still "
                   "camera) into DIR/frames/0000/ ..., with contact.png and preview.gif")
    r.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks, library warnings and kernel compiler output")
    r.set_defaults(fn=cmd_render)

    d = sub.add_parser("devices", help="list OpenCL platforms and devices")
    d.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks")
    d.set_defaults(fn=cmd_devices)

    g = sub.add_parser("graph", help="inspect graphs")
    gsub = g.add_subparsers(dest="graph_command", required=True, parser_class=_Parser)
    gs = gsub.add_parser("show", help="print the resolved plan")
    gs.add_argument("graph", metavar="GRAPH", help="a graph YAML or a packaged graph's name")
    gs.add_argument("--scene", default=None, metavar="SCENE",
                    help="apply this scene's effects (ao: false culls the AO nodes)")
    gs.add_argument("--output", action="append", default=[], metavar="NAME",
                    help="plan only for this output or NODE.PORT (repeatable)")
    gs.add_argument("--dot", default=None, metavar="FILE",
                    help="also write the plan as Graphviz dot")
    gs.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks")
    gs.set_defaults(fn=cmd_graph_show)

    v = sub.add_parser("validate", help="check scene, graph and sweep files")
    v.add_argument("files", nargs="+", metavar="FILE",
                   help="scene, graph or sweep YAML files, mesh files, or G-buffer files "
                   "(.exr, .npz, a folder of channel files, a %%04d pattern or glob)")
    v.add_argument("--conventions", default=None, metavar="FILE",
                   help="check the G-buffer FILEs against this conventions file or preset")
    v.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks")
    v.set_defaults(fn=cmd_validate)

    b = sub.add_parser("bench", help="time graphs per stage on devices",
                       description="Time each stage of graphs on every OpenCL device (or those "
                       "named) over a series of sizes; write bench.json and scaling.png and "
                       "print a table with each device's name and driver version.")
    b.add_argument("scenes", nargs="*", metavar="SCENE",
                   help="scene files or packaged names (default demo)")
    b.add_argument("--graph", action="append", default=[], metavar="GRAPH",
                   help="graph to time (repeatable; default ssao)")
    b.add_argument("--devices", default="all", metavar="all|SPEC,...",
                   help="devices to time: all (default) or comma-separated cpu, gpu, P:D or "
                   "parts of names")
    b.add_argument("--size", action="append", default=[], metavar="WxH",
                   help="image size (repeatable, a resolution series; default the scene's)")
    b.add_argument("--runs", type=int, default=5, metavar="N",
                   help="timed runs after one warm-up; median, min and max kept (default 5)")
    b.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override a parameter in the graphs that have the node (repeatable)")
    b.add_argument("--schedule", action="append", default=[], metavar="KNOB=VALUE",
                   help="force a schedule knob on every node that has it, e.g. local=8x8, "
                   "loops=runtime, pixels_per_item=1, bvh=binary (repeatable)")
    b.add_argument("--out", default="out", metavar="DIR",
                   help="folder for bench.json and scaling.png (default ./out)")
    b.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks")
    b.set_defaults(fn=cmd_bench)

    rp = sub.add_parser("report", help="write DIR/report.html for a render, bench or sweep "
                                       "folder (self-contained, viewable offline)")
    rp.add_argument("dir", help="the --out folder of `clao render`, `clao bench` or "
                                "`clao sweep`")
    rp.add_argument("--metric", default=None, metavar="NAME",
                    help="what a sweep's plots, front and budget list rank by: "
                    f"{', '.join(METRIC_NAMES)} (default: the sweep's own, else mae)")
    rp.add_argument("--budgets", default=None, metavar="MS,MS,...",
                    help="time budgets to recommend a setting for (default: the sweep's, "
                    "else 1, 2, 4, 8, … ms up to the slowest row)")
    rp.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                    help="show tracebacks")
    rp.set_defaults(fn=cmd_report)

    t = sub.add_parser("tune", help="search a graph's parameters for the lowest error "
                                    "against the reference within a device-time budget")
    t.add_argument("graph", help="a graph YAML or a packaged graph's name")
    t.add_argument("scenes", nargs="*", help="scenes to tune on (default: demo); each "
                   "scene's cameras (or a seeded orbit) are split into tuning and held-out "
                   "views")
    t.add_argument("--budget-ms", required=True, metavar="X",
                   help="device time allowed for every node after the G-buffer, ms; "
                   "`default`: the default settings' own measured time")
    t.add_argument("--device", default=None, help="cpu, gpu, P:D or part of a device name")
    t.add_argument("--trials", type=int, default=30, help="optuna trials (default 30)")
    t.add_argument("--out", default="out", help="folder for best.yaml, trials.csv, "
                   "tune.json and the resumable optuna journal")
    t.add_argument("--size", default=None, metavar="WxH",
                   help="image size of every scene (default: each scene's own)")
    t.add_argument("--runs", type=int, default=3, help="timed runs per view after a "
                   "warm-up; the median counts (default 3)")
    t.add_argument("--reference-samples", type=int, default=256,
                   help="rays per pixel of the cached reference (default 256)")
    t.add_argument("--metric", default="mae", metavar="|".join(METRIC_NAMES),
                   help="error against the reference to rank by: "
                   f"{', '.join(METRIC_NAMES)} (default mae; higher is better for psnr and "
                   "ssim)")
    t.add_argument("--seed", type=int, default=0, help="seed of the search and the renders")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks")
    t.set_defaults(fn=cmd_tune)

    sw = sub.add_parser("sweep", help="error against device time over a parameter grid",
                        description="Render every combination of scenes (and their cameras), "
                        "sizes, graphs and grid values; compare each output `ao` with the "
                        "cached ray-traced reference; write sweep.csv, sweep.json, sweep.md "
                        "and pareto.png.")
    sw.add_argument("inputs", nargs="*", metavar="SCENE|SWEEP.yaml",
                    help="scenes (files or packaged names; default demo), or one sweep file "
                    "with scenes:, graphs:, grid:, sizes:, devices:, runs:, reference_samples:")
    sw.add_argument("--graph", action="append", default=[], metavar="GRAPH",
                    help="graph to sweep (repeatable; default: every packaged graph with an "
                    "`ao` output other than the reference)")
    sw.add_argument("--grid", action="append", default=[], metavar="NODE.PARAM=V1,V2,...",
                    help="values of one parameter (repeatable; applies to every graph with "
                    "that node; `auto` takes 4 values of the declared tuning range; default: "
                    "the AO node's first tunable integer range or preset, auto)")
    sw.add_argument("--size", action="append", default=[], metavar="WxH",
                    help="image size (repeatable; default each scene's own)")
    sw.add_argument("--device", default=None, metavar="SPEC[,SPEC...]|all",
                    help="devices whose workers share the combinations (default "
                    "$CLAO_DEVICE, else the first GPU, else the CPU)")
    sw.add_argument("--workers", type=int, default=None, metavar="N",
                    help="worker processes per device (default 1; 0 runs everything in this "
                    "process, without Dask)")
    sw.add_argument("--runs", type=int, default=None, metavar="N",
                    help="timed runs per combination after one warm-up (at least 5, the "
                    "default; up to 30 while the median's 95 %% interval is wider than 10 %%); "
                    "the median and its interval are kept")
    sw.add_argument("--metric", default=None, metavar="|".join(METRIC_NAMES),
                    help="the error every plot, front and summary ranks by (default mae; "
                    "for psnr and ssim higher is better)")
    sw.add_argument("--frames", type=int, default=None, metavar="N",
                    help="measure N-frame sequences along each scene's camera_path (or of a "
                    "still camera) against per-frame references: the last frame's metrics, "
                    "per-frame time, flicker, temporal instability and ghosting")
    sw.add_argument("--budgets", default=None, metavar="MS,MS,...",
                    help="time budgets sweep.md recommends a setting for (default 1, 2, 4, "
                    "8, … ms up to the slowest row)")
    sw.add_argument("--reference-samples", type=int, default=None, metavar="N",
                    dest="reference_samples",
                    help="rays per pixel of the ray-traced reference (default 1024)")
    sw.add_argument("--seed", type=int, default=None, help="base seed of every render "
                    "(default 0)")
    sw.add_argument("--gbuffer", default=None, metavar="FILE|PATTERN",
                    help="sweep over imported frames (an .exr/.npz or a %%04d pattern or glob "
                    "of them) instead of scenes, each frame against its ao_truth channel")
    sw.add_argument("--conventions", default=None, metavar="FILE",
                    help="how the --gbuffer frames are stored (a conventions YAML or preset)")
    sw.add_argument("--resume", action="store_true",
                    help="skip combinations already committed in --out")
    sw.add_argument("--out", default="out", help="output folder (default ./out)")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on an existing Dask cluster, tcp://HOST:PORT (default "
                    "$CLAO_DASK_SCHEDULER; else a local cluster, one worker per device)")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                    help="show tracebacks")
    sw.set_defaults(fn=cmd_sweep)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from .device import show_build_logs
    show_build_logs(args.debug)
    library_logs = _LibraryLogs()
    if not args.debug:                   # with --debug, Python's own handling: tracebacks
        logging.getLogger().addHandler(library_logs)
    try:
        return int(args.fn(args) or 0)
    except ClaoError as exc:
        if args.debug:
            raise
        print(f"clao: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("clao: interrupted; nothing half-written was left in the output folder",
              file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug:
            raise
        problem = _environment_problem(exc)
        if problem:
            print(f"clao: error: {problem}", file=sys.stderr)
            return 3
        print(f"clao: internal error: {exc.__class__.__name__}: {exc} "
              "(this is a bug in clao; run with --debug for the traceback)", file=sys.stderr)
        return 1
    finally:
        show_build_logs(False)
        logging.getLogger().removeHandler(library_logs)


class _LibraryLogs(logging.Handler):
    """Libraries' warnings (trimesh's, say) as one line each, once, without the traceback
    that Python's last-resort handler would print."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.seen: set[tuple[str, str]] = set()

    def emit(self, record):
        key = (record.name, record.getMessage())
        if key not in self.seen:
            self.seen.add(key)
            print(f"clao: warning: {record.name}: {record.getMessage()} (run with --debug "
                  "for details)", file=sys.stderr)


def _environment_problem(exc: Exception) -> str | None:
    """The message for an OpenCL failure that the machine causes (out of memory, a
    driver's runtime failure), or None. `LogicError` (an invalid argument or work-group
    size) is clao's bug, not the machine's, and is reported as one."""
    try:
        import pyopencl as cl
    except ImportError:
        return None
    if isinstance(exc, cl.LogicError):
        return None
    if isinstance(exc, cl.MemoryError):
        return f"OpenCL ran out of memory: {exc} (fix: try a smaller --size or another --device)"
    if isinstance(exc, cl.RuntimeError):
        return f"OpenCL failed: {exc} (fix: try another --device or update its driver)"
    return None


if __name__ == "__main__":
    sys.exit(main())
