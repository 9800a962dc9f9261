"""The `clao` command line: a thin layer over `clao.render` and friends.

Every `ClaoError` is printed as one line (file, YAML line, fix) with its exit status:
2 for a user's mistake, 3 for the environment. Tracebacks only with --debug.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import ClaoError, EnvironmentProblem, UserError
from .output import output_files


class _Parser(argparse.ArgumentParser):
    def error(self, message):           # argparse's own exit 2, but in clao's one-line form
        self.print_usage(sys.stderr)
        print(f"clao: error: {message}", file=sys.stderr)
        sys.exit(2)


def _overrides(pairs: list[str]) -> dict:
    from .yamlio import parse_value
    out = {}
    for item in pairs or []:
        if "=" not in item:
            raise UserError(f"--set {item!r}: expected NODE.PARAM=VALUE",
                            fix="for example --set ssao.samples=64")
        key, value = item.split("=", 1)
        out[key.strip()] = parse_value(value)
    return out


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
    from .api import parse_size, render
    from .device import get_device
    from .graph.plan import make_plan
    from .graph.spec import load_graph
    from .scene import load_scene

    # every file and value is checked before a device is chosen or touched
    graph = load_graph(args.graph)
    overrides = _overrides(args.set)
    graph.validated_params(overrides)
    parse_size(args.size)
    scene = load_scene(args.scene)
    make_plan(graph, args.output or None, scene.effects)
    check_out_dir(args.out)
    dev = get_device(args.device)
    print(f"device: {dev.describe()}")
    result = render(scene, graph, device=dev, size=args.size, overrides=overrides,
                    outputs=args.output or None, seed=args.seed, out_dir=args.out,
                    progress=sys.stderr.isatty())
    rep = result.report
    print(f"scene {rep['scene']}, graph {rep['graph']}, {rep['size'][0]}x{rep['size'][1]}, "
          f"seed {rep['seed']}")
    print(stage_table(rep["stages"], rep["culled"]))
    print(f"  total device {rep['total_device_ms']:.3f} ms, transfers {rep['transfer_ms']:.3f}"
          f" ms, wall {rep['wall_ms']:.1f} ms")
    out = Path(args.out)
    for name, value in result.outputs.items():
        files = [str(out / f) for f in output_files(name, value)]
        print(f"wrote {', '.join(files[:-1])} and {files[-1]}")
    for item in rep.get("not_written", []):
        print(f"not written: {item['output']} ({item['reason']})")
    print(f"wrote {out / 'report.json'}")
    return 0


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
    from .device import _type_name, all_devices, INSTALL_HINT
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
    return 0


def cmd_graph_show(args) -> int:
    from .graph.plan import make_plan
    from .graph.spec import load_graph
    from .scene import load_scene
    graph = load_graph(args.graph)
    effects = load_scene(args.scene).effects if args.scene else None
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
    from .graph.spec import load_graph
    from .scene import load_scene
    from .yamlio import load_file
    for f in args.files:
        data = load_file(f)
        scene_keys = {"camera", "image", "objects", "lights", "effects"}
        is_graph = isinstance(data, dict) and bool({"nodes", "outputs"} & set(data)) \
            and not (scene_keys & set(data))
        if is_graph:
            g = load_graph(f)
            print(f"{f}: valid graph {g.name!r} ({len(g.nodes)} nodes, outputs "
                  f"{', '.join(g.outputs)})")
        else:
            s = load_scene(f)
            print(f"{f}: valid scene {s.name!r} ({len(s.objects)} objects, "
                  f"{s.triangle_count} triangles, {s.width}x{s.height})")
    return 0


def cmd_bench(args) -> int:
    from .benchmark import run_bench
    run_bench(scenes=args.scenes or ["demo"], graphs=args.graph or ["ssao"],
              devices=args.devices, sizes=args.size or [None], runs=args.runs, out_dir=args.out)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="clao", description="Ambient occlusion on OpenCL, as a graph of stages.")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("render", help="render a scene through a graph")
    r.add_argument("scene", nargs="?", default="demo")
    r.add_argument("--graph", default="ssao")
    r.add_argument("--out", default="out")
    r.add_argument("--device", default=None)
    r.add_argument("--size", default=None)
    r.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
    r.add_argument("--output", action="append", default=[], metavar="NAME")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks")
    r.set_defaults(fn=cmd_render)

    d = sub.add_parser("devices", help="list OpenCL platforms and devices")
    d.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks")
    d.set_defaults(fn=cmd_devices)

    g = sub.add_parser("graph", help="inspect graphs")
    gsub = g.add_subparsers(dest="graph_command", required=True, parser_class=_Parser)
    gs = gsub.add_parser("show", help="print the resolved plan")
    gs.add_argument("graph")
    gs.add_argument("--scene", default=None)
    gs.add_argument("--output", action="append", default=[])
    gs.add_argument("--dot", default=None)
    gs.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks")
    gs.set_defaults(fn=cmd_graph_show)

    v = sub.add_parser("validate", help="check scene and graph files")
    v.add_argument("files", nargs="+")
    v.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks")
    v.set_defaults(fn=cmd_validate)

    b = sub.add_parser("bench", help="time graphs per stage on devices")
    b.add_argument("scenes", nargs="*")
    b.add_argument("--graph", action="append", default=[])
    b.add_argument("--devices", default="all")
    b.add_argument("--size", action="append", default=[])
    b.add_argument("--runs", type=int, default=5)
    b.add_argument("--out", default="out")
    b.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks")
    b.set_defaults(fn=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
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


def _environment_problem(exc: Exception) -> str | None:
    try:
        import pyopencl as cl
    except ImportError:
        return None
    if isinstance(exc, (cl.MemoryError, cl.LogicError, cl.RuntimeError)):
        return (f"OpenCL failed: {exc} (fix: try a smaller --size or another --device)")
    return None


if __name__ == "__main__":
    sys.exit(main())
