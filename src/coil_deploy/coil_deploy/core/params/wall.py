"""C_wall, the aneurysm wall polygon parameter (model.wall_polygon, Table 3-1), checked."""

from __future__ import annotations

from typing import Sequence

from shapely.geometry import Polygon
from shapely.validation import explain_validity

from coil_deploy.core.errors import ScenarioError


def wall_polygon(points: Sequence[tuple[float, float]]) -> Polygon:
    """C_wall as a shapely polygon; refuses a self-intersecting or non-convex one."""
    if len(points) < 3:
        raise ScenarioError("parameter 'model.wall_polygon' needs at least 3 points")
    poly = Polygon(points)
    if not poly.is_valid:
        raise ScenarioError("parameter 'model.wall_polygon' is not a simple polygon: "
                            + explain_validity(poly))
    if poly.area <= 0.0:
        raise ScenarioError("parameter 'model.wall_polygon' has zero area")
    if abs(poly.convex_hull.area - poly.area) > 1e-9 * poly.area:
        raise ScenarioError("parameter 'model.wall_polygon' is not convex (area "
                            f'{poly.area:.6g} m^2, convex hull {poly.convex_hull.area:.6g} m^2)')
    return poly
