"""Theory of the sampled, delayed loop (rps3_mj.studies.sampled_loop) against independent
checks: the Jury closed form, the continuous delay equation, scipy's exact discretisation, and
direct time-domain simulations on the plant-step grid (the oracles below: a loop over plant
steps that keeps the commands in flight, no lifting, no matrices of the module)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import linalg

from rps3_mj.control.controllers import FLGains
from rps3_mj.studies import sampled_loop as sl
from rps3_mj.studies import scenarios

H = 1e-3  # the scenarios' plant step (s)


def _scenario_gains() -> tuple[float, float, dict]:
    """The FL and SMC gains of the scenarios, read from where they are defined (per axis
    equal for FL; SMC eps differs between the axes)."""
    sc = scenarios.get("nominal")
    fl: FLGains = sc.fl_gains
    assert len(set(np.asarray(fl.kp))) == 1 and len(set(np.asarray(fl.kd))) == 1
    g = sc.smc_gains
    smc = {k: np.asarray(getattr(g, k), dtype=float) for k in ("gamma", "eta", "beta", "eps")}
    smc["boundary"] = np.asarray(g.boundary, dtype=float)
    return float(fl.kp[0]), float(fl.kd[0]), smc


KP, KD, SMC = _scenario_gains()


def _pd_oracle(kp, kd, h, n_hold, n_delay, steps, z0=(1e-2, 0.0)):
    """e'' = u on the plant grid h: sample every n_hold steps, the command acts n_delay steps
    later and is held; exact per-step ZOH of the double integrator. Returns |z| per step."""
    e, ed = z0
    pending: dict[int, float] = {}
    u = 0.0
    norm = np.empty(steps)
    for j in range(steps):
        if j % n_hold == 0:
            pending[j + n_delay] = -kp * e - kd * ed
        if j in pending:
            u = pending.pop(j)
        norm[j] = math.hypot(e, ed)
        e, ed = e + h * ed + 0.5 * h * h * u, ed + h * u
    return norm


def _rate(norm: np.ndarray, window: int) -> float:
    """log growth per step between the peaks of the middle and the last window."""
    n = len(norm)
    a = norm[n // 2 - window : n // 2].max()
    b = norm[n - window :].max()
    return math.log(b / a) / (n - n // 2)


def test_critical_period_without_delay_is_the_jury_closed_form() -> None:
    # two gain sets so that both branches of min(2/Kd, 2 Kd/Kp) are exercised
    for kp, kd in ((KP, KD), (100.0, 5.0)):
        tc = sl.critical_period(kp, kd)
        assert tc == pytest.approx(sl.jury_critical_period(kp, kd), rel=1e-9)  # brentq xtol
    assert sl.jury_critical_period(KP, KD) == pytest.approx(2.0 / KD)
    assert sl.jury_critical_period(100.0, 5.0) == pytest.approx(0.1)


@settings(max_examples=40, deadline=None)
@given(kd=st.floats(2.5, 60.0), ratio=st.floats(0.25, 50.0))
def test_critical_period_is_the_jury_closed_form_for_any_underdamped_gains(kd, ratio) -> None:
    kp = ratio * kd**2  # ratio >= 1/4: damping ratio <= 1, where the closed form holds
    tc = sl.critical_period(kp, kd)
    assert tc == pytest.approx(sl.jury_critical_period(kp, kd), rel=1e-8)  # brentq xtol
    assert sl.spectral_radius(kp, kd, 0.99 * tc) < 1.0 < sl.spectral_radius(kp, kd, 1.01 * tc)


def test_closed_loop_is_the_exact_discretisation() -> None:
    # scipy's matrix exponential of the augmented [A B; 0 0] over T and over sub-intervals
    T, kp, kd = 4e-3, KP, KD
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])

    def zoh(t: float) -> tuple[np.ndarray, np.ndarray]:
        big = np.zeros((3, 3))
        big[:2, :2], big[:2, 2:] = A, B
        E = linalg.expm(big * t)
        return E[:2, :2], E[:2, 2]

    phi, gam = zoh(T)
    M, b = sl.closed_loop(kp, kd, T, 0.0)
    np.testing.assert_allclose(M, phi - np.outer(gam, [kp, kd]), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b, gam, rtol=1e-12)  # an added command acts as the PD's does
    # delay 1.5 T: c_{m-2} acts over the first T/2, then c_{m-1}
    M, _ = sl.closed_loop(kp, kd, T, 1.5 * T)
    ph2, g_late = zoh(T / 2)  # effect over the last half
    _, g_first = zoh(T / 2)
    a_sig = ph2 @ g_first  # input over [0, T/2), propagated over [T/2, T)
    np.testing.assert_allclose(M[:2, :2], phi, rtol=1e-12)
    np.testing.assert_allclose(M[:2, 2], g_late, rtol=1e-12)  # c_{m-1} over [T/2, T)
    np.testing.assert_allclose(M[:2, 3], a_sig, rtol=1e-12)  # c_{m-2} over [0, T/2)
    # the characteristic polynomial is that of the matrix (monic, the poles as roots)
    p = sl.characteristic_polynomial(kp, kd, T, 1.5 * T)
    assert p[0] == 1.0 and len(p) == M.shape[0] + 1
    np.testing.assert_allclose(
        np.sort_complex(np.roots(p)), np.sort_complex(np.linalg.eigvals(M)), atol=1e-9
    )


@pytest.mark.parametrize("n_hold", [1, 5])
def test_time_domain_decays_below_and_grows_above_the_critical_delay(n_hold: int) -> None:
    T = n_hold * H
    tau_c = sl.critical_delay(KP, KD, T)
    d_c = tau_c / H
    steps = 30_000  # 30 s: ~140 periods of the ~31 rad/s oscillation
    window = 400
    for d, stable in ((math.floor(d_c) - 1, True), (math.ceil(d_c) + 1, False)):
        norm = _pd_oracle(KP, KD, H, n_hold, d, steps)
        rate = _rate(norm, window)
        assert (rate < 0) == stable, (d, rate)
        # and at the rate the largest pole predicts (per step: log(rho) / n_hold); the
        # estimate from two windowed peaks is good to a few % of a rate this small
        rho = sl.spectral_radius(KP, KD, T, d * H)
        assert rate == pytest.approx(math.log(rho) / n_hold, rel=0.05)


def test_time_domain_at_the_critical_period() -> None:
    tc = sl.critical_period(KP, KD)  # 2 / Kd = 66.7 ms
    n_c = tc / H
    for n, stable in ((math.floor(n_c) - 2, True), (math.ceil(n_c) + 2, False)):
        norm = _pd_oracle(KP, KD, H, n, 0, 30_000)
        assert (_rate(norm, 2 * n) < 0) == stable, n


def test_small_periods_recover_the_continuous_critical_delay() -> None:
    # e'' + Kd e'(t - tau) + Kp e(t - tau) = 0 (43.2 ms for Kp = 225, Kd = 30); the zero-order
    # hold adds T/2 of delay: tau_c(T) + T/2 -> tau. Measured: the remainder is 1.2e-6, 2.0e-6
    # and 7.5e-8 s at T = 2, 1, 0.2 ms; asserted below 1 % of T.
    tau = sl.continuous_critical_delay(KP, KD)
    for T in (2e-3, 1e-3, 5e-4):
        tau_T = sl.critical_delay(KP, KD, T, max_delay=0.1)
        assert abs(tau_T + T / 2 - tau) < 0.01 * T, T


def test_continuous_delay_equation_crossover() -> None:
    # at omega and tau of the closed form, s = i omega solves s^2 + (Kd s + Kp) exp(-s tau) = 0
    tau = sl.continuous_critical_delay(KP, KD)
    w = math.sqrt((KD**2 + math.sqrt(KD**4 + 4 * KP**2)) / 2)
    s = 1j * w
    assert abs(s * s + (KD * s + KP) * np.exp(-s * tau)) < 1e-9 * w * w


def test_unstable_without_delay_is_refused() -> None:
    with pytest.raises(ValueError, match="not stable at the start"):
        sl.critical_delay(KP, KD, 0.1)  # T above 2 / Kd


# ---------------------------------------------------------------------------------------------
# SMC


def _smc_oracle(gamma, eta, beta, eps, phi_b, n_delay, seconds=3.0, e0=1e-2):
    """The full per-axis SMC law (beta |e| kept, saturation) on e'' = u, sampled every plant
    step, the command acting n_delay steps later. Returns e and s per step."""
    steps = int(round(seconds / H))
    e, ed, u = e0, 0.0, 0.0
    pending: dict[int, float] = {}
    E, S = np.empty(steps), np.empty(steps)
    for j in range(steps):
        s = ed + gamma * e
        pending[j + n_delay] = -(eta + gamma) * ed - (beta * abs(e) + eps) * min(
            1.0, max(-1.0, s / phi_b)
        )
        if j in pending:
            u = pending.pop(j)
        E[j], S[j] = e, s
        e, ed = e + H * ed + 0.5 * H * H * u, ed + H * u
    return E, S


@pytest.mark.parametrize("axis", [0, 2])
def test_smc_layer_is_stable_below_its_critical_delay_and_cycles_above(axis: int) -> None:
    g = {k: float(v[axis]) for k, v in SMC.items()}
    kp, kd = sl.smc_layer_gains(g["gamma"], g["eta"], g["eps"], g["boundary"])
    tau_c = sl.critical_delay(kp, kd, H, max_delay=0.05)
    assert 2e-3 < tau_c < 4e-3  # phi: 3.2 ms, Zc: 2.5 ms (eps/Phi = 400, 500 1/s)
    below = math.floor(tau_c / H)
    assert sl.smc_limit_cycle(g["gamma"], g["eta"], g["eps"], g["boundary"], H, below * H) is None
    E, _ = _smc_oracle(g["gamma"], g["eta"], g["beta"], g["eps"], g["boundary"], below)
    assert np.max(np.abs(E[-500:])) < 1e-8  # decays to nothing from 1e-2


@pytest.mark.parametrize("axis", [0, 2])
@pytest.mark.parametrize("n_delay", [4, 5, 10, 20])
def test_smc_limit_cycle_amplitude_against_simulation(axis: int, n_delay: int) -> None:
    g = {k: float(v[axis]) for k, v in SMC.items()}
    lc = sl.smc_limit_cycle(g["gamma"], g["eta"], g["eps"], g["boundary"], H, n_delay * H)
    assert lc is not None and lc.layer_ratio > 1.0
    E, S = _smc_oracle(g["gamma"], g["eta"], g["beta"], g["eps"], g["boundary"], n_delay)
    tail = slice(-1000, None)  # the last second: the cycle has settled (transient < 1 s)
    a_e = (E[tail].max() - E[tail].min()) / 2
    a_s = (S[tail].max() - S[tail].min()) / 2
    # the describing function keeps the fundamental only. e is s filtered by 1/(p + gamma),
    # so its harmonics are weak: measured within 2.5 % for 4-20 ms; 5 % allowed. s carries the
    # saturation's harmonics (flat tops): measured 1-14 % low over the same range; 15 %.
    assert lc.e_amplitude == pytest.approx(a_e, rel=0.05)
    assert lc.s_amplitude == pytest.approx(a_s, rel=0.15)
    # the frequency from the zero crossings of e over the last second
    crossings = np.count_nonzero(np.diff(np.signbit(E[tail] - E[tail].mean())))
    assert lc.frequency == pytest.approx(crossings / 2.0, rel=0.05, abs=1.0)  # +-1 crossing


def test_describing_function_of_the_saturation() -> None:
    # the fundamental of eps sat(A sin(wt) / Phi) by quadrature, against the closed form
    eps, phi = 8.0, 0.02
    th = np.linspace(0.0, 2 * np.pi, 200_001)
    for A in (0.01, 0.02, 0.03, 0.1, 1.0):
        y = eps * np.clip(A * np.sin(th) / phi, -1, 1)
        b1 = np.trapezoid(y * np.sin(th), th) / np.pi
        assert sl.saturation_describing_function(A, eps, phi) == pytest.approx(b1 / A, rel=1e-6)


def test_the_study_script_prints_and_writes_the_theory(tmp_path) -> None:
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "validate" / "implementation.py"
    proc = subprocess.run(
        [sys.executable, str(script), "--out", str(tmp_path), "--theory-only"],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    th = json.loads((tmp_path / "theory.json").read_text())
    fl = th["fl"][0]
    assert fl["critical_period_s"] == pytest.approx(2.0 / KD, rel=1e-9)
    assert fl["critical_delay_s"] == pytest.approx(sl.critical_delay(KP, KD, H), rel=1e-12)
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("FL   phi"))
    assert f"critical delay {fl['critical_delay_s'] * 1e3:.3g} ms" in line
    assert not (tmp_path / "implementation.csv").exists()  # the theory only


def test_fl_on_the_nonlinear_plant_loses_stability_at_the_theory_s_control_period() -> None:
    # the analytic plant (the full nonlinear model, RK4 at 1 ms) under FL sampled every T: the
    # loop's own zero-order hold (control_dt), no other effect. Theory: T_c = 2 / Kd = 66.7 ms.
    from rps3_mj.sim.loop import simulate

    sc = scenarios.get("nominal")
    tc = sl.critical_period(KP, KD)
    envelopes = {}
    for n_ms in (66, 67):  # the whole-ms periods either side of T_c
        T = n_ms * 1e-3
        r = simulate(
            sc.controller("fl"),
            sc.reference,
            x0=sc.x0,
            duration=150 * T,  # ~10 s, a whole number of periods
            plant_params=sc.plant_params,
            dt=H,
            control_dt=T,
        )
        e = np.max(np.abs(r.e), axis=1)
        envelopes[n_ms] = (e[(r.t >= 1) & (r.t < 2)].max(), e[(r.t >= 8) & (r.t < 9)].max())
    assert 66e-3 < tc < 67e-3
    early, late = envelopes[66]
    assert late < early  # decays (rho 0.973 per period) towards the ~0.4 mrad tracking floor
    early, late = envelopes[67]
    # grows as rho^(t/T): rho(67 ms) = 1.0133, 7 s -> x3.98; measured x3.99. The tracking floor
    # (~0.4 mrad against an envelope of 2-8 mrad) and the nonlinearity: 25 % allowed
    predicted = sl.spectral_radius(KP, KD, 67e-3) ** (7.0 / 67e-3)
    assert late / early == pytest.approx(predicted, rel=0.25)
