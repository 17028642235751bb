"""Georef transforms: independent references (WGS84 defining constants, closed-form ECEF,
meridian arc by quadrature, published quarter meridian), round trips, headings, heights, and
the strict file format."""

from __future__ import annotations

import copy
import json
import math
import pickle

import numpy as np
import pytest
from pyproj import Geod
from scipy.integrate import quad

from pnd_fly.errors import GeorefError, InputError
from pnd_fly.georef import EXAMPLE, Georef, heights

# WGS84 defining constants (NIMA TR8350.2)
A = 6378137.0
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)
B = A * (1.0 - F)  # 6356752.314245 m


@pytest.fixture(autouse=True)
def _no_geoid(monkeypatch: pytest.MonkeyPatch) -> None:
    """Reproducible heights whether or not a geoid grid is installed on this machine."""
    monkeypatch.setenv(heights.NO_GEOID_ENV, "1")


def ecef_closed_form(lat_deg: np.ndarray, lon_deg: np.ndarray, h_m: np.ndarray) -> np.ndarray:
    """Textbook geodetic -> ECEF (independent of PROJ)."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = A / np.sqrt(1.0 - E2 * np.sin(lat) ** 2)
    return np.column_stack(
        [
            (n + h_m) * np.cos(lat) * np.cos(lon),
            (n + h_m) * np.cos(lat) * np.sin(lon),
            (n * (1.0 - E2) + h_m) * np.sin(lat),
        ]
    )


def enu_rotation(lat_deg: float, lon_deg: float) -> np.ndarray:
    """Rows: east, north, up unit vectors in ECEF (textbook)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    return np.array(
        [
            [-math.sin(lon), math.cos(lon), 0.0],
            [-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat)],
            [math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)],
        ]
    )


ECEF_IDENTITY = Georef.from_similarity("EPSG:4978", 1.0, np.eye(3), np.zeros(3))


# ---- independent references ------------------------------------------------------------------


def test_ecef_of_defining_points() -> None:
    llh = np.array([[0.0, 0.0, 0.0], [0.0, 90.0, 0.0], [90.0, 0.0, 0.0], [-90.0, 0.0, 100.0]])
    ecef = ECEF_IDENTITY.local_from_wgs84(llh)
    expected = np.array([[A, 0, 0], [0, A, 0], [0, 0, 6356752.314245], [0, 0, -6356852.314245]])
    np.testing.assert_allclose(ecef, expected, atol=1e-6)


def test_ecef_matches_closed_form_and_inverts() -> None:
    rng = np.random.default_rng(1)
    llh = np.column_stack(
        [rng.uniform(-89, 89, 200), rng.uniform(-180, 180, 200), rng.uniform(-100, 5000, 200)]
    )
    ecef = ECEF_IDENTITY.local_from_wgs84(llh)
    np.testing.assert_allclose(ecef, ecef_closed_form(*llh.T), atol=1e-6)
    back = ECEF_IDENTITY.wgs84_from_local(ecef_closed_form(*llh.T))
    np.testing.assert_allclose(back[:, :2], llh[:, :2], atol=1e-10)  # 1e-10 deg = 11 um
    np.testing.assert_allclose(back[:, 2], llh[:, 2], atol=1e-6)


def _meridian_arc(lat_deg: float) -> float:
    """Meridian arc length from the equator (m), by numerical quadrature."""

    def m(phi: float) -> float:
        return A * (1 - E2) / (1 - E2 * math.sin(phi) ** 2) ** 1.5

    return quad(m, 0.0, math.radians(lat_deg), epsabs=1e-9, limit=200)[0]


def test_meridian_arc_quadrature_matches_published_quarter_meridian() -> None:
    # WGS84 quarter meridian, 10 001 965.729 m (e.g. Wikipedia "Earth's circumference")
    assert _meridian_arc(90.0) == pytest.approx(10_001_965.729, abs=1e-3)


@pytest.mark.parametrize("lat_deg", [0.0, 30.0, 45.0, 47.0707, 60.0])
def test_utm_central_meridian_northing(lat_deg: float) -> None:
    """On the central meridian (15 E for zone 33) UTM northing = 0.9996 * meridian arc and
    easting = 500 000 m."""
    g = Georef.from_similarity("EPSG:32633", 1.0, np.eye(3), np.zeros(3))
    e, n, h = g.local_from_wgs84(np.array([lat_deg, 15.0, 123.0]))
    assert e == pytest.approx(500_000.0, abs=1e-6)
    assert n == pytest.approx(0.9996 * _meridian_arc(lat_deg), abs=1e-3)
    assert h == pytest.approx(123.0, abs=1e-9)


def test_origin_georef_matches_textbook_enu() -> None:
    rng = np.random.default_rng(2)
    for heading in (90.0, 0.0, 33.3, 271.0):
        g = Georef.from_origin(47.0707, 15.4395, 400.0, heading_deg=heading)
        p = rng.uniform(-3000, 3000, (50, 3))
        llh = g.wgs84_from_local(p)
        # independent: local -> ENU (yaw rotation) -> ECEF with the textbook matrices
        th = math.radians(90.0 - heading)  # local +x is at math angle 90 - heading in ENU
        Rz = np.array(
            [[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1]]
        )
        enu = p @ Rz.T
        origin = ecef_closed_form(np.array([47.0707]), np.array([15.4395]), np.array([400.0]))[0]
        expected_ecef = origin + enu @ enu_rotation(47.0707, 15.4395)
        got_ecef = ecef_closed_form(*llh.T)
        np.testing.assert_allclose(got_ecef, expected_ecef, atol=1e-6)


def test_local_axes_directions_by_geodesic_azimuth() -> None:
    geod = Geod(ellps="WGS84")
    for heading in (0.0, 90.0, 30.0, 200.0):
        g = Georef.from_origin(-33.9, 151.2, 50.0, heading_deg=heading)
        llh = g.wgs84_from_local(np.array([[0.0, 0, 0], [100.0, 0, 0], [0, 100.0, 0]]))
        az_x = geod.inv(llh[0, 1], llh[0, 0], llh[1, 1], llh[1, 0])[0] % 360
        az_y = geod.inv(llh[0, 1], llh[0, 0], llh[2, 1], llh[2, 0])[0] % 360
        assert az_x == pytest.approx(heading % 360, abs=1e-4)
        assert az_y == pytest.approx((heading - 90.0) % 360, abs=1e-4)  # +y is 90 deg CCW of +x


# ---- round trips -----------------------------------------------------------------------------


def _disc(rng: np.random.Generator, n: int, radius_m: float) -> np.ndarray:
    r = radius_m * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([r * np.cos(a), r * np.sin(a), rng.uniform(-100, 500, n)])


@pytest.mark.parametrize(
    "georef",
    [
        EXAMPLE,
        Georef.from_origin(69.6, 18.9, 20.0, heading_deg=317.0),
        Georef.from_origin(-0.5, -179.99, 3000.0, heading_deg=12.0),
        Georef.from_similarity(
            "EPSG:32633",
            0.9996,
            np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]),
            [533_000.0, 5_213_000.0, 400.0],
        ),
        Georef.from_similarity(
            "EPSG:4978", 1.0, np.eye(3), [4_194_000.0, 1_158_000.0, 4_648_000.0]
        ),
    ],
    ids=["example", "tromso", "antimeridian", "utm33", "ecef"],
)
def test_round_trip_below_1mm_within_5km(georef: Georef) -> None:
    rng = np.random.default_rng(3)
    p = _disc(rng, 20_000, 5000.0)
    back = georef.local_from_wgs84(georef.wgs84_from_local(p))
    err = np.linalg.norm(back - p, axis=1)
    assert err.max() < 1e-3
    assert err.max() < 1e-6  # what pyproj actually achieves (a few nanometres)


def test_pickle_and_deepcopy_after_use() -> None:
    p = np.array([10.0, 20.0, 30.0])
    expected = EXAMPLE.wgs84_from_local(p)
    for g in (pickle.loads(pickle.dumps(EXAMPLE)), copy.deepcopy(EXAMPLE)):
        assert g == EXAMPLE
        np.testing.assert_array_equal(g.wgs84_from_local(p), expected)


def test_shapes_and_no_mutation() -> None:
    p = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    keep = p.copy()
    assert EXAMPLE.wgs84_from_local(p).shape == (2, 3)
    assert EXAMPLE.wgs84_from_local(p[0]).shape == (3,)
    assert EXAMPLE.wgs84_from_local(np.zeros((0, 3))).shape == (0, 3)
    assert EXAMPLE.amsl_from_local(p).shape == (2,)
    assert EXAMPLE.alt_rel_from_local(p, [0, 0, 0]).shape == (2,)
    np.testing.assert_array_equal(p, keep)


# ---- headings --------------------------------------------------------------------------------


def test_heading_from_yaw_contract() -> None:
    yaw = np.radians([0.0, 90.0, 180.0, -90.0, 45.0])
    np.testing.assert_allclose(
        EXAMPLE.heading_deg_from_local_yaw(yaw), [90, 0, 270, 180, 45], atol=1e-4
    )
    north = Georef.from_origin(47.0, 15.0, 400.0, heading_deg=0.0)
    np.testing.assert_allclose(
        north.heading_deg_from_local_yaw(yaw), [0, 270, 180, 90, 315], atol=1e-4
    )
    h = north.heading_deg_from_local_yaw(np.radians(np.linspace(-720, 720, 97)))
    assert np.all((h >= 0) & (h < 360))


def test_heading_includes_meridian_convergence() -> None:
    """3 km east of the origin true north is rotated by ~dlon * sin(lat) against grid north."""
    h = EXAMPLE.heading_deg_from_local_yaw(np.radians([90.0]), np.array([3000.0, 0.0, 0.0]))[0]
    dlon = math.degrees(3000.0 / (A * math.cos(math.radians(47.0707))))
    # true north there tilts west, towards the origin's meridian: local +y is east of it
    expected = dlon * math.sin(math.radians(47.0707))
    assert h == pytest.approx(expected, abs=2e-4)
    yaw = EXAMPLE.local_yaw_from_heading_deg([h], np.array([3000.0, 0.0, 0.0]))
    assert math.degrees(yaw[0]) == pytest.approx(90.0, abs=1e-6)


# ---- heights ---------------------------------------------------------------------------------


def test_example_heights() -> None:
    assert EXAMPLE.amsl_from_local(np.zeros((1, 3)))[0] == pytest.approx(353.0)
    assert EXAMPLE.amsl_from_local(np.array([[0, 0, 12.5]]))[0] == pytest.approx(365.5, abs=1e-6)
    assert "amsl_m of the origin" in (EXAMPLE.amsl_source or "")
    assert Georef.from_origin(47.0, 15.0, 400.0).amsl_from_local(np.zeros(3)) is None
    assert Georef.from_origin(47.0, 15.0, 400.0).amsl_source is None


def test_alt_rel_is_height_above_launch() -> None:
    launch = np.array([10.0, -5.0, 2.0])
    p = np.array([[10.0, -5.0, 32.0], [20.0, 0.0, 2.0]])
    alt = EXAMPLE.alt_rel_from_local(p, launch)
    np.testing.assert_allclose(alt, [30.0, 0.0], atol=1e-4)
    # far away the tangent plane rises above the ellipsoid by d^2 / 2R
    far = EXAMPLE.alt_rel_from_local(np.array([[2000.0, 0.0, 0.0]]), np.zeros(3))[0]
    assert far == pytest.approx(2000.0**2 / (2 * 6_380_000.0), rel=0.01)


def test_geoid_grid_is_used_when_present(monkeypatch: pytest.MonkeyPatch) -> None:
    class FakeGeoid:
        name = "FAKE"
        vertical_crs = "EPSG:0"

        def amsl_from_wgs84(self, llh: np.ndarray) -> np.ndarray:
            return llh[:, 2] - 48.0 - 0.001 * (llh[:, 1] - 15.4395) * 1000  # tilted geoid

    monkeypatch.setattr(heights, "geoid_model", lambda: FakeGeoid())
    g = Georef.from_origin(47.0707, 15.4395, 400.0, heading_deg=90.0)  # no amsl_m
    assert g.amsl_from_local(np.zeros((1, 3)))[0] == pytest.approx(352.0)
    assert "FAKE" in (g.amsl_source or "")
    # relative altitude follows AMSL differences, as PX4 flies
    alt = g.alt_rel_from_local(np.array([[1000.0, 0, 0]]), np.zeros(3))[0]
    dlon = g.wgs84_from_local(np.array([1000.0, 0, 0]))[1] - 15.4395
    assert alt == pytest.approx(1000.0**2 / (2 * 6_380_000.0) - dlon, abs=2e-3)


def test_real_geoid_detection_does_not_fake_a_grid(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(heights.NO_GEOID_ENV)
    model = heights.geoid_model()
    if model is not None:  # a grid is installed: it must really shift heights (N ~ 47 m in Graz)
        assert 40.0 < model.undulation_m(47.0707, 15.4395) < 55.0


def test_launch_from_latlon() -> None:
    p = np.array([120.0, -40.0, 0.0])
    llh = EXAMPLE.wgs84_from_local(p)
    launch = EXAMPLE.launch_local_from_latlon(llh[0], llh[1])
    np.testing.assert_allclose(launch, p, atol=1e-6)
    launch = EXAMPLE.launch_local_from_latlon(llh[0], llh[1], z_local=3.5)
    assert launch[2] == pytest.approx(3.5, abs=1e-7)
    # the plumb line at p is tilted by |p| / R against local z: 3.5 m * 2e-5 rad
    np.testing.assert_allclose(launch[:2], [120.0, -40.0], atol=1e-4)


# ---- the file format -------------------------------------------------------------------------


def test_json_round_trip(tmp_path) -> None:
    for g in (
        EXAMPLE,
        Georef.from_similarity("32633", 0.9996, np.eye(3), [533_000.0, 5_213_000.0, 400.0], 47.0),
    ):
        assert Georef.from_json(json.loads(json.dumps(g.to_json()))) == g
        path = g.save(tmp_path / "georef.json")
        loaded = Georef.load(path)
        assert loaded == g
        np.testing.assert_array_equal(
            loaded.wgs84_from_local(np.ones(3)), g.wgs84_from_local(np.ones(3))
        )
    assert EXAMPLE.to_json() == {
        "format": "pnd-fly-georef",
        "version": 1,
        "kind": "origin",
        "lat_deg": 47.0707,
        "lon_deg": 15.4395,
        "h_ellipsoid_m": 400.0,
        "heading_deg": 90.0,
        "amsl_m": 353.0,
    }


def _write(tmp_path, data) -> object:
    path = tmp_path / "g.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"version": 2}, "unsupported pnd-fly-georef version 2"),
        ({"format": "pnd-fly-mission"}, "not a 'pnd-fly-georef' file"),
        ({"extra": 1}, "unknown key(s) extra"),
        ({"kind": "magic"}, "kind must be one of"),
        ({"lat_deg": 95.0}, "latitude 95.0 is outside"),
        ({"lat_deg": "47"}, "'lat_deg' must be a finite number"),
        ({"h_ellipsoid_m": 40000.0}, "not plausible"),
        ({"amsl_m": 400.0 - 300.0}, "not a geoid undulation"),
    ],
)
def test_bad_origin_files(tmp_path, change: dict, message: str) -> None:
    path = _write(tmp_path, EXAMPLE.to_json() | change)
    with pytest.raises(InputError) as info:
        Georef.load(path)
    assert message in info.value.message
    assert info.value.path == path


def test_missing_key(tmp_path) -> None:
    data = EXAMPLE.to_json()
    del data["heading_deg"]
    with pytest.raises(InputError, match="missing key"):
        Georef.load(_write(tmp_path, data))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"crs": "EPSG:999999"}, "unknown CRS EPSG:999999"),
        ({"crs": "EPSG:4326"}, "geographic"),
        ({"crs": "+proj=utm"}, "EPSG code"),
        ({"R_crs_from_local": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, "not a rotation"),
        ({"R_crs_from_local": [[1, 0], [0, 1]]}, "3x3"),
        ({"scale": -1.0}, "scale must be positive"),
        ({"t_crs_m": [1.0, 2.0]}, "t_crs_m"),
    ],
)
def test_bad_similarity_files(tmp_path, change: dict, message: str) -> None:
    good = Georef.from_similarity("EPSG:32633", 1.0, np.eye(3), [533_000.0, 5_213_000.0, 400.0])
    path = _write(tmp_path, good.to_json() | change)
    with pytest.raises(
        GeorefError if "EPSG" in message or "geographic" in message else InputError
    ) as info:
        Georef.load(path)
    assert message in info.value.message
    assert info.value.path == path


def test_from_origin_validates() -> None:
    with pytest.raises(GeorefError, match="latitude"):
        Georef.from_origin(147.0, 15.0, 400.0)
    with pytest.raises(GeorefError, match="longitude"):
        Georef.from_origin(47.0, 195.0, 400.0)
    with pytest.raises(GeorefError, match="latitude"):
        EXAMPLE.local_from_wgs84(np.array([[91.0, 15.0, 0.0]]))
