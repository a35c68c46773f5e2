"""routing.locate_on_line is shapely.line_locate_point (GEOS) bit for bit, only faster."""

import numpy as np
import shapely

from geovla_core.scenes.routing import locate_on_line


def test_equals_shapely_on_random_polylines():
    rng = np.random.default_rng(0)
    for _ in range(12):
        k = int(rng.integers(2, 400))
        steps = rng.normal(size=(k - 1, 2)) * rng.uniform(0.2, 3.0)
        line = np.cumsum(np.vstack([rng.uniform(-500, 500, (1, 2)), steps]), axis=0)
        line[int(rng.integers(k))] = line[max(int(rng.integers(k)) - 1, 0)]  # a repeated vertex now and then
        q = np.concatenate([line[rng.integers(k, size=30)],  # on vertices
                            line[:-1][: 50] + rng.uniform(0, 1, (min(50, k - 1), 1)) * np.diff(line, axis=0)[:50],
                            rng.uniform(line.min(0) - 40, line.max(0) + 40, (60, 2)),  # anywhere around
                            line[:1] - 5.0, line[-1:] + 5.0])  # beyond both ends
        got = locate_on_line(line, q)
        want = shapely.line_locate_point(shapely.LineString(line), shapely.points(q))
        np.testing.assert_array_equal(got, want)
