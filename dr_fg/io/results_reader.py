"""Read back what a run wrote (a results folder) and the truth a simulated drive carries, for inspection.

A results folder (written by ``dr-fg run``) holds ``run.toml``, one ``trajectory_<method>.tum`` per
method, and optionally ``metrics.json``, ``gnss.npz``, ``states_<name>.npz`` (sensor states estimated by
a method, or by a step several methods share such as ``calibration``) and ``vo_tracks.npz``.
:func:`read_results` reads all of it into one frozen :class:`RunResults`, checking every array's shape
and type against the others; anything malformed raises :class:`~dr_fg.errors.DataError` naming the file
(and the key, row or epoch). A simulated drive's ``truth/`` folder is read by :func:`read_drive_truth`.
"""

from __future__ import annotations

import json
import tomllib
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from dr_fg.errors import DataError
from dr_fg.io.results import read_tum
from dr_fg.trajectory import Trajectory

GNSS_SERIES_FILE = "gnss.npz"
VO_TRACKS_FILE = "vo_tracks.npz"
STATE_FIELDS = (
    "wheel_scale",
    "gyro_bias_radps",
    "gyro_scale_correction",
    "clock_drift_mps",
    "clock_drift_slope_mps2",
)
"""The optional per-epoch series of ``states_<name>.npz`` (beside its time column ``t_s``)."""
_FILTERED_KEYS = {
    "filtered_t_s": (("M",), "f"),
    "filtered_p_enu_m": (("M", 3), "f"),
    "filtered_yaw_rad": (("M",), "f"),
}
# An online smoother's filtered poses (at its M update epochs); read and checked, not plotted.

# gnss.npz: key -> (shape in terms of E epochs and S satellites, kind: "f" float, "b" bool, "i" integer)
_GNSS_KEYS = {
    "t_gps_s": (("E",), "f"),
    "prn": (("S",), "i"),
    "el_rad": (("E", "S"), "f"),
    "az_rad": (("E", "S"), "f"),
    "n_visible": (("E",), "i"),
    "conv_used": (("E", "S"), "b"),
    "conv_excluded": (("E", "S"), "b"),
    "conv_valid": (("E",), "b"),
    "conv_heading_rad": (("E",), "f"),
}
_GNSS_OPTIONAL_KEYS = {
    "tc_accepted": (("E",), "b"),
    "tc_heading_rad": (("E",), "f"),
    "tc_sigma_rad": (("E",), "f"),
    "tc_reason": (("E",), "i"),
    "tc_speed_scale_error": (("E",), "f"),
    "tc_used": (("E", "S"), "b"),
    "tc_excluded": (("E", "S"), "b"),
    "tc_cn0_excluded": (("E", "S"), "b"),
    "joint_rejected": (("E", "S"), "b"),
    "rx_enu_m": (("E", 3), "f"),
    "rx_source": (("E",), "i"),
    "long_pseudorange": (("E", "S"), "b"),
}
_VO_KEYS = {
    "frame_t_s": (("N",), "f"),
    "frame_index": (("M",), "i"),
    "track_id": (("M",), "i"),
    "uv_px": (("M", 2), "f"),
    "inlier": (("M",), "b"),
}
_KIND_NAMES = {"f": "float", "b": "bool", "i": "integer"}


@dataclass(frozen=True)
class GnssSeries:
    """Per GNSS epoch (E,) and GPS satellite column (S,), what the GNSS estimators saw and decided.

    Azimuth is from north, clockwise; elevation and azimuth are NaN where a satellite was not observed.
    ``conv_*`` is the conventional per-epoch Doppler velocity (>= 4 satellites; ``conv_valid``: its heading
    was usable), ``tc_*`` the time-series tightly coupled heading (None when no TC method ran or the run
    did not keep that array): ``tc_sigma_rad`` its 1-sigma and ``tc_speed_scale_error`` the window's
    wheel-speed scale error ``eps`` wherever the window was solved (NaN elsewhere), ``tc_reason`` the
    :class:`dr_fg.staged.tc_heading.TcReason` code of each epoch (0 where accepted),
    ``tc_cn0_excluded`` the signals it left out by their C/N0 (``[tc] nlos_cn0_deficit_db``);
    ``joint_rejected`` (or None) marks measurements a joint method down-weighted as NLOS.
    ``rx_enu_m`` (E, 3) the receiver positions the line of sight was computed from, ENU m, and
    ``rx_source`` their :class:`dr_fg.products.ReceiverPositions` source code (None in runs before them);
    ``long_pseudorange`` (or None) the signals whose Dopplers ``exclude_long_pseudoranges`` left out.
    """

    t_gps_s: np.ndarray
    prn: np.ndarray
    el_rad: np.ndarray
    az_rad: np.ndarray
    n_visible: np.ndarray
    conv_used: np.ndarray
    conv_excluded: np.ndarray
    conv_valid: np.ndarray
    conv_heading_rad: np.ndarray
    tc_accepted: np.ndarray | None = None
    tc_heading_rad: np.ndarray | None = None
    tc_sigma_rad: np.ndarray | None = None
    tc_reason: np.ndarray | None = None
    tc_speed_scale_error: np.ndarray | None = None
    tc_used: np.ndarray | None = None
    tc_excluded: np.ndarray | None = None
    tc_cn0_excluded: np.ndarray | None = None
    joint_rejected: np.ndarray | None = None
    rx_enu_m: np.ndarray | None = None
    rx_source: np.ndarray | None = None
    long_pseudorange: np.ndarray | None = None


@dataclass(frozen=True)
class MethodStates:
    """Sensor states one estimator estimated, at times ``t_s`` (K,) in GPS seconds.

    ``series`` maps a name of :data:`STATE_FIELDS` (wheel scale, gyro bias in rad/s, gyro scale
    correction, receiver clock drift ``c * dtr_dot`` in m/s, its slope in m/s^2) to a (K,) array; only
    the states it estimates.
    """

    t_s: np.ndarray
    series: Mapping[str, np.ndarray]


@dataclass(frozen=True)
class VoTracks:
    """Tracked image features: one row (M,) per feature per frame.

    ``frame_t_s`` (N,) frame times in GPS seconds, ``frame_index`` (M,) the row's frame, ``track_id``
    (M,), ``uv_px`` (M, 2) pixel position (u right, v down), ``inlier`` (M,) kept by the geometry check.
    """

    frame_t_s: np.ndarray
    frame_index: np.ndarray
    track_id: np.ndarray
    uv_px: np.ndarray
    inlier: np.ndarray


@dataclass(frozen=True)
class RunResults:
    """Everything one run wrote.

    Attributes
    ----------
    path : the run folder.
    config : run.toml as a dict.
    drive_path : ``[drive] path`` of run.toml (relative paths are taken from the run folder), or None.
    drive_name : ``[drive] name``, or None.
    methods : the methods of run.toml (``[config] methods``, or a top-level ``methods``), in its order.
    trajectories : method -> :class:`Trajectory` (GPS seconds, ENU of the drive).
    metrics : metrics.json as a dict, or None when the run had no reference.
    gnss : gnss.npz, or None.
    states : name -> :class:`MethodStates`, one per ``states_<name>.npz`` (a method, or a shared step
        such as ``calibration``).
    vo_tracks : vo_tracks.npz, or None.
    """

    path: Path
    config: Mapping
    drive_path: Path | None
    drive_name: str | None
    methods: tuple[str, ...]
    trajectories: Mapping[str, Trajectory]
    metrics: Mapping | None
    gnss: GnssSeries | None
    states: Mapping[str, MethodStates]
    vo_tracks: VoTracks | None


@dataclass(frozen=True)
class BuildingFootprints:
    """Buildings as vertical prisms on the ground (ENU u = 0): ``footprint_enu_m`` (N, 4, 2) corners
    counter-clockwise seen from above, ``height_m`` (N,)."""

    footprint_enu_m: np.ndarray
    height_m: np.ndarray


@dataclass(frozen=True)
class GnssTruth:
    """The simulator's signal path per epoch (E,) and satellite (S,): ``path_class`` (E, S) is one of
    ``dr_fg.sim.raytrace.PATH_*`` (below mask, LOS, NLOS, blocked); ``tracked`` (E, S) the receiver
    reported the satellite."""

    t_gps_s: np.ndarray
    prn: np.ndarray
    path_class: np.ndarray
    tracked: np.ndarray


@dataclass(frozen=True)
class DriveTruth:
    """What a simulated drive's ``truth/`` folder says (each part None when the file is absent)."""

    buildings: BuildingFootprints | None = None
    gnss: GnssTruth | None = None


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise DataError(f"not a readable numpy .npz file ({err})", path) from None


def _check_arrays(
    path: Path, arrays: dict[str, np.ndarray], required: dict, optional: dict | None = None
) -> dict:
    """Check keys, kinds and shapes (symbolic dimensions must agree across keys); return the arrays."""
    optional = optional or {}
    missing = sorted(set(required) - set(arrays))
    if missing:
        raise DataError(f"missing arrays {missing}", path)
    unknown = sorted(set(arrays) - set(required) - set(optional))
    if unknown:
        raise DataError(f"unknown arrays {unknown} (expected {sorted(required) + sorted(optional)})", path)
    dims: dict[str, int] = {}
    for key, value in arrays.items():
        shape, kind = (required | optional)[key]
        ok_kind = {"f": value.dtype.kind in "fiu", "b": value.dtype == bool, "i": value.dtype.kind in "iu"}[
            kind
        ]
        if not ok_kind:
            raise DataError(f"array {key!r} has dtype {value.dtype}, expected {_KIND_NAMES[kind]}", path)
        if value.ndim != len(shape):
            raise DataError(f"array {key!r} has shape {value.shape}, expected {len(shape)} dimensions", path)
        for size, dim in zip(value.shape, shape, strict=True):
            if isinstance(dim, int):
                expected = dim
            else:
                expected = dims.setdefault(dim, size)
            if size != expected:
                raise DataError(
                    f"array {key!r} has shape {value.shape}; its dimension {dim} disagrees with the other "
                    f"arrays ({expected})",
                    path,
                )
    return {k: (v.astype(float) if (required | optional)[k][1] == "f" else v) for k, v in arrays.items()}


def _check_times(path: Path, key: str, t_s: np.ndarray) -> None:
    """Raise unless the time array is finite and strictly increasing (naming the first bad index)."""
    bad = np.flatnonzero(~np.isfinite(t_s))
    if bad.size:
        raise DataError(f"{key} is not finite", path, epoch=int(bad[0]))
    bad = np.flatnonzero(np.diff(t_s) <= 0)
    if bad.size:
        raise DataError(f"{key} does not increase", path, epoch=int(bad[0]) + 1)


def read_gnss_series(path: str | Path) -> GnssSeries:
    """Read a run's ``gnss.npz`` (see :class:`GnssSeries`); raise DataError when malformed."""
    path = Path(path)
    a = _check_arrays(path, _load_npz(path), _GNSS_KEYS, _GNSS_OPTIONAL_KEYS)
    _check_times(path, "t_gps_s", a["t_gps_s"])
    if a["n_visible"].size and a["n_visible"].min() < 0:
        raise DataError("n_visible holds a negative count", path, epoch=int(np.argmin(a["n_visible"])))
    if "tc_reason" in a and "tc_accepted" in a:
        bad = np.flatnonzero((a["tc_reason"] < 0) | ((a["tc_reason"] == 0) != a["tc_accepted"]))
        if bad.size:
            raise DataError(
                "tc_reason must be 0 exactly where tc_accepted is true (a positive code elsewhere)",
                path,
                epoch=int(bad[0]),
            )
    return GnssSeries(**a)


def read_method_states(path: str | Path) -> MethodStates:
    """Read a ``states_<name>.npz`` (see :class:`MethodStates`); raise DataError when malformed."""
    path = Path(path)
    arrays = _load_npz(path)
    spec = {"t_s": (("K",), "f")}
    optional = {name: (("K",), "f") for name in STATE_FIELDS} | _FILTERED_KEYS
    a = _check_arrays(path, arrays, spec, optional)
    _check_times(path, "t_s", a["t_s"])
    series = {k: a[k] for k in STATE_FIELDS if k in a}
    return MethodStates(t_s=a["t_s"], series=MappingProxyType(series))


def read_vo_tracks(path: str | Path) -> VoTracks:
    """Read a run's ``vo_tracks.npz`` (see :class:`VoTracks`); raise DataError when malformed."""
    path = Path(path)
    a = _check_arrays(path, _load_npz(path), _VO_KEYS)
    _check_times(path, "frame_t_s", a["frame_t_s"])
    fi = a["frame_index"]
    bad = np.flatnonzero((fi < 0) | (fi >= a["frame_t_s"].size))
    if bad.size:
        raise DataError(
            f"frame_index {int(fi[bad[0]])} at row {int(bad[0])} is not a frame of frame_t_s", path
        )
    return VoTracks(**a)


def _read_toml(path: Path) -> dict:
    if not path.is_file():
        raise DataError("no run.toml: not a results folder written by `dr-fg run`", path)
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise DataError(f"invalid TOML ({err})", path) from None


def _read_json(path: Path) -> dict:
    try:
        obj = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DataError(f"invalid JSON ({err.msg})", path, row=err.lineno) from None
    if not isinstance(obj, dict):
        raise DataError("expected a JSON object at the top level", path)
    return obj


def _methods(doc: dict, path: Path) -> tuple[str, ...]:
    """The run's methods: ``[config] methods`` (the resolved configuration) or a top-level ``methods``."""
    section = doc.get("config", {})
    found = {
        k: v
        for k, v in (
            ("[config] methods", section.get("methods") if isinstance(section, dict) else None),
            ("methods", doc.get("methods")),
        )
        if v is not None
    }
    if not found:
        raise DataError("no list of methods ('[config] methods' or 'methods')", path)
    if len(found) == 2 and found["methods"] != found["[config] methods"]:
        raise DataError("'methods' and '[config] methods' disagree", path)
    key, methods = next(iter(found.items()))
    if not isinstance(methods, list) or not methods or not all(isinstance(m, str) for m in methods):
        raise DataError(f"expected a non-empty list of method names in {key!r}", path)
    if len(set(methods)) != len(methods):
        raise DataError(f"method listed twice in {key!r}: {methods}", path)
    return tuple(methods)


def _check_metrics(metrics: dict, methods: tuple[str, ...], path: Path) -> None:
    """``methods`` must be an object whose keys are methods of the run (all of them when the drive has a
    reference; none without one), each an object."""
    per_method = metrics.get("methods")
    if not isinstance(per_method, dict):
        raise DataError("expected an object 'methods' with one entry per evaluated method", path)
    for m, entry in per_method.items():
        if m not in methods:
            raise DataError(f"metrics for method {m!r}, which run.toml does not list", path)
        if not isinstance(entry, dict):
            raise DataError(f"metrics of method {m!r} are not an object", path)


def read_results(path: str | Path) -> RunResults:
    """Read a results folder (one run of ``dr-fg run``).

    Parameters
    ----------
    path
        The run folder, the one holding ``run.toml``.

    Returns
    -------
    RunResults
        Trajectories of every method of run.toml, plus the optional metrics, GNSS series, sensor states and
        VO tracks.

    Raises
    ------
    DataError
        No run.toml, a method without its trajectory file, or any malformed file (naming it).
    """
    root = Path(path)
    if not root.is_dir():
        raise DataError("results folder does not exist", root)
    toml_path = root / "run.toml"
    config = _read_toml(toml_path)
    methods = _methods(config, toml_path)
    drive = config.get("drive", {})
    if not isinstance(drive, dict):
        raise DataError("expected a table [drive]", toml_path)
    drive_path = Path(drive["path"]) if "path" in drive else None
    if drive_path is not None and not drive_path.is_absolute():
        drive_path = root / drive_path

    trajectories = {}
    for m in methods:
        tum = root / f"trajectory_{m}.tum"
        if not tum.is_file():
            raise DataError(f"trajectory of method {m!r} is missing (run.toml lists it)", tum)
        trajectories[m] = Trajectory(*read_tum(tum))

    metrics = None
    if (root / "metrics.json").is_file():
        metrics = _read_json(root / "metrics.json")
        _check_metrics(metrics, methods, root / "metrics.json")
    gnss = read_gnss_series(root / GNSS_SERIES_FILE) if (root / GNSS_SERIES_FILE).is_file() else None
    states = {
        f.stem.removeprefix("states_"): read_method_states(f) for f in sorted(root.glob("states_*.npz"))
    }
    vo = read_vo_tracks(root / VO_TRACKS_FILE) if (root / VO_TRACKS_FILE).is_file() else None
    return RunResults(
        path=root,
        config=MappingProxyType(config),
        drive_path=drive_path,
        drive_name=drive.get("name"),
        methods=methods,
        trajectories=MappingProxyType(trajectories),
        metrics=MappingProxyType(metrics) if metrics is not None else None,
        gnss=gnss,
        states=MappingProxyType(states),
        vo_tracks=vo,
    )


def _read_buildings(path: Path) -> BuildingFootprints:
    doc = _read_json(path)
    for key in ("footprint_enu_m", "height_m"):
        if key not in doc:
            raise DataError(f"missing key {key!r}", path)
    try:
        fp = np.asarray(doc["footprint_enu_m"], dtype=float).reshape(-1, 4, 2)
        h = np.asarray(doc["height_m"], dtype=float).reshape(-1)
    except (TypeError, ValueError) as err:
        raise DataError(
            f"footprint_enu_m must be (N, 4, 2) and height_m (N,) numbers ({err})", path
        ) from None
    if fp.shape[0] != h.size:
        raise DataError(f"{fp.shape[0]} footprints but {h.size} heights", path)
    if not (np.isfinite(fp).all() and np.isfinite(h).all()):
        raise DataError("building footprints or heights are not finite", path)
    return BuildingFootprints(footprint_enu_m=fp, height_m=h)


def _read_gnss_truth(path: Path) -> GnssTruth:
    spec = {
        "t_gps_s": (("E",), "f"),
        "prn": (("S",), "i"),
        "path_class": (("E", "S"), "i"),
        "tracked": (("E", "S"), "b"),
    }
    arrays = {k: v for k, v in _load_npz(path).items() if k in spec}  # the rest is the simulator's own
    a = _check_arrays(path, arrays, spec)
    _check_times(path, "t_gps_s", a["t_gps_s"])
    return GnssTruth(**a)


def read_drive_truth(drive_path: str | Path) -> DriveTruth:
    """Read ``<drive>/truth/buildings.json`` and ``<drive>/truth/gnss_truth.npz`` where present.

    Parameters
    ----------
    drive_path
        The drive folder (a recorded drive has no ``truth/``: both parts are then None).

    Raises
    ------
    DataError
        A truth file that is present but malformed.
    """
    truth = Path(drive_path) / "truth"
    b, g = truth / "buildings.json", truth / "gnss_truth.npz"
    return DriveTruth(
        buildings=_read_buildings(b) if b.is_file() else None,
        gnss=_read_gnss_truth(g) if g.is_file() else None,
    )
