"""Road courses: a random self-avoiding street route with smoothly rounded corners.

A route is a chain of straight streets joined by turns. Within a turn of angle dpsi the heading follows a
quintic smoothstep ``x^3 (10 - 15 x + 6 x^2)`` over an arc length ``L = 1.875 |dpsi| r``, so the curvature
rises from zero to its peak ``1/r`` and back with a continuous slope (no step in yaw rate or in yaw
acceleration, hence none in body roll rate either) and the mean turn radius is ``1.875 r``. Positions
are the integral of the heading, so heading, curvature and position are consistent by construction. The
route lies on the ENU ground plane (u = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from dr_fg.errors import ConfigError

_GRID_STEP_M = 0.5
"""Arc-length step of the integrated position samples (interpolated with exact tangents in between)."""
_MAX_RESTARTS = 200
_TURN_LENGTH_PER_RAD = 1.875
"""Turn arc length per radian of turn and metre of corner radius (the smoothstep's peak slope)."""


@dataclass(frozen=True)
class RouteParams:
    """Parameters of a random street route (lengths in m, angles in degrees).

    Attributes
    ----------
    length_m : total course length along the centreline.
    segment_length_range_m : (min, max) length of one straight street between two turns.
    turn_angle_range_deg : (min, max) magnitude of a turn; the direction (left/right) is random.
    corner_radius_m : smallest radius of curvature inside a turn.
    street_width_range_m : (min, max) carriageway width, drawn per street.
    clearance_m : smallest distance between two streets of the route that are not joined by a turn.
    """

    length_m: float = 500.0
    segment_length_range_m: tuple[float, float] = (110.0, 190.0)
    turn_angle_range_deg: tuple[float, float] = (75.0, 105.0)
    corner_radius_m: float = 10.0
    street_width_range_m: tuple[float, float] = (12.0, 30.0)
    clearance_m: float = 70.0

    def check(self) -> None:
        """Raise :class:`~dr_fg.errors.ConfigError` for values out of range."""
        lo, hi = self.segment_length_range_m
        if not (self.length_m > 0 and np.isfinite(self.length_m)):
            raise ConfigError(f"route length must be a positive number of metres, got {self.length_m!r}")
        if not (0 < lo <= hi):
            raise ConfigError(f"segment_length_range_m must be 0 < min <= max, got {(lo, hi)!r}")
        if not (0 < self.turn_angle_range_deg[0] <= self.turn_angle_range_deg[1] < 180):
            raise ConfigError(f"turn_angle_range_deg must lie in (0, 180), got {self.turn_angle_range_deg!r}")
        turn_m = _TURN_LENGTH_PER_RAD * np.radians(self.turn_angle_range_deg[1]) * self.corner_radius_m
        if not (0 < turn_m < lo):
            raise ConfigError(f"corner_radius_m {self.corner_radius_m!r} makes turns longer than a street")
        if not (0 < self.street_width_range_m[0] <= self.street_width_range_m[1]):
            raise ConfigError(
                f"street_width_range_m must be 0 < min <= max, got {self.street_width_range_m!r}"
            )


@dataclass(frozen=True)
class Route:
    """A smooth route parametrised by arc length s (m) from its start.

    Attributes
    ----------
    heading0_rad : heading of the first street (from east, counter-clockwise).
    turn_s_m : (K,) arc length of the middle of each turn.
    turn_rad : (K,) signed heading change of each turn (positive = left).
    turn_length_m : (K,) arc length over which each turn runs.
    street_width_m : (K + 1,) carriageway width of each street.
    length_m : total length.
    """

    heading0_rad: float
    turn_s_m: np.ndarray
    turn_rad: np.ndarray
    turn_length_m: np.ndarray
    street_width_m: np.ndarray
    length_m: float

    def _progress(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Turn progress x in [0, 1] (N, K) and its derivative dx/ds."""
        x = np.asarray(s_m, dtype=float)[..., None] - self.turn_s_m + 0.5 * self.turn_length_m
        x = x / self.turn_length_m
        inside = (x > 0) & (x < 1)
        return np.clip(x, 0.0, 1.0), np.where(inside, 1.0 / self.turn_length_m, 0.0)

    def heading(self, s_m: np.ndarray) -> np.ndarray:
        """Heading (rad, from east, counter-clockwise, not wrapped) at arc lengths ``s_m``."""
        x, _ = self._progress(s_m)
        return self.heading0_rad + np.sum(self.turn_rad * _smoothstep(x), axis=-1)

    def curvature(self, s_m: np.ndarray) -> np.ndarray:
        """Curvature d heading / ds (1/m, positive turning left) at ``s_m``."""
        x, dx = self._progress(s_m)
        return np.sum(self.turn_rad * 30.0 * x**2 * (1.0 - x) ** 2 * dx, axis=-1)

    def street_width(self, s_m: np.ndarray) -> np.ndarray:
        """Carriageway width (m) at ``s_m``, blended across each turn with the same smoothstep."""
        x, _ = self._progress(s_m)
        return self.street_width_m[0] + np.sum(np.diff(self.street_width_m) * _smoothstep(x), axis=-1)

    @property
    def _spline(self) -> CubicHermiteSpline:
        # Built on demand and not stored: the dataclass stays a plain value.
        n = max(int(np.ceil(self.length_m / _GRID_STEP_M)), 1)
        s = np.linspace(0.0, self.length_m, n + 1)
        # 3-point Gauss-Legendre integration of the unit tangent on every step.
        nodes = np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)])
        weights = np.array([5.0, 8.0, 5.0]) / 18.0
        mid, half = 0.5 * (s[1:] + s[:-1]), 0.5 * np.diff(s)
        psi = self.heading(mid[:, None] + half[:, None] * nodes)
        step = np.stack([np.cos(psi) @ weights, np.sin(psi) @ weights], axis=-1) * np.diff(s)[:, None]
        p = np.vstack([np.zeros((1, 2)), np.cumsum(step, axis=0)])
        psi_s = self.heading(s)
        return CubicHermiteSpline(s, p, np.stack([np.cos(psi_s), np.sin(psi_s)], axis=-1), axis=0)

    def position(self, s_m: np.ndarray) -> np.ndarray:
        """East/north positions (N, 2), m, at arc lengths ``s_m`` (the route starts at the origin)."""
        return self._spline(np.clip(np.asarray(s_m, dtype=float), 0.0, self.length_m))

    def centreline(self, step_m: float = 2.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Evenly spaced centreline samples: (s (M,), east/north (M, 2), street width (M,)), m."""
        s = np.linspace(0.0, self.length_m, max(int(np.ceil(self.length_m / step_m)), 1) + 1)
        return s, self.position(s), self.street_width(s)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """Quintic smoothstep on [0, 1]: value, slope and curvature continuous at both ends."""
    return x**3 * (10.0 + x * (6.0 * x - 15.0))


def segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Smallest distance between the segment p0-p1 (2,) and each segment q0[i]-q1[i] (N, 2), m (2-D)."""

    def point_seg(a, b0, b1):
        d = b1 - b0
        t = np.clip(np.einsum("...i,...i", a - b0, d) / np.maximum(np.einsum("...i,...i", d, d), 1e-12), 0, 1)
        return np.linalg.norm(a - (b0 + t[..., None] * d), axis=-1)

    def cross(a, b):
        return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]

    r, s = p1 - p0, q1 - q0
    denom = cross(r, s)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross(q0 - p0, s) / denom
        u = cross(q0 - p0, r) / denom
    intersect = (denom != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    d = np.minimum.reduce(
        [point_seg(p0, q0, q1), point_seg(p1, q0, q1), point_seg(q0, p0, p1), point_seg(q1, p0, p1)]
    )
    return np.where(intersect, 0.0, d)


def random_route(params: RouteParams, rng: np.random.Generator) -> Route:
    """Draw a self-avoiding street route of ``params.length_m``.

    Streets of random length are joined by left or right turns of random angle; a street that would come
    closer than ``clearance_m`` to an earlier one (other than its neighbour) is redrawn, and the whole
    route is redrawn if no street fits. The first heading is uniform, so the street grid has a random
    orientation. The last street is cut to give the exact length.

    Parameters
    ----------
    params
        Route parameters.
    rng
        Random generator.

    Returns
    -------
    Route

    Raises
    ------
    ConfigError
        Bad parameters, or no self-avoiding route found.
    """
    params.check()
    lo, hi = params.segment_length_range_m
    r = params.corner_radius_m
    for _ in range(_MAX_RESTARTS):
        heading = first_heading = rng.uniform(-np.pi, np.pi)
        vertices = [np.zeros(2)]
        lengths: list[float] = []
        turns: list[float] = []
        total = 0.0
        ok = True
        while total < params.length_m and ok:
            ok = False
            for _attempt in range(12):
                turn = (
                    0.0
                    if not lengths
                    else rng.choice([-1.0, 1.0]) * np.radians(rng.uniform(*params.turn_angle_range_deg))
                )
                length = min(rng.uniform(lo, hi), params.length_m - total)
                new_heading = heading + turn
                end = vertices[-1] + length * np.array([np.cos(new_heading), np.sin(new_heading)])
                if len(vertices) >= 3:
                    q = np.array(vertices)
                    d = segment_distance(vertices[-1], end, q[:-2], q[1:-1])
                    if np.any(d < params.clearance_m):
                        continue
                ok = True
                break
            if not ok:
                break
            if lengths:
                turns.append(turn)
            heading = new_heading
            vertices.append(end)
            lengths.append(length)
            total += length
        if not ok:
            continue
        # A too-short last street cannot hold the second half of the turn before it: merge it.
        while len(lengths) > 1 and lengths[-1] < 0.75 * _TURN_LENGTH_PER_RAD * abs(turns[-1]) * r:
            last = lengths.pop()
            lengths[-1] += last
            turns.pop()
        turn_rad = np.asarray(turns, dtype=float)
        s_turn = np.cumsum(lengths)[:-1]
        return Route(
            heading0_rad=float(first_heading),
            turn_s_m=s_turn,
            turn_rad=turn_rad,
            turn_length_m=_TURN_LENGTH_PER_RAD * np.abs(turn_rad) * r,
            street_width_m=rng.uniform(*params.street_width_range_m, size=len(lengths)),
            length_m=float(sum(lengths)),
        )
    raise ConfigError(f"no self-avoiding route of {params.length_m} m found with these route parameters")
