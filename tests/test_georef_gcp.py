"""Ground control points: CSV reading (strict, one clear error each) and the Umeyama fit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pyproj import Transformer

from pnd_fly.errors import GeorefError, InputError
from pnd_fly.georef import Georef, fit_georef, heights, read_gcps, umeyama

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
TRUTH = Georef.from_origin(47.07085, 15.43905, 401.2, heading_deg=120.0, amsl_m=354.2)
HEADER = "id,x_m,y_m,z_m,lat_deg,lon_deg,h_ellipsoid_m"


@pytest.fixture(autouse=True)
def _no_geoid(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(heights.NO_GEOID_ENV, "1")


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def _gcp_csv(tmp_path: Path, local: np.ndarray, llh: np.ndarray, name: str = "gcps.csv") -> Path:
    lines = [HEADER] + [
        f"G{i},{p[0]:.4f},{p[1]:.4f},{p[2]:.4f},{q[0]:.10f},{q[1]:.10f},{q[2]:.4f}"
        for i, (p, q) in enumerate(zip(local, llh, strict=True))
    ]
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _building_points(rng: np.random.Generator, n: int = 8) -> np.ndarray:
    return np.column_stack(
        [rng.uniform(-30, 30, n), rng.uniform(-20, 20, n), rng.uniform(0, 20, n)]
    )


def test_umeyama_recovers_a_random_similarity() -> None:
    rng = np.random.default_rng(10)
    src = rng.normal(size=(20, 3)) * 50
    R, s, t = _rotation(rng), 2.5, np.array([1e6, -2e6, 3e5])
    s_fit, R_fit, t_fit = umeyama(src, s * src @ R.T + t)
    assert s_fit == pytest.approx(s, rel=1e-12)
    np.testing.assert_allclose(R_fit, R, atol=1e-12)
    np.testing.assert_allclose(t_fit, t, atol=1e-6)
    # three planar points are enough, and no reflection comes out
    s3, R3, _ = umeyama(src[:3], s * src[:3] @ R.T + t)
    assert s3 == pytest.approx(s, rel=1e-9)
    np.testing.assert_allclose(R3, R, atol=1e-9)
    assert np.linalg.det(R3) > 0


def test_fit_reproduces_the_true_georef(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    local = _building_points(rng)
    path = _gcp_csv(tmp_path, local, TRUTH.wgs84_from_local(local))
    fit = fit_georef(read_gcps(path))
    g = fit.georef
    assert g.kind == "similarity" and g.crs == "EPSG:4978"
    assert g.scale == pytest.approx(1.0, abs=1e-6)
    assert g.fit is not None and g.fit.rms_m < 1e-3 and g.fit.n_points == 8
    assert fit.suspicious == ()
    # the fitted frame agrees with the truth everywhere within 1 km (cm-level rounding of input)
    test = rng.uniform(-1000, 1000, (200, 3))
    err = np.linalg.norm(g.local_from_wgs84(TRUTH.wgs84_from_local(test)) - test, axis=1)
    assert err.max() < 0.05
    # headings and heights agree too
    yaw = rng.uniform(-np.pi, np.pi, 50)
    dh = (
        g.heading_deg_from_local_yaw(yaw, local[0])
        - TRUTH.heading_deg_from_local_yaw(yaw, local[0])
        + 180
    ) % 360 - 180
    assert np.abs(dh).max() < 1e-3
    np.testing.assert_allclose(
        g.alt_rel_from_local(local, local[0]), TRUTH.alt_rel_from_local(local, local[0]), atol=1e-3
    )


def test_fit_in_utm_agrees_with_ecef(tmp_path: Path) -> None:
    rng = np.random.default_rng(12)
    local = _building_points(rng)
    gcps = read_gcps(_gcp_csv(tmp_path, local, TRUTH.wgs84_from_local(local)))
    ecef = fit_georef(gcps).georef
    utm = fit_georef(gcps, crs="32633").georef
    assert utm.crs == "EPSG:32633"
    assert utm.scale == pytest.approx(0.9996, abs=3e-4)  # the UTM grid scale factor near 15.4 E
    assert utm.fit is not None and utm.fit.rms_m < 0.01
    p = _building_points(rng, 50)
    d = np.linalg.norm(ecef.local_from_wgs84(utm.wgs84_from_local(p)) - p, axis=1)
    assert d.max() < 0.01


def test_example_files_fit_at_centimetre_level() -> None:
    geo = fit_georef(read_gcps(EXAMPLES / "gcps_graz.csv"))
    utm = fit_georef(read_gcps(EXAMPLES / "gcps_graz_utm33.csv"))
    assert geo.georef.fit is not None and utm.georef.fit is not None
    assert geo.georef.fit.rms_m < 0.03 and utm.georef.fit.rms_m < 0.03
    assert geo.georef.geoid_undulation_m == pytest.approx(47.0, abs=0.01)  # from alt_amsl_m
    assert utm.georef.crs == "EPSG:32633"
    p = np.array([[12.0, 9.0, 0.0]])
    np.testing.assert_allclose(
        geo.georef.wgs84_from_local(p)[:, :2], TRUTH.wgs84_from_local(p)[:, :2], atol=3e-7
    )


def test_outlier_is_flagged(tmp_path: Path) -> None:
    rng = np.random.default_rng(13)
    local = _building_points(rng, 8)
    llh = TRUTH.wgs84_from_local(local + rng.normal(0, 0.01, local.shape))
    llh[5, 2] += 1.5  # a typo in one height
    fit = fit_georef(read_gcps(_gcp_csv(tmp_path, local, llh)))
    assert fit.suspicious == ("G5",)
    assert any("suspicious residual" in w and "G5" in w for w in fit.warnings)


def test_two_outliers_are_flagged_and_clean_data_is_not(tmp_path: Path) -> None:
    rng = np.random.default_rng(17)
    local = _building_points(rng, 10)
    llh = TRUTH.wgs84_from_local(local + rng.normal(0, 0.01, local.shape))
    llh[2, 0] += 0.8 / 111_000  # 0.8 m north
    llh[7, 2] -= 0.5
    assert set(fit_georef(read_gcps(_gcp_csv(tmp_path, local, llh))).suspicious) == {"G2", "G7"}
    false_alarms = 0
    for seed in range(30):
        rng = np.random.default_rng(100 + seed)
        local = _building_points(rng, int(rng.integers(4, 12)))
        llh = TRUTH.wgs84_from_local(local + rng.normal(0, 0.01, local.shape))
        false_alarms += len(fit_georef(read_gcps(_gcp_csv(tmp_path, local, llh))).suspicious)
    assert false_alarms == 0


def test_wrong_units_warn_about_scale(tmp_path: Path) -> None:
    rng = np.random.default_rng(14)
    local = _building_points(rng)
    fit = fit_georef(read_gcps(_gcp_csv(tmp_path, local * 1000.0, TRUTH.wgs84_from_local(local))))
    assert any("scale" in w for w in fit.warnings)


# ---- degenerate input ------------------------------------------------------------------------


def test_too_few_points(tmp_path: Path) -> None:
    local = np.array([[0.0, 0, 0], [10, 0, 0]])
    with pytest.raises(GeorefError, match="2 GCP"):
        fit_georef(read_gcps(_gcp_csv(tmp_path, local, TRUTH.wgs84_from_local(local))))


def test_collinear_points(tmp_path: Path) -> None:
    local = np.array([[0.0, 0, 0], [10, 0, 0], [20, 0, 0], [35, 0, 0]])
    with pytest.raises(GeorefError, match="collinear"):
        fit_georef(read_gcps(_gcp_csv(tmp_path, local, TRUTH.wgs84_from_local(local))))


def test_duplicated_points(tmp_path: Path) -> None:
    local = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 0, 0]])
    with pytest.raises(GeorefError, match=r"G1.*G3.*duplicated"):
        fit_georef(read_gcps(_gcp_csv(tmp_path, local, TRUTH.wgs84_from_local(local))))


def test_mirrored_local_frame_is_refused(tmp_path: Path) -> None:
    rng = np.random.default_rng(18)
    local = _building_points(rng, 6)
    llh = TRUTH.wgs84_from_local(local)
    mirrored = local * np.array([1.0, -1.0, 1.0])
    with pytest.raises(GeorefError, match="mirrored"):
        fit_georef(read_gcps(_gcp_csv(tmp_path, mirrored, llh)))


def test_swapped_lat_lon_is_refused(tmp_path: Path) -> None:
    rng = np.random.default_rng(15)
    local = _building_points(rng, 5)
    llh = TRUTH.wgs84_from_local(local)
    llh[2, [0, 1]] = llh[2, [1, 0]]
    with pytest.raises(GeorefError, match=r"G2' \(line 4\).*km from the other GCPs.*swapped"):
        fit_georef(read_gcps(_gcp_csv(tmp_path, local, llh)))


# ---- CSV errors ------------------------------------------------------------------------------


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (f"{HEADER}\n1,0,0,0,97.0,15.0,400\n", "line 2: latitude 97.0 is outside"),
        (
            f"{HEADER}\n1,0,0,0,47.0,15.0,abc\n",
            "line 2: column h_ellipsoid_m: 'abc' is not a number",
        ),
        (f"# comment\n{HEADER}\n1,0,0,0,47.0,15.0\n", "line 3: expected 7 cells"),
        (f"{HEADER}\n1,0,0,0,47.0,15.0,nan\n", "not a finite number"),
        ("id,x_m,y_m,z_m,lat_deg,lon_deg\n", "missing column(s) h_ellipsoid_m"),
        (f"{HEADER},colour\n", "unknown column(s) colour"),
        (f"{HEADER},crs\n", "mixes geodetic columns"),
        ("id,x_m,y_m,z_m\n", "no measured coordinates"),
        ("", "empty GCP file"),
        (f"{HEADER}\nA,0,0,0,47,15,400\nA,1,0,0,47,15,400\n", "ids are not unique: A"),
        (
            "id,x_m,y_m,z_m,crs,crs_x_m,crs_y_m,crs_z_m\n"
            "1,0,0,0,EPSG:32633,533000,5213000,400\n2,1,0,0,EPSG:25833,533001,5213000,400\n",
            "mixed CRSs in one GCP file: EPSG:32633 (first on line 2), EPSG:25833 (first on line 3)",
        ),
        (
            "id,x_m,y_m,z_m,crs,crs_x_m,crs_y_m,crs_z_m\n1,0,0,0,EPSG:999999,1,2,3\n",
            "unknown CRS EPSG:999999",
        ),
    ],
)
def test_bad_csv(tmp_path: Path, text: str, message: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as info:
        read_gcps(path)
    assert message in info.value.message
    assert info.value.path == path


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="file not found"):
        read_gcps(tmp_path / "nope.csv")


def test_unknown_fit_crs(tmp_path: Path) -> None:
    gcps = read_gcps(EXAMPLES / "gcps_graz.csv")
    with pytest.raises(GeorefError, match="unknown CRS EPSG:123456"):
        fit_georef(gcps, crs="EPSG:123456")
    with pytest.raises(GeorefError, match="geographic"):
        fit_georef(gcps, crs="4326")


def test_crs_gcps_in_geographic_and_utm(tmp_path: Path) -> None:
    """GCPs in a CRS: a UTM file and a geographic-CRS file (x = lon, y = lat) both work."""
    rng = np.random.default_rng(16)
    local = _building_points(rng)
    llh = TRUTH.wgs84_from_local(local)
    t = Transformer.from_crs("EPSG:4979", "EPSG:32633", always_xy=True)
    e, n, h = t.transform(llh[:, 1], llh[:, 0], llh[:, 2])
    rows = ["id,x_m,y_m,z_m,crs,crs_x_m,crs_y_m,crs_z_m"]
    rows += [
        f"{i},{p[0]},{p[1]},{p[2]},EPSG:32633,{e[i]:.4f},{n[i]:.4f},{h[i]:.4f}"
        for i, p in enumerate(local)
    ]
    utm = fit_georef(read_gcps(_write(tmp_path, "\n".join(rows))))
    rows = ["id,x_m,y_m,z_m,crs,crs_x_m,crs_y_m,crs_z_m"]
    rows += [
        f"{i},{p[0]},{p[1]},{p[2]},epsg:4979,{llh[i, 1]:.10f},{llh[i, 0]:.10f},{llh[i, 2]:.4f}"
        for i, p in enumerate(local)
    ]
    geo = fit_georef(read_gcps(_write(tmp_path, "\n".join(rows))))
    assert utm.georef.crs == "EPSG:32633" and geo.georef.crs == "EPSG:4978"
    for g in (utm.georef, geo.georef):
        assert g.fit is not None and g.fit.rms_m < 0.01
