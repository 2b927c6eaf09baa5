"""Input checks shared by the containers and the array functions: a time axis, and the dtype of a
stored array.

A float narrower than 64 bits is refused rather than widened: the digits it lost are gone by the time
it arrives. float32 keeps about 7 significant digits, so GPS seconds (~1.4e9) come 128 s apart and
pseudoranges (~2e7 m) 2 m apart. Each check raises :class:`~dr_fg.errors.DataError`, naming the file
and row where a file is known and the index (epoch) where not.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dr_fg.errors import DataError


def _narrow_float(what: str, values: np.ndarray, path: Path | None) -> DataError:
    """The error for a float array narrower than float64, with the spacing its largest value has."""
    finite = values[np.isfinite(values)]
    largest = np.abs(finite).max() if finite.size else values.dtype.type(1)
    spacing = float(np.spacing(values.dtype.type(largest)))
    return DataError(
        f"{what} is {values.dtype}, which holds values only {spacing:.3g} apart at {float(largest):.6g}; "
        "pass float64",
        path,
    )


def as_float64(what: str, values, path: Path | None = None) -> np.ndarray:
    """``values`` (any shape; NaN allowed) as float64: integers are widened, which is exact, and a
    narrower float is refused, as its lost digits cannot be restored."""
    values = np.asarray(values)
    if values.dtype.kind == "f" and values.dtype.itemsize < 8:
        raise _narrow_float(what, values, path)
    if values.dtype.kind not in "fiu":
        raise DataError(f"{what} must be numbers, got dtype {values.dtype}", path)
    return values.astype(np.float64, copy=False)


def as_times(
    what: str,
    t_s,
    *,
    path: Path | None = None,
    first_row: int | None = None,
    min_size: int = 1,
    order: str = "increasing",
) -> np.ndarray:
    """``t_s`` as a float64 1-D array of finite times in the given order, s.

    Parameters
    ----------
    what : the name of the time axis in the error, e.g. ``"can.csv t"``.
    t_s : (N,) times, s; float64 or integer (integers are exact in float64).
    path : the file the times came from, named in the error.
    first_row : the file row of element 0 (2 for a CSV with one header line); the error then names the
        row, otherwise the index of the offending element as its epoch.
    min_size : the fewest times accepted.
    order : ``"increasing"`` (each time later than the one before) or ``"non-decreasing"``.

    Returns
    -------
    (N,) float64 array (``t_s`` itself when it is one).
    """
    t = as_float64(what, t_s, path)
    if t.ndim != 1 or t.size < min_size:
        raise DataError(f"{what}: expected a 1-D time axis of at least {min_size}, got shape {t.shape}", path)

    def where(i: int) -> dict:
        return {"row": i + first_row} if first_row is not None else {"epoch": i}

    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(f"{what}: time is not finite", path, **where(int(bad[0])))
    step = np.diff(t)
    bad = np.flatnonzero({"increasing": step <= 0, "non-decreasing": step < 0}[order])
    if bad.size:
        i = int(bad[0]) + 1
        verb = "does not increase" if order == "increasing" else "decreases"
        raise DataError(f"{what}: time {verb} ({float(t[i - 1])!r} then {float(t[i])!r})", path, **where(i))
    return t


def require_float64(what: str, values: np.ndarray, path: Path | None = None) -> None:
    """Raise unless ``values`` is a float64 array: a container built by hand stores what the loader
    stores."""
    values = np.asarray(values)
    if values.dtype == np.float64:
        return
    if values.dtype.kind == "f":
        raise _narrow_float(what, values, path)
    raise DataError(f"{what} is {values.dtype}; store float64 (values.astype(np.float64))", path)


def require_integer(what: str, values: np.ndarray, path: Path | None = None) -> None:
    """Raise unless ``values`` is an integer array (PRNs, health words, issue numbers)."""
    values = np.asarray(values)
    if values.dtype.kind not in "iu":
        raise DataError(f"{what} must be integers, got dtype {values.dtype}", path)


def check_time(t_s: np.ndarray, path: Path | None, what: str, first_row: int | None = 2) -> None:
    """Raise unless ``t_s`` is a float64, finite, strictly increasing 1-D array.

    ``first_row`` is the file row of element 0 (2 for a CSV with one header line), so the error can name
    the offending row; None names its index as the epoch instead (a RINEX file has no row per epoch).
    """
    require_float64(what, t_s, path)
    as_times(what, t_s, path=path, first_row=first_row)


COMPASS_YAW_HINT = "it is a heading clockwise from north (a compass heading): write yaw_deg = 90 - heading"
"""What :func:`check_yaw_follows_course` adds for a ``yaw_deg`` column that holds a compass heading."""


def check_yaw_follows_course(
    what: str,
    t_s: np.ndarray,
    yaw_rad,
    path: Path | None,
    *,
    swapped_hint: str,
    v_en_mps=None,
    p_en_m=None,
    min_speed_mps: float = 2.0,
    max_deg: float = 20.0,
) -> None:
    """Raise :class:`DataError` unless a car's yaw follows its direction of travel while it moves: the
    median of ``|wrap(yaw - atan2(vn, ve))|`` over the samples faster than ``min_speed_mps`` within
    ``max_deg`` (a car's sideslip is a few degrees; reversing is rare). Yaw is the ENU yaw, from east
    counter-clockwise (rad, (N,) at ``t_s``); the travel is the velocity ``v_en_mps`` (N, 2) east and
    north, or where that is None the rate of the positions ``p_en_m`` (N, 2), m.

    Where the yaw reflected about north-east (``90 deg - yaw``) follows the travel instead, the angle
    was written in the other convention, and the error adds ``swapped_hint``, which says how to mend it
    in the caller's column. Nothing is checked without a moving sample."""
    from dr_fg.frames import wrap_angle  # frames imports the containers, which import this module

    t, yaw = np.asarray(t_s, dtype=float), np.asarray(yaw_rad, dtype=float)
    if v_en_mps is not None:
        v = np.asarray(v_en_mps, dtype=float)
    elif t.size >= 2:
        v = np.gradient(np.asarray(p_en_m, dtype=float), t, axis=0)
    else:
        return
    moving = np.hypot(v[:, 0], v[:, 1]) > min_speed_mps
    if not moving.any():
        return
    course = np.arctan2(v[moving, 1], v[moving, 0])
    off = float(np.degrees(np.median(np.abs(wrap_angle(yaw[moving] - course)))))
    if off <= max_deg:
        return
    swapped = float(np.degrees(np.median(np.abs(wrap_angle(np.pi / 2 - yaw[moving] - course)))))
    hint = f"; {swapped_hint}" if swapped <= max_deg else ""
    raise DataError(
        f"{what} disagrees with the direction of travel by a median {off:.1f} deg over {int(moving.sum())} "
        f"moving samples (yaw is from east, counter-clockwise){hint}",
        path,
    )
