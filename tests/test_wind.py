"""Wind field: Dryden turbulence statistics, discrete gusts, determinism and input checks.

Expected values come from MIL-F-8785C as written in MathWorks' Dryden blocks, evaluated here in
feet independently of the module under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from aircatch.config.models import GustConfig, TurbulenceConfig, WindConfig
from aircatch.errors import InvalidStateError
from aircatch.world.wind import GustGenerator, WindField

DT = 0.01
W20 = 3.0
DIRECTION_DEG = 30.0
AIRSPEED = 16.0


def mil_f_8785c(h_m: float) -> tuple[float, float, float, float]:
    """(Lu, Lw, sigma_u, sigma_w) in m and m/s at h_m, from the low-altitude formulas in feet."""
    h = h_m / 0.3048
    k = 0.177 + 0.000823 * h
    sigma_w = 0.1 * W20
    return h / k**1.2 * 0.3048, h * 0.3048, sigma_w / k**0.4, sigma_w


def to_wind_axes(w_W: np.ndarray) -> np.ndarray:
    """ENU velocities (..., 3) to (u along the mean wind, v to its left, w up)."""
    psi = math.radians(DIRECTION_DEG)
    c, s = math.cos(psi), math.sin(psi)
    return np.stack([c * w_W[..., 0] + s * w_W[..., 1], -s * w_W[..., 0] + c * w_W[..., 1], w_W[..., 2]],
                    axis=-1)


def autocorr(x: np.ndarray, lag: int) -> float:
    """Autocorrelation of the columns of x (T, m) at ``lag`` samples, pooled over columns."""
    x = x - x.mean(axis=0)
    return float((x[:-lag] * x[lag:]).mean() / (x * x).mean())


def turbulence_only(mean_speed: float = 0.0) -> WindConfig:
    return WindConfig(mean_speed_mps=mean_speed, direction_deg=DIRECTION_DEG,
                      turbulence=TurbulenceConfig(enabled=True, w20_mps=W20),
                      gusts=GustConfig(enabled=False))


def run(field: WindField, altitude: np.ndarray, airspeed: np.ndarray, steps: int) -> np.ndarray:
    out = np.empty((steps, field.n_bodies, 3), dtype=np.float32)
    for k in range(steps):
        out[k] = field.step(altitude, airspeed)
    return out


@pytest.fixture(scope="module")
def long_run() -> np.ndarray:
    """2000 s at 100 Hz for 20 bodies: bodies 0-9 at 10 m and 10-19 at 50 m for the first half,
    swapped for the second, so every body also goes through a change of altitude."""
    n, half = 20, 100_000
    field = WindField(turbulence_only(), n, DT, np.random.default_rng(7))
    airspeed = np.full(n, AIRSPEED)
    h1 = np.r_[np.full(10, 10.0), np.full(10, 50.0)]
    first = run(field, h1, airspeed, half)
    second = run(field, h1[::-1].copy(), airspeed, half)
    # (altitude 10 m | 50 m, time, 10 bodies, uvw), each altitude 10 bodies x 2000 s.
    at10 = np.concatenate([first[:, :10], second[:, 10:]], axis=0)
    at50 = np.concatenate([first[:, 10:], second[:, :10]], axis=0)
    return to_wind_axes(np.stack([at10, at50]).astype(np.float64))


@pytest.mark.parametrize("index, h_m", [(0, 10.0), (1, 50.0)])
def test_turbulence_standard_deviation_matches_mil_f_8785c(long_run, index, h_m):
    _, _, sigma_u, sigma_w = mil_f_8785c(h_m)
    uvw = long_run[index]
    std = uvw.reshape(-1, 3).std(axis=0)
    np.testing.assert_allclose(std, [sigma_u, sigma_u, sigma_w], rtol=0.10)
    assert np.all(np.abs(uvw.reshape(-1, 3).mean(axis=0)) < 0.15 * np.array([sigma_u, sigma_u, sigma_w]))


def test_turbulence_correlation_times_follow_dryden_spectra(long_run):
    L_u, L_w, _, _ = mil_f_8785c(10.0)
    uvw = long_run[0]
    # Longitudinal: exp(-tau V / L).
    lag_u = round(L_u / AIRSPEED / DT)
    assert autocorr(uvw[:, :, 0], lag_u) == pytest.approx(math.exp(-1.0), abs=0.08)
    # Lateral and vertical: (1 - tau V / (2 L)) exp(-tau V / L): exp(-1)/2 at L/V, zero at 2 L/V.
    assert autocorr(uvw[:, :, 1], lag_u) == pytest.approx(0.5 * math.exp(-1.0), abs=0.06)
    lag_w = round(L_w / AIRSPEED / DT)
    assert autocorr(uvw[:, :, 2], lag_w) == pytest.approx(0.5 * math.exp(-1.0), abs=0.04)
    assert autocorr(uvw[:, :, 2], 2 * lag_w) == pytest.approx(0.0, abs=0.04)


def test_bodies_have_independent_turbulence(long_run):
    u = long_run[0][:, :, 0]
    u = u - u.mean(axis=0)
    rho = (u[:, 0] * u[:, 1]).mean() / (u[:, 0].std() * u[:, 1].std())
    assert abs(rho) < 0.1


def test_nearby_bodies_fly_in_the_same_eddies_and_distant_ones_do_not():
    # Three bodies at 10 m: two 2 m apart, one 2 km away; 400 s at 10 Hz, flying at 16 m/s.
    dt, steps = 0.1, 4000
    field = WindField(turbulence_only(), 3, dt, np.random.default_rng(11))
    p = np.array([[0.0, 0.0, 10.0], [2.0, 0.0, 10.0], [2000.0, 0.0, 10.0]])
    h, v = np.full(3, 10.0), np.full(3, AIRSPEED)
    uvw = to_wind_axes(np.array([field.step(h, v, p) for _ in range(steps)], dtype=np.float64))
    L_u, L_w, sigma_u, sigma_w = mil_f_8785c(10.0)

    def rho(a, b, axis):
        x, y = uvw[:, a, axis] - uvw[:, a, axis].mean(), uvw[:, b, axis] - uvw[:, b, axis].mean()
        return float((x * y).mean() / (x.std() * y.std()))
    # The Dryden correlation exp(-d / L) at 2 m: 0.96 along and across the wind, 0.81 vertically.
    assert rho(0, 1, 0) == pytest.approx(math.exp(-2.0 / L_u), abs=0.05)
    assert rho(0, 1, 1) == pytest.approx(math.exp(-2.0 / L_u), abs=0.05)
    assert rho(0, 1, 2) == pytest.approx(math.exp(-2.0 / L_w), abs=0.05)
    assert abs(rho(0, 2, 0)) < 0.2 and abs(rho(1, 2, 2)) < 0.2
    # Each body's own intensity is that of MIL-F-8785C still.
    np.testing.assert_allclose(uvw[:, 0].std(axis=0), [sigma_u, sigma_u, sigma_w], rtol=0.2)


def test_positions_of_the_wrong_shape_or_not_finite_are_refused():
    field = WindField(turbulence_only(), 2, DT, np.random.default_rng(1))
    with pytest.raises(ValueError, match="positions_m"):
        field.step(np.full(2, 10.0), np.full(2, AIRSPEED), np.zeros((3, 3)))
    with pytest.raises(InvalidStateError, match="positions_m"):
        field.step(np.full(2, 10.0), np.full(2, AIRSPEED), np.array([[0.0, 0.0, 1.0], [np.nan, 0.0, 1.0]]))


def test_turbulence_variance_does_not_depend_on_the_time_step():
    # A coarse step still gives the right intensity: the discretisation is exact, not Euler.
    n, dt = 20, 0.2
    field = WindField(turbulence_only(), n, dt, np.random.default_rng(3))
    uvw = to_wind_axes(run(field, np.full(n, 10.0), np.full(n, AIRSPEED), 10_000).astype(np.float64))
    _, _, sigma_u, sigma_w = mil_f_8785c(10.0)
    np.testing.assert_allclose(uvw.reshape(-1, 3).std(axis=0), [sigma_u, sigma_u, sigma_w], rtol=0.10)


def test_slow_bodies_use_the_airspeed_floor():
    def wind(mean_speed: float, airspeed: float) -> np.ndarray:
        field = WindField(turbulence_only(mean_speed), 3, DT, np.random.default_rng(5))
        return run(field, np.full(3, 8.0), np.full(3, airspeed), 200)

    # Still air: V is floored at 1 m/s, so hovering equals flying at 1 m/s.
    np.testing.assert_array_equal(wind(0.0, 0.0), wind(0.0, 1.0))
    # In a 3 m/s wind a slow body uses the mean wind speed; a fast one its own airspeed.
    np.testing.assert_array_equal(wind(3.0, 0.5), wind(3.0, 3.0))
    assert not np.array_equal(wind(3.0, 6.0), wind(3.0, 3.0))


def test_calm_config_gives_exactly_the_mean_wind():
    cfg = WindConfig(mean_speed_mps=3.0, direction_deg=120.0,
                     turbulence=TurbulenceConfig(enabled=False), gusts=GustConfig(enabled=False))
    field = WindField(cfg, 4, DT, np.random.default_rng(0))
    expected = 3.0 * np.array([math.cos(math.radians(120.0)), math.sin(math.radians(120.0)), 0.0])
    np.testing.assert_allclose(field.mean_W, expected, atol=1e-15)
    for _ in range(50):
        w = field.step(np.full(4, 5.0), np.array([0.0, 2.0, 4.0, 6.0]))
        assert w.shape == (4, 3)
        np.testing.assert_array_equal(w, np.tile(field.mean_W, (4, 1)))


def test_same_seed_same_wind_and_different_seed_different_wind():
    def wind(seed: int) -> np.ndarray:
        field = WindField(WindConfig(), 5, DT, np.random.default_rng(seed))
        return run(field, np.linspace(1.0, 15.0, 5), np.linspace(0.0, 8.0, 5), 3000)

    np.testing.assert_array_equal(wind(11), wind(11))
    assert np.abs(wind(11) - wind(12)).max() > 0.1


def test_gusts_are_shared_along_the_mean_wind_and_leave_turbulence_unchanged():
    gusts = GustConfig(enabled=True, amplitude_mps=2.0, duration_s=1.0, mean_interval_s=3.0)
    on = WindConfig(direction_deg=DIRECTION_DEG, gusts=gusts)
    off = WindConfig(direction_deg=DIRECTION_DEG, gusts=GustConfig(enabled=False))
    h, v = np.full(3, 6.0), np.full(3, 4.0)
    diff = (run(WindField(on, 3, DT, np.random.default_rng(2)), h, v, 6000)
            - run(WindField(off, 3, DT, np.random.default_rng(2)), h, v, 6000)).astype(np.float64)
    # The same gust at every body, along the mean wind, horizontal.
    np.testing.assert_allclose(diff[:, 1:], np.repeat(diff[:, :1], 2, axis=1), atol=1e-5)
    uvw = to_wind_axes(diff[:, 0])
    np.testing.assert_allclose(uvw[:, 1:], 0.0, atol=1e-5)
    assert uvw[:, 0].max() > 0.99 * gusts.amplitude_mps
    assert uvw[:, 0].min() > -1e-5


def test_gusts_arrive_as_a_poisson_process_with_the_configured_shape():
    cfg = GustConfig(enabled=True, amplitude_mps=2.0, duration_s=0.2, mean_interval_s=10.0)
    steps = 500_000
    gen = GustGenerator(cfg, DT, math.radians(DIRECTION_DEG), np.random.default_rng(4))
    speed = np.array([gen.step()[0] for _ in range(steps)]) / math.cos(math.radians(DIRECTION_DEG))
    on = speed > 0.0
    starts = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    ends = np.flatnonzero(on[:-1] & ~on[1:]) + 1
    ends = ends[ends > starts[0]][: len(starts)]
    starts = starts[: len(ends)]
    expected = steps * DT / cfg.mean_interval_s
    assert abs(len(starts) - expected) < 0.15 * expected
    intervals = np.diff(starts) * DT
    # Exponential inter-arrival times: mean = the configured interval, spread = the mean.
    assert intervals.mean() == pytest.approx(cfg.mean_interval_s, rel=0.15)
    assert intervals.std() / intervals.mean() == pytest.approx(1.0, abs=0.15)
    peaks = np.array([speed[a:b].max() for a, b in zip(starts, ends)])
    lengths = (ends - starts) * DT
    single = lengths <= cfg.duration_s + 1.5 * DT
    assert single.mean() > 0.9
    # Sampled at 100 Hz, a 0.2 s 1-cosine gust peaks within 1 % of its amplitude.
    assert np.all(peaks[single] == pytest.approx(cfg.amplitude_mps, rel=0.01))
    assert np.all(peaks >= 0.99 * cfg.amplitude_mps)
    assert np.all(np.abs(lengths[single] - cfg.duration_s) <= 1.5 * DT)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_inputs_raise_invalid_state(bad):
    field = WindField(WindConfig(), 2, DT, np.random.default_rng(0))
    with pytest.raises(InvalidStateError, match="finite"):
        field.step(np.array([5.0, bad]), np.array([1.0, 1.0]))
    with pytest.raises(InvalidStateError, match="finite"):
        field.step(np.array([5.0, 5.0]), np.array([bad, 1.0]))


def test_negative_airspeed_raises_invalid_state():
    field = WindField(WindConfig(), 2, DT, np.random.default_rng(0))
    with pytest.raises(InvalidStateError, match="airspeed"):
        field.step(np.array([5.0, 5.0]), np.array([1.0, -1.0]))


def test_wrong_shapes_raise_value_error():
    field = WindField(WindConfig(), 2, DT, np.random.default_rng(0))
    with pytest.raises(ValueError, match="shape"):
        field.step(np.array([5.0, 5.0, 5.0]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="shape"):
        field.step(np.array([[5.0, 5.0]]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="n_bodies"):
        WindField(WindConfig(), 0, DT, np.random.default_rng(0))
    with pytest.raises(ValueError, match="dt"):
        WindField(WindConfig(), 2, 0.0, np.random.default_rng(0))
