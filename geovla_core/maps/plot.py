"""Drawing a :class:`RoadMap` with matplotlib (Agg): lanes, boundaries styled by line type,
intersections, crosswalks and areas."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

from geovla_core.maps.model import LineType
from geovla_core.maps.roadmap import RoadMap

__all__ = ["LINE_STYLES", "plot_map"]

#: line type -> (colour, linestyle, linewidth)
LINE_STYLES: dict[LineType, tuple[str, object, float]] = {
    LineType.SOLID: ("#222222", "-", 1.0),
    LineType.DASHED: ("#222222", (0, (4, 4)), 0.8),
    LineType.CURB: ("#8b4513", "-", 1.6),
    LineType.ROAD_BORDER: ("#c00000", "-", 1.4),
    LineType.VIRTUAL: ("#9a9a9a", (0, (1, 3)), 0.6),
    LineType.UNKNOWN: ("#4060c0", "-", 0.5),
}


def _polys(geom) -> list[np.ndarray]:
    return [shapely.get_coordinates(p.exterior) for p in shapely.get_parts(geom) if p.geom_type == "Polygon" and not p.is_empty]


def plot_map(rmap: RoadMap, output: str | Path, *, dpi: int = 150, label_ids: bool = False, size: float = 10.0) -> Path:
    """Render ``rmap`` to ``output`` (format from its suffix) and return the path."""
    import matplotlib

    from ..atomic import IMAGE_SUFFIXES, check_output_file

    check_output_file(output, IMAGE_SUFFIXES, "image")

    matplotlib.use("Agg", force=True)
    from matplotlib import pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    x0, y0, x1, y1 = rmap.extent
    w, h = max(x1 - x0, 1.0), max(y1 - y0, 1.0)
    fig, ax = plt.subplots(figsize=(size, max(2.0, min(size * h / w, 2 * size))))
    try:
        for a in rmap.areas.values():
            for ring in _polys(a.polygon):
                ax.fill(ring[:, 0], ring[:, 1], color="#d8e8d0", lw=0, zorder=0)
        for lane in rmap.lanes.values():
            colour = "#e9e9e9" if lane.drivable else "#f3e7c9"
            for ring in _polys(lane.polygon):
                ax.fill(ring[:, 0], ring[:, 1], color=colour, lw=0, zorder=1)
        for inter in rmap.intersections.values():
            if inter.polygon is not None:
                for ring in _polys(inter.polygon):
                    ax.fill(ring[:, 0], ring[:, 1], color="#ffd27f", alpha=0.5, lw=0, zorder=2)
        for cw in rmap.crosswalks.values():
            for ring in _polys(cw.polygon):
                ax.fill(ring[:, 0], ring[:, 1], facecolor="white", edgecolor="#333333", hatch="||", lw=0.5, zorder=3)
        for lane in rmap.lanes.values():
            ax.plot(lane.centerline[:, 0], lane.centerline[:, 1], color="#7fa7d9", lw=0.4, zorder=4)
            for b in (lane.left, lane.right):
                c, ls, lw = LINE_STYLES[b.line_type]
                ax.plot(b.points[:, 0], b.points[:, 1], color=c, linestyle=ls, lw=lw, zorder=5)
            if label_ids:
                m = lane.point_at(0.5 * lane.length)
                ax.text(m[0], m[1], lane.id, fontsize=5, ha="center", va="center", zorder=6)
        for b in rmap.boundaries.values():
            c, ls, lw = LINE_STYLES[b.line_type]
            ax.plot(b.points[:, 0], b.points[:, 1], color=c, linestyle=ls, lw=lw * 1.3, zorder=5)
        handles = [Line2D([], [], color=c, linestyle=ls, lw=lw * 1.5, label=t.value) for t, (c, ls, lw) in LINE_STYLES.items()]
        handles.append(Patch(color="#ffd27f", alpha=0.5, label="intersection"))
        ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.8)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{rmap.name} ({rmap.source_format}): {len(rmap.lanes)} lanes, {len(rmap.intersections)} intersections",
                     fontsize=9)
        out = Path(output)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out
