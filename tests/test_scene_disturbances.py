"""Disturbance models (pure numpy): gust statistics, drag, noise, seeding, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.scene import disturbances_from_dict
from apfsa_mj.scene.disturbances import (
    DRYDEN_INTENSITIES,
    DisturbanceGenerator,
    Disturbances,
    DrydenConfig,
    DrydenGusts,
    MotorFault,
    SensorNoiseConfig,
    WindConfig,
)

DT = 0.01
STATE = [1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0, 0.5, -0.5, 0.25, 0.1, 0.2, 0.3]


def gusts(wind: WindConfig, seed: int, steps: int) -> np.ndarray:
    """Air velocity seen by a UAV at rest, one row per control step."""
    gen = DisturbanceGenerator(Disturbances(wind=wind), seed, DT)
    rows = []
    for _ in range(steps):
        rows.append(gen.wind_velocity())
        gen.wind_force([0.0, 0.0, 0.0])
    return np.array(rows)


def test_gusts_are_gauss_markov_with_the_configured_spread_and_correlation() -> None:
    wind = WindConfig(mean=(2.0, -1.0, 0.0), gust=3.0, correlation_time=0.5)
    w = gusts(wind, seed=1, steps=200_000)  # 2000 s = 4000 correlation times
    g = w - np.array(wind.mean)
    # The mean of T = 2000 s of a process with tau = 0.5 s has a standard error of
    # sigma sqrt(2 tau / T) = 0.067 m/s; allow 4 of them.
    assert g.mean(axis=0) == pytest.approx([0, 0, 0], abs=0.27)
    assert g.std(axis=0) == pytest.approx([3.0, 3.0, 1.5], rel=0.05)  # vertical half
    lag = round(wind.correlation_time / DT)
    rho = [np.corrcoef(g[:-lag, i], g[lag:, i])[0, 1] for i in range(3)]
    assert rho == pytest.approx([math.exp(-1)] * 3, abs=0.04)


def test_drag_is_half_rho_cda_v_squared_along_the_relative_air_velocity() -> None:
    wind = WindConfig(mean=(3.0, 0.0, 0.0))
    gen = DisturbanceGenerator(Disturbances(wind=wind), 0, DT)
    at_rest = gen.wind_force([0.0, 0.0, 0.0])
    # 0.5 * 1.225 kg/m^3 * 0.05 m^2 * (3 m/s)^2 = 0.2756 N along the wind.
    assert at_rest == pytest.approx([0.5 * 1.225 * 0.05 * 9.0, 0.0, 0.0])
    assert at_rest[0] == pytest.approx(0.276, abs=1e-3)
    assert gen.wind_force([3.0, 0.0, 0.0]) == pytest.approx([0.0, 0.0, 0.0])  # drifting along
    headwind = gen.wind_force([-2.0, 0.0, 4.0])  # v_rel = (5, 0, -4)
    speed = math.hypot(5.0, 4.0)
    k = wind.drag_constant
    assert headwind == pytest.approx([k * speed * 5.0, 0.0, -k * speed * 4.0])
    assert gen.stats()["wind_force_max_n"] == pytest.approx(k * speed**2)


def test_no_disturbance_changes_nothing() -> None:
    gen = DisturbanceGenerator(Disturbances.none(), 0, DT)
    assert not gen.wind_active and not gen.noise_active
    assert gen.wind_force([1.0, 2.0, 3.0]) == [0.0, 0.0, 0.0]
    assert gen.measure(STATE) is STATE
    assert not Disturbances.none().active
    assert Disturbances.none().describe() == "none"


def test_white_noise_has_the_configured_spread_and_keeps_a_unit_quaternion() -> None:
    noise = SensorNoiseConfig(position=0.05, velocity=0.1, attitude=0.02, rate=0.3)
    gen = DisturbanceGenerator(Disturbances(noise=noise), 3, DT)
    seen = np.array([gen.measure(STATE) for _ in range(20_000)])
    err = seen - np.array(STATE)
    assert err[:, 0:3].std(axis=0) == pytest.approx([0.05] * 3, rel=0.05)
    assert err[:, 7:10].std(axis=0) == pytest.approx([0.1] * 3, rel=0.05)
    assert err[:, 10:13].std(axis=0) == pytest.approx([0.3] * 3, rel=0.05)
    assert np.linalg.norm(seen[:, 3:7], axis=1) == pytest.approx(1.0, abs=1e-12)
    # From the identity, the seen quaternion is exp(theta / 2): x, y, z = theta / 2.
    assert (2 * seen[:, 4:7]).std(axis=0) == pytest.approx([0.02] * 3, rel=0.05)
    lag1 = [np.corrcoef(err[:-1, i], err[1:, i])[0, 1] for i in (0, 7)]
    assert np.abs(lag1).max() < 0.05  # white: independent from step to step
    assert gen.stats()["position_error_rms_m"] == pytest.approx(0.05 * math.sqrt(3), rel=0.05)


def test_correlated_noise_wanders_slowly_with_the_same_spread() -> None:
    noise = SensorNoiseConfig(position=0.05, correlation_time=1.0)
    gen = DisturbanceGenerator(Disturbances(noise=noise), 4, DT)
    err = np.array([gen.measure(STATE)[0] - STATE[0] for _ in range(200_000)])
    assert err.std() == pytest.approx(0.05, rel=0.1)
    assert np.corrcoef(err[:-100], err[100:])[0, 1] == pytest.approx(math.exp(-1), abs=0.05)


def test_same_seed_same_numbers_and_streams_are_independent() -> None:
    wind = WindConfig(mean=(1.0, 0.0, 0.0), gust=2.0)
    noise = SensorNoiseConfig(position=0.1)
    a = gusts(wind, seed=7, steps=500)
    assert np.array_equal(a, gusts(wind, seed=7, steps=500))
    assert not np.array_equal(a, gusts(wind, seed=8, steps=500))
    # Adding noise does not change the wind sequence of the same seed.
    gen = DisturbanceGenerator(Disturbances(wind=wind, noise=noise), 7, DT)
    rows = []
    for _ in range(500):
        rows.append(gen.wind_velocity())
        gen.measure(STATE)
        gen.wind_force([0.0, 0.0, 0.0])
    assert np.array_equal(a, np.array(rows))
    # The draw block size is a speed knob, not part of the numbers.
    small = DisturbanceGenerator(Disturbances(noise=noise), 5, DT, block=3)
    large = DisturbanceGenerator(Disturbances(noise=noise), 5, DT)
    assert [small.measure(STATE) for _ in range(10)] == [large.measure(STATE) for _ in range(10)]


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: WindConfig(gust=-1.0), "wind.gust: -1.0 must be >= 0"),
        (lambda: WindConfig(mean=(1.0, math.nan, 0.0)), "wind.mean"),
        (lambda: WindConfig(correlation_time=0.0), "must be > 0"),
        (lambda: WindConfig(drag_area=-0.1), "wind.drag_area"),
        (lambda: SensorNoiseConfig(position=-0.1), "noise.position"),
        (lambda: SensorNoiseConfig(attitude=math.inf), "noise.attitude"),
        (lambda: MotorFault(0, 1.5), "must be in [0, 1]"),
        (lambda: MotorFault(-1, 0.5), "must be an integer >= 0"),
        (lambda: Disturbances(payload_mass_error=-1.0), "must be > -1"),
        (lambda: Disturbances(motor_faults=(MotorFault(1, 0.5), MotorFault(1, 0.6))),
         "motor 1 appears twice"),
    ],
)
def test_bad_settings_are_config_errors(build: object, message: str) -> None:
    with pytest.raises(ConfigError, match=None) as err:
        build()  # type: ignore[operator]
    assert message in str(err.value)


def test_describe_and_thrust_scales() -> None:
    d = Disturbances(
        wind=WindConfig(mean=(0.0, 3.0, 0.0), gust=3.0),
        noise=SensorNoiseConfig(position=0.05),
        motor_faults=(MotorFault(2, 0.7),),
        payload_mass_error=0.2,
    )
    assert d.active and d.faults_active
    assert d.thrust_scales(4) == [1.0, 1.0, 0.7, 1.0]
    assert d.describe() == (
        "wind 3 m/s + gusts 3 m/s, position noise 0.05 m, motor 2 at 70 %, payload +20 % mass"
    )


# --- Dryden turbulence (MIL-F-8785C) and the linear drag ----------------------------------

# Short time constants (T_u = 0.61 s, T_v = 0.61 s, T_w = 0.083 s at 60 m/s), so that a
# 2000 s sample holds thousands of correlation times.
FAST_DRYDEN = DrydenConfig(w20=DRYDEN_INTENSITIES["moderate"], altitude=5.0, airspeed=60.0)


def dryden_samples(config: DrydenConfig, steps: int, seed: int = 3) -> np.ndarray:
    """``(u, v, w)`` of Dryden turbulence, one row per step of DT."""
    rng = np.random.default_rng(seed)
    process = DrydenGusts(config, DT, (1.0, 0.0), lambda: rng.standard_normal(5).tolist())
    rows = []
    for _ in range(steps):
        process.step()
        rows.append(process.components())
    return np.array(rows)


def test_dryden_scale_lengths_and_intensities_follow_mil_f_8785c() -> None:
    cfg = DrydenConfig.of("moderate", altitude=50 * 0.3048, airspeed=5.0)
    h = cfg.altitude / 0.3048  # 50 ft
    lu, lv, lw = cfg.scale_lengths
    su, sv, sw = cfg.sigmas
    assert lw == pytest.approx(h * 0.3048)
    assert lu == lv == pytest.approx(h / (0.177 + 0.000823 * h) ** 1.2 * 0.3048)
    assert sw == pytest.approx(0.1 * 30 * 1852 / 3600)  # 0.1 W20, W20 = 30 knots
    assert su == sv == pytest.approx(sw / (0.177 + 0.000823 * h) ** 0.4)
    assert cfg.time_constants == pytest.approx((lu / 5.0, lv / 5.0, lw / 5.0))
    # Below 10 ft the model holds its 10 ft values.
    assert DrydenConfig(altitude=1.0).scale_lengths == DrydenConfig(altitude=3.048).scale_lengths
    assert [DrydenConfig.of(n).w20 for n in ("light", "moderate", "severe")] == pytest.approx(
        [15 * 1852 / 3600, 30 * 1852 / 3600, 45 * 1852 / 3600]
    )


def test_dryden_gusts_have_the_variances_and_correlations_of_the_spectra() -> None:
    """The autocorrelations are the spectra's Fourier transforms (module docstring):
    R_u = s_u^2 exp(-t/T_u), R_v = s_v^2 exp(-t/T_v) (1 - t/(2 T_v)), likewise w. Each
    estimate must lie within 4 standard errors of a sample of N dt seconds."""
    steps = 200_000
    x = dryden_samples(FAST_DRYDEN, steps)
    span = steps * DT
    sigmas = FAST_DRYDEN.sigmas
    for i, tau in enumerate(FAST_DRYDEN.time_constants):
        sigma2 = sigmas[i] ** 2
        series = x[:, i]
        # Sampling error of a variance: sqrt(2 * (2 int_0^inf rho^2) / span); the integral
        # is T/2 for the first-order u and 5T/16 for the second-order v and w.
        integral = tau / 2 if i == 0 else 5 * tau / 16
        se_var = math.sqrt(4 * integral / span)
        assert abs(series.var() / sigma2 - 1.0) < 4 * se_var, (i, series.var() / sigma2)
        assert abs(series.mean()) < 4 * sigmas[i] * math.sqrt(2 * tau / span)
        for frac in (0.25, 0.5, 1.0, 2.0):
            lag = max(1, round(frac * tau / DT))
            t = lag * DT
            rho = float(np.mean(series[:-lag] * series[lag:]) / sigma2)
            theory = math.exp(-t / tau) * (1.0 if i == 0 else 1.0 - t / (2 * tau))
            assert abs(rho - theory) < 4 * se_var + 0.01, (i, frac, rho, theory)


def test_dryden_axes_follow_the_mean_wind_and_drive_the_drag() -> None:
    wind = WindConfig(mean=(0.0, 2.0, 0.0), dryden=FAST_DRYDEN)
    gen = DisturbanceGenerator(Disturbances(wind=wind), seed=1, dt=DT)
    assert gen.wind_active and gen.dryden is not None
    u, v, w = gen.dryden.components()
    # u along the mean wind (+y), v across it (-x), w vertical.
    assert gen.wind_velocity() == pytest.approx([-v, 2.0 + u, w])
    force = gen.wind_force([0.0, 0.0, 0.0])
    rel = np.array([-v, 2.0 + u, w])
    assert force == pytest.approx(list(wind.drag_constant * np.linalg.norm(rel) * rel))
    again = DisturbanceGenerator(Disturbances(wind=wind), seed=1, dt=DT)
    assert again.wind_velocity() == pytest.approx([-v, 2.0 + u, w])  # seeded


def test_dryden_replaces_gauss_markov_gusts_it_does_not_add_to_them() -> None:
    with pytest.raises(ConfigError, match=r"either Gauss-Markov .* or Dryden, not both"):
        WindConfig(gust=1.0, dryden=FAST_DRYDEN)


def test_the_linear_drag_is_c_times_the_air_relative_velocity() -> None:
    still = DisturbanceGenerator(Disturbances(linear_drag=0.3), seed=0, dt=DT)
    assert still.wind_active
    assert still.wind_force([2.0, -1.0, 0.5]) == pytest.approx([-0.6, 0.3, -0.15])
    windy = Disturbances(wind=WindConfig(mean=(3.0, 0.0, 0.0)), linear_drag=0.3)
    gen = DisturbanceGenerator(windy, seed=0, dt=DT)
    k = windy.wind.drag_constant
    assert gen.wind_force([1.0, 0.0, 0.0]) == pytest.approx([k * 2.0 * 2.0 + 0.3 * 2.0, 0, 0])


def test_new_vehicle_settings_are_off_by_default_and_absent_from_old_files() -> None:
    nominal = Disturbances()
    assert nominal.motor_lag == 0.0 and nominal.linear_drag == 0.0
    assert nominal.wind.dryden is None and not nominal.active
    old = nominal.to_dict()
    assert "motor_lag" not in old and "linear_drag" not in old and "dryden" not in old["wind"]
    full = Disturbances(wind=WindConfig(dryden=FAST_DRYDEN), motor_lag=0.05, linear_drag=0.2)
    data = full.to_dict()
    assert data["motor_lag"] == 0.05 and data["linear_drag"] == 0.2
    assert data["wind"]["dryden"] == {"w20": FAST_DRYDEN.w20, "altitude": 5.0, "airspeed": 60.0}
    assert disturbances_from_dict(data) == full
    assert full.describe() == (
        "Dryden moderate turbulence, motor lag 50 ms, linear drag 0.2 N s/m"
    )
    assert disturbances_from_dict({"wind": {"dryden": {"intensity": "severe"}}}).wind.dryden == (
        DrydenConfig.of("severe")
    )


@pytest.mark.parametrize("wind", [
    WindConfig(mean=(1.0, 2.0, 0.0), gust=1.0),
    WindConfig(mean=(3.0, 0.0, 0.0), dryden=DrydenConfig()),
    WindConfig(mean=(2.0, 0.0, 0.0)),
], ids=["gauss-markov", "dryden", "steady"])
def test_the_gusts_read_ahead_are_those_the_next_wind_forces_use(wind: WindConfig) -> None:
    """``gusts_ahead(n)`` draws nothing and gives, bit for bit, the gust of each of the
    next ``n`` ``wind_force`` calls; None where a new block of normals would be drawn."""
    generator = DisturbanceGenerator(Disturbances(wind=wind), 3, 0.01, block=7)
    missing = 0
    for _ in range(30):
        ahead = generator.gusts_ahead(4)
        if ahead is None:
            missing += 1
            generator.wind_force([0.5, 0.0, 0.0])
            continue
        assert generator.gusts_ahead(4) == ahead  # nothing was drawn
        used = []
        for _ in range(4):
            used.append(list(generator._gust))
            generator.wind_force([0.5, 0.0, 0.0])
        assert ahead == used
    assert missing > 0 if wind.gust > 0.0 or wind.dryden is not None else missing == 0


@pytest.mark.parametrize("noise", [
    SensorNoiseConfig(position=0.05, velocity=0.02, attitude=0.01, rate=0.03),
    SensorNoiseConfig(position=0.1, correlation_time=0.5),
], ids=["white", "correlated"])
def test_the_sensor_errors_read_ahead_are_those_the_next_measurements_add(
    noise: SensorNoiseConfig,
) -> None:
    """``noise_ahead(n)`` draws nothing and gives, bit for bit, the error each of the
    next ``n`` ``measure`` calls adds; None where a new block would be drawn."""
    generator = DisturbanceGenerator(Disturbances(noise=noise), 4, DT, block=9)
    zero = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    missing = 0
    for _ in range(30):
        ahead = generator.noise_ahead(3)
        if ahead is None:
            missing += 1
            generator.measure(zero)
            continue
        assert generator.noise_ahead(3) == ahead  # nothing was drawn
        for e in ahead:
            seen = generator.measure(zero)
            assert seen[0:3] == e[0:3] and seen[7:13] == [*e[3:6], *e[9:12]]
            if noise.attitude == 0.0:
                assert seen[3:7] == zero[3:7]
    assert missing > 0
