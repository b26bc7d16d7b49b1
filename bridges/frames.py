"""The vehicle's local NED frame <-> the swarm's world frame. Pure numpy.

World frame (every ``Obs``/``Cmd``): x, y horizontal and right-handed seen from above, z up;
with the default heading x = east, y = north (ENU). A vehicle's LOCAL_POSITION_NED is x north,
y east, z down about its EKF origin. ``Frame`` maps one onto the other:

* ``origin_ned_m``: where the world origin lies in the vehicle's local NED frame [m];
* ``x_heading_deg``: the compass heading of the world +x axis (90: east; 0: north). World +y
  points 90 degrees counter-clockwise of +x seen from above (heading ``x_heading_deg - 90``).

With h = x_heading_deg and d = ned - origin:
``x = d_n cos h + d_e sin h``, ``y = d_n sin h - d_e cos h``, ``z = -d_d``. The 2x2 map is its own
inverse (a reflection: NED is left-handed seen from above, the world right-handed), so
``d_n = x cos h + y sin h``, ``d_e = x sin h - y cos h``, ``d_d = -z``. Velocities and
accelerations use the same map without the origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Frame"]


@dataclass(frozen=True)
class Frame:
    origin_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """World origin in the vehicle's local NED frame [m]."""
    x_heading_deg: float = 90.0
    """Compass heading of world +x [deg] (90: east, so x east / y north / z up)."""

    def _m(self) -> np.ndarray:
        h = math.radians(self.x_heading_deg)
        c, s = math.cos(h), math.sin(h)
        return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])

    def vec_to_world(self, ned: np.ndarray) -> np.ndarray:
        """A velocity or acceleration, NED -> world (3 components)."""
        return self._m() @ np.asarray(ned, dtype=float)

    def vec_to_ned(self, world: np.ndarray) -> np.ndarray:
        """A velocity or acceleration, world (3 components) -> NED."""
        return self._m() @ np.asarray(world, dtype=float)

    def pos_to_world(self, ned: np.ndarray) -> np.ndarray:
        return self.vec_to_world(np.asarray(ned, dtype=float) - np.asarray(self.origin_ned_m))

    def pos_to_ned(self, world: np.ndarray) -> np.ndarray:
        return self.vec_to_ned(world) + np.asarray(self.origin_ned_m)
