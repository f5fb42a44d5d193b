"""Motion metrics against closed forms and an independent spectral computation."""

import math

import numpy as np
import pytest
from scipy import integrate

from dpl_aug_env.metrics import (
    derivatives,
    log_dimensionless_jerk,
    motion_metrics,
    sparc,
)


def _minjerk_speed(duration: float, dt: float, amplitude: float = 1.0) -> np.ndarray:
    t = np.arange(0.0, duration + dt / 2, dt)
    tau = t / duration
    return amplitude / duration * (30 * tau**2 - 60 * tau**3 + 30 * tau**4)


def test_sine_means_match_closed_form():
    amplitude, omega, dt = 0.7, 2 * math.pi * 1.5, 0.001
    t = np.arange(0.0, 4.0 + dt / 2, dt)  # six whole periods
    position = np.column_stack([amplitude * np.sin(omega * t), np.zeros_like(t)])
    m = motion_metrics(position, dt, joints=[0])
    # Over whole periods the mean of |sin| and |cos| is 2/pi.
    assert m.mean_abs_vel == pytest.approx(2 * amplitude * omega / math.pi, rel=2e-3)
    assert m.mean_abs_acc == pytest.approx(2 * amplitude * omega**2 / math.pi, rel=2e-3)
    assert m.mean_abs_jerk == pytest.approx(2 * amplitude * omega**3 / math.pi, rel=5e-3)
    assert m.peak_abs_vel == pytest.approx(amplitude * omega, rel=1e-3)
    assert m.per_joint["mean_abs_vel"][1] == 0.0
    both = motion_metrics(position, dt)
    assert both.mean_abs_vel == pytest.approx(m.mean_abs_vel / 2)


def test_derivatives_exact_on_cubic():
    dt = 0.01
    t = np.arange(0.0, 1.0 + dt / 2, dt)
    v, a, j = derivatives(2.0 * t**3 - t, dt)
    # Second-order central and one-sided differences are exact up to quadratics; the cubic's
    # first derivative carries an O(dt^2) error, its jerk is exactly 12 in the interior.
    np.testing.assert_allclose(v[:, 0], 6 * t**2 - 1, atol=5e-4)
    np.testing.assert_allclose(a[3:-3, 0], 12 * t[3:-3], atol=1e-6)
    np.testing.assert_allclose(j[3:-3, 0], 12.0, atol=1e-6)


def test_ldlj_of_minimum_jerk_bump():
    # Jerk of the bump: (D / T^3)(60 - 360 tau + 360 tau^2); its squared integral is 720 D^2/T^5
    # and the peak speed is 1.875 D/T, so the dimensionless jerk is 720 / 1.875^2.
    expected = -math.log(720 / 1.875**2)
    for duration in (0.8, 2.5):
        assert log_dimensionless_jerk(_minjerk_speed(duration, 0.001, 0.3), 0.001) == (
            pytest.approx(expected, abs=5e-3)
        )


def _sparc_by_quadrature(duration: float, cutoff: float = 10.0, threshold: float = 0.05) -> float:
    """SPARC of the continuous min-jerk speed: Fourier integrals by quadrature, no FFT."""

    def speed(t: float) -> float:
        tau = t / duration
        return (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration

    freqs = np.linspace(0.0, cutoff, 4001)
    mags = []
    for f in freqs:
        re = integrate.quad(lambda t, f=f: speed(t) * math.cos(2 * math.pi * f * t), 0, duration)
        im = integrate.quad(lambda t, f=f: speed(t) * math.sin(2 * math.pi * f * t), 0, duration)
        mags.append(math.hypot(re[0], im[0]))
    mags = np.array(mags) / max(mags)
    last = np.flatnonzero(mags >= threshold)[-1] + 1
    freqs, mags = freqs[:last], mags[:last]
    return -float(np.sqrt((np.diff(freqs) / freqs[-1]) ** 2 + np.diff(mags) ** 2).sum())


def test_sparc_of_minimum_jerk_bump_matches_quadrature_and_is_invariant():
    value = sparc(_minjerk_speed(1.0, 0.005), 0.005)
    # The FFT's frequency grid (0.05 Hz here) moves the adaptive cut-off by up to one bin.
    assert value == pytest.approx(_sparc_by_quadrature(1.0), abs=4e-3)
    assert value == pytest.approx(-1.406, abs=5e-3)
    # Dimensionless: amplitude and duration do not matter.
    assert sparc(5.0 * _minjerk_speed(1.0, 0.005), 0.005) == pytest.approx(value, abs=1e-9)
    assert sparc(_minjerk_speed(1.7, 0.005), 0.005) == pytest.approx(value, abs=5e-3)


def test_sparc_and_ldlj_rank_submovements_as_less_smooth():
    dt = 0.005
    bump = _minjerk_speed(0.6, dt)
    gap = np.zeros(40)
    two = np.concatenate([bump, gap, bump])
    assert sparc(two, dt) < sparc(bump, dt) - 0.3
    assert log_dimensionless_jerk(two, dt) < log_dimensionless_jerk(bump, dt) - 0.5


def test_a_higher_sparc_cutoff_sees_the_steps_between_waypoints():
    # A 1.5 s reach whose speed steps at 20 Hz (waypoints at 2x): a 10 Hz cut-off is blind to
    # the ripple, a 40 Hz one counts it.
    dt = 0.005
    smooth = _minjerk_speed(1.5, dt)
    t = np.arange(smooth.size) * dt
    stepped = smooth * (1.0 + 0.2 * np.sign(np.sin(2 * np.pi * 20.0 * t)))
    position = np.cumsum(stepped) * dt
    assert sparc(stepped, dt) == pytest.approx(sparc(smooth, dt), abs=0.01)
    assert sparc(stepped, dt, cutoff_hz=40.0) < sparc(smooth, dt, cutoff_hz=40.0) - 0.5
    metrics = motion_metrics(position, dt, sparc_cutoff_hz=40.0)
    default = motion_metrics(position, dt)
    assert metrics.sparc < default.sparc - 0.5
    assert metrics.mean_abs_acc == default.mean_abs_acc
    with pytest.raises(ValueError, match="sparc_cutoff_hz"):
        motion_metrics(position, dt, sparc_cutoff_hz=0.0)


def test_tracking_rmse_and_task_time():
    dt = 0.01
    t = np.arange(0.0, 1.0, dt)
    reference = np.column_stack([np.sin(t), np.cos(t), t])
    position = reference + np.array([0.01, -0.02, 0.0])
    m = motion_metrics(position, dt, reference=reference, joints=[0, 1], task_time_s=3.5)
    assert m.tracking_rmse == pytest.approx(math.sqrt((0.01**2 + 0.02**2) / 2))
    np.testing.assert_allclose(m.per_joint["tracking_rmse"], [0.01, 0.02, 0.0], atol=1e-12)
    assert m.task_time_s == 3.5
    payload = m.to_json()
    assert payload["joints"] == [0, 1]
    assert len(payload["per_joint"]["mean_abs_jerk"]) == 3


def test_bad_inputs_raise():
    good = np.zeros((10, 2))
    with pytest.raises(ValueError, match="NaN"):
        motion_metrics(np.full((10, 2), np.nan), 0.01)
    with pytest.raises(ValueError, match="dt"):
        motion_metrics(good, 0.0)
    with pytest.raises(ValueError, match="at least 3"):
        motion_metrics(np.zeros((2, 2)), 0.01)
    with pytest.raises(ValueError, match="out of range"):
        motion_metrics(good, 0.01, joints=[2])
    with pytest.raises(ValueError, match="reference has shape"):
        motion_metrics(good, 0.01, reference=np.zeros((10, 3)))
    with pytest.raises(ValueError, match="shape"):
        motion_metrics(np.zeros((4, 2, 2)), 0.01)
    assert math.isnan(sparc(np.zeros(20), 0.01))
