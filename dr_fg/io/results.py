"""Writers (and the TUM reader) for what a run produces: trajectories, metrics, configuration, run folder.

TUM trajectory lines are ``t x y z qx qy qz qw``: time in seconds, position in the drive's ENU frame in
metres, orientation ``R_enu_body`` as a unit quaternion (Hamilton, scalar last), one space between fields
so evo reads the file as it is.
"""

from __future__ import annotations

import json
import math
from datetime import datetime
from pathlib import Path

import numpy as np
import tomli_w
from scipy.spatial.transform import Rotation

from dr_fg.errors import DataError
from dr_fg.io.tables import parse_numeric, read_lines

TUM_FIELDS = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")
QUAT_NORM_TOL = 1e-3
"""Largest | |q| - 1 | accepted when reading a TUM file (files written with 4 decimals stay inside)."""
ROTATION_TOL = 1e-6
"""Largest entry of ``R^T R - I`` accepted by :func:`write_tum`."""


def write_tum(path: str | Path, t_s: np.ndarray, p_enu_m: np.ndarray, R_enu_body: np.ndarray) -> None:
    """Write a trajectory as a TUM file.

    Parameters
    ----------
    path
        Output file (its folder must exist).
    t_s
        (N,) pose times, GPS seconds, strictly increasing; written with 9 decimals.
    p_enu_m
        (N, 3) positions in the ENU frame, m; written with 6 decimals.
    R_enu_body
        (N, 3, 3) body-to-ENU rotations; written as unit quaternions with ``qw >= 0``.

    Raises
    ------
    ValueError
        No poses, shapes disagree, a value is not finite, time does not increase, or a matrix is not a
        rotation.
    """
    t_s = np.asarray(t_s, dtype=float)
    p = np.asarray(p_enu_m, dtype=float)
    R = np.asarray(R_enu_body, dtype=float)
    n = t_s.size
    if n == 0:
        raise ValueError("no poses to write")
    if t_s.shape != (n,) or p.shape != (n, 3) or R.shape != (n, 3, 3):
        raise ValueError(f"shapes t {t_s.shape}, p {p.shape}, R {R.shape}: expected (N,), (N, 3), (N, 3, 3)")
    if not (np.isfinite(t_s).all() and np.isfinite(p).all() and np.isfinite(R).all()):
        raise ValueError("trajectory holds NaN or inf")
    if np.any(np.diff(t_s) <= 0):
        raise ValueError(f"time does not increase at pose {int(np.flatnonzero(np.diff(t_s) <= 0)[0]) + 1}")
    ortho = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max()
    if ortho > ROTATION_TOL or np.any(np.linalg.det(R) < 0.0):
        raise ValueError(f"R_enu_body is not a rotation (max |R^T R - I| = {ortho:.2e})")
    q = Rotation.from_matrix(R).as_quat()  # (x, y, z, w)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0.0] *= -1.0  # q and -q are one rotation; fix the sign so files compare line by line
    np.savetxt(path, np.column_stack([t_s, p, q]), fmt=["%.9f"] + ["%.6f"] * 3 + ["%.9f"] * 4, delimiter=" ")


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read any TUM trajectory file (``t x y z qx qy qz qw`` separated by whitespace).

    Blank lines and lines starting with ``#`` are skipped; error rows are 1-based file lines.

    Parameters
    ----------
    path
        The TUM file.

    Returns
    -------
    t_s : (N,) time, s.
    p_enu_m : (N, 3) position, m (in whatever frame the file was written; ENU for this project's files).
    R_enu_body : (N, 3, 3) rotations from the (normalised) quaternions.

    Raises
    ------
    DataError
        Missing or empty file, a line without 8 numbers, NaN/inf, a quaternion far from unit length, or a
        time that does not increase; naming the file and row.
    """
    path = Path(path)
    lines = read_lines(path)
    keep = [i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if not keep:
        raise DataError("no poses in the file", path)
    rows = np.asarray(keep) + 1
    values = parse_numeric(
        [lines[i] for i in keep], rows, path, names=TUM_FIELDS, cols=range(8), n_fields=8, delimiter=None
    )
    t_s, p, q = values[:, 0], values[:, 1:4], values[:, 4:]
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUAT_NORM_TOL)
    if bad.size:
        i = int(bad[0])
        raise DataError(f"quaternion norm {norm[i]:.6f} is not 1", path, row=int(rows[i]))
    bad = np.flatnonzero(np.diff(t_s) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise DataError(
            f"time does not increase ({float(t_s[i - 1])!r} then {float(t_s[i])!r})", path, row=int(rows[i])
        )
    return t_s, p, Rotation.from_quat(q / norm[:, None]).as_matrix()


def _plain(obj, where: str):
    """``obj`` with numpy values turned into Python ones and non-finite floats into None."""
    if isinstance(obj, dict):
        return {_plain_key(k, where): _plain(v, f"{where}.{k}") for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind == "f":
            out = obj.astype(object)
            out[~np.isfinite(obj)] = None
            return out.tolist()
        return _plain(obj.tolist(), where)
    if isinstance(obj, np.generic):
        return _plain(obj.item(), where)
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, bool | int | str):
        return obj
    raise TypeError(f"{where}: cannot write a {type(obj).__name__}")


def _plain_key(key, where: str):
    key = key.item() if isinstance(key, np.generic) else key
    if not isinstance(key, str | int | bool):
        raise TypeError(f"{where}: key {key!r} is not a string or integer")
    return key


def write_json(path: str | Path, obj) -> None:
    """Write ``obj`` as JSON (indented, valid JSON: NaN and inf are written as ``null``).

    Parameters
    ----------
    path
        Output file.
    obj
        Nested dicts, lists and tuples of str, int, float, bool, None, :class:`~pathlib.Path`, numpy
        scalars and numpy arrays (written as nested lists).

    Raises
    ------
    TypeError
        A value of another type, naming where it sits.
    """
    text = json.dumps(_plain(obj, "$"), indent=2, allow_nan=False)
    Path(path).write_text(text + "\n")


def _toml_plain(obj, where: str):
    """Like :func:`_plain`, but TOML has no null: None in a table means 'not set' and is left out."""
    if isinstance(obj, dict):
        return {str(k): _toml_plain(v, f"{where}.{k}") for k, v in obj.items() if v is not None}
    if isinstance(obj, list | tuple | np.ndarray):
        items = obj.tolist() if isinstance(obj, np.ndarray) else obj
        if any(v is None for v in items):
            raise TypeError(f"{where}: TOML arrays cannot hold None")
        return [_toml_plain(v, f"{where}[{i}]") for i, v in enumerate(items)]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, bool | int | float | str | datetime):
        return obj
    raise TypeError(f"{where}: cannot write a {type(obj).__name__}")


def write_toml(path: str | Path, data: dict) -> None:
    """Write a dict as TOML (e.g. the resolved configuration of a run).

    Parameters
    ----------
    path
        Output file.
    data
        Nested dicts of TOML-representable values; numpy scalars/arrays and paths are converted, keys
        whose value is None are left out (TOML has no null).

    Raises
    ------
    TypeError
        A value TOML cannot hold, naming where it sits.
    """
    Path(path).write_text(tomli_w.dumps(_toml_plain(data, "$")))


def make_run_dir(out_root: str | Path, stamp: datetime | None = None) -> Path:
    """Create a fresh run folder ``<out_root>/YYYYmmdd-HHMMSS`` (``-2``, ``-3``, ... when taken).

    Parameters
    ----------
    out_root
        Parent folder, created if needed.
    stamp
        Time to name the folder by; default now (local time).

    Returns
    -------
    Path
        The new, empty folder.
    """
    root = Path(out_root)
    root.mkdir(parents=True, exist_ok=True)
    base = (stamp or datetime.now()).strftime("%Y%m%d-%H%M%S")
    for k in range(1, 10_000):
        run = root / (base if k == 1 else f"{base}-{k}")
        try:
            run.mkdir()  # atomic: two runs started in the same second never share a folder
        except FileExistsError:
            continue
        return run
    raise FileExistsError(f"{root}: no free run folder name for {base}")


def write_run_arrays(out_dir: str | Path, arrays: dict[str, dict[str, np.ndarray]]) -> None:
    """Write each group of per-epoch arrays as ``<out_dir>/<stem>.npz`` (uncompressed numpy archive)."""
    for stem, group in arrays.items():
        np.savez(Path(out_dir) / f"{stem}.npz", **{k: np.asarray(v) for k, v in group.items()})


VELOCITY_COLUMNS = ("t", "ve_mps", "vn_mps", "vu_mps", "clock_drift_mps", "n_used", "n_excluded")


def write_velocity_csv(path: str | Path, velocity) -> None:
    """Write conventional Doppler velocity fixes as CSV, one row per epoch.

    Columns ``t`` (GPS s), ``ve_mps, vn_mps, vu_mps`` (ENU at the receiver, m/s; empty where no fix),
    ``clock_drift_mps`` (c times the receiver clock drift, m/s), ``n_used``, ``n_excluded``.
    """
    v = velocity
    cols = [v.t_gps_s, v.v_enu_mps[:, 0], v.v_enu_mps[:, 1], v.v_enu_mps[:, 2], v.clock_drift_mps]
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(",".join(VELOCITY_COLUMNS) + "\n")
        for row in zip(*cols, v.n_used, v.n_excluded, strict=True):
            t, *vals = row[:5]
            num = ",".join("" if not np.isfinite(x) else f"{x:.4f}" for x in vals)
            f.write(f"{t:.3f},{num},{int(row[5])},{int(row[6])}\n")


def write_figures(out_dir: str | Path, figures: dict, *, dpi: int) -> list[Path]:
    """Save matplotlib figures as ``<out_dir>/<stem>.png`` (folder created); returns the paths in order."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for stem, fig in figures.items():
        path = out / f"{stem}.png"
        fig.savefig(path, dpi=dpi)
        paths.append(path)
    return paths
