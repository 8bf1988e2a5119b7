"""Tables and plots of an experiment: ``table.md``, ``table.csv``, ``marker_error_<take>.png``
(per-frame marker error of every variant on one take, as the paper's Fig. 15(b)),
``mean_error.png`` (mean marker error per variant) and ``experiment.json`` (the grid)."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from mocap.experiment.schema import describe_spec

COLUMNS = ["take", "variant", "method", "settings", "frames", "mean_cm", "median_cm", "max_cm",
           "lost_frames", "mpjpe_cm", "s_per_frame", "status", "run"]


def _num(x, digits=2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def rows(variants, takes, jobs, records) -> list[dict]:
    """One row per (take, variant), then per variant its mean over the takes ("all")."""
    settings = {v.name: v.settings for v in variants}
    out = []
    for job in jobs:
        rec = records.get(job.key)
        m = (rec or {}).get("metrics") or {}
        out.append({
            "take": job.take, "variant": job.label, "method": job.method, "settings": settings[job.variant],
            "frames": (rec or {}).get("frames"), "mean_cm": m.get("marker_mean_cm"),
            "median_cm": m.get("marker_median_cm"), "max_cm": m.get("marker_max_cm"),
            "lost_frames": m.get("lost_frames"), "mpjpe_cm": m.get("mpjpe_cm"),
            "s_per_frame": (rec or {}).get("seconds_per_frame"),
            "status": (rec or {}).get("status", "missing"), "run": f"runs/{job.key}",
        })
    if len(takes) > 1:
        for v in variants:
            mine = [r for r in out[: len(jobs)] if r["variant"] == v.label and r["status"] == "done"]
            if not mine:
                continue

            def mean(k):
                vals = [r[k] for r in mine if r[k] is not None]
                return float(np.mean(vals)) if vals else None

            lost = [r["lost_frames"] for r in mine if r["lost_frames"] is not None]
            mx = [r["max_cm"] for r in mine if r["max_cm"] is not None]
            out.append({
                "take": "all (mean)", "variant": v.label, "method": v.method, "settings": v.settings,
                "frames": sum(r["frames"] or 0 for r in mine), "mean_cm": mean("mean_cm"),
                "median_cm": mean("median_cm"), "max_cm": max(mx) if mx else None,
                "lost_frames": sum(lost) if lost else None, "mpjpe_cm": mean("mpjpe_cm"),
                "s_per_frame": mean("s_per_frame"),
                "status": "done" if len(mine) == len(takes) else f"{len(mine)}/{len(takes)} takes", "run": "",
            })
    return out


def markdown(spec, header: dict, table: list[dict], lost_cm: float, mpjpe: bool) -> str:
    cols = [("take", "take"), ("variant", "variant"), ("settings", "settings"), ("frames", "frames"),
            ("mean_cm", "mean (cm)"), ("median_cm", "median (cm)"), ("max_cm", "max (cm)"),
            ("lost_frames", f"lost > {lost_cm:g} cm"), ("mpjpe_cm", "MPJPE (cm)"), ("s_per_frame", "s/frame"),
            ("status", "status")]
    if not mpjpe:
        cols = [c for c in cols if c[0] != "mpjpe_cm"]
    lines = [f"# {spec.name}", ""]
    if spec.note:
        lines += [spec.note.strip(), ""]
    lines += [
        f"- takes: {header['takes']}", f"- tier: {header['tier']}", f"- frames: {header['frames']}",
        f"- track: {header['track']}", f"- base config: {header['base']}", f"- shared overrides: {header['set']}",
        f"- code: {header['code']}", f"- written: {header['written']}",
        "- marker error: the paper's (ground-truth markers tied to the tracked mesh at the first frame)",
        "",
        "| " + " | ".join(c[1] for c in cols) + " |",
        "| " + " | ".join("---" for _ in cols) + " |",
    ]
    for r in table:
        cells = []
        for k, _ in cols:
            v = r[k]
            cells.append(_num(v, 3 if k == "s_per_frame" else 2) if k not in ("take", "variant", "settings", "status")
                         else str(v).replace("|", "\\|"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def csv_text(header: dict, table: list[dict]) -> str:
    buf = io.StringIO()
    cols = COLUMNS + ["tier", "frame_range", "track", "base", "shared_overrides"]
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in table:
        w.writerow({**{k: ("" if r[k] is None else r[k]) for k in COLUMNS}, "tier": header["tier"],
                    "frame_range": header["frames"], "track": header["track"], "base": header["base"],
                    "shared_overrides": header["set"]})
    return buf.getvalue()


def _figure(w, h):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, format="png")
    os.replace(tmp, path)
    return path


def plot_curves(path: Path, take: str, curves: list[tuple[str, list, list]], lost_cm: float) -> Path:
    """Per-frame marker error of every variant on one take (the paper's Fig. 15(b))."""
    fig = _figure(8, 3.4)
    ax = fig.add_subplot(1, 1, 1)
    top = lost_cm
    for label, frames, err in curves:
        e = np.array([np.nan if x is None else x for x in err], dtype=float)
        ax.plot(frames, e, lw=1.2, label=f"{label} (mean {np.nanmean(e):.2f} cm)" if np.isfinite(e).any() else label)
        if np.isfinite(e).any():
            top = max(top, float(np.nanmax(e)))
    ax.axhline(lost_cm, color="tab:red", ls=":", lw=1.0, label=f"lost > {lost_cm:g} cm")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylim(0, top * 1.1)
    ax.set_xlabel("frame")
    ax.set_ylabel("marker error (cm)")
    ax.set_title(f"Marker error per frame: {take}")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def plot_bars(path: Path, takes: list[str], labels: list[str], means: dict[tuple[str, str], float]) -> Path:
    """Mean marker error per variant, one bar per take."""
    fig = _figure(max(5.0, 1.2 * len(labels) * max(1, len(takes)) / 2 + 3), 3.6)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(labels))
    width = 0.8 / max(1, len(takes))
    for i, take in enumerate(takes):
        vals = [means.get((take, lab), np.nan) for lab in labels]
        bars = ax.bar(x + (i - (len(takes) - 1) / 2) * width, vals, width, label=take)
        for b, v in zip(bars, vals):
            if np.isfinite(v):
                ax.annotate(f"{v:.1f}", (b.get_x() + b.get_width() / 2, v), ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=20, ha="right")
    ax.set_ylabel("mean marker error (cm)")
    ax.set_title("Mean marker error per variant")
    ax.grid(alpha=0.3, axis="y")
    if len(takes) > 1:
        ax.legend(fontsize=8)
    return _save(fig, path)


def write_report(spec, variants, takes, jobs, records, out: Path, code_note: str = "") -> dict[str, Path]:
    """Write every table and plot of the records there are; returns name -> path."""
    from mocap.experiment.methods import code_version, get_method

    header = describe_spec(spec)
    codes = sorted({code_version(get_method(v.method), spec.code_version) for v in variants})
    header["code"] = f"{spec.code_version} " + ",".join(codes) + (f" ({code_note})" if code_note else "")
    header["written"] = time.strftime("%Y-%m-%d %H:%M:%S")
    table = rows(variants, takes, jobs, records)
    files: dict[str, Path] = {}
    md = out / "table.md"
    md.write_text(markdown(spec, header, table, spec.metrics.lost_cm, spec.metrics.mpjpe), encoding="utf-8")
    files["table.md"] = md
    cs = out / "table.csv"
    cs.write_text(csv_text(header, table), encoding="utf-8")
    files["table.csv"] = cs
    plot_takes = spec.metrics.plot_takes or [t.name for t in takes]
    labels = [v.label for v in variants]
    means: dict[tuple[str, str], float] = {}
    for ref in takes:
        curves = []
        for job in (j for j in jobs if j.take == ref.name):
            m = (records.get(job.key) or {}).get("metrics")
            if not m:
                continue
            curves.append((job.label, m["frame_index"], m["per_frame_cm"]))
            if m["marker_mean_cm"] is not None:
                means[(ref.name, job.label)] = m["marker_mean_cm"]
        if curves and ref.name in plot_takes:
            p = plot_curves(out / f"marker_error_{ref.name}.png", ref.name, curves, spec.metrics.lost_cm)
            files[p.name] = p
    if means:
        files["mean_error.png"] = plot_bars(out / "mean_error.png", [t.name for t in takes], labels, means)
    grid = {
        "name": spec.name, "note": spec.note, "header": header,
        "takes": [{"name": t.name, "path": str(t.path), "source": t.source} for t in takes],
        "variants": [{"name": v.name, "label": v.label, "method": v.method, "settings": v.settings} for v in variants],
        "runs": [{"take": j.take, "variant": j.variant, "key": j.key,
                  "status": (records.get(j.key) or {}).get("status", "missing")} for j in jobs],
    }
    tmp = out / "experiment.json.tmp"
    tmp.write_text(json.dumps(grid, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, out / "experiment.json")
    files["experiment.json"] = out / "experiment.json"
    return files
