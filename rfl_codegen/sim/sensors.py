"""Sensor models, discretised as firmware would run them (Tustin at the controller period).

* encoder quantisation: ``counts`` per revolution (the pendulum's 2500-line encoder
  read in quadrature: 10,000 counts, section 5.1);
* first-order low-pass a/(s + a) on position and/or velocity (50 rad/s, section 5.1);
* velocity from position through the high-pass 300 s/(s + 300) followed by the
  low-pass 500/(s + 500) (section 5.2).

Each filter is y_k = alpha y_{k-1} + beta (u_k + u_{k-1}) (low-pass) or
y_k = alpha y_{k-1} + gamma (u_k - u_{k-1}) (high-pass derivative), with
alpha = (2 - a Ts)/(2 + a Ts), beta = a Ts/(2 + a Ts), gamma = 2 a/(2 + a Ts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from ..errors import DesignError


@dataclass(frozen=True)
class SensorConfig:
    encoder_counts: int | None = None
    position_lowpass: float | None = None
    velocity: str = "true"  # "true" (tachometer) or "derivative"
    velocity_lowpass: float | None = None
    derivative_highpass: float = 300.0

    def state_size(self, n: int) -> int:
        s = 0
        if self.position_lowpass:
            s += 2 * n  # y, u_prev
        if self.velocity == "derivative":
            s += 2 * n  # high-pass y, u_prev
        if self.velocity_lowpass:
            s += 2 * n
        return s


PRESETS = {
    "ideal": SensorConfig(),
    "pendulum": SensorConfig(encoder_counts=10000, position_lowpass=50.0, velocity="true", velocity_lowpass=50.0),
    "exo4": SensorConfig(encoder_counts=None, velocity="derivative", derivative_highpass=300.0, velocity_lowpass=500.0),
}


def preset(name: str) -> SensorConfig:
    if name not in PRESETS:
        raise DesignError(f"--sensors: unknown preset {name!r} (use: {', '.join(PRESETS)})")
    return PRESETS[name]


def _lowpass(a, Ts):
    d = 2.0 + a * Ts
    return (2.0 - a * Ts) / d, a * Ts / d


def sensor_function(cfg: SensorConfig, n: int, Ts: float, revolute: list[bool]) -> ca.Function:
    """sense(q, dq, s) -> (q_meas, dq_meas, s_next) as one CasADi Function."""
    q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    ns = cfg.state_size(n)
    s = ca.SX.sym("s", ns)
    out_s = []
    k = 0

    def take():
        nonlocal k
        y, u = s[k : k + n], s[k + n : k + 2 * n]
        k += 2 * n
        return y, u

    qm = q
    if cfg.encoder_counts:
        res = [2 * math.pi / cfg.encoder_counts if r else 1e-6 for r in revolute]
        qm = ca.vertcat(*[ca.floor(q[i] / res[i] + 0.5) * res[i] for i in range(n)])
    q_raw = qm
    if cfg.position_lowpass:
        al, be = _lowpass(cfg.position_lowpass, Ts)
        y, u = take()
        qm = al * y + be * (q_raw + u)
        out_s += [qm, q_raw]
    if cfg.velocity == "derivative":
        a = cfg.derivative_highpass
        d = 2.0 + a * Ts
        al, ga = (2.0 - a * Ts) / d, 2.0 * a / d
        y, u = take()
        v = al * y + ga * (q_raw - u)
        out_s += [v, q_raw]
    elif cfg.velocity == "true":
        v = dq
    else:
        raise DesignError(f"velocity source must be 'true' or 'derivative', got {cfg.velocity!r}")
    if cfg.velocity_lowpass:
        al, be = _lowpass(cfg.velocity_lowpass, Ts)
        y, u = take()
        vf = al * y + be * (v + u)
        out_s += [vf, v]
        v = vf
    s_next = ca.vertcat(*out_s) if out_s else ca.SX(0, 1)
    return ca.Function("sense", [q, dq, s], [qm, v, s_next], ["q", "dq", "s"], ["q_meas", "dq_meas", "s_next"])


def initial_sensor_state(cfg: SensorConfig, q0, dq0) -> list[float]:
    """Filters start settled at the initial state (no start-up transient)."""
    import numpy as np

    q0, dq0 = np.asarray(q0, float), np.asarray(dq0, float)
    out = []
    if cfg.position_lowpass:
        out += [q0, q0]
    if cfg.velocity == "derivative":
        out += [dq0, q0]
    if cfg.velocity_lowpass:
        out += [dq0, dq0]
    return np.concatenate(out).tolist() if out else []


__all__ = ["PRESETS", "SensorConfig", "initial_sensor_state", "preset", "sensor_function"]
