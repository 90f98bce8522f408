"""Figures: signals with changepoints and the run-length posterior (as in 001 Fig. 5)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from manigraph.io import atomic_path

MODALITY_LABELS = {
    "pose": "pose (z-scored)",
    "ft": "force/torque (z-scored)",
    "electrodes": "electrodes (z-scored)",
    "vibration": "vibration (z-scored)",
}


def plot_segmentation(
    path: str | Path,
    signal: np.ndarray,
    columns: dict[str, slice],
    changepoints: Sequence[int],
    posterior: np.ndarray | None = None,
    map_run_length: np.ndarray | None = None,
    events: Sequence[tuple[str, int]] = (),
    rate_hz: int = 100,
    title: str = "",
) -> None:
    """Writes a PNG: one panel per modality with detected changepoints (red) and labelled
    events (grey), then the run-length posterior with its MAP path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    n_panels = len(columns) + (posterior is not None)
    fig, axes = plt.subplots(
        n_panels, 1, figsize=(11, 1.9 * n_panels + 0.6), sharex=True, squeeze=False
    )
    axes = axes[:, 0]
    frames = signal.shape[0]
    t = np.arange(frames) / rate_hz
    for ax, (name, cols) in zip(axes, columns.items(), strict=False):
        ax.plot(t, signal[:, cols], lw=0.6)
        ax.set_ylabel(MODALITY_LABELS.get(name, name), fontsize=8)
    for ax in axes:
        for _, f in events:
            ax.axvline(f / rate_hz, color="0.55", lw=1.0, ls=":")
        for c in changepoints:
            ax.axvline(c / rate_hz, color="tab:red", lw=0.9, alpha=0.8)
    if events:
        top = axes[0]
        for name, f in events:
            top.annotate(
                name,
                (f / rate_hz, 1.0),
                xycoords=("data", "axes fraction"),
                rotation=90,
                fontsize=6,
                va="bottom",
                ha="center",
                color="0.3",
            )
    if posterior is not None:
        ax = axes[-1]
        img = np.where(posterior.T > 0, posterior.T, np.nan)
        ax.imshow(
            img,
            origin="lower",
            aspect="auto",
            cmap="Greys",
            norm=LogNorm(vmin=1e-6, vmax=1.0),
            extent=(0, frames / rate_hz, 0, frames),
            interpolation="nearest",
        )
        if map_run_length is not None:
            ax.plot(t, map_run_length, color="tab:blue", lw=0.8, label="MAP run length")
            ax.legend(loc="upper left", fontsize=7)
        ax.set_ylabel("run length\nP(r_t | x_1..t)", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title or "BOCPD segmentation: changepoints (red), labelled events (grey)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
