"""Local tangent frame of the simulated vehicle: NED metres about the home point <-> WGS84.

The simulator works in a local north-east-down frame (`ned`, metres, origin = home at ground
level, z down, as PX4's LOCAL_POSITION_NED). Over a few kilometres a tangent plane with the
WGS84 radii of curvature at home is accurate to millimetres, which is all a simulator needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True)
class HomeFrame:
    """Tangent plane at the home point: lat_deg, lon_deg and alt_amsl_m of home (ground)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float

    @property
    def _radii_m(self) -> tuple[float, float]:
        """(meridian radius M, prime-vertical radius N * cos(lat)) at home, in metres."""
        phi = math.radians(self.lat_deg)
        s = 1.0 - WGS84_E2 * math.sin(phi) ** 2
        m = WGS84_A_M * (1.0 - WGS84_E2) / s**1.5
        n = WGS84_A_M / math.sqrt(s)
        return m, n * math.cos(phi)

    def wgs84_from_ned(self, n_m: float, e_m: float, d_m: float) -> tuple[float, float, float]:
        """NED offset from home (m) -> (lat_deg, lon_deg, alt_amsl_m)."""
        m, nc = self._radii_m
        return (
            self.lat_deg + math.degrees(n_m / m),
            self.lon_deg + math.degrees(e_m / nc),
            self.alt_amsl_m - d_m,
        )

    def ned_from_wgs84(
        self, lat_deg: float, lon_deg: float, alt_amsl_m: float
    ) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) -> NED offset from home (m)."""
        m, nc = self._radii_m
        return (
            math.radians(lat_deg - self.lat_deg) * m,
            math.radians(lon_deg - self.lon_deg) * nc,
            self.alt_amsl_m - alt_amsl_m,
        )
