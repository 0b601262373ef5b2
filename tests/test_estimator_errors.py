"""Own-state errors like a real EKF's: Gauss-Markov processes of the configured size and time
scale, reproducible from the seed, nothing at all for ``ideal``, presets and overrides checked at
load, and a vehicle that flies on its estimate, so that its true position is off by the error."""

import math

import numpy as np
import pytest

from aircatch.config.loader import parse_scenario
from aircatch.config.models import (ESTIMATOR_PRESETS, EstimatorErrorParams, EstimatorPreset,
                                    SensorNoiseConfig)
from aircatch.errors import ScenarioError
from aircatch.experiments.simulation import Simulation
from aircatch.messages import PositionCommand
from aircatch.sensors.estimator_errors import EstimatorErrors, GaussMarkov, VelocityDrift
from aircatch.sensors.own_state import OwnStateSensor

DT = 0.01  # the default control period (s)
P0, V0, Q0, W0 = (1.0, -2.0, 5.0), (0.5, 0.0, -0.1), (0.9238795, 0.0, 0.0, 0.3826834), (0.0, 0.1, 0.0)
NO_ERRORS = dict.fromkeys((k for k in EstimatorErrorParams.model_fields if k != "output_tau_s"), 0.0) | {
    k: 1.0 for k in EstimatorErrorParams.model_fields if k.endswith("_tau_s") and k != "output_tau_s"}


def _sigma_and_tau(x: np.ndarray, dt: float) -> tuple[float, float]:
    """RMS of a zero-mean series x (steps, axes) and its correlation time: the lag (s) at which
    the autocorrelation, pooled over the axes, falls to 1/e (interpolated between steps)."""
    n = len(x)
    f = np.fft.rfft(x, 2 * n, axis=0)
    acf = np.fft.irfft(f * f.conj(), axis=0)[:n].sum(axis=1)
    acf /= acf[0]
    k = int(np.argmax(acf < 1 / math.e))
    lag = k - 1 + (acf[k - 1] - 1 / math.e) / (acf[k - 1] - acf[k])
    return float(np.sqrt(np.mean(x ** 2))), lag * dt


def _run(params: EstimatorErrorParams, steps: int, seed: int = 1):
    errors = EstimatorErrors(params, DT, np.random.default_rng(seed))
    out = [errors.step() for _ in range(steps)]
    return {name: np.array([getattr(e, name) for e in out]) for name in ("p_W", "v_W", "theta_W", "omega_B")}


def test_each_process_has_its_configured_sigma_and_correlation_time():
    # Time scales of 10-25 control periods and 2e5 periods (over 8000 correlation times even for
    # the single-axis terms) put the estimates' spread at 1-3 %.
    params = EstimatorErrorParams(**NO_ERRORS | dict(
        output_tau_s=0.04, horizontal_sigma_m=0.4, horizontal_tau_s=0.20, vertical_sigma_m=0.25, vertical_tau_s=0.15,
        velocity_sigma_mps=0.1, velocity_tau_s=0.10, roll_pitch_sigma_deg=0.5, roll_pitch_tau_s=0.25,
        yaw_sigma_deg=2.0, yaw_tau_s=0.12, gyro_bias_sigma_deg_s=0.2, gyro_bias_tau_s=0.18))
    e = _run(params, 200_000)
    terms = [("horizontal", e["p_W"][:, :2], params.horizontal_sigma_m, params.horizontal_tau_s),
             ("vertical", e["p_W"][:, 2:], params.vertical_sigma_m, params.vertical_tau_s),
             ("velocity", e["v_W"], params.velocity_sigma_mps, params.velocity_tau_s),
             ("roll/pitch", e["theta_W"][:, :2], math.radians(params.roll_pitch_sigma_deg), params.roll_pitch_tau_s),
             ("yaw", e["theta_W"][:, 2:], math.radians(params.yaw_sigma_deg), params.yaw_tau_s),
             ("gyro bias", e["omega_B"], math.radians(params.gyro_bias_sigma_deg_s), params.gyro_bias_tau_s)]
    for name, x, sigma, tau in terms:
        got_sigma, got_tau = _sigma_and_tau(x, DT)
        assert got_sigma == pytest.approx(sigma, rel=0.1), name
        assert got_tau == pytest.approx(tau, rel=0.1), name


def test_gyro_noise_is_white_with_the_density_s_standard_deviation_per_period():
    density = 0.0194  # deg/s/sqrt(Hz)
    w = _run(EstimatorErrorParams(**NO_ERRORS | {"gyro_noise_deg_s_rthz": density}), 20_000)["omega_B"]
    assert np.sqrt(np.mean(w ** 2)) == pytest.approx(math.radians(density) / math.sqrt(DT), rel=0.05)
    lag1 = np.sum(w[1:] * w[:-1]) / np.sum(w ** 2)
    assert abs(lag1) < 0.03


def test_processes_start_stationary_so_sigma_holds_from_the_first_tick():
    # A process started at zero would have sigma sqrt(1 - a^2), about 0.014 here, after one step.
    gm = GaussMarkov(np.full(20_000, 0.5), np.full(20_000, 100.0), DT, np.random.default_rng(3))
    assert np.std(gm.x) == pytest.approx(0.5, rel=0.03)
    assert np.std(gm.step()) == pytest.approx(0.5, rel=0.03)


def _errors_of(sensor: OwnStateSensor, ticks: int, between=lambda: None) -> np.ndarray:
    out = []
    for _ in range(ticks):
        p, v, q, w = sensor.measure(P0, V0, Q0, W0)
        out.append(np.concatenate([np.subtract(p, P0), np.subtract(v, V0), np.subtract(q, Q0), np.subtract(w, W0)]))
        between()
    return np.array(out)


def _gnss(**white) -> SensorNoiseConfig:
    return SensorNoiseConfig(estimator="gnss", **white)


def test_same_seed_same_errors_different_seed_different():
    a = _errors_of(OwnStateSensor(_gnss(), DT, np.random.default_rng(5)), 300)
    b = _errors_of(OwnStateSensor(_gnss(), DT, np.random.default_rng(5)), 300)
    c = _errors_of(OwnStateSensor(_gnss(), DT, np.random.default_rng(6)), 300)
    assert np.array_equal(a, b)
    assert np.all(np.abs(a - c).max(axis=0) > 0)


def test_errors_depend_on_the_tick_count_not_on_other_draws_from_the_vehicle_s_generator():
    """The lidar shares the vehicle's generator and is read when the mission asks."""
    quiet = _errors_of(OwnStateSensor(_gnss(), DT, np.random.default_rng(5)), 200)
    rng = np.random.default_rng(5)
    busy = _errors_of(OwnStateSensor(_gnss(), DT, rng), 200, between=lambda: rng.normal(size=3))
    assert np.array_equal(quiet, busy)


def test_ideal_passes_the_true_state_through_and_draws_nothing(make_scenario):
    rng = np.random.default_rng(7)
    before = rng.bit_generator.state
    sensor = OwnStateSensor(SensorNoiseConfig(), DT, rng)
    for _ in range(10):
        out = sensor.measure(P0, V0, Q0, W0)
        assert all(got is given for got, given in zip(out, (P0, V0, Q0, W0)))
    assert rng.bit_generator.state == before
    assert rng.bit_generator.seed_seq.n_children_spawned == 0
    # In the simulator, the vehicle reports the world's truth exactly.
    sim = Simulation(make_scenario())
    sim.run_for(0.5)
    g = sim.vehicles["grabber"]
    g.control_tick()  # measures the world as it is now
    st, truth = g.state(), sim.world.body_state("grabber")
    assert np.array_equal(st.p_W, truth.p) and np.array_equal(st.q_WB, truth.q)


def test_white_noise_fields_add_white_noise_on_top_of_the_processes():
    with_white = _errors_of(OwnStateSensor(_gnss(position_m=0.3), DT, np.random.default_rng(9)), 4000)
    without = _errors_of(OwnStateSensor(_gnss(), DT, np.random.default_rng(9)), 4000)
    white = (with_white - without)[:, :3]
    assert np.std(white) == pytest.approx(0.3, rel=0.05)
    assert abs(np.sum(white[1:] * white[:-1]) / np.sum(white ** 2)) < 0.05
    assert np.array_equal(with_white[:, 3:6], without[:, 3:6])


def _estimator(est):
    sc = parse_scenario({"name": "t", "uavs": [{"name": "u", "sensors": {"estimator": est}}]})
    return sc.uavs[0].sensors.estimator


def test_a_preset_name_is_that_preset_and_an_override_changes_only_its_number():
    gnss = ESTIMATOR_PRESETS[EstimatorPreset.GNSS]
    assert _estimator("gnss").resolve() == gnss
    got = _estimator({"preset": "gnss", "velocity_sigma_mps": 0.2}).resolve()
    changed = {k for k in EstimatorErrorParams.model_fields if getattr(got, k) != getattr(gnss, k)}
    assert changed == {"velocity_sigma_mps"} and got.velocity_sigma_mps == 0.2
    assert not _estimator("ideal").resolve().any_error()


@pytest.mark.parametrize("est, field, allowed", [
    ("rtk2", "uavs.0.sensors.estimator.preset", "'ideal', 'rtk', 'gnss' or 'degraded'"),
    ({"preset": "gnss", "velocity_sigma_mps": -0.1}, "uavs.0.sensors.estimator.velocity_sigma_mps",
     "greater than or equal to 0"),
    ({"preset": "rtk", "yaw_tau_s": 0.0}, "uavs.0.sensors.estimator.yaw_tau_s", "greater than 0"),
])
def test_a_bad_estimator_is_rejected_at_load_with_the_field_named(est, field, allowed):
    with pytest.raises(ScenarioError) as err:
        _estimator(est)
    assert f"field {field}:" in str(err.value) and allowed in str(err.value)


def _hover_at(make_scenario, estimator, target=(1.0, -1.0, 5.0)):
    """Take off, fly to ``target`` and hold it; the estimated and true positions (n, 3) over 8 s."""
    sc = make_scenario(uavs=[{"name": "grabber", "manipulator": {}, "sensors": {"estimator": estimator}}])
    sim = Simulation(sc, seed=4)
    g = sim.vehicles["grabber"]
    g.arm_and_takeoff(target[2])
    sim.run_for(6.0)
    g.send_position(PositionCommand(sim.t, np.array(target)))
    sim.run_for(10.0)
    est, true = [], []
    sim.run_for(8.0, lambda s: (est.append(g.state().p_W), true.append(s.world.body_state("grabber").p)))
    return np.array(est), np.array(true), np.array(target)


def test_a_hovering_vehicle_holds_its_estimate_and_is_truly_off_by_the_estimator_s_error(make_scenario):
    # A position error that stays put over the run (1000 s correlation time), of a standalone
    # receiver's size, and nothing else.
    biased = {"preset": "ideal", "horizontal_sigma_m": 0.5, "horizontal_tau_s": 1000.0,
              "vertical_sigma_m": 0.5, "vertical_tau_s": 1000.0}
    est, true, target = _hover_at(make_scenario, biased)
    # The autopilot flies on the estimate: that is where the vehicle holds ...
    assert np.linalg.norm(est.mean(axis=0) - target) < 0.05
    assert np.sqrt(np.mean(np.sum((est - target) ** 2, axis=1))) < 0.08
    # ... so it truly is off the target, by about a standalone receiver's error (0.5 m per axis).
    assert 0.25 < np.linalg.norm(true.mean(axis=0)[:2] - target[:2]) < 2.0
    # With no errors the same flight holds the target itself.
    _, true0, _ = _hover_at(make_scenario, "ideal")
    assert np.linalg.norm(true0.mean(axis=0) - target) < 0.05


def test_a_velocity_bias_carries_the_position_off_at_its_rate_until_the_fixes_hold_it():
    drift = VelocityDrift(tau_s=1.6, dt_s=DT)
    bias = np.array([0.1, -0.05, 0.0])
    first = drift.step(bias).copy()
    # At first the estimate moves as its velocity says, as an EKF's does between fixes ...
    assert first == pytest.approx(bias * DT, rel=0.01)
    for _ in range(3000):
        q = drift.step(bias)
    # ... and the fixes stop it at the bias times their time constant.
    assert q == pytest.approx(bias * 1.6, rel=1e-3)


def test_the_position_error_moves_with_the_velocity_error_and_stays_bounded():
    # Velocity error alone: the position error is all drift.
    params = EstimatorErrorParams(**NO_ERRORS | dict(velocity_sigma_mps=0.1, velocity_tau_s=1.0,
                                                     position_pull_tau_s=1.6))
    e = _run(params, 100_000)
    p, v = e["p_W"], e["v_W"]
    # Over 0.1 s the position error changes with the integral of the velocity error (for
    # independent processes the correlation would be nil); the rest is the fixes' pull.
    k = 10
    integral = np.cumsum(v, axis=0) * DT
    assert np.corrcoef((p[k:] - p[:-k]).ravel(), (integral[k:] - integral[:-k]).ravel())[0, 1] > 0.7
    # The fixes keep it bounded: a random walk at 0.1 m/s with a 1 s correlation time would
    # wander sqrt(2 sigma^2 tau t), 14 m over the 1000 s run; the drift stays at decimetres.
    rms = float(np.sqrt(np.mean(p ** 2)))
    assert 0.03 < rms < params.velocity_sigma_mps * params.position_pull_tau_s
