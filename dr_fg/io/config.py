"""Schema of ``dataset.toml``, the metadata and calibration file of a ``dr-fg/1`` drive.

The file is read with :mod:`tomllib` and validated by pydantic models that forbid unknown keys (they are
usually typos). Every validation fault becomes one :class:`~dr_fg.errors.DataError` line naming the file
and the dotted key, e.g. ``dataset.toml: unknown key 'camera.fxx'``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from dr_fg.errors import DataError
from dr_fg.io.containers import CameraCalibration, Origin

FORMAT = "dr-fg/1"
"""The only ``format`` value this version reads."""

ROTATION_TOL = 1e-6
"""Largest entry of ``R^T R - I`` accepted for the rotation block of ``T_body_camera``."""


class _Section(BaseModel):
    # strict: TOML is typed, so a string where a number belongs is a mistake, not something to coerce.
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


class OriginConfig(_Section):
    """``[origin]``: geodetic origin of the local ENU frame (WGS-84; degrees, metres above the ellipsoid)."""

    lat_deg: float = Field(ge=-90.0, le=90.0)
    lon_deg: float = Field(ge=-180.0, le=180.0)
    height_m: float

    def origin(self) -> Origin:
        return Origin(lat_deg=self.lat_deg, lon_deg=self.lon_deg, height_m=self.height_m)


class GnssConfig(_Section):
    """``[gnss]``: the antenna position in the body frame (x forward, y left, z up), metres."""

    antenna_lever_arm_m: list[float] = Field(min_length=3, max_length=3)


class CameraConfig(_Section):
    """``[camera]``: pinhole-radtan intrinsics in pixels and the body-from-camera extrinsic."""

    model: Literal["pinhole-radtan"]
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fx: float = Field(gt=0.0)
    fy: float = Field(gt=0.0)
    cx: float
    cy: float
    distortion: list[float] = Field(min_length=5, max_length=5)
    T_body_camera: list[list[float]]

    @field_validator("T_body_camera")
    @classmethod
    def _rigid_transform(cls, rows: list[list[float]]) -> list[list[float]]:
        T = np.asarray(rows, dtype=float) if all(len(r) == 4 for r in rows) else None
        if T is None or T.shape != (4, 4):
            raise ValueError("must be a 4x4 matrix written as 4 rows of 4 numbers")
        if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
            raise ValueError(f"last row must be [0, 0, 0, 1], got {T[3].tolist()}")
        R = T[:3, :3]
        err = float(np.max(np.abs(R.T @ R - np.eye(3))))
        if err > ROTATION_TOL or np.linalg.det(R) < 0.0:
            raise ValueError(
                f"rotation block is not a proper rotation (max |R^T R - I| = {err:.2e}, "
                f"det = {np.linalg.det(R):.6f}; need <= {ROTATION_TOL:g} and det = +1)"
            )
        return rows

    @model_validator(mode="after")
    def _principal_point_inside(self) -> CameraConfig:
        if not (0.0 < self.cx < self.width and 0.0 < self.cy < self.height):
            raise ValueError(
                f"principal point ({self.cx}, {self.cy}) lies outside the {self.width}x{self.height} image"
            )
        return self

    def calibration(self) -> CameraCalibration:
        return CameraCalibration(
            width=self.width,
            height=self.height,
            fx=self.fx,
            fy=self.fy,
            cx=self.cx,
            cy=self.cy,
            distortion=np.asarray(self.distortion, dtype=float),
            T_body_camera=np.asarray(self.T_body_camera, dtype=float),
        )


class DatasetConfig(_Section):
    """The whole of ``dataset.toml``.

    ``[gnss]`` is required: the lever arm changes the antenna velocity whenever the car turns, so it is
    never assumed (write ``[0.0, 0.0, 0.0]`` if the antenna sits at the body origin). ``name`` defaults
    to the drive folder's name (the loader fills it in).
    """

    format: Literal["dr-fg/1"]
    name: str | None = None
    origin: OriginConfig | None = None
    gnss: GnssConfig
    camera: CameraConfig | None = None


def _dotted(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _describe(error: dict) -> str:
    key = _dotted(error["loc"])
    kind = error["type"]
    if kind == "extra_forbidden":
        return f"unknown key '{key}'"
    if kind == "missing":
        return f"missing key '{key}'"
    msg = error["msg"].removeprefix("Value error, ")
    where = f"key '{key}'" if key else "file"
    if kind == "value_error":
        return f"{where}: {msg}"
    got = repr(error.get("input"))
    return f"{where}: {msg} (got {got if len(got) <= 60 else got[:57] + '...'})"


def check_calibration(calibration: CameraCalibration, source: Path | None = None) -> None:
    """Raise :class:`DataError` unless a calibration passes the checks that ``dataset.toml``'s
    ``[camera]`` does: positive size and focal lengths, the principal point inside the image, five
    distortion coefficients and a rigid ``T_body_camera``. For a calibration built in code; the loader
    validates the file itself."""

    def plain(x):  # numpy scalars as Python numbers: the strict schema takes what TOML gives
        return x.item() if isinstance(x, np.generic) else x

    raw = {
        "model": "pinhole-radtan",
        **{k: plain(getattr(calibration, k)) for k in ("width", "height", "fx", "fy", "cx", "cy")},
        "distortion": np.asarray(calibration.distortion).tolist(),
        "T_body_camera": np.asarray(calibration.T_body_camera).tolist(),
    }
    try:
        CameraConfig.model_validate(raw)
    except ValidationError as exc:
        faults = "; ".join(_describe(e).removeprefix("file: ") for e in exc.errors())
        raise DataError(f"camera calibration: {faults}", source) from None


def read_dataset_toml(path: str | Path) -> DatasetConfig:
    """Read and validate ``dataset.toml``.

    Parameters
    ----------
    path
        The ``dataset.toml`` file.

    Returns
    -------
    DatasetConfig
        The validated content.

    Raises
    ------
    DataError
        The file is missing, is not TOML, or breaks the schema; one line naming the file and every
        offending key.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError("required file is missing", path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"not valid TOML: {' '.join(str(exc).split())}", path) from None
    try:
        return DatasetConfig.model_validate(raw)
    except ValidationError as exc:
        # Unknown keys first: a typo is the usual cause of the 'missing key' that comes with it.
        errors = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")
        raise DataError("; ".join(_describe(e) for e in errors), path) from None
