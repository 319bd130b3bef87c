"""Matplotlib drawings of crossnorm results (Matplotlib is optional: ``pip install matplotlib``).

:func:`heatmap` draws the picture the CLI writes as heatmap.png: ln V-bar over (alpha,
beta) in viridis, pixels below the float64 floor in grey (noise, not structure), the
converge/diverge boundary (growth rate = 0) in white, the line alpha + beta = 1 dashed,
a red cross at (0, 0) (no normalization), and markers at CrossNorm (1/2, 1/2) and
CrossRenorm (0.99, 0.01).
"""
from __future__ import annotations

from typing import Any, Optional, Tuple

import numpy as np

from ._crossnorm import DIVERGES

__all__ = ["colour_range", "default_vmax", "heatmap"]

#: Colour of pixels below the floating-point floor (the CLI's RGB 200, 200, 200).
BELOW_FLOOR = (200 / 255, 200 / 255, 200 / 255)


def default_vmax(res: Any) -> float:
    """The CLI's top of the colour scale for ``res``: ``res.vmax`` (the ``vmax`` given to
    :func:`crossnorm.phase_diagram`, else ln V-bar at theta0 + 30; summary.json's
    ``vmax``)."""
    return float(res.vmax)


def colour_range(res: Any, vmax: Optional[float] = None) -> Tuple[float, float]:
    """The CLI's colour range [lo, hi] of ``res``: ``res.colour_range(vmax)``, from the
    grid's floor (or the smallest value above it) to the largest finite value, capped at
    ``vmax`` (None: no cap)."""
    lo, hi = res.colour_range(vmax)
    return float(lo), float(hi)


def _half(v: np.ndarray) -> float:
    return float(v[1] - v[0]) / 2.0 if len(v) > 1 else 0.5


def heatmap(res: Any, ax: Any = None, vmax: Optional[float] = None, title: bool = True) -> Any:
    """Draw a :class:`crossnorm.PhaseDiagram` as the CLI's heatmap; returns the Axes.

    ax: the Axes to draw on (default: a new 9 x 7.6 inch figure). vmax: top of the colour
    scale, larger values saturate (default as the CLI: ln V-bar at theta0 + 30).
    title: put the CLI's title and subtitle above the axes.
    """
    try:
        import matplotlib.pyplot as plt
        from matplotlib.collections import LineCollection
        from matplotlib.colors import Normalize
        from matplotlib.patches import Patch
    except ImportError as e:  # pragma: no cover - exercised only without Matplotlib
        raise ImportError(
            "crossnorm.plot.heatmap needs Matplotlib: pip install matplotlib"
        ) from e

    alpha, beta = np.asarray(res.alpha), np.asarray(res.beta)
    ln_v, floor_px = np.asarray(res.ln_v), np.asarray(res.pixel_floor)
    verdict = np.asarray(res.verdict)
    s = res.summary
    if ax is None:
        _, ax = plt.subplots(figsize=(9, 7.6))
    if vmax is None:
        vmax = default_vmax(res)
    lo, hi = colour_range(res, vmax)
    cmap = plt.get_cmap("viridis")
    norm = Normalize(vmin=lo, vmax=hi, clip=True)
    rgba = cmap(norm(np.nan_to_num(ln_v, nan=lo, posinf=hi, neginf=lo)))
    below = ln_v < floor_px
    rgba[below] = (*BELOW_FLOOR, 1.0)
    ha, hb = _half(alpha), _half(beta)
    xa, xb = alpha[0] - ha, alpha[-1] + ha
    ya, yb = beta[0] - hb, beta[-1] + hb
    ax.imshow(rgba, origin="lower", extent=(xa, xb, ya, yb), aspect="auto",
              interpolation="nearest")

    # Converge/diverge boundary: pixels whose verdict differs from a right or upper neighbour.
    div = verdict == DIVERGES
    edges = []
    ib, ia = np.nonzero(div[:, :-1] != div[:, 1:])
    for i, j in zip(ib, ia):
        x = alpha[j] + ha
        edges.append([(x, beta[i] - hb), (x, beta[i] + hb)])
    ib, ia = np.nonzero(div[:-1, :] != div[1:, :])
    for i, j in zip(ib, ia):
        y = beta[i] + hb
        edges.append([(alpha[j] - ha, y), (alpha[j] + ha, y)])
    handles = []
    lc = LineCollection(edges, colors="white", linewidths=2,
                        label="growth rate = 0 (converge | diverge)")
    ax.add_collection(lc)
    handles.append(lc)
    lo_x, hi_x = max(xa, 1.0 - yb), min(xb, 1.0 - ya)
    if lo_x < hi_x:
        (line,) = ax.plot([lo_x, hi_x], [1.0 - lo_x, 1.0 - hi_x], "--", color="black",
                          alpha=0.8, lw=1, label="α + β = 1")
        handles.append(line)

    def inside(a: float, b: float) -> bool:
        return xa <= a <= xb and ya <= b <= yb

    if inside(0.0, 0.0):
        handles.append(ax.scatter([0.0], [0.0], marker="x", s=120, c="red", linewidths=3,
                                  label="(0, 0): no normalization", zorder=3))
    if inside(0.5, 0.5):
        handles.append(ax.scatter([0.5], [0.5], marker="o", s=80, facecolors="none",
                                  edgecolors="white", linewidths=2,
                                  label="(½, ½): CrossNorm", zorder=3))
    if inside(0.99, 0.01):
        handles.append(ax.scatter([0.99], [0.01], marker="^", s=80, c="magenta",
                                  label="(0.99, 0.01): CrossRenorm", zorder=3))
    if below.any():
        handles.append(Patch(color=BELOW_FLOOR,
                             label=f"below float64 floor (ln V̄ < {res.floor:.1f})"))
    ax.legend(handles=handles, loc="upper right", framealpha=0.85, edgecolor="black",
              fontsize=9)
    ax.set_xlim(xa, xb)
    ax.set_ylim(ya, yb)
    ax.set_xlabel("α  (weight of E[φ(s, a)], the replay batch)")
    ax.set_ylabel("β  (weight of E[φ(s', π(s'))], the policy batch)")
    saturated = bool(np.any(ln_v > hi))
    mappable = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    cbar = ax.figure.colorbar(mappable, ax=ax)
    cbar.set_label("ln V̄   (top: ≥)" if saturated else "ln V̄")
    if title:
        method = s.get("method", "power")
        ax.set_title(
            f"{s['problem']} — ln V̄ after T = {s['iters']} updates, η = {s['eta']}\n"
            f"expected TD(0), features recentered by m = α E[φ] + β E[φ'];  "
            f"γ = {s['gamma']}, k = {s['features']}, {method}",
            fontsize=10,
        )
    return ax
