"""`--frames N`: a sequence of renders along the scene's `camera_path` (or N frames of a
still camera), with the state that stateful stages (`Stage.state`) keep from frame to frame.

Each frame runs the same plan on the same device: the scene seen through frame k's camera
(`Scene.with_frame`), the frame index and the previous frame's world-to-view matrix in the
`RunContext` (the G-buffer's motion vectors, the temporal filter's reprojection), and one
`states` dict carried from frame to frame. With an output folder it writes

    DIR/frames/0000/ ...   what a single render writes (NAME.npy, NAME.png, report.json)
    DIR/contact.png        the frames of one output side by side (`ao` where there is one)
    DIR/preview.gif        the same frames as an animation (imageio's GIF writer, pillow)
    DIR/report.json        the first frame's header, "frames": N, per-frame totals, and the
                           totals over all frames

all staged in a hidden folder of DIR and moved into place at the end, so that a failure
leaves no half-written sequence.
"""
from __future__ import annotations

import json
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import UserError

MAX_FRAMES = 100000
PREVIEW_TILE_WIDTH = 320          # contact sheet and preview frames at most this wide
PREVIEW_FPS = 12


def check_frames(frames, what: str = "--frames") -> int:
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)):
        raise UserError(f"{what} {frames!r}: expected a whole number of frames ≥ 1",
                        fix=f"give {what} 8, for example")
    if not 1 <= int(frames) <= MAX_FRAMES:
        raise UserError(f"{what} {frames} is out of range", fix=f"give 1 to {MAX_FRAMES} frames")
    return int(frames)


@dataclass
class FrameResult:
    outputs: dict
    report: dict
    camera: object = None           # the `Camera` of this frame


@dataclass
class FramesRun:
    frames: list[FrameResult] = field(default_factory=list)
    report: dict = field(default_factory=dict)


def _camera_json(cam) -> dict:
    return {"position": [float(x) for x in cam.position],
            "look_at": [float(x) for x in cam.look_at], "up": [float(x) for x in cam.up],
            "fov_y": float(cam.fov_y)}


def _evict_view(scene, view_matrix: np.ndarray) -> None:
    """Drop the scene's caches keyed by one camera (per-view triangle data, device copies),
    so that a long sequence does not keep one of each per frame."""
    key_bytes = view_matrix.tobytes()
    for key in list(scene.cache):
        if isinstance(key, tuple) and key_bytes in key:
            scene.cache.pop(key, None)


def run_frames(prepared, dev, *, seed: int, frames: int, keep_outputs=None,
               on_frame=None, schedule: dict | None = None) -> FramesRun:
    """Render `frames` frames of a `PreparedRun` on device `dev`; `on_frame(k, result)`
    is called after each. `keep_outputs` (names) limits what each frame's result keeps in
    memory (None: everything)."""
    from .graph.run import run_plan
    plan, scene = prepared.plan, prepared.scene
    states: dict = {}
    previous = None
    run = FramesRun()
    try:
        for k in range(frames):
            t0 = time.perf_counter()
            scene_k = scene.with_frame(k, frames)
            vm = scene_k.camera.view_matrix
            result = run_plan(plan, dev, prepared.params, scene=scene_k, view=scene_k.view,
                              seed=seed, frame=k, view_matrix=vm, previous_view_matrix=previous,
                              states=states, schedule=schedule)
            if previous is not None and not np.array_equal(previous, vm):
                _evict_view(scene, previous)
            previous = vm
            report = {
                "frame": k, "camera": _camera_json(scene_k.camera),
                "stages": result.stages,
                "total_device_ms": float(sum(s["device_ms"] or 0.0 for s in result.stages)),
                "transfer_ms": float(result.transfer_ms),
                "wall_ms": float((time.perf_counter() - t0) * 1e3),
            }
            outputs = result.outputs if keep_outputs is None else \
                {n: v for n, v in result.outputs.items() if n in keep_outputs}
            fr = FrameResult(outputs, report, scene_k.camera)
            fr.ports, fr.view = result.ports, result.view
            if on_frame is not None:
                on_frame(k, fr, result)
            run.frames.append(fr)
    finally:
        for st in states.values():
            for img in st.values():
                if img is not None:
                    img.release()
    return run


def preview_output(outputs: dict) -> str | None:
    """The output the contact sheet and preview show: `ao`, else the first scalar or colour
    image."""
    if "ao" in outputs:
        return "ao"
    for name, v in outputs.items():
        if not isinstance(v, (list, tuple)) and np.ndim(v) in (2, 3) and \
                (np.ndim(v) == 2 or np.shape(v)[2] == 3):
            return name
    return None


def _tile(pixels: np.ndarray) -> np.ndarray:
    step = max(1, int(np.ceil(pixels.shape[1] / PREVIEW_TILE_WIDTH)))
    tile = pixels[::step, ::step]
    return np.repeat(tile[..., None], 3, -1) if tile.ndim == 2 else tile


def contact_sheet(tiles: list[np.ndarray], columns: int | None = None) -> np.ndarray:
    """8-bit RGB tiles (all one size) side by side, row by row, 2-pixel grey gutters."""
    n = len(tiles)
    columns = columns or int(min(n, max(1, round(np.sqrt(n * 16 / 9)))))
    rows = -(-n // columns)
    h, w = tiles[0].shape[:2]
    gap = 2
    sheet = np.full((rows * (h + gap) - gap, columns * (w + gap) - gap, 3), 64, np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[r * (h + gap):r * (h + gap) + h, c * (w + gap):c * (w + gap) + w] = t
    return sheet


def totals(frames: list[FrameResult]) -> dict:
    dev = [f.report["total_device_ms"] for f in frames]
    return {"total_device_ms": float(sum(dev)),
            "mean_device_ms": float(np.mean(dev)) if dev else 0.0,
            "median_device_ms": float(np.median(dev)) if dev else 0.0,
            "transfer_ms": float(sum(f.report["transfer_ms"] for f in frames))}


def render_frames(prepared, dev, *, seed: int, frames: int, out_dir=None,
                  schedule: dict | None = None, hidden_outputs=(), annotate=None,
                  summarise=None) -> FramesRun:
    """The sequence of `frames` frames, written to `out_dir` when given (see the module).
    `hidden_outputs` are kept in memory but not written. `annotate(k, frame, folder)`,
    called after frame k renders and before its report is written, writes what it likes
    into the frame's (staged) folder and returns entries for the frame's report.json;
    `summarise(run)` returns entries for the sequence's report.json. Both run before
    anything is moved into `out_dir`, so that their failure leaves nothing half-written."""
    from .output import to_png_pixels, write_outputs
    frames = check_frames(frames)
    stage = None
    tiles: list[np.ndarray] = []
    shown = {"name": None}
    if out_dir is not None:
        out = Path(out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create the output folder ({exc.strerror})", file=str(out),
                            fix="give a writable folder as --out") from None
        stage = Path(tempfile.mkdtemp(prefix=".frames-", dir=out))

    def on_frame(k, fr, result):
        if stage is None:
            if annotate is not None:
                fr.report.update(annotate(k, fr, None) or {})
            return
        visible = {n: v for n, v in result.outputs.items() if n not in hidden_outputs}
        name = shown["name"] = shown["name"] or preview_output(visible)
        rep = dict(fr.report)
        folder = stage / "frames" / f"{k:04d}"
        if annotate is not None:
            folder.mkdir(parents=True, exist_ok=True)
            extra = annotate(k, fr, folder) or {}
            rep.update(extra)
            fr.report.update(extra)
        write_outputs(folder, visible, result.ports, rep)
        if name is not None and name in result.outputs:
            port = result.ports.get(name)
            pixels, _ = to_png_pixels(result.outputs[name],
                                      port.png_encoding if port is not None else "unit")
            tiles.append(_tile(pixels))

    try:
        run = run_frames(prepared, dev, seed=seed, frames=frames, on_frame=on_frame,
                         schedule=schedule)
        scene, graph = prepared.scene, prepared.graph
        first = run.frames[0]
        view = first.view or scene.view
        report = {
            "device": {k: dev.info()[k] for k in ("platform", "name", "type", "driver")},
            "scene": scene.name, "graph": graph.name, "size": [view.width, view.height],
            "seed": int(seed), "camera": prepared.camera, "frames": frames,
            "camera_path": scene.camera_path is not None,
            "stateful": {n: list(graph.nodes[n].stage_cls.state) for n in prepared.plan.order
                         if graph.nodes[n].stage_cls.state},
            "culled": [{"node": n, "reason": r} for n, r in prepared.plan.culled.items()],
            "not_written": [{"output": k, "reason": r}
                            for k, r in prepared.plan.dropped_outputs.items()],
            "per_frame": [{**{k: f.report[k] for k in ("frame", "camera", "total_device_ms",
                                                       "transfer_ms", "wall_ms")},
                           **({"mae": f.report["reference"].get("mae")}
                              if "reference" in f.report else {})}
                          for f in run.frames],
            **totals(run.frames),
            "load_ms": float(prepared.load_ms),
        }
        if summarise is not None:
            report.update(summarise(run) or {})
        report["wall_ms"] = float((time.perf_counter() - prepared.started) * 1e3)
        if stage is not None:
            import imageio.v3 as iio
            if tiles:
                iio.imwrite(stage / "contact.png", contact_sheet(tiles), extension=".png")
                iio.imwrite(stage / "preview.gif", np.stack(tiles), extension=".gif",
                            duration=int(1000 / PREVIEW_FPS), loop=0)
                report["preview"] = {"output": shown["name"], "contact_sheet": "contact.png",
                                     "animation": "preview.gif"}
            (stage / "report.json").write_text(json.dumps(report, indent=2) + "\n")
            _move_into(stage, Path(out_dir))
            stage = None
        run.report = report
        return run
    finally:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)


def _move_into(stage: Path, out: Path) -> None:
    """Replace out/frames, out/contact.png, out/preview.gif and out/report.json by the
    staged ones (the report last)."""
    stale = out / "report.json"
    if stale.exists():
        stale.unlink()
    for name in ("frames", "contact.png", "preview.gif"):
        target = out / name
        if target.is_dir():
            shutil.rmtree(target)
        elif target.exists():
            target.unlink()
        if (stage / name).exists():
            (stage / name).rename(target)
    (stage / "report.json").rename(out / "report.json")
    shutil.rmtree(stage, ignore_errors=True)
