"""`clao render --exr`: one multi-layer `outputs.exr` beside the .npy/.png files, holding
every output asked for and always the G-buffer ports needed to read it back (position,
depth, normal, albedo, mask; motion where present) and the reference as `ao_truth` where
one was computed. Channels are `NAME` for scalars, `NAME.R/G/B` for colour and `NAME.X/Y/Z`
(`.X/.Y` for motion) for vectors, float32, ZIP; the header's `clao_conventions` attribute
holds the conventions (YAML), so `--gbuffer DIR/outputs.exr` reads it back with no
conventions file."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .conventions import PRESETS

# the G-buffer ports the file always carries, as `node.port` outputs of the graph
GBUFFER_EXPORT = ("position", "depth", "normal", "albedo", "mask", "motion")
EXR_NAME = "outputs.exr"


def exr_channels(name: str, value, encoding: str) -> dict[str, np.ndarray]:
    """The EXR channels of one output array `name`."""
    a = np.asarray(value, np.float32)
    if a.ndim == 2:
        return {name: a}
    if a.shape[2] == 2:
        return {f"{name}.X": a[..., 0], f"{name}.Y": a[..., 1]}
    suffix = "RGB" if encoding == "color" else "XYZ"
    return {f"{name}.{s}": a[..., k] for k, s in enumerate(suffix)}


def header_text(fov_y: float, present: set[str], view=None) -> str:
    """The conventions of clao's own EXR: preset `clao`, its channels that are present, the
    projection of its view: fov_y for a symmetric camera, else the view's matrix (its
    principal-point shift as m02, m12; `view` a `clao.core.view.View`)."""
    import yaml
    chans = {k: v for k, v in PRESETS["clao"]["channels"].items() if k in present}
    projection = {"fov_y": float(fov_y)}
    if view is not None and not view.symmetric:
        projection = {"matrix": [[float(x) for x in row] for row in view.matrix()]}
    data = {"preset": "clao", "channels": chans, "depth": "view_z", "normals": "view",
            "normal_encoding": "unit", "projection": projection}
    return yaml.safe_dump(data, sort_keys=False)


def write_outputs_exr(out_dir: str | Path, outputs: dict, ports: dict, gbuffer: dict,
                      fov_y: float, reference: np.ndarray | None = None, view=None) -> Path:
    """Write `out_dir/outputs.exr` (atomically): `outputs` {name: array} with their
    `ports` (for colour or vector naming), `gbuffer` {port: array} of the run's G-buffer
    node, `reference` the ray-traced AO if computed. MIP-chain outputs are left out (they
    are no image of the frame's size)."""
    from ..files import write_atomic
    from ..output import is_mip_value
    from .exr import write_exr
    channels: dict[str, np.ndarray] = {}
    for port in GBUFFER_EXPORT:
        if port in gbuffer:
            enc = "color" if port == "albedo" else ""
            channels.update(exr_channels(port, gbuffer[port], enc))
    present = {p for p in GBUFFER_EXPORT if p in gbuffer}
    if reference is not None:
        channels["ao_truth"] = np.asarray(reference, np.float32)
        present.add("ao_truth")
    for name, value in outputs.items():
        if is_mip_value(value):
            continue
        enc = ports[name].png_encoding if name in ports else ""
        channels.update(exr_channels(name, value, enc))
    attrs = {"clao_conventions": header_text(fov_y, present, view),
             "clao_fov_y": repr(float(fov_y))}
    path = Path(out_dir) / EXR_NAME
    write_atomic(path, lambda t: write_exr(t, channels, attrs))
    return path
