import numpy as np
import pytest

import insbench as ib
from insbench.nav import earth


def test_somigliana_equator_and_pole():
    assert earth.normal_gravity(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert earth.normal_gravity(np.pi / 2, 0.0) == pytest.approx(9.8321849378, abs=1e-9)


def test_gravity_decreases_with_height_at_free_air_gradient():
    # d gamma / d h ~ -3.086e-6 s^-2 near the surface
    dg = earth.normal_gravity(0.5, 1000.0) - earth.normal_gravity(0.5, 0.0)
    assert dg / 1000.0 == pytest.approx(-3.086e-6, rel=5e-3)


def test_radii_against_wgs84_values():
    r_m, r_n = earth.radii(0.0)
    assert r_m == pytest.approx(6335439.327, abs=1e-3)
    assert r_n == pytest.approx(6378137.0, abs=1e-6)
    r_m, r_n = earth.radii(np.pi / 2)
    assert r_m == pytest.approx(6399593.626, abs=1e-3)
    assert r_n == pytest.approx(6399593.626, abs=1e-3)


def test_earth_rate_and_transport_rate():
    lat = np.deg2rad(30.42)
    w = earth.earth_rate_enu(lat)
    assert w[0] == 0.0
    assert np.hypot(w[1], w[2]) == pytest.approx(7.292115e-5, rel=1e-12)
    assert w[2] / w[1] == pytest.approx(np.tan(lat))
    r_m, r_n = earth.radii(lat)
    w_en = earth.transport_rate_enu(lat, 100.0, 10.0, 20.0)
    assert w_en == pytest.approx(
        (-20.0 / (r_m + 100), 10.0 / (r_n + 100), 10 * np.tan(lat) / (r_n + 100))
    )


def test_ecef_known_point_and_roundtrip():
    xyz = earth.lla_to_ecef(np.array([[0.0, 0.0, 0.0], [np.pi / 2, 0.0, 0.0]]))
    np.testing.assert_allclose(xyz[0], [earth.A, 0, 0], atol=1e-6)
    np.testing.assert_allclose(xyz[1], [0, 0, earth.B], atol=1e-6)
    gen = np.random.default_rng(0)
    lla = np.column_stack(
        [gen.uniform(-1.5, 1.5, 200), gen.uniform(-3, 3, 200), gen.uniform(-500, 2e5, 200)]
    )
    np.testing.assert_allclose(earth.ecef_to_lla(earth.lla_to_ecef(lla)), lla, atol=1e-8)


def test_enu_axes_and_roundtrip():
    origin = ib.DEFAULT_ORIGIN_LLA
    r_m, r_n = earth.radii(origin[0])
    d = 1e-6  # rad
    north = ib.lla_to_enu(origin + [d, 0, 0], origin)
    east = ib.lla_to_enu(origin + [0, d, 0], origin)
    up = ib.lla_to_enu(origin + [0, 0, 10.0], origin)
    assert north == pytest.approx([0, (r_m + origin[2]) * d, 0], abs=1e-4)
    assert east == pytest.approx([(r_n + origin[2]) * np.cos(origin[0]) * d, 0, 0], abs=1e-4)
    assert up == pytest.approx([0, 0, 10.0], abs=1e-9)
    enu = np.random.default_rng(1).uniform(-5e4, 5e4, (100, 3))
    np.testing.assert_allclose(ib.lla_to_enu(ib.enu_to_lla(enu, origin), origin), enu, atol=1e-6)
