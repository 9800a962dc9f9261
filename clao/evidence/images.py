"""Error images of one render against its reference: `ao_error.png`, the signed error
(technique − reference; red: too bright, blue: too dark) with a colour bar,
`ao_flip_error.png`, NVIDIA FLIP's perceptual error map (0 to 1) with a colour bar, and
`compare.png`, reference | technique | error side by side, labelled, with the metrics."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .metrics import compare


def error_limit(error: np.ndarray, mask: np.ndarray) -> float:
    """Symmetric colour range: the 99th percentile of |error| over the mask (≥ 0.02), so
    that a few outliers do not wash the map out."""
    m = mask > 0.5
    if not m.any():
        return 0.1
    return float(max(np.percentile(np.abs(error[m]), 99), 0.02))


def _error_axes(ax, fig, error, mask, lim):
    import numpy.ma as ma
    import matplotlib
    cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad="0.6")   # background grey
    img = ax.imshow(ma.masked_where(mask <= 0.5, error), cmap=cmap, vmin=-lim, vmax=lim,
                    interpolation="nearest")
    bar = fig.colorbar(img, ax=ax, fraction=0.046, pad=0.03)
    bar.set_label("technique − reference (AO; + too bright)")
    ax.set_axis_off()
    return img


def write_error_images(out_dir: str | Path, technique: np.ndarray, reference,
                       label: str = "technique") -> dict:
    """Write ao_error.png and compare.png into `out_dir`; return the metrics (with the
    reference's noise floor). `reference` is a `reference.Reference`."""
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from ..files import write_atomic
    from .metrics import corrected_rmse, masked_flip, noise_floor

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(technique, np.float64)
    r = np.asarray(reference.ao, np.float64)
    mask = np.asarray(reference.mask)
    err = t - r
    lim = error_limit(err, mask)
    metrics = compare(t, r, mask)
    floor = noise_floor(reference.stderr, mask)
    metrics.update(noise_floor=floor, rmse_corrected=corrected_rmse(metrics["rmse"], floor))
    metrics["flip"], flip = masked_flip(t, r, mask)
    h, w = t.shape
    aspect = w / h

    fig, ax = plt.subplots(figsize=(min(12, 5 * aspect + 1.8), 5.4))
    _error_axes(ax, fig, err, mask, lim)
    ax.set_title(f"{label}: signed error against the ray-traced reference "
                 f"({reference.meta.get('samples')} spp); grey = background", fontsize=10)
    fig.tight_layout()
    write_atomic(out / "ao_error.png", lambda p: fig.savefig(p, format="png", dpi=110))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(min(12, 5 * aspect + 1.8), 5.4))
    shown = ax.imshow(flip, cmap="magma", vmin=0, vmax=1, interpolation="nearest")
    fig.colorbar(shown, ax=ax, fraction=0.046, pad=0.03).set_label("FLIP error (0 none, 1 most)")
    ax.set_axis_off()
    ax.set_title(f"{label}: NVIDIA FLIP against the reference, mean over geometry "
                 f"{metrics['flip']:.4f}", fontsize=10)
    fig.tight_layout()
    write_atomic(out / "ao_flip_error.png", lambda p: fig.savefig(p, format="png", dpi=110))
    plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(min(20, 3 * (4 * aspect) + 2.5), 4.6))
    for ax, img, title in ((axes[0], r, f"reference (ray traced, "
                            f"{reference.meta.get('samples')} spp)"),
                           (axes[1], t, label)):
        shown = ax.imshow(img, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(title, fontsize=10)
        ax.set_axis_off()
    fig.colorbar(shown, ax=axes[:2].tolist(), fraction=0.025, pad=0.02).set_label(
        "AO (accessibility)")
    _error_axes(axes[2], fig, err, mask, lim)
    psnr = metrics["psnr"]
    axes[2].set_title(f"error: MAE {metrics['mae']:.4f}, RMSE {metrics['rmse']:.4f}, "
                      f"bias {metrics['bias']:+.4f}\nSSIM {metrics['ssim']:.3f}, PSNR "
                      f"{'∞' if not np.isfinite(psnr) else f'{psnr:.1f} dB'}, FLIP "
                      f"{metrics['flip']:.3f}", fontsize=9)
    write_atomic(out / "compare.png", lambda p: fig.savefig(p, format="png", dpi=110,
                                                            bbox_inches="tight"))
    plt.close(fig)
    return metrics


def write_reference_arrays(out: Path, ao) -> None:
    """reference.npy and reference.png (the reference AO) into `out`, as a render with
    --reference writes them (for `clao report`'s flip view)."""
    import imageio.v3 as iio

    from ..files import write_atomic
    from ..output import _save_npy, to_png_pixels
    write_atomic(out / "reference.npy", lambda t: _save_npy(t, np.asarray(ao, np.float32)))
    pixels = to_png_pixels(ao, "unit")[0]
    write_atomic(out / "reference.png", lambda t: iio.imwrite(t, pixels, extension=".png"))
