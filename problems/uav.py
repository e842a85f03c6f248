"""UAV-UAV reciprocal collision avoidance (paper section V), as torchagent's UAV.md defines it.

Two identical quadcopters A and B meet on a collision course; at detection both feed the
same network with the state (Eq. 14) and fly the mutually coherent maneuver it plans: a
speed change (SC, one accelerates, the other decelerates) or a direction change (DC, both
deviate to their left), ending on their original paths at the nominal speed. The paper's
simulator (TRACE) and its feasibility classifier are not public; this module is the
kinematic model of UAV.md, which keeps what the paper states and makes the rest explicit:

- A flies along ``u_A = (1, 0)``, B along ``u_B = (cos theta, sin theta)``, both at ``v0``,
  meeting at the origin at ``t_c = R / V_c`` with ``V_c = 2 v0 sin(theta / 2)``; at
  detection (``t = 0``) they are ``R`` apart, ``P_i(0) = -v0 t_c u_i``.
- Both maneuvers start at the reaction time ``t_r`` and last ``T_m = 2 (t_c - t_r)``, shaped
  by the bump ``beta(xi) = 256 xi^4 (1 - xi)^4``, ``xi = (t - t_r) / T_m``.
- A maneuver succeeds at range ``R`` when it is feasible (``T_m > 0``, peak acceleration
  within ``a_max``) and the separation stays at least ``d_col`` for all ``t >= 0``.
- The required detection range ``R*(theta)`` is the smallest range that succeeds, found by a
  geometric grid and a bisection (:func:`required_detection_ranges`); the fitness is
  ``-max R*`` over the 12 training angles (the paper's worst case) or ``-mean R*``.

Reduced frame. With ``e1 = (u_A - u_B) / |u_A - u_B|``, the relative position
``dP = P_A - P_B`` is ``v0 tau (u_A - u_B)`` plus ``delta (u_A + u_B)`` for SC or
``y (n_A - n_B)`` for DC (``tau = t - t_c``), and both added vectors are perpendicular to
``e1`` (``|u_A + u_B| = 2 cos(theta / 2)``, ``n_A - n_B`` is ``u_A - u_B`` turned by 90 deg).
So the separation during a maneuver is ``|(a (xi - 1/2), b g(xi))|`` with
``a = 2 sin(theta / 2) v0 T_m`` and ``g = B`` (the bump's integral), ``b = 2 cos(theta / 2)
dV T_m`` for SC, ``g = beta``, ``b = 2 sin(theta / 2) Y`` for DC: two numbers per scenario,
which is what lets :func:`min_separation` check a whole population at every angle and
candidate range in a few array operations. :func:`positions` gives the same trajectories in
world coordinates and :func:`simulate_positions` integrates them step by step (the tests
compare the three).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from torchagent._jit import jit
from torchagent.problem import Evaluation

if TYPE_CHECKING:
    from torchagent.genome import Genome
    from torchagent.nn.population import Backend, PopulationNet

Objective = Literal["max", "mean"]
Policy = Callable[[np.ndarray], np.ndarray]
"""Maps network inputs ``(n, 4)`` to outputs ``(n, 3)`` in [0, 1]."""
BatchedPolicy = Callable[[np.ndarray], np.ndarray]
"""Maps the inputs of ``G`` policies ``(G, n, 4)`` to their outputs ``(G, n, 3)``."""

N_INPUTS = 4
N_OUTPUTS = 3

# ----------------------------------------------------------------------------- the bump
BUMP_SLOPE_MAX = 3.808
"""max |beta'|, as UAV.md rounds it (exactly 3.80830); it sets Y and the SC acceleration."""
BUMP_CURVATURE_MAX = 32.0
"""max |beta''| (at xi = 1/2), which sets the DC acceleration."""
BUMP_AREA = 128.0 / 315.0
"""The bump's integral over [0, 1]: an SC leaves A ``dV T_m 128/315`` ahead of schedule."""


def bump(xi: np.ndarray) -> np.ndarray:
    """beta(xi) = 256 xi^4 (1 - xi)^4 on [0, 1] (zero outside): 0 at both ends, 1 at 1/2."""
    x = np.clip(np.asarray(xi, dtype=np.float64), 0.0, 1.0)
    return 256.0 * (x * (1.0 - x)) ** 4


def bump_integral(xi: np.ndarray) -> np.ndarray:
    """B(xi), the integral of beta from 0 to xi (clipped to [0, 1]), in closed form."""
    x = np.clip(np.asarray(xi, dtype=np.float64), 0.0, 1.0)
    # 256 * integral of s^4 - 4 s^5 + 6 s^6 - 4 s^7 + s^8, by Horner.
    poly = 1.0 / 5.0 + x * (-2.0 / 3.0 + x * (6.0 / 7.0 + x * (-1.0 / 2.0 + x / 9.0)))
    return 256.0 * x**5 * poly


def bump_slope(xi: np.ndarray) -> np.ndarray:
    """beta'(xi) on [0, 1] (zero outside)."""
    x = np.asarray(xi, dtype=np.float64)
    inside = (x >= 0.0) & (x <= 1.0)
    u = x * (1.0 - x)
    return np.where(inside, 1024.0 * u**3 * (1.0 - 2.0 * x), 0.0)


def bump_curvature(xi: np.ndarray) -> np.ndarray:
    """beta''(xi) on [0, 1] (zero outside)."""
    x = np.asarray(xi, dtype=np.float64)
    inside = (x >= 0.0) & (x <= 1.0)
    u = x * (1.0 - x)
    return np.where(inside, 256.0 * (12.0 * u**2 * (1.0 - 2.0 * x) ** 2 - 8.0 * u**3), 0.0)


# ------------------------------------------------------------------------- constants
@dataclass(frozen=True, kw_only=True)
class UAVConstants:
    """Every constant of the model (UAV.md, "Constants"); [paper] marks Table IV's values.

    Raises:
        ValueError: naming the field and its allowed range, for any invalid value.
    """

    v0: float = 8.0
    """Nominal speed of both UAVs, m/s [paper]; > v_min."""
    v_max: float = 15.0
    """Maximum speed, m/s [paper]; scales the velocity inputs; > 0."""
    reaction_time: float = 0.1
    """t_r, s, from detection to the start of the maneuver [paper]; >= 0."""
    diameter: float = 0.092
    """UAV diameter, m (a 28 g quadcopter); d_col = 2 diameter [paper]; > 0."""
    a_max: float = 15.0
    """Peak acceleration a maneuver may demand, m/s^2 (the feasibility test); > 0."""
    v_min: float = 1.0
    """Slowest speed of an SC, m/s, so |dV| <= dV_max = v0 - v_min; in [0, v0)."""
    phi_max_deg: float = 55.0
    """Largest DC heading change phi_max, degrees; in (0, 90)."""
    r_hi: float = 20.0
    """Largest detection range searched, m (R_hi; also scales the position inputs); > d_col."""
    r_penalty: float = 200.0
    """R_pen, m: R* of an angle where even R_hi fails; >= r_hi."""
    grid_points: int = 24
    """Geometrically spaced ranges in [R_lo, R_hi] evaluated before bisecting; >= 2."""
    tolerance: float = 0.005
    """Width, m, to which the bisection brackets R*; > 0."""
    segments: int = 512
    """Segments of the finely sampled maneuver in the separation test; even (so the middle,
    the closest approach of a DC, is a sample), >= 2."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            integer = f.type in ("int", int)
            if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
                kind = "an integer" if integer else "a number"
                raise ValueError(f"UAVConstants.{f.name} must be {kind}, got {value!r}")
        checks: tuple[tuple[str, bool, str], ...] = (
            ("v_min", self.v_min >= 0.0, ">= 0"),
            ("v0", self.v0 > self.v_min, f"> v_min = {self.v_min}"),
            ("v_max", self.v_max > 0.0, "> 0"),
            ("reaction_time", self.reaction_time >= 0.0, ">= 0"),
            ("diameter", self.diameter > 0.0, "> 0"),
            ("a_max", self.a_max > 0.0, "> 0"),
            ("phi_max_deg", 0.0 < self.phi_max_deg < 90.0, "in (0, 90)"),
            ("r_hi", self.r_hi > 2.0 * self.diameter, f"> d_col = {2.0 * self.diameter}"),
            ("r_penalty", self.r_penalty >= self.r_hi, f">= r_hi = {self.r_hi}"),
            ("tolerance", self.tolerance > 0.0, "> 0"),
        )
        for name, ok, allowed in checks:
            value = getattr(self, name)
            if not (math.isfinite(value) and ok):
                raise ValueError(f"UAVConstants.{name} must be {allowed}, got {value!r}")
        for name, ok, allowed in (
            ("grid_points", self.grid_points >= 2, "an integer >= 2"),
            ("segments", self.segments >= 2 and self.segments % 2 == 0, "an even integer >= 2"),
        ):
            value = getattr(self, name)
            if not ok:
                raise ValueError(f"UAVConstants.{name} must be {allowed}, got {value!r}")

    @property
    def d_col(self) -> float:
        """Collision distance, 2 x diameter [paper]."""
        return 2.0 * self.diameter

    @property
    def r_lo(self) -> float:
        """Smallest detection range searched, R_lo = d_col."""
        return self.d_col

    @property
    def dv_max(self) -> float:
        """Largest SC speed change, v0 - v_min."""
        return self.v0 - self.v_min

    @property
    def phi_max(self) -> float:
        """phi_max in radians."""
        return math.radians(self.phi_max_deg)


UAV = UAVConstants()
"""UAV.md's constants."""

TRAINING_ANGLES: np.ndarray = np.linspace(10.0, 180.0, 12)
"""The 12 training encounter angles theta, degrees, evenly from 10 to 180 (head-on)."""
TRAINING_ANGLES.setflags(write=False)
TEST_ANGLES: np.ndarray = 10.0 + 170.0 * (np.arange(1, 145) - 0.5) / 144.0
"""The 144 test angles [paper count], theta_j = 10 + 170 (j - 1/2) / 144 degrees: none is a
training angle."""
TEST_ANGLES.setflags(write=False)


def test_angles() -> np.ndarray:
    """The 144 unseen test angles, degrees (a copy of :data:`TEST_ANGLES`)."""
    return TEST_ANGLES.copy()


# ---------------------------------------------------------------------------- checks
def _angles(angles_deg: Any) -> np.ndarray:
    a = np.asarray(angles_deg, dtype=np.float64)
    if a.size == 0:
        raise ValueError("angles_deg is empty")
    if not np.all(np.isfinite(a)) or np.any(a <= 0.0) or np.any(a > 180.0):
        raise ValueError(
            "angles_deg must be finite encounter angles in (0, 180] degrees "
            f"(theta and 360 - theta are the same encounter); got {a.ravel()[:8]}"
        )
    return a


def _ranges(ranges: Any) -> np.ndarray:
    r = np.asarray(ranges, dtype=np.float64)
    if r.size == 0 or not np.all(np.isfinite(r)) or np.any(r <= 0.0):
        raise ValueError(f"detection ranges must be finite and > 0, got {r.ravel()[:8]}")
    return r


def _outputs(outputs: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    o = np.asarray(outputs, dtype=np.float64)
    if o.ndim == 0 or o.shape[-1] != N_OUTPUTS:
        raise ValueError(f"outputs must have a last axis of {N_OUTPUTS}, got shape {o.shape}")
    if shape is not None and o.shape != shape:
        raise ValueError(f"the policy returned shape {o.shape}, expected {shape}")
    if not np.all(np.isfinite(o)) or np.any(o < 0.0) or np.any(o > 1.0):
        raise ValueError("outputs must be finite and in [0, 1] (the range of every output node)")
    return o


# -------------------------------------------------------------------------- geometry
def closing_speed(angles_deg: Any, constants: UAVConstants = UAV) -> np.ndarray:
    """V_c = 2 v0 sin(theta / 2), the rate at which the separation shrinks on the collision
    course.

    Raises:
        ValueError: an angle outside (0, 180] degrees.
    """
    theta = np.radians(_angles(angles_deg))
    return 2.0 * constants.v0 * np.sin(theta / 2.0)


def lead_time(r_star: Any, angles_deg: Any, constants: UAVConstants = UAV) -> np.ndarray:
    """The detection lead time R* / V_c, s: how long before the collision the peer must be
    detected (the paper reports under 1.7 s).

    Raises:
        ValueError: a bad angle or range.
    """
    return _ranges(r_star) / closing_speed(angles_deg, constants)


def network_inputs(angles_deg: Any, ranges: Any, constants: UAVConstants = UAV) -> np.ndarray:
    """The network's inputs at detection (Eq. 14): ``dP = P_A(0) - P_B(0)`` and the peer's
    velocity ``V_B``, both in A's heading frame (A heads along x, so that frame is the world
    frame), scaled as ``dP / R_hi`` and ``V_B / v_max``.

    Args:
        angles_deg: encounter angles theta, degrees in (0, 180].
        ranges: detection ranges R, m, > 0; broadcast against ``angles_deg``.
        constants: the model's constants.

    Returns:
        ``(..., 4)`` float64: ``(dP_x, dP_y, V_Bx, V_By)`` scaled, over the broadcast shape.

    Raises:
        ValueError: a bad angle or range.
    """
    theta = np.radians(_angles(angles_deg))
    r = _ranges(ranges)
    theta, r = np.broadcast_arrays(theta, r)
    # dP = -v0 t_c (u_A - u_B) has length R, along -(u_A - u_B) / |u_A - u_B|.
    half = theta / 2.0
    dpx = -r * np.sin(half)
    dpy = r * np.cos(half)
    vbx = constants.v0 * np.cos(theta)
    vby = constants.v0 * np.sin(theta)
    return np.stack(
        (dpx / constants.r_hi, dpy / constants.r_hi, vbx / constants.v_max, vby / constants.v_max),
        axis=-1,
    )


def decode_inputs(inputs: Any, constants: UAVConstants = UAV) -> tuple[np.ndarray, np.ndarray]:
    """The encounter angle (degrees) and detection range (m) behind network inputs (the
    inverse of :func:`network_inputs`, for oracle policies)."""
    x = np.asarray(inputs, dtype=np.float64)
    if x.ndim == 0 or x.shape[-1] != N_INPUTS:
        raise ValueError(f"inputs must have a last axis of {N_INPUTS}, got shape {x.shape}")
    theta = np.degrees(np.arctan2(x[..., 3], x[..., 2]))
    r = np.hypot(x[..., 0], x[..., 1]) * constants.r_hi
    return theta, r


@dataclass(frozen=True)
class Maneuver:
    """Decoded network outputs, as arrays of the outputs' leading shape.

    Attributes:
        dv: SC speed change dV = (2 o_1 - 1) dV_max, m/s (A gains it, B loses it).
        phi: DC peak heading change phi = o_2 phi_max, radians.
        direction_change: True where s = o_3 > 0.5 selects DC, False for SC [paper].
    """

    dv: np.ndarray
    phi: np.ndarray
    direction_change: np.ndarray


def decode_outputs(outputs: Any, constants: UAVConstants = UAV) -> Maneuver:
    """The maneuver that outputs ``(..., 3)`` in [0, 1] describe.

    Raises:
        ValueError: outputs of the wrong shape, not finite or outside [0, 1].
    """
    o = _outputs(outputs)
    return Maneuver(
        dv=(2.0 * o[..., 0] - 1.0) * constants.dv_max,
        phi=o[..., 1] * constants.phi_max,
        direction_change=o[..., 2] > 0.5,
    )


@dataclass(frozen=True)
class _Plan:
    """Everything a scenario's trajectories need, flattened to one axis."""

    sin_half: np.ndarray
    cos_half: np.ndarray
    t_c: np.ndarray
    t_m: np.ndarray  # maneuver duration, clamped to a tiny positive value where <= 0
    started: np.ndarray  # T_m > 0
    dc: np.ndarray
    dv: np.ndarray
    lateral: np.ndarray  # Y of a DC, 0 for SC
    acceleration: np.ndarray  # peak acceleration demanded


def _plan(angles_deg: Any, ranges: Any, outputs: Any, constants: UAVConstants) -> _Plan:
    theta = np.radians(_angles(angles_deg))
    r = _ranges(ranges)
    o = _outputs(outputs)
    theta, r, o1, o2, o3 = np.broadcast_arrays(theta, r, o[..., 0], o[..., 1], o[..., 2])
    theta, r = theta.ravel(), r.ravel()
    m = decode_outputs(np.stack((o1.ravel(), o2.ravel(), o3.ravel()), axis=-1), constants)
    sin_half, cos_half = np.sin(theta / 2.0), np.cos(theta / 2.0)
    t_c = r / (2.0 * constants.v0 * sin_half)
    t_m_raw = 2.0 * (t_c - constants.reaction_time)
    started = t_m_raw > 0.0
    t_m = np.where(started, t_m_raw, 1e-300)
    dc = m.direction_change
    tan_phi = np.tan(m.phi)
    lateral = np.where(dc, constants.v0 * tan_phi * t_m / BUMP_SLOPE_MAX, 0.0)
    acceleration = np.where(
        dc,
        constants.v0 * tan_phi * BUMP_CURVATURE_MAX / (BUMP_SLOPE_MAX * t_m),
        np.abs(m.dv) * BUMP_SLOPE_MAX / t_m,
    )
    dv = np.where(dc, 0.0, m.dv)
    return _Plan(sin_half, cos_half, t_c, t_m, started, dc, dv, lateral, acceleration)


def _shape(angles_deg: Any, ranges: Any, outputs: Any) -> tuple[int, ...]:
    return np.broadcast_shapes(np.shape(angles_deg), np.shape(ranges), np.shape(outputs)[:-1])


def feasible(
    angles_deg: Any, ranges: Any, outputs: Any, constants: UAVConstants = UAV
) -> np.ndarray:
    """Whether the maneuver can be flown (in place of the paper's bagged-tree classifier):
    ``T_m > 0`` and a peak acceleration within ``a_max`` (SC: ``|dV| 3.808 / T_m``; DC:
    ``v0 tan(phi) 32 / (3.808 T_m)``).

    Args:
        angles_deg, ranges, outputs: broadcast together (``outputs`` over its leading axes).
        constants: the model's constants.

    Returns:
        Booleans over the broadcast shape.

    Raises:
        ValueError: a bad angle, range or output.
    """
    p = _plan(angles_deg, ranges, outputs, constants)
    ok = p.started & (p.acceleration <= constants.a_max)
    return ok.reshape(_shape(angles_deg, ranges, outputs))


# ---------------------------------------------------------------------- trajectories
def _times(t: Any) -> np.ndarray:
    tt = np.asarray(t, dtype=np.float64)
    if tt.ndim != 1 or tt.size == 0 or not np.all(np.isfinite(tt)) or np.any(tt < 0.0):
        raise ValueError("t must be a non-empty 1-D array of finite times >= 0")
    return tt


def _scenario(angle_deg: float, r: float, output: Any, constants: UAVConstants) -> _Plan:
    if np.ndim(angle_deg) != 0 or np.ndim(r) != 0 or np.shape(output) != (N_OUTPUTS,):
        raise ValueError("one scenario: a scalar angle and range and outputs of shape (3,)")
    return _plan(angle_deg, r, np.asarray(output, dtype=np.float64)[None], constants)


def positions(
    angle_deg: float, r: float, output: Any, t: Any, constants: UAVConstants = UAV
) -> tuple[np.ndarray, np.ndarray]:
    """Both UAVs' positions in closed form, ``P_i(t) = P_i(0) + (v0 t +- delta) u_i + y n_i``
    (A takes +delta), straight before the reaction and after the maneuver.

    Args:
        angle_deg: the encounter angle theta, degrees in (0, 180].
        r: the detection range R, m.
        output: the network's outputs ``(3,)`` for this scenario.
        t: times ``(T,)``, s, >= 0.
        constants: the model's constants.

    Returns:
        ``(P_A, P_B)``, each ``(T, 2)``, m.

    Raises:
        ValueError: a bad angle, range, output or time array.
    """
    p = _scenario(angle_deg, r, output, constants)
    tt = _times(t)
    theta = math.radians(float(angle_deg))
    u_a, u_b = np.array([1.0, 0.0]), np.array([math.cos(theta), math.sin(theta)])
    n_a, n_b = np.array([0.0, 1.0]), np.array([-math.sin(theta), math.cos(theta)])
    t_c = float(p.t_c[0])
    if p.started[0]:
        xi = (tt - constants.reaction_time) / float(p.t_m[0])
        delta = float(p.dv[0]) * float(p.t_m[0]) * bump_integral(xi)
        y = float(p.lateral[0]) * bump(xi)
    else:  # no time to react: both fly straight
        delta = y = np.zeros_like(tt)
    along = constants.v0 * tt
    p_a = (-constants.v0 * t_c + along + delta)[:, None] * u_a + y[:, None] * n_a
    p_b = (-constants.v0 * t_c + along - delta)[:, None] * u_b + y[:, None] * n_b
    return p_a, p_b


def separation(
    angle_deg: float, r: float, output: Any, t: Any, constants: UAVConstants = UAV
) -> np.ndarray:
    """|P_A(t) - P_B(t)| in closed form (see :func:`positions`), m, shape ``(T,)``."""
    p_a, p_b = positions(angle_deg, r, output, t, constants)
    return np.hypot(*(p_a - p_b).T)


def simulate_positions(
    angle_deg: float,
    r: float,
    output: Any,
    dt: float = 1e-4,
    t_end: float | None = None,
    constants: UAVConstants = UAV,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same trajectories as :func:`positions`, integrated step by step from each UAV's
    acceleration (SC: ``+-dV beta'(xi) / T_m`` along its heading; DC:
    ``Y beta''(xi) / T_m^2`` along its left normal) with the trapezoidal rule, once for the
    velocity and once for the position; a check of the closed form, not used in training.

    Args:
        angle_deg, r, output: the scenario, as for :func:`positions`.
        dt: the time step, s, > 0.
        t_end: the last time, s; default the end of the maneuver plus 0.5 s.
        constants: the model's constants.

    Returns:
        ``(t, P_A, P_B)``: times ``(T,)`` from 0 in steps of ``dt`` and the positions
        ``(T, 2)``.

    Raises:
        ValueError: a bad scenario, ``dt`` or ``t_end``.
    """
    p = _scenario(angle_deg, r, output, constants)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be > 0, got {dt!r}")
    t_m = float(p.t_m[0]) if p.started[0] else 0.0
    end = constants.reaction_time + t_m + 0.5 if t_end is None else t_end
    if not (math.isfinite(end) and end > 0.0):
        raise ValueError(f"t_end must be > 0, got {t_end!r}")
    tt = np.arange(int(math.ceil(end / dt)) + 1) * dt
    theta = math.radians(float(angle_deg))
    u_a, u_b = np.array([1.0, 0.0]), np.array([math.cos(theta), math.sin(theta)])
    n_a, n_b = np.array([0.0, 1.0]), np.array([-math.sin(theta), math.cos(theta)])
    if p.started[0]:
        xi = (tt - constants.reaction_time) / t_m
        along_acc = float(p.dv[0]) * bump_slope(xi) / t_m
        lateral_acc = float(p.lateral[0]) * bump_curvature(xi) / t_m**2
    else:
        along_acc = lateral_acc = np.zeros_like(tt)
    t_c = float(p.t_c[0])

    def integrate(acc: np.ndarray, v_start: np.ndarray, p_start: np.ndarray) -> np.ndarray:
        steps = (acc[1:] + acc[:-1]) * (dt / 2.0)
        vel = v_start + np.concatenate((np.zeros((1, 2)), np.cumsum(steps, axis=0)))
        moves = (vel[1:] + vel[:-1]) * (dt / 2.0)
        return p_start + np.concatenate((np.zeros((1, 2)), np.cumsum(moves, axis=0)))

    v0 = constants.v0
    p_a = integrate(
        along_acc[:, None] * u_a + lateral_acc[:, None] * n_a, v0 * u_a, -v0 * t_c * u_a
    )
    p_b = integrate(
        -along_acc[:, None] * u_b + lateral_acc[:, None] * n_b, v0 * u_b, -v0 * t_c * u_b
    )
    return tt, p_a, p_b


# ------------------------------------------------------------------- success test
_XI = np.linspace(0.0, 1.0, UAV.segments + 1)


def _profiles(segments: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xi = _XI if segments == UAV.segments else np.linspace(0.0, 1.0, segments + 1)
    return xi - 0.5, bump(xi), bump_integral(xi)


def _min_on_segments(a: np.ndarray, b: np.ndarray, h: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The distance from the origin to the polyline through ``(a h_k, b g_k)``, per row: a
    compiled loop when numba is installed (no ``(rows, segments)`` temporaries, about 20
    times faster), else the same arithmetic in numpy."""
    if a.size == 0:
        return np.empty(0)
    kernel = jit(_min_on_segments_loop)
    if kernel is not None:
        out = np.empty(a.size)
        kernel(a, b, h, g, out)
        return out
    return _min_on_segments_numpy(a, b, h, g)


def _min_on_segments_numpy(
    a: np.ndarray, b: np.ndarray, h: np.ndarray, g: np.ndarray
) -> np.ndarray:
    x0 = a[:, None] * h[None, :-1]
    y0 = b[:, None] * g[None, :-1]
    dx = a[:, None] * np.diff(h)[None, :]
    dy = b[:, None] * np.diff(g)[None, :]
    dd = dx * dx + dy * dy
    s = np.clip(-(x0 * dx + y0 * dy) / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
    ex = x0 + s * dx
    ey = y0 + s * dy
    return np.sqrt(np.min(ex * ex + ey * ey, axis=1))


def _min_on_segments_loop(
    a: np.ndarray, b: np.ndarray, h: np.ndarray, g: np.ndarray, out: np.ndarray
) -> None:
    """:func:`_min_on_segments_numpy` as one loop per row, for numba (written into ``out``)."""
    for i in range(a.size):
        best = np.inf
        x0, y0 = a[i] * h[0], b[i] * g[0]
        for k in range(h.size - 1):
            x1, y1 = a[i] * h[k + 1], b[i] * g[k + 1]
            dx, dy = x1 - x0, y1 - y0
            dd = dx * dx + dy * dy
            s = 0.0
            if dd > 0.0:
                s = min(max(-(x0 * dx + y0 * dy) / dd, 0.0), 1.0)
            ex, ey = x0 + s * dx, y0 + s * dy
            best = min(best, ex * ex + ey * ey)
            x0, y0 = x1, y1
        out[i] = np.sqrt(best)


def min_separation(
    angles_deg: Any, ranges: Any, outputs: Any, constants: UAVConstants = UAV
) -> np.ndarray:
    """The smallest separation over ``t >= 0`` as the success test measures it (UAV.md,
    "Success"): ``R - V_c t_r`` before the reaction; during the maneuver, the distance from
    A to the polyline of B's relative position through ``constants.segments + 1`` equally
    spaced samples (the distance between consecutive samples' segments); after it, the
    exact closest approach of the straight motion. Where ``T_m <= 0`` there is no time to
    react and they collide: 0.

    Args:
        angles_deg, ranges, outputs: broadcast together (``outputs`` over its leading axes).
        constants: the model's constants.

    Returns:
        Separations, m, over the broadcast shape.

    Raises:
        ValueError: a bad angle, range or output.
    """
    p = _plan(angles_deg, ranges, outputs, constants)
    h, beta, big_b = _profiles(constants.segments)
    v0 = constants.v0
    a = 2.0 * p.sin_half * v0 * p.t_m
    b = np.where(p.dc, 2.0 * p.sin_half * p.lateral, 2.0 * p.cos_half * p.dv * p.t_m)
    pre = 2.0 * p.sin_half * v0 * (p.t_c - constants.reaction_time)
    during = np.empty_like(a)
    dc = p.dc
    during[dc] = _min_on_segments(a[dc], b[dc], h, beta)
    during[~dc] = _min_on_segments(a[~dc], b[~dc], h, big_b)
    # After the maneuver: from (a/2, b g(1)) at relative velocity (2 sin(theta/2) v0, 0).
    end_x = a / 2.0
    end_y = np.where(dc, 0.0, b * BUMP_AREA)
    rel_v = 2.0 * p.sin_half * v0
    wait = np.maximum(0.0, -end_x / rel_v)
    post = np.hypot(end_x + rel_v * wait, end_y)
    out = np.where(p.started, np.minimum(np.minimum(pre, during), post), 0.0)
    return out.reshape(_shape(angles_deg, ranges, outputs))


def succeeds(
    angles_deg: Any, ranges: Any, outputs: Any, constants: UAVConstants = UAV
) -> np.ndarray:
    """Success at range R (UAV.md): feasible, and the separation (:func:`min_separation`)
    at least d_col for all t >= 0. Booleans over the broadcast shape.

    Raises:
        ValueError: a bad angle, range or output.
    """
    ok = feasible(angles_deg, ranges, outputs, constants)
    return ok & (min_separation(angles_deg, ranges, outputs, constants) >= constants.d_col)


# ------------------------------------------------------------------ R* and policies
def _search(
    policy: BatchedPolicy, angles_deg: Any, n_policies: int, constants: UAVConstants
) -> tuple[np.ndarray, int]:
    """R* of ``n_policies`` policies at every angle, and the number of policy calls."""
    if isinstance(n_policies, bool) or not isinstance(n_policies, int) or n_policies < 1:
        raise ValueError(f"n_policies must be an integer >= 1, got {n_policies!r}")
    angles = _angles(angles_deg)
    if angles.ndim != 1:
        raise ValueError(f"angles_deg must be 1-D, got shape {angles.shape}")
    shape = (n_policies, angles.size)

    def success(r: np.ndarray) -> np.ndarray:
        obs = network_inputs(angles[None, :], r, constants)
        out = _outputs(policy(obs), (*shape, N_OUTPUTS))
        return succeeds(angles[None, :], r, out, constants)

    grid = np.geomspace(constants.r_lo, constants.r_hi, constants.grid_points)
    ok = np.stack([success(np.full(shape, r)) for r in grid], axis=-1)
    calls = grid.size
    failed = ~ok
    # The largest failing grid point: R* lies between it and the next one.
    last_fail = grid.size - 1 - np.argmax(failed[..., ::-1], axis=-1)
    bracketed = failed.any(axis=-1) & ~failed[..., -1]
    k = np.where(bracketed, last_fail, 0)
    lo = grid[k]
    hi = grid[np.minimum(k + 1, grid.size - 1)]
    active = bracketed & (hi - lo > constants.tolerance)
    while active.any():
        mid = np.where(active, (lo + hi) / 2.0, hi)
        good = success(mid)
        calls += 1
        hi = np.where(active & good, mid, hi)
        lo = np.where(active & ~good, mid, lo)
        active &= hi - lo > constants.tolerance
    r_star = np.where(failed[..., -1], constants.r_penalty, np.where(bracketed, hi, grid[0]))
    return r_star, calls


def required_detection_ranges(
    policy: BatchedPolicy, angles_deg: Any, n_policies: int, constants: UAVConstants = UAV
) -> np.ndarray:
    """R*(theta) of several policies at once (UAV.md, "Objective"), every angle and policy
    searched together: ``grid_points`` geometrically spaced ranges in [R_lo, R_hi]; R_pen
    where R_hi fails, R_lo where all succeed, else a bisection between the largest failing
    range and the next one to ``tolerance``, keeping the upper (succeeding) end. Each call
    evaluates every policy once at every angle, at one range per (policy, angle).

    Args:
        policy: maps inputs ``(n_policies, n_angles, 4)`` to outputs of the same leading
            shape ``(n_policies, n_angles, 3)`` in [0, 1] (e.g. :func:`population_policy`).
        angles_deg: the encounter angles, 1-D, degrees in (0, 180].
        n_policies: G, the number of policies the batched policy answers for.
        constants: the model's constants.

    Returns:
        R*, ``(n_policies, n_angles)``, m.

    Raises:
        ValueError: bad angles or ``n_policies``, or the policy returned outputs of the
            wrong shape, not finite or outside [0, 1].
    """
    return _search(policy, angles_deg, n_policies, constants)[0]


def required_detection_range(
    policy: Policy, angles_deg: Any, constants: UAVConstants = UAV
) -> np.ndarray:
    """R*(theta) of one policy at each angle (see :func:`required_detection_ranges`).

    Args:
        policy: maps inputs ``(n, 4)`` to outputs ``(n, 3)`` in [0, 1]: a network, a
            constant, an oracle.
        angles_deg: the encounter angles, 1-D, degrees in (0, 180].
        constants: the model's constants.

    Returns:
        R*, ``(n_angles,)``, m.

    Raises:
        ValueError: as :func:`required_detection_ranges`.
    """
    return required_detection_ranges(lambda x: policy(x[0])[None], angles_deg, 1, constants)[0]


def population_policy(
    genomes: Sequence[Genome], *, backend: Backend = "auto", threads: int | None = 1
) -> BatchedPolicy:
    """A batched policy playing each genome's network on its rows of inputs
    ``(len(genomes), n, 4)``, through one :class:`~torchagent.nn.population.PopulationNet`
    per row count ``n`` (built on first use, float64). Every call restarts the memory
    history first (``reset_state``), so each evaluation is an episode's first step and a
    memory node sees a zero derivative: the maneuver is planned once, at detection.

    Raises:
        ValueError: genomes of the wrong sizes (on the first call), or inputs of a shape
            other than ``(len(genomes), n, 4)``.
    """
    import torch

    from torchagent.nn.population import PopulationNet

    nets: dict[int, PopulationNet] = {}
    n_genomes = len(genomes)

    def policy(obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64)
        if x.ndim != 3 or x.shape[0] != n_genomes or x.shape[2] != N_INPUTS:
            raise ValueError(f"expected inputs ({n_genomes}, n, {N_INPUTS}), got {x.shape}")
        n = x.shape[1]
        net = nets.get(n)
        if net is None:
            net = PopulationNet(genomes, n, backend=backend, dtype=torch.float64, threads=threads)
            nets[n] = net
        net.reset_state()
        out = np.asarray(net(x.reshape(n_genomes * n, N_INPUTS)), dtype=np.float64)
        return out.reshape(n_genomes, n, net.n_outputs)

    return policy


def genome_policy(genome: Genome, *, backend: Backend = "auto") -> Policy:
    """One genome's network as a :data:`Policy` (see :func:`population_policy`)."""
    batched = population_policy([genome], backend=backend)
    return lambda x: batched(np.asarray(x, dtype=np.float64)[None])[0]


def oracle_policy(
    inputs: Any, *, direction_change_only: bool = False, constants: UAVConstants = UAV
) -> np.ndarray:
    """A range-adaptive reference policy: at each (theta, R) it reads from the inputs, the
    strongest feasible SC (``|dV| = min(dV_max, a_max T_m / 3.808)``) and the strongest
    feasible DC (``Y = a_max T_m^2 / 32``, phi capped at phi_max), each a hair below the
    acceleration limit, and keeps the one with the larger :func:`min_separation`. Both
    separations grow with the maneuver's size at every instant, so no other maneuver of
    the same kind succeeds where these fail. UAV.md: a test mean R* of about 3.39 m, 3.90 m
    with ``direction_change_only``.

    Args:
        inputs: network inputs ``(..., 4)`` (see :func:`network_inputs`).
        direction_change_only: always DC.
        constants: the model's constants.

    Returns:
        Outputs ``(..., 3)`` in [0, 1].
    """
    theta, r = decode_inputs(inputs, constants)
    theta = np.clip(theta, 1e-9, 180.0)
    t_m = np.maximum(2.0 * (r / closing_speed(theta, constants) - constants.reaction_time), 0.0)
    margin = 1.0 - 1e-9
    tan_phi = margin * constants.a_max * BUMP_SLOPE_MAX * t_m / (BUMP_CURVATURE_MAX * constants.v0)
    o_phi = np.minimum(np.arctan(tan_phi), margin * constants.phi_max) / constants.phi_max
    dv = np.minimum(margin * constants.a_max * t_m / BUMP_SLOPE_MAX, constants.dv_max)
    o_dv = np.minimum(0.5 + 0.5 * dv / constants.dv_max, 1.0)
    dc_out = np.stack((np.full_like(o_phi, 0.5), o_phi, np.full_like(o_phi, 0.75)), axis=-1)
    if direction_change_only:
        return dc_out
    sc_out = np.stack((o_dv, np.zeros_like(o_dv), np.full_like(o_dv, 0.25)), axis=-1)
    r_safe = np.maximum(r, 1e-12)
    dc_sep = np.where(succeeds(theta, r_safe, dc_out, constants), 1.0, 0.0)
    dc_sep += min_separation(theta, r_safe, dc_out, constants)
    sc_sep = np.where(succeeds(theta, r_safe, sc_out, constants), 1.0, 0.0)
    sc_sep += min_separation(theta, r_safe, sc_out, constants)
    return np.where((sc_sep > dc_sep)[..., None], sc_out, dc_out)


# --------------------------------------------------------------------------- problem
class UAVProblem:
    """Reciprocal collision avoidance as a torchagent problem: fitness ``-max R*`` over the
    training angles (the paper's worst case), or ``-mean R*`` with ``objective="mean"``;
    higher is better, -R_pen for a network that fails at some angle even from R_hi.

    Args:
        objective: ``"max"`` (the paper's) or ``"mean"``.
        angles_deg: the training angles, degrees in (0, 180]; default :data:`TRAINING_ANGLES`.
        constants: the model's constants.
        backend: the :class:`~torchagent.nn.population.PopulationNet` backend.

    Raises:
        ValueError: an unknown objective or bad angles.
    """

    n_inputs = N_INPUTS
    n_outputs = N_OUTPUTS

    def __init__(
        self,
        objective: Objective = "max",
        *,
        angles_deg: Any = None,
        constants: UAVConstants = UAV,
        backend: Backend = "auto",
    ) -> None:
        if objective not in ("max", "mean"):
            raise ValueError(f"objective must be 'max' or 'mean', got {objective!r}")
        angles = TRAINING_ANGLES if angles_deg is None else _angles(angles_deg)
        if angles.ndim != 1:
            raise ValueError(f"angles_deg must be 1-D, got shape {angles.shape}")
        self.objective: Objective = objective
        self.angles = np.array(angles, dtype=np.float64)
        self.constants = constants
        self.backend: Backend = backend

    def ranges(self, genomes: Sequence[Genome], angles_deg: Any = None) -> np.ndarray:
        """R* ``(len(genomes), n_angles)`` of each genome at the training angles (or
        ``angles_deg``)."""
        angles = self.angles if angles_deg is None else angles_deg
        policy = population_policy(genomes, backend=self.backend)
        return required_detection_ranges(policy, angles, len(genomes), self.constants)

    def fitness(self, r_star: np.ndarray) -> np.ndarray:
        """F = -max (or -mean) of R* over the last axis."""
        return -(r_star.max(axis=-1) if self.objective == "max" else r_star.mean(axis=-1))

    def evaluate(
        self, genomes: Sequence[Genome], rng: np.random.Generator, state: dict[str, Any]
    ) -> Evaluation:
        """Fitness of each genome; an episode is one (genome, angle) search, an env step
        one network evaluation at one (theta, R)."""
        del rng, state  # deterministic scenarios
        if not genomes:
            return Evaluation([])
        policy = population_policy(genomes, backend=self.backend)
        r_star, calls = _search(policy, self.angles, len(genomes), self.constants)
        n = len(genomes) * self.angles.size
        return Evaluation(self.fitness(r_star).tolist(), episodes=n, env_steps=n * calls)

    def report(
        self, champion: Genome, initial: Genome | None = None, png: Path | None = None
    ) -> list[str]:
        """The paper's test of a trained planner (what ``torchagent eval`` prints): R* on
        the 144 unseen :data:`TEST_ANGLES` for ``champion``, the best ``initial`` genome
        when given, and two references (the best direction change at every range and the
        range-adaptive :func:`oracle_policy`), each beside its worst case on the training
        angles; with ``png``, Fig. 6b (:func:`plot_test_angles`) drawn there.

        Returns:
            The table's lines.
        """
        names = ["AGENT champion", "best initial genome"][: 1 if initial is None else 2]
        genomes = [champion] if initial is None else [champion, initial]
        train, test = self.ranges(genomes), self.ranges(genomes, TEST_ANGLES)
        rows = [(name, train[i], test[i], "-") for i, name in enumerate(names)]
        c = self.constants
        references: list[tuple[str, Policy]] = [
            (
                "reference: best direction change",
                lambda x: oracle_policy(x, direction_change_only=True, constants=c),
            ),
            ("reference: range-adaptive oracle", lambda x: oracle_policy(x, constants=c)),
        ]
        for name, policy in references:
            train = required_detection_range(policy, self.angles, c)
            rows.append((name, train, required_detection_range(policy, TEST_ANGLES, c), "--"))
        lines = [
            f"R* (m) over the {TEST_ANGLES.size} unseen test angles, beside the training "
            f"worst case ({self.angles.size} angles)",
            f"{'policy':<34} {'train max':>9} {'test max':>9} {'test mean':>9} {'max lead s':>10}",
        ]
        for name, train, test, _ in rows:
            fig = detection_figures(test, TEST_ANGLES, c)
            lines.append(
                f"{name:<34} {train.max():>9.3f} {fig.max:>9.3f} {fig.mean:>9.3f} "
                f"{fig.max_lead:>10.3f}"
            )
        if png is not None:
            plot_test_angles([(test, name, style) for name, _, test, style in rows], png, c)
        return lines


@dataclass(frozen=True)
class DetectionFigures:
    """What UAV.md reports over a set of angles: the largest and the mean R* (m) and the
    largest lead time R* / V_c (s; the paper: under 1.7 s)."""

    max: float
    mean: float
    max_lead: float


def detection_figures(
    r_star: Any, angles_deg: Any = TEST_ANGLES, constants: UAVConstants = UAV
) -> DetectionFigures:
    """Max R*, mean R* and the largest lead time of ``r_star`` measured at ``angles_deg``."""
    r = np.asarray(r_star, dtype=np.float64)
    lead = lead_time(r, angles_deg, constants)
    return DetectionFigures(float(r.max()), float(r.mean()), float(np.max(lead)))


def plot_test_angles(
    curves: Sequence[tuple[np.ndarray, str, str]],
    path: Path,
    constants: UAVConstants = UAV,
    angles_deg: Any = TEST_ANGLES,
) -> Path:
    """The paper's Fig. 6b: R* (left) and lead time R* / V_c (right) over ``angles_deg``
    for each curve ``(r_star, label, line style)``; an R_pen value (failed) is drawn as a
    cross at the top edge. Written as a PNG to ``path`` (atomically; matplotlib, Agg)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchagent.genome import atomic_write

    angles = _angles(angles_deg)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    try:
        for ax, lead in zip(axes, (False, True), strict=True):

            def y(r: np.ndarray, lead: bool = lead) -> np.ndarray:
                return np.asarray(lead_time(r, angles, constants) if lead else r, np.float64)

            finite = [y(r)[r < constants.r_penalty] for r, _, _ in curves]
            cap = 1.1 * max((float(v.max()) for v in finite if v.size), default=1.0)
            for r, label, style in curves:
                pen = r >= constants.r_penalty
                shown = np.where(pen, np.nan, y(r))
                (line,) = ax.plot(angles, shown, style, label=label, lw=1.6 if style == "-" else 1)
                if pen.any():
                    ax.plot(angles[pen], np.full(pen.sum(), cap), "x", color=line.get_color())
            ax.set_xlabel("encounter angle theta (deg)")
            ax.set_ylabel("lead time R*/V_c (s)" if lead else "required detection range R* (m)")
            ax.set_xlim(angles[0] - 2, angles[-1] + 2)
            ax.set_ylim(0.0, cap * 1.04)
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper left", fontsize=8)
        fig.suptitle(
            f"UAV-UAV collision avoidance on {angles.size} unseen angles (x: R* = R_pen, failed)"
        )
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120)
    finally:
        plt.close(fig)
    return atomic_write(Path(path), lambda fh: fh.write(buf.getvalue()))


def make_problem(
    *,
    objective: Objective = "max",
    scenarios: Any = None,
    progressive: Any = None,
    threshold: Any = None,
    device: Any = None,
    scale_observations: Any = None,
) -> UAVProblem:
    """The registry's builder: the run settings ``torchagent run`` passes (scenarios,
    progressive, threshold, device, scale_observations) do not apply to these fixed
    scenarios and scaled inputs (UAV.md) and are ignored."""
    del scenarios, progressive, threshold, device, scale_observations
    return UAVProblem(objective)
