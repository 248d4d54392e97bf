"""Integral sliding variable (5.39)-(5.43) via identity I1, and the golden ISM example of Sec. 2.4.3."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput, MatrixGain, Sine, ZeroOrderHold

from dnnism_drake.control.oracle import DuffingOracle
from dnnism_drake.control.sliding import IntegralSlidingVariable
from dnnism_drake.control.sliding_math import (
    SlidingConfig,
    integral_sigma,
    sigma0,
    sliding_matrices,
    w_initial,
    w_rate,
    z_hat_rate,
)
from dnnism_drake.control.switching import DiscontinuousControl
from dnnism_drake.control.switching_math import SwitchingConfig
from dnnism_drake.errors import ConfigError
from dnnism_drake.plants.duffing import DuffingConfig, DuffingPlant


def test_identity_I1_equals_the_literal_form():
    """sigma = C x - w equals sigma0 - z_hat of (5.39)-(5.43) for a C^1 reference."""
    rng = np.random.default_rng(0)
    n, m, Ts = 6, 3, 1e-3
    C1, C2 = rng.normal(size=(m, n - m)), np.eye(m) + 0.1 * rng.normal(size=(m, m))
    C = np.hstack([C1, C2])
    x, xr = rng.normal(size=n), rng.normal(size=n)
    w = w_initial(C, x)
    z = sigma0(C1, C2, x, xr)                         # z_hat(t0) = sigma0(x(t0))
    for _ in range(500):
        f1, f2, B, un = rng.normal(size=n - m), rng.normal(size=m), rng.normal(size=(m, m)), rng.normal(size=m)
        xdr = rng.normal(size=n)
        s_I1 = integral_sigma(C, x, w)
        s_lit = sigma0(C1, C2, x, xr) - z
        np.testing.assert_allclose(s_I1, s_lit, atol=1e-10)
        w = w + Ts * w_rate(C1, C2, f1, f2, B, un)
        z = z + Ts * z_hat_rate(C1, C2, f1, f2, B, un, xdr)
        xr = xr + Ts * xdr                             # the reference moves with its derivative
        x = x + Ts * rng.normal(size=n)                # any plant motion


def test_sliding_matrices_validation():
    C1, C2 = sliding_matrices(4, 2)
    np.testing.assert_array_equal(C1, np.eye(2))
    with pytest.raises(ConfigError, match="C2"):
        sliding_matrices(4, 2, C2=[[1.0, 1.0], [1.0, 1.0]])
    with pytest.raises(ConfigError, match="C1"):
        sliding_matrices(5, 2)
    with pytest.raises(ConfigError, match="C1"):
        sliding_matrices(4, 2, C1=[[1.0, 0.0, 0.0]])
    with pytest.raises(ConfigError, match="f1"):
        SlidingConfig(f1="known").validate()


def _golden_ism(T: float, with_ur: bool = True, dt: float = 1e-4):
    """Sec. 2.4.3, numpy: Duffing (eta = 1), h = B w, w = 0.15 sin 2t cos 0.1t, sigma0 = x1 + x2,
    u_n = -4 x1 + x1^3 - 2 x2, u_r = -0.25 sign(sigma), explicit Euler at dt; the filter mu = 0.01."""
    C1, C2 = np.eye(1), np.eye(1)
    x = np.array([1.0, 0.0])
    wv = w_initial(np.hstack([C1, C2]), x)
    a = math.exp(-dt / 0.01)
    u_av = 0.0
    N = int(round(T / dt))
    sig = np.empty(N)
    err_eq = np.empty(N)
    xs = np.empty(N)
    for k in range(N):
        t = k * dt
        x1, x2 = x
        s = float(integral_sigma(np.hstack([C1, C2]), x, wv)[0])
        un = -4.0 * x1 + x1 ** 3 - 2.0 * x2
        ur = -0.25 * np.sign(s) if with_ur else 0.0
        u_av = a * u_av + (1.0 - a) * ur
        dist = 0.15 * math.sin(2 * t) * math.cos(0.1 * t)
        sig[k], err_eq[k], xs[k] = s, u_av + dist, max(abs(x1), abs(x2))
        f2 = x1 * (1 - x1 * x1) - x2
        wv = wv + dt * w_rate(C1, C2, [x2], [f2], np.eye(1), [un])
        x = x + dt * np.array([x2, f2 + un + ur + dist])
    return np.arange(N) * dt, sig, err_eq, xs


def test_golden_ism_example_numbers():
    # spec-ch2-4 §1.10 quotes 30 s; every figure below is reached by 12 s
    t, sig, err_eq, xs = _golden_ism(12.0)
    assert sig[0] == 0.0
    assert np.max(np.abs(sig)) <= 1e-4 * (0.25 + 0.15) + 1e-12      # dt (rho + max|w|) = 4e-5
    assert np.max(np.abs(err_eq[t > 1.0])) < 1e-2                   # u_eq,av ~ -w (2.74)-(2.76)
    assert np.max(xs[t > 10.0]) < 1e-4                              # the nominal loop, disturbance rejected


def test_golden_ism_negative_control():
    _, sig, _, _ = _golden_ism(5.0, with_ur=False)                  # its maximum is at t = pi/2
    assert np.max(np.abs(sig)) == pytest.approx(0.149, abs=5e-3)     # without u_r sigma drifts


class _GoldenNominal(LeafSystem):
    """u_n = -4 x1 + x1^3 - 2 x2 (Sec. 2.4.3)."""

    def __init__(self):
        super().__init__()
        self._x = self.DeclareVectorInputPort("x", 2)
        self.DeclareVectorOutputPort("u_n", 1, self._calc)

    def _calc(self, context, output):
        x1, x2 = self._x.Eval(context)
        output.SetFromVector([-4.0 * x1 + x1 ** 3 - 2.0 * x2])


def _golden_diagram(T: float, x0, jump=None):
    """The modular oracle ISM (S0) in Drake: IntegralSlidingVariable fed by DuffingOracle."""
    Ts = 1e-4
    b = DiagramBuilder()
    plant = b.AddSystem(DuffingPlant(DuffingConfig(x0=list(x0))))
    oracle = b.AddSystem(DuffingOracle())
    isv = b.AddSystem(IntegralSlidingVariable(SlidingConfig(), period=Ts))
    nom = b.AddSystem(_GoldenNominal())
    law = b.AddSystem(DiscontinuousControl(SwitchingConfig(law="sign")))
    rho = b.AddSystem(ConstantVectorSource(np.array([0.25])))
    add = b.AddSystem(Adder(2, 1))
    zoh = b.AddSystem(ZeroOrderHold(Ts, 1))
    # w(t) = 0.15 sin 2t cos 0.1t = 0.075 (sin 2.1t + sin 1.9t)
    sines = b.AddSystem(Sine(np.array([0.075, 0.075]), np.array([2.1, 1.9]), np.zeros(2)))
    hsum = b.AddSystem(MatrixGain(np.array([[1.0, 1.0]])))
    b.Connect(sines.get_output_port(0), hsum.get_input_port())
    b.Connect(hsum.get_output_port(), plant.GetInputPort("h"))
    for dst in (oracle.GetInputPort("x"), isv.GetInputPort("x"), nom.GetInputPort("x")):
        b.Connect(plant.GetOutputPort("x"), dst)
    b.Connect(oracle.GetOutputPort("f2"), isv.GetInputPort("f_hat"))
    b.Connect(oracle.GetOutputPort("B_vec"), isv.GetInputPort("B_hat"))
    b.Connect(nom.GetOutputPort("u_n"), isv.GetInputPort("u_n"))
    b.Connect(nom.GetOutputPort("u_n"), add.get_input_port(0))
    b.Connect(isv.GetOutputPort("sigma"), law.GetInputPort("sigma"))
    b.Connect(rho.get_output_port(), law.GetInputPort("rho"))
    b.Connect(law.GetOutputPort("u_r"), add.get_input_port(1))
    b.Connect(add.get_output_port(), zoh.get_input_port())
    b.Connect(zoh.get_output_port(), plant.GetInputPort("u"))
    log = LogVectorOutput(isv.GetOutputPort("sigma"), b, Ts)
    d = b.Build()
    sim = Simulator(d)
    ResetIntegratorFromFlags(sim, "explicit_euler", Ts)
    sim.AdvanceTo(T)
    return log.FindLog(sim.get_context()).data()[0], isv


def test_golden_ism_in_drake_and_no_feedthrough():
    sig, isv = _golden_diagram(2.0, [1.0, 0.0])
    assert sig[0] == 0.0
    assert np.max(np.abs(sig)) <= 1e-4 * (0.25 + 0.15) + 1e-12
    for name in ("f_hat", "B_hat", "u_n"):
        assert not isv.HasDirectFeedthrough(isv.GetInputPort(name).get_index(), isv.GetOutputPort("sigma").get_index())
    assert isv.HasDirectFeedthrough(isv.GetInputPort("x").get_index(), isv.GetOutputPort("sigma").get_index())


def test_sigma_zero_at_t0_from_the_actual_state():
    for x0 in ([0.3, -2.0], [-1.0, 0.5]):
        sig, _ = _golden_diagram(1e-3, x0)
        assert sig[0] == 0.0
        assert np.max(np.abs(sig)) <= 1e-4 * 0.4 + 1e-12


def test_isv_config_errors():
    with pytest.raises(ConfigError, match="period"):
        IntegralSlidingVariable(period=0.0)
    with pytest.raises(ConfigError, match="known_f1"):
        IntegralSlidingVariable(SlidingConfig(f1="callable"))
    with pytest.raises(ConfigError, match="num_inputs"):
        IntegralSlidingVariable(num_states=2, num_inputs=3)
    with pytest.raises(ConfigError, match="f1='none'"):                 # n = m needs the class without x1
        IntegralSlidingVariable(num_states=2, num_inputs=2)
    IntegralSlidingVariable(SlidingConfig(f1="none"), num_states=2, num_inputs=2)


def test_observer_form_7_10_equals_the_literal_transient_integral():
    """form='observer': sigma = sigma0 - z with sigma0 = C (x - x_hat) (7.5) and the literal z of
    (7.10), Euler-integrated here from z(t0) = sigma0(t0), for time-varying inputs."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, Sine

    from dnnism_drake.control.sliding import IntegralSlidingVariable
    from dnnism_drake.control.sliding_math import SlidingConfig

    n, m, Ts = 4, 2, 1e-3
    C1, C2 = [[1.0, 0.5], [-0.2, 2.0]], [[1.5, 0.1], [0.1, 0.8]]
    blk = IntegralSlidingVariable(SlidingConfig(C1=C1, C2=C2, form="observer"), num_states=n, num_inputs=m, period=Ts)
    b = DiagramBuilder()
    s = b.AddSystem(blk)
    rng = np.random.default_rng(3)
    sources = {}
    for name, size in (("x", n), ("x_hat", n), ("f_hat", n), ("d", n), ("B_x", m * m), ("B_xhat", m * m),
                       ("u", m), ("v_n", m)):
        amp, w, ph = rng.uniform(0.2, 1.0, size), rng.uniform(1.0, 9.0, size), rng.uniform(0, 6, size)
        src = b.AddSystem(Sine(amp, w, ph))
        b.Connect(src.get_output_port(0), s.GetInputPort(name))
        sources[name] = (amp, w, ph)
    log = LogVectorOutput(s.GetOutputPort("sigma"), b, Ts)
    sim = Simulator(b.Build())
    sim.AdvanceTo(200 * Ts)
    sig = log.FindLog(sim.get_context()).data().T
    val = lambda name, t: sources[name][0] * np.sin(sources[name][1] * t + sources[name][2])   # noqa: E731
    C1, C2 = np.array(C1), np.array(C2)
    C = np.hstack([C1, C2])
    z = None
    for k in range(sig.shape[0]):
        t = k * Ts
        x, xh, f, d = (val(nm, t) for nm in ("x", "x_hat", "f_hat", "d"))
        Bx, Bxh = (val(nm, t).reshape(m, m, order="F") for nm in ("B_x", "B_xhat"))
        sigma0 = C @ (x - xh)
        if z is None:
            z = sigma0.copy()                                         # z(t0) = sigma0(t0) (here x_hat(t0) != x(t0))
        np.testing.assert_allclose(sig[k], sigma0 - z, rtol=1e-9, atol=1e-12)
        z = z + Ts * (C1 @ (f[:2] - d[:2]) + C2 @ (f[2:] - d[2:] + (Bx - Bxh) @ val("u", t) - Bxh @ val("v_n", t)))
    assert np.max(np.abs(sig)) > 1e-3


def test_c1_zero_is_the_scheme_b_surface_and_negative_scales_are_rejected():
    """(6.31): sigma0 = x2 (C1 = 0, C2 = I) is allowed; c1 < 0 or c2 <= 0 names the field."""
    C1, C2 = SlidingConfig(c1=0.0).matrices(2, 1)
    np.testing.assert_array_equal(C1, [[0.0]])
    np.testing.assert_array_equal(C2, [[1.0]])
    with pytest.raises(ConfigError, match="c1=-1.0"):
        SlidingConfig(c1=-1.0).validate()
    with pytest.raises(ConfigError, match="c2=0.0"):
        SlidingConfig(c2=0.0).validate()
