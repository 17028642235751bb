"""Multicopter point mass, wind and battery of the simulated vehicle.

Frame: `ned` (metres about home at ground level, z down), velocities in m/s NED, yaw in rad
clockwise from north (as PX4's heading). The vehicle tracks a commanded velocity with a first
order response (`tau_s`), limited horizontal/vertical acceleration and a yaw-rate limit; wind
(steady + Gauss-Markov gusts) pushes it through a linear drag term the controller has to
work against. The ground is the plane d = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class WindParams:
    steady_ne_mps: tuple[float, float] = (0.0, 0.0)  # wind velocity (towards), north/east
    gust_sigma_mps: float = 0.0  # standard deviation of each horizontal gust component
    gust_tau_s: float = 4.0


@dataclass
class PointMass:
    """Mutable physical state (truth)."""

    n_m: float = 0.0
    e_m: float = 0.0
    d_m: float = 0.0
    vn_mps: float = 0.0
    ve_mps: float = 0.0
    vd_mps: float = 0.0
    an_mps2: float = 0.0
    ae_mps2: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate_radps: float = 0.0
    on_ground: bool = True

    def speed_h_mps(self) -> float:
        return math.hypot(self.vn_mps, self.ve_mps)

    def roll_pitch_rad(self) -> tuple[float, float]:
        """Tilt that produces the current horizontal acceleration (rad)."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        a_fwd = c * self.an_mps2 + s * self.ae_mps2
        a_right = -s * self.an_mps2 + c * self.ae_mps2
        return math.atan2(a_right, GRAVITY_MPS2), -math.atan2(a_fwd, GRAVITY_MPS2)


class Wind:
    """Steady wind plus gusts; `step` advances the gust process."""

    def __init__(self, params: WindParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self.gust_n_mps = 0.0
        self.gust_e_mps = 0.0

    def step(self, dt_s: float) -> None:
        p = self.params
        if p.gust_sigma_mps <= 0:
            return
        a = math.exp(-dt_s / p.gust_tau_s)
        z = self._rng.standard_normal(2)
        k = math.sqrt(1.0 - a * a) * p.gust_sigma_mps
        self.gust_n_mps = a * self.gust_n_mps + k * float(z[0])
        self.gust_e_mps = a * self.gust_e_mps + k * float(z[1])

    def velocity_ne_mps(self) -> tuple[float, float]:
        n, e = self.params.steady_ne_mps
        return n + self.gust_n_mps, e + self.gust_e_mps


@dataclass(frozen=True)
class Limits:
    acc_h_mps2: float = 3.0
    acc_up_mps2: float = 4.0
    acc_down_mps2: float = 3.0
    yaw_rate_radps: float = math.radians(45.0)
    tau_s: float = 0.35  # velocity response time constant
    drag_per_s: float = 0.25  # coupling of the air-relative velocity (wind) into acceleration


def step_point_mass(
    s: PointMass,
    dt_s: float,
    v_cmd_ned_mps: tuple[float, float, float],
    yaw_cmd_rad: float | None,
    wind_ne_mps: tuple[float, float],
    limits: Limits,
    flying: bool,
) -> None:
    """Advance `s` in place by dt_s. `flying` False: motors off, the vehicle rests on the ground."""
    if not flying and s.on_ground:
        s.vn_mps = s.ve_mps = s.vd_mps = s.an_mps2 = s.ae_mps2 = 0.0
        s.yaw_rate_radps = 0.0
        return
    if not flying:
        v_cmd_ned_mps = (s.vn_mps, s.ve_mps, 5.0)  # falls / sinks without thrust control
    an = (v_cmd_ned_mps[0] - s.vn_mps) / limits.tau_s
    ae = (v_cmd_ned_mps[1] - s.ve_mps) / limits.tau_s
    ad = (v_cmd_ned_mps[2] - s.vd_mps) / limits.tau_s
    ah = math.hypot(an, ae)
    if ah > limits.acc_h_mps2:
        an *= limits.acc_h_mps2 / ah
        ae *= limits.acc_h_mps2 / ah
    ad = max(-limits.acc_up_mps2, min(limits.acc_down_mps2, ad))
    if not s.on_ground:
        wn, we = wind_ne_mps
        an += limits.drag_per_s * (wn - s.vn_mps)
        ae += limits.drag_per_s * (we - s.ve_mps)
    s.an_mps2, s.ae_mps2 = an, ae
    s.vn_mps += an * dt_s
    s.ve_mps += ae * dt_s
    s.vd_mps += ad * dt_s
    s.n_m += s.vn_mps * dt_s
    s.e_m += s.ve_mps * dt_s
    s.d_m += s.vd_mps * dt_s
    if s.d_m >= 0.0:
        s.d_m = 0.0
        if s.vd_mps >= 0.0:
            s.vn_mps = s.ve_mps = s.vd_mps = 0.0
            s.an_mps2 = s.ae_mps2 = 0.0
            s.on_ground = True
    elif s.d_m < -0.05:
        s.on_ground = False
    if yaw_cmd_rad is not None:
        err = wrap_pi(yaw_cmd_rad - s.yaw_rad)
        step = limits.yaw_rate_radps * dt_s
        d = max(-step, min(step, err))
        s.yaw_rad = wrap_pi(s.yaw_rad + d)
        s.yaw_rate_radps = d / dt_s
    else:
        s.yaw_rate_radps = 0.0


def wrap_pi(a_rad: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a_rad + math.pi) % (2.0 * math.pi) - math.pi


class Battery:
    """Coulomb counter: current = idle when armed on the ground, hover current (a little more
    with speed) in the air. `remaining` is the fraction of capacity left, in [0, 1]."""

    def __init__(self, capacity_mah: float, cells: int, v_charged: float, v_empty: float) -> None:
        self.capacity_mah = capacity_mah
        self.cells = cells
        self.v_charged = v_charged
        self.v_empty = v_empty
        self.consumed_mah = 0.0
        self.current_a = 0.0

    @property
    def remaining(self) -> float:
        return max(0.0, min(1.0, 1.0 - self.consumed_mah / self.capacity_mah))

    def voltage_v(self) -> float:
        r = self.remaining
        return self.cells * (self.v_empty + (self.v_charged - self.v_empty) * r)

    def step(
        self, dt_s: float, armed: bool, in_air: bool, speed_mps: float, hover_a: float
    ) -> None:
        if not armed:
            self.current_a = 0.5
        elif not in_air:
            self.current_a = 0.15 * hover_a
        else:
            self.current_a = hover_a * (1.0 + 0.004 * speed_mps * speed_mps)
        self.consumed_mah += self.current_a * dt_s / 3.6

    def set_remaining(self, fraction: float) -> None:
        self.consumed_mah = (1.0 - fraction) * self.capacity_mah
