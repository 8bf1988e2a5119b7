"""The per-frame marker error plot (as the paper's Fig. 15(b)), drawn without pyplot's global
state so it works in threads and headless machines (Agg canvas)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def plot_marker_error(
    path: str | os.PathLike,
    frames: np.ndarray,
    per_frame_cm: np.ndarray,
    lost_cm: float = 10.0,
    title: str = "Marker error",
) -> Path:
    """Write a PNG: error (cm) against timeline frame, its mean dashed, the lost threshold dotted.

    frames (T,) timeline frames; per_frame_cm (T,) errors (NaN frames are gaps).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    frames = np.asarray(frames)
    err = np.asarray(per_frame_cm, dtype=np.float64)
    fig = Figure(figsize=(8, 3.2), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(frames, err, color="tab:blue", lw=1.2, label="marker error")
    if np.isfinite(err).any():
        mean = float(np.nanmean(err))
        ax.axhline(mean, color="tab:blue", ls="--", lw=1.0, label=f"mean {mean:.2f} cm")
        lost = np.isfinite(err) & (err > lost_cm)
        if lost.any():
            ax.scatter(frames[lost], err[lost], s=8, color="tab:red", zorder=3, label="lost")
        top = max(float(np.nanmax(err)), lost_cm) * 1.1
    else:
        top = lost_cm * 1.1
    ax.axhline(lost_cm, color="tab:red", ls=":", lw=1.0, label=f"lost > {lost_cm:g} cm")
    ax.set_xlim(frames.min() if frames.size else 0, frames.max() if frames.size > 1 else 1)
    ax.set_ylim(0, top)
    ax.set_xlabel("frame")
    ax.set_ylabel("error (cm)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, format="png")
    os.replace(tmp, path)
    return path
