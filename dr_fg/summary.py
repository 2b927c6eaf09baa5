"""A short, human-readable summary of a loaded drive (what ``dr-fg info`` shows)."""

from __future__ import annotations

import numpy as np

from dr_fg.io.containers import Drive


def _rate_hz(t_s: np.ndarray) -> float:
    """Median sample rate of a time column, Hz (NaN for fewer than two samples)."""
    return float(1.0 / np.median(np.diff(t_s))) if t_s.size > 1 else float("nan")


def _gaps(gaps: np.ndarray, threshold_s: float, t0: float) -> str:
    """'none', or how many gaps (K, 2) there are, how long they last and where the longest starts (s
    from ``t0``)."""
    if gaps.size == 0:
        return f"none longer than {threshold_s:.2f} s"
    width = gaps[:, 1] - gaps[:, 0]
    k = int(np.argmax(width))
    return (
        f"{width.size} longer than {threshold_s:.2f} s, {width.sum():.2f} s in all; the longest "
        f"{width[k]:.2f} s at {gaps[k, 0] - t0:.1f} s"
    )


def _not_read(counts: dict[str, int]) -> str:
    """The observation file's satellite records left unread, by system, or 'none'."""
    if not counts:
        return "none (every record is GPS with L1 C/A)"
    listed = ", ".join(f"{what} {n}" for what, n in counts.items())
    return f"{listed} (dr-fg reads GPS L1 C/A only)"


def summarize_drive(drive: Drive) -> dict[str, str]:
    """Key figures of a drive as display strings, in a stable order.

    Returns duration (s), the rate of every stream (Hz), GPS satellites with Doppler per epoch
    (min / median / max), the observation records not read (other systems), the CAN log's gaps,
    camera frames and the reference path length (m, horizontal ENU).
    """
    t0 = min(drive.gnss.t_gps_s[0], drive.can.t_s[0])
    t1 = max(drive.gnss.t_gps_s[-1], drive.can.t_s[-1])
    n_sat = np.isfinite(drive.gnss.doppler_hz).sum(axis=1)
    o, eph = drive.origin, drive.ephemerides
    out = {
        "name": drive.name,
        "path": str(drive.path),
        "origin": f"{o.lat_deg:.7f} deg, {o.lon_deg:.7f} deg, {o.height_m:.2f} m",
        "duration": f"{t1 - t0:.1f} s",
        "gnss epochs": f"{drive.gnss.n_epochs} at {_rate_hz(drive.gnss.t_gps_s):.2f} Hz",
        "gps satellites/epoch": f"min {n_sat.min()}, median {np.median(n_sat):g}, max {n_sat.max()}",
        "records not read": _not_read(drive.gnss.records_not_read),
        "ephemeris records": f"{eph.n_records} for {np.unique(eph.prn).size} satellites",
        "can samples": f"{drive.can.t_s.size} at {_rate_hz(drive.can.t_s):.2f} Hz",
        "can gaps": _gaps(drive.can.gaps(), drive.can.gap_threshold_s(), t0),
    }
    if drive.camera is not None:
        cal = drive.camera.calibration
        out["camera frames"] = (
            f"{len(drive.camera)} at {_rate_hz(drive.camera.t_s):.2f} Hz, {cal.width}x{cal.height}"
        )
    else:
        out["camera frames"] = "none"
    if drive.reference is not None:
        ref = drive.reference
        out["reference"] = (
            f"{ref.t_s.size} poses at {_rate_hz(ref.t_s):.2f} Hz, path {ref.path_length_m:.1f} m"
        )
    else:
        out["reference"] = "none"
    return out
