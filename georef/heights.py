"""Vertical datums: ellipsoidal heights (WGS84) versus heights above mean sea level (AMSL).

Three heights appear in pnd-fly:

* `h_ellipsoid_m`: height above the WGS84 ellipsoid (what pyproj's EPSG:4979 uses and what
  a GNSS receiver computes internally);
* `alt_amsl_m`: height above mean sea level, i.e. above the geoid, `H = h - N` with the geoid
  undulation `N` (about +47 m in Graz). PX4 reports and flies AMSL (the receiver's EGM96);
* `alt_rel_m`: height above the launch/home point, what MAVLink missions in
  MAV_FRAME_GLOBAL_RELATIVE_ALT carry.

`N` comes from pyproj's geoid support (EGM96, then EGM2008) when PROJ can find the grid file
(`us_nga_egm96_15.tif` / `us_nga_egm08_25.tif` in a PROJ data directory). PROJ would silently
fall back to a "ballpark" transformation that leaves the height unchanged when the grid is
missing; `geoid_model()` detects that case and returns None, and callers fall back to a constant
undulation taken from the user's AMSL height of the origin (good to a few cm over a site of a
few km) or report no AMSL at all.
"""

from __future__ import annotations

import functools
import logging
import os
import warnings
from dataclasses import dataclass

import numpy as np
from pyproj import CRS, Transformer
from pyproj.transformer import TransformerGroup

log = logging.getLogger(__name__)

#: Geoid models tried in this order: (EPSG code of the vertical CRS, name, grid file).
GEOID_MODELS = (
    ("EPSG:5773", "EGM96", "us_nga_egm96_15.tif"),
    ("EPSG:3855", "EGM2008", "us_nga_egm08_25.tif"),
)

#: Set this environment variable to 1 to ignore installed geoid grids (reproducible tests).
NO_GEOID_ENV = "PND_FLY_NO_GEOID"


@dataclass(frozen=True)
class GeoidModel:
    """A geoid grid that PROJ can use: converts WGS84 ellipsoidal heights to AMSL."""

    name: str
    vertical_crs: str
    transformer: Transformer

    def amsl_from_wgs84(self, llh: np.ndarray) -> np.ndarray:
        """AMSL heights (m, above this geoid) of points `llh` (n, 3): lat_deg, lon_deg,
        h_ellipsoid_m. Points outside the grid give NaN."""
        llh = np.asarray(llh, dtype=float).reshape(-1, 3)
        _, _, amsl = self.transformer.transform(llh[:, 1], llh[:, 0], llh[:, 2])
        amsl = np.asarray(amsl, dtype=float)
        return np.where(np.isfinite(amsl), amsl, np.nan)

    def undulation_m(self, lat_deg: float, lon_deg: float) -> float:
        """Geoid undulation N = h_ellipsoid - H_amsl (m) at one place."""
        return float(-self.amsl_from_wgs84(np.array([[lat_deg, lon_deg, 0.0]]))[0])


@functools.lru_cache(maxsize=1)
def _find_geoid_model() -> GeoidModel | None:
    source = CRS("EPSG:4979")
    for vertical, name, grid in GEOID_MODELS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            group = TransformerGroup(source, CRS(f"EPSG:4326+{vertical[5:]}"), always_xy=True)
        for transformer in group.transformers:
            if "ballpark" in transformer.description.lower():
                continue
            # A real grid shift changes the height somewhere on Earth; a pass-through does not.
            _, _, h = transformer.transform(15.0, 47.0, 0.0)
            if np.isfinite(h) and abs(h) > 1e-3:
                log.info("geoid model %s available (grid %s)", name, grid)
                return GeoidModel(name=name, vertical_crs=vertical, transformer=transformer)
    log.info(
        "no geoid grid found (%s); AMSL heights need the user's AMSL height of the origin",
        ", ".join(g for _, _, g in GEOID_MODELS),
    )
    return None


def geoid_model() -> GeoidModel | None:
    """The first geoid model whose grid PROJ can find, or None (also when the environment
    variable PND_FLY_NO_GEOID is 1)."""
    if os.environ.get(NO_GEOID_ENV, "") == "1":
        return None
    return _find_geoid_model()
