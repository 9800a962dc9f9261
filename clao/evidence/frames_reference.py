"""`clao render --frames N --reference [S]`: every frame of a sequence against its own
ray-traced reference, as `clao render --reference` compares one frame.

Each frame's reference is the scene seen through that frame's camera (`Scene.with_frame`),
at the render's size, G-buffer stage and AO radius, with S samples a pixel: the request a
`clao sweep --frames` row makes of it (`temporal.frame_request`), so the two share the
reference cache. All N are looked up (computed and cached where missing) before the first
frame renders, so that a failure there writes nothing; while the frames render each is read
back from the cache, so that no more than one is held at a time.

Each frame's folder gets what a single `render --reference` writes (ao_error.png,
ao_flip_error.png, compare.png, reference.npy/.png) and its report.json a `reference`
entry with the metrics; the sequence's report.json gets `reference`: the metrics' means
over the frames, each frame's MAE, and the sweep's temporal columns
(`temporal.temporal_metrics`: flicker on a still camera, temporal instability on a moving
one, ghosting), which need the frames' AO, references and true G-buffers held until the
end (H x W of each, per frame).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .metrics import as_json, compare

METRIC_KEYS = ("mae", "rmse", "rmse_corrected", "noise_floor", "psnr", "ssim", "flip", "bias")
GBUFFER_PORTS = ("depth", "position", "motion", "mask")


def reference_outputs(asked, graph) -> tuple[list[str], tuple[str, ...]]:
    """(outputs to plan, those only the comparison needs): `ao` must be among those asked
    for; the G-buffer ports the temporal metrics read are added, not written."""
    from ..graph.roles import gbuffer_node
    gnode = gbuffer_node(graph)
    base = list(asked or graph.outputs)
    hidden = tuple(f"{gnode}.{p}" for p in GBUFFER_PORTS if f"{gnode}.{p}" not in base)
    return base + list(hidden), hidden


class FramesAgainstReference:
    """The per-frame references of a `PreparedRun` rendered for `frames` frames, and the
    `annotate` / `summarise` hooks of `frames.render_frames` that compare against them."""

    def __init__(self, scene_arg: str, prepared, overrides: dict, frames: int, samples: int):
        from ..graph.roles import ao_radius, falloff_definition, gbuffer_node
        from .reference import ReferenceCache, ReferenceRequest
        graph, scene = prepared.graph, prepared.scene
        params = graph.validated_params(overrides, scene=scene)
        self.node, _, self.radius = ao_radius(graph, params)
        self.gnode = gbuffer_node(graph)
        self.label = graph.name
        self.frames = int(frames)
        self.scene = scene
        base = ReferenceRequest(str(scene_arg), int(prepared.camera),
                                (int(prepared.width), int(prepared.height)),
                                graph.nodes[self.gnode].stage,
                                tuple(sorted(params[self.gnode].model_dump().items())),
                                self.radius, int(samples),
                                falloff_range=falloff_definition(graph, params),
                                frames=self.frames)
        self.requests = [dataclasses.replace(base, frame=k).with_key(self.seen(k))
                         for k in range(self.frames)]
        self.cache = ReferenceCache()
        self.cached: list[bool] = []
        self.computed_ms = 0.0
        self.ao: list[np.ndarray] = []
        self.truth: list[np.ndarray] = []
        self.gbuffers: list[dict] = []
        self.views: list[np.ndarray] = []
        self.per_frame: list[dict] = []

    def seen(self, k: int):
        return self.scene.with_frame(k, self.frames) if self.frames > 1 else self.scene

    def _get(self, k: int, progress: bool = False):
        from .reference import fastest_device_spec, get_reference
        return get_reference(self.requests[k], self.cache, scene=self.seen(k),
                             device=fastest_device_spec(), progress=progress)

    def prefetch(self, echo=print, progress: bool = False) -> None:
        """Every frame's reference into the cache (computed where missing), before any
        frame renders."""
        for k in range(self.frames):
            ref, hit = self._get(k, progress)
            self.cached.append(bool(hit))
            if not hit:
                self.computed_ms += float(ref.meta.get("ms", 0.0))
            del ref
        computed = self.cached.count(False)
        echo(f"references: {self.frames} frame(s) at {self.requests[0].samples} spp, radius "
             f"{self.radius:g}: {self.frames - computed} cached, {computed} computed"
             + (f" in {self.computed_ms / 1e3:.1f} s" if computed else ""))

    def annotate(self, k: int, fr, folder) -> dict:
        """Frame k against its reference: error images into `folder` (when given), the
        metrics for its report.json."""
        from .images import write_error_images, write_reference_arrays
        from .metrics import corrected_rmse, masked_flip, noise_floor
        if "ao" not in fr.outputs:
            from ..errors import UserError
            raise UserError(f"graph {self.label!r} produced no `ao` output to compare",
                            fix="use a graph with an `ao` output")
        ref, _ = self._get(k)
        ao = np.asarray(fr.outputs["ao"], np.float32)
        if folder is not None:
            metrics = write_error_images(folder, ao, ref, label=self.label)
            write_reference_arrays(folder, ref.ao)
        else:
            metrics = compare(ao, ref.ao, ref.mask)
            floor = noise_floor(ref.stderr, ref.mask)
            metrics.update(noise_floor=floor,
                           rmse_corrected=corrected_rmse(metrics["rmse"], floor))
            metrics["flip"] = masked_flip(ao, ref.ao, ref.mask)[0]
        entry = {"key": ref.key, "stage": ref.meta.get("stage"), "samples": ref.meta.get(
                 "samples"), "max_distance": ref.meta.get("max_distance"),
                 "definition": ref.meta.get("definition"),
                 "cached": self.cached[k] if k < len(self.cached) else None,
                 **{m: as_json(metrics.get(m)) for m in METRIC_KEYS}}
        if ref.screen is not None:
            vs = compare(ao, ref.screen, ref.mask)
            own = compare(ref.screen, ref.ao, ref.mask)
            entry.update(mae_vs_screen_ref=as_json(vs["mae"]),
                         screen_ref_mae=as_json(own["mae"]))
        self.per_frame.append(entry)
        self.ao.append(ao)
        self.truth.append(np.asarray(ref.ao, np.float32))
        self.gbuffers.append({p: fr.outputs[f"{self.gnode}.{p}"] for p in GBUFFER_PORTS})
        self.views.append(np.asarray(fr.camera.view_matrix, np.float64))
        return {"reference": entry}

    def summarise(self, run) -> dict:
        """The sequence's `reference` entry: means over frames, per-frame MAE, the
        temporal metrics."""
        from .temporal import temporal_metrics
        tm = temporal_metrics(self.ao, self.truth, self.gbuffers, self.views)
        means = {}
        for m in METRIC_KEYS:
            vals = [e[m] for e in self.per_frame if e.get(m) is not None]
            means[m] = float(np.mean(vals)) if vals and all(math.isfinite(v) for v in vals) \
                else None
        doc = {"samples": self.requests[0].samples, "radius": as_json(self.radius),
               "stage": self.per_frame[0]["stage"] if self.per_frame else None,
               "definition": self.per_frame[0]["definition"] if self.per_frame else None,
               "cached": self.cached.count(True), "computed": self.cached.count(False),
               "computed_ms": self.computed_ms,
               "mean": means, **tm.columns()}
        self.ao, self.truth, self.gbuffers = [], [], []     # nothing outlives the summary
        return {"reference": doc}
