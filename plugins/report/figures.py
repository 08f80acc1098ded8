"""PNG figures (matplotlib, Agg backend, headless): BER per attack per model (the paper's Figures 12-13),
BER against attack strength, and a model coloured by watermark displacement."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from meshmark.plugins.geometry import signed_volume
from meshmark.plugins.report.rows import is_number
from meshmark.plugins.report.tables import attack_label, format_value, pivot_table

__all__ = ["ber_bar_figure", "ber_strength_figure", "displacement_figure", "strength_families", "view_rotation"]


def _figure(width: float, height: float):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure  # no pyplot state: figures are freed with their last reference

    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def _save(fig, path) -> Path:
    """Write the PNG atomically (meshmark's one writer): an interrupted run leaves no half image."""
    from meshmark.flow.files import write_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_file(path, lambda fh: fig.savefig(fh, format="png"), force=True)  # the run's own figures


def _value_scale(values):
    """(log?, floor): log scale when the positive values span two decades or more; zeros drawn at the floor."""
    positive = [v for v in values if is_number(v) and v > 0]
    if not positive:
        return False, 0.0
    lo, hi = min(positive), max(positive)
    has_zero = any(is_number(v) and v == 0 for v in values)
    if hi / lo >= 100 or (has_zero and hi / lo >= 10):
        return True, 10 ** math.floor(math.log10(lo) - 1)
    return False, 0.0


def ber_bar_figure(
    rows, path, *, value: str = "ber", title: str | None = None, include_sweeps: bool = False
) -> Path | None:
    """Grouped bars of *value* per attack (groups) and model (bars), one panel per domain (paper Figures 12-13).

    Log scale when the values span decades, zeros drawn at a floor one decade under the smallest
    positive value and annotated ``0``; every bar is annotated with its value. Attack families swept
    over several strengths are left to :func:`ber_strength_figure` unless ``include_sweeps`` (or unless
    nothing else is left). Returns ``None`` (and writes nothing) when no row carries *value*.
    """
    rows = [r for r in rows if is_number(r.get(value))]
    if not include_sweeps:
        swept = strength_families(rows, value=value)
        kept = [r for r in rows if str(r.get("attack", "none")) not in swept]
        rows = kept or rows
    if not rows:
        return None
    domains = list(dict.fromkeys(r.get("domain") for r in rows))
    panels = []
    for d in domains:
        i, c, m = pivot_table(rows, attack_label, "model", value, where=lambda r, d=d: r.get("domain") == d)
        panels.append((d, i, c, m))
    all_values = [v for _, _, _, m in panels for line in m for v in line]
    log, floor = _value_scale(all_values)
    models = list(dict.fromkeys(c for _, _, cs, _ in panels for c in cs))
    n_groups = max(len(i) for _, i, _, _ in panels)
    fig = _figure(min(24.0, max(6.0, 0.55 * n_groups * max(1, len(models)) ** 0.5 + 2)), 3.6 * len(panels))
    axes = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
    colors = [f"C{k % 10}" for k in range(len(models))]
    top = max((v for v in all_values if is_number(v)), default=1.0) or 1.0
    for ax, (d, attacks, cols, m) in zip(axes, panels):
        width = 0.8 / max(1, len(models))
        x = np.arange(len(attacks))
        for k, model in enumerate(models):
            if model not in cols:
                continue
            j = cols.index(model)
            vals = [m[a][j] for a in range(len(attacks))]
            xs = [x[a] + (k - (len(models) - 1) / 2) * width for a in range(len(attacks)) if vals[a] is not None]
            vs = [vals[a] for a in range(len(attacks)) if vals[a] is not None]
            heights = [max(v, floor) - floor if log else v for v in vs]
            ax.bar(xs, heights, width, bottom=floor if log else 0.0, color=colors[k], label=model)
            for xv, v in zip(xs, vs):
                y = max(v, floor) if log else v
                ann = ax.annotate(
                    format_value(float(v)),
                    (xv, y),
                    xytext=(0, 2),
                    textcoords="offset points",
                    ha="center",
                    va="bottom",
                    rotation=90,
                    fontsize=6,
                )
                ann.set_in_layout(False)  # labels sit inside the axes; keep them out of the layout solver
        if log:
            from matplotlib.ticker import NullLocator

            ax.set_yscale("log")
            ax.yaxis.set_minor_locator(NullLocator())  # minor log ticks cost much layout time, add little
            ax.set_ylim(floor, top * 20)
        else:
            ax.set_ylim(0, top * 1.35)
        ax.set_xticks(x, attacks, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(value.upper() if value == "ber" else value)
        ax.set_title(f"{title or value.upper() + ' per attack'}" + (f" — {d} domain" if d else ""), fontsize=10)
        ax.legend(fontsize=7, ncols=min(len(models), 6))
        ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def strength_families(rows, *, value: str = "ber") -> dict[str, list[float]]:
    """Attacks that appear with two or more distinct numeric strengths: ``{attack: sorted strengths}``."""
    out: dict[str, set] = {}
    for r in rows:
        if is_number(r.get(value)) and is_number(r.get("strength")):
            out.setdefault(str(r.get("attack", "none")), set()).add(float(r["strength"]))
    return {a: sorted(s) for a, s in out.items() if len(s) >= 2}


def ber_strength_figure(rows, path, *, value: str = "ber") -> Path | None:
    """*value* against attack strength, one panel per attack family with several strengths, a line per
    model (dashed for the normal domain). Returns ``None`` (and writes nothing) when no family qualifies."""
    rows = list(rows)
    families = strength_families(rows, value=value)
    if not families:
        return None
    n = len(families)
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    fig = _figure(4.0 * ncols, 3.0 * nrows)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    models = list(dict.fromkeys(str(r.get("model")) for r in rows if r.get("model") is not None))
    for ax, (attack, _) in zip(axes, families.items()):
        sel = [r for r in rows if str(r.get("attack")) == attack and is_number(r.get("strength")) and is_number(r.get(value))]
        for k, model in enumerate(models):
            for d in dict.fromkeys(r.get("domain") for r in sel):
                pts: dict[float, list[float]] = {}
                for r in sel:
                    if str(r.get("model")) == model and r.get("domain") == d:
                        pts.setdefault(float(r["strength"]), []).append(float(r[value]))
                if not pts:
                    continue
                xs = sorted(pts)
                ys = [sum(pts[s]) / len(pts[s]) for s in xs]
                label = model + (f" ({d})" if d else "")
                ax.plot(xs, ys, marker="o", ms=3, color=f"C{k % 10}", ls="--" if d == "normal" else "-", label=label)
        ax.set_title(attack, fontsize=10)
        ax.set_xlabel("strength")
        ax.set_ylabel(value.upper() if value == "ber" else value)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[n:]:
        ax.set_visible(False)
    return _save(fig, path)


def view_rotation(azimuth: float, elevation: float) -> np.ndarray:
    """Rotation taking model coordinates to view coordinates (x right, y up, z towards the viewer).

    ``azimuth`` turns about the model's y axis, then ``elevation`` tilts about the view's x axis (degrees).
    """
    a, e = np.radians(azimuth), np.radians(elevation)
    ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rx = np.array([[1, 0, 0], [0, np.cos(e), -np.sin(e)], [0, np.sin(e), np.cos(e)]])
    return rx @ ry


def _closed_and_oriented(F: np.ndarray, n: int) -> bool:
    """Every directed edge appears once and its reverse appears too (a closed, consistently oriented surface)."""
    if F.shape[0] == 0:
        return False
    a = F.ravel()
    b = F[:, [1, 2, 0]].ravel()
    fwd = np.sort(a * np.int64(n) + b)
    if np.any(fwd[1:] == fwd[:-1]):
        return False
    rev = np.sort(b * np.int64(n) + a)
    return bool(np.array_equal(fwd, rev))


def displacement_figure(
    V,
    F,
    displacement_magnitude,
    path,
    *,
    title: str | None = None,
    views: tuple = ((0.0, 10.0), (90.0, 10.0)),
    cmap: str = "inferno",
    label: str = "displacement",
) -> Path:
    """The model from fixed views, coloured by watermark displacement (where the mark went).

    Each view is a painter's-algorithm drawing: triangles projected orthographically, sorted far to near,
    drawn as one ``PolyCollection`` with a colormap of the displacement, darkened by a Lambert factor so
    the shape reads. Back faces are culled when the mesh is closed and consistently oriented.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    displacement_magnitude : (n,) or (m,) float
        Per-vertex (averaged per face) or per-face values, e.g. ``||v'_i - v_i||``.
    path : path-like
        PNG to write.
    views : sequence of (azimuth, elevation)
        Degrees; one panel each (default: front and side).
    cmap : str
        Matplotlib colormap name.

    Raises
    ------
    ValueError
        When the values match neither the vertex nor the face count.
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize
    from meshmark.plugins.mesh import as_mesh_arrays

    V, F = as_mesh_arrays(V, F)
    d = np.asarray(displacement_magnitude, dtype=np.float64).ravel()
    if d.shape[0] == V.shape[0]:
        face_value = d[F].mean(axis=1)
    elif d.shape[0] == F.shape[0]:
        face_value = d
    else:
        raise ValueError(
            f"displacement_magnitude must have one value per vertex ({V.shape[0]}) or per face ({F.shape[0]}), "
            f"got {d.shape[0]}"
        )
    face_value = np.nan_to_num(face_value, nan=0.0, posinf=0.0, neginf=0.0)
    vmax = float(np.percentile(face_value, 99.5)) if face_value.size else 0.0
    if vmax <= 0:
        vmax = float(face_value.max()) if face_value.size and face_value.max() > 0 else 1.0
    norm = Normalize(vmin=0.0, vmax=vmax)
    colormap = colormaps[cmap]
    base_rgba = colormap(norm(face_value))
    cull = _closed_and_oriented(F, V.shape[0])
    if cull:
        orient = 1.0 if signed_volume(V, F) >= 0 else -1.0

    fig = _figure(4.2 * len(views) + 0.8, 4.4)
    axes = fig.subplots(1, len(views), squeeze=False)[0]
    centre = (V.max(axis=0) + V.min(axis=0)) / 2 if V.size else np.zeros(3)
    for ax, (azimuth, elevation) in zip(axes, views):
        P = (V - centre) @ view_rotation(azimuth, elevation).T
        tri = P[F]  # (m, 3, 3)
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normal, axis=1)
        nz = np.divide(normal[:, 2], length, out=np.zeros_like(length), where=length > 0)
        keep = np.ones(F.shape[0], dtype=bool) if not cull else orient * nz > 0
        depth = tri[:, :, 2].mean(axis=1)
        order = np.flatnonzero(keep)[np.argsort(depth[keep], kind="stable")]
        shade = 0.35 + 0.65 * np.abs(nz[order])
        rgba = base_rgba[order].copy()
        rgba[:, :3] *= shade[:, None]
        coll = PolyCollection(tri[order][:, :, :2], facecolors=rgba, edgecolors=rgba, linewidths=0.0, antialiaseds=False)
        ax.add_collection(coll)
        lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
        pad = 0.03 * float(max(hi - lo)) if P.size else 1.0
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.set_title(f"azimuth {azimuth:g}°, elevation {elevation:g}°", fontsize=8)
    fig.colorbar(ScalarMappable(norm=norm, cmap=colormap), ax=list(axes), shrink=0.8, label=label)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)
