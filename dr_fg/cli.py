"""The ``dr-fg`` command line: a thin layer over the library.

Every command turns a known error (:class:`~dr_fg.errors.DrFgError`) into one line on stderr and exit
status 1; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Annotated

import typer

from dr_fg import __version__
from dr_fg.errors import ConfigError, DataError, DrFgError

app = typer.Typer(
    name="dr-fg",
    help="Dead reckoning for road vehicles in urban canyons: camera, CAN wheel speed and gyro, GPS Doppler.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def known_errors(fn):
    """Print a DrFgError, or a file that cannot be read or written, as one line and exit 1."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except DrFgError as err:
            typer.echo(f"dr-fg: error: {err}", err=True)
            raise typer.Exit(1) from None
        except OSError as err:
            if err.filename is None:
                raise
            typer.echo(f"dr-fg: error: {err.filename}: {err.strerror or err}", err=True)
            raise typer.Exit(1) from None

    return wrapper


def _version(value: bool) -> None:
    if value:
        typer.echo(f"dr-fg {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """dr-fg: dead reckoning for road vehicles in urban canyons."""


@app.command()
@known_errors
def info(
    drive: Annotated[Path, typer.Argument(help="Drive folder in the dr-fg/1 format.")],
    verify_images: Annotated[bool, typer.Option(help="Decode every camera image to check it.")] = True,
) -> None:
    """Summarise a drive: duration, stream rates, satellites per epoch, CAN gaps, camera frames, path
    length; then the CAN log against the Doppler fixes (units, signs, time offset) and the C/N0 against
    elevation (signals likely reflected)."""
    from dr_fg.io import load_drive
    from dr_fg.pipeline import RunConfig, can_checks
    from dr_fg.products import gnss_products, receiver_positions
    from dr_fg.summary import summarize_drive

    loaded = load_drive(drive, verify_images=verify_images)
    summary = summarize_drive(loaded)
    width = max(len(k) for k in summary)
    for key, value in summary.items():
        typer.echo(f"{key:<{width}}  {value}")
    try:
        rx = receiver_positions(loaded.gnss, loaded.ephemerides)
    except DataError as err:  # no Doppler fixes to judge the CAN log by; the streams are listed above
        typer.echo(f"{'can vs doppler':<{width}}  not checked: {err}")
        return
    gnss = gnss_products(loaded.gnss, loaded.ephemerides, loaded.origin, rx=rx)  # raises on a Doppler fault
    units, timing = can_checks(loaded, gnss, RunConfig())  # raises on a wrong sign or unit
    for key, value in (
        ("doppler vs orbits", _doppler_text(gnss.doppler_fit)),
        ("can vs doppler", _units_text(units)),
        ("can time offset", _timing_text(timing, loaded.can)),
        ("c/n0 vs elevation", _cn0_text(gnss)),
        ("receiver fixes", _fixes_text(gnss.rx)),
    ):
        typer.echo(f"{key:<{width}}  {value}")


SCATTERED_FIXES_SHARE = 0.1
"""``dr-fg info`` suggests the dead-reckoned receiver track when more than this share of the fixes lie
off their running median (the robust track's outliers; 58 % on the simulated demo drive)."""


def _doppler_text(fit) -> str:
    """The Doppler's slope against the satellites' own range rates (:mod:`dr_fg.gnss.doppler_check`)."""
    if fit.n_epochs == 0:
        return "not checked (no epoch with three Dopplers)"
    return (
        f"slope {fit.slope:.3f} against the satellites' range rates (1 for a Doppler as RINEX defines it), "
        f"R² {fit.r2:.4f} over {fit.n_epochs} epochs"
    )


def _fixes_text(rx) -> str:
    """How many single-point fixes the robust track for the line of sight turned away as outliers."""
    from dr_fg.products import TRACK_MAX_DEVIATION_M, TRACK_WINDOW_S

    if rx.fix_ecef_m is None:
        return "static: the observation header's APPROX POSITION"
    n_fix, n_off = len(rx.source) - rx.n_held, rx.n_rejected
    share = 100 * n_off / max(n_fix, 1)
    text = (
        f"{n_fix} epochs with a fix, {n_off} ({share:.0f} %) more than {TRACK_MAX_DEVIATION_M:g} m off "
        f"their {TRACK_WINDOW_S:g} s median"
    )
    if n_off > SCATTERED_FIXES_SHARE * n_fix:
        text += ' (NLOS pseudoranges: receiver_track = "dead-reckoning" takes the line of sight from the '
        text += "dead reckoning instead, and exclude_long_pseudoranges = true leaves the reflected signals "
        text += "it finds out of the TC heading and the joint graph)"
    return text


def _cn0_text(gnss) -> str:
    """The direct-signal C/N0 template of the drive's signals above the TC heading's elevation mask, and
    how many lie further below it than the TC heading's suggested ``nlos_cn0_deficit_db``."""
    import numpy as np

    from dr_fg.errors import EstimationError
    from dr_fg.gnss.cn0_template import learn_los_cn0_template
    from dr_fg.staged.tc_heading import TcHeadingConfig

    cfg, cn0, el = TcHeadingConfig(), gnss.obs.cn0_dbhz, gnss.el_rad
    with np.errstate(invalid="ignore"):
        use = np.isfinite(cn0) & (el >= np.radians(cfg.elevation_mask_deg)) & (cn0 >= cfg.min_cn0_dbhz)
    try:
        tpl = learn_los_cn0_template(cn0[use], el[use])
    except EstimationError as err:
        return f"no template: {err}"
    weak = int(tpl.weaker_than(cn0[use], el[use], SUGGESTED_CN0_DEFICIT_DB).sum())
    return (
        f"direct signals {tpl.cn0_dbhz[0]:.1f} dB-Hz at {tpl.el_deg[0]:.0f} deg to {tpl.cn0_dbhz[-1]:.1f} at "
        f"{tpl.el_deg[-1]:.0f} deg; {weak} of {use.sum()} signals ({100 * weak / use.sum():.0f} %) more than "
        f"{SUGGESTED_CN0_DEFICIT_DB:g} dB below, likely reflected ([tc] nlos_cn0_deficit_db leaves them out)"
    )


SUGGESTED_CN0_DEFICIT_DB = 6.0
"""``dr-fg info`` counts the signals this far below the direct-signal C/N0 template (README: the real
ESBC00DNK station's weakest direct signal lies 5.4 dB below)."""


def _units_text(units) -> str:
    yaw = (
        f"Doppler heading turns {units.yaw_ratio:.3f} x the yaw rate's over {units.yaw_ratios.size} pairs"
        if units.yaw_ratios.size
        else "no turn between fixes"
    )
    speed = (
        f"Doppler speed {units.speed_ratio:.3f} x the wheel's over {units.speed_ratios.size} fixes"
        if units.speed_ratios.size
        else "no moving fix"
    )
    return f"{yaw}; {speed}"


def _timing_text(timing, can) -> str:
    if timing.turn_offset_s.size == 0:
        return "not determined (no turn with enough fixes)"
    verdict = "significant" if timing.significant() else "not significant"
    text = (
        f"{1e3 * timing.offset_s:+.0f} +- {1e3 * timing.sigma_s:.0f} ms late "
        f"({timing.turn_offset_s.size} turns, {verdict})"
    )
    if timing.significant():
        text += f"; or {_lever_text(timing.lever_x_equivalent_m(can.t_s, can.wheel_speed_mps))}"
    return text


def _lever_text(lever_x_m: float) -> str:
    """The antenna lever-arm error that looks like a CAN time offset in the turns."""
    return f"the antenna about {lever_x_m:+.2f} m further ahead than dataset.toml's lever arm says"


@app.command("gnss-velocity")
@known_errors
def gnss_velocity(
    drive: Annotated[Path | None, typer.Argument(help="Drive folder (or give --obs and --nav).")] = None,
    obs: Annotated[Path | None, typer.Option(help="RINEX observation file.")] = None,
    nav: Annotated[Path | None, typer.Option(help="RINEX GPS navigation file.")] = None,
    out: Annotated[Path, typer.Option(help="Output CSV, one row per epoch.")] = Path("gnss_velocity.csv"),
) -> None:
    """Conventional Doppler velocity (>= 4 satellites) per epoch, written as CSV."""
    from dr_fg.io import load_drive, read_nav, read_obs
    from dr_fg.io.results import write_velocity_csv
    from dr_fg.products import conventional_velocity

    if drive is not None and (obs or nav):
        raise ConfigError("give either DRIVE or --obs and --nav, not both")
    if drive is not None:
        loaded = load_drive(drive)
        observations, ephemerides = loaded.gnss, loaded.ephemerides
    elif obs is not None and nav is not None:
        observations, ephemerides = read_obs(obs), read_nav(nav)
    else:
        raise ConfigError("give a DRIVE folder, or both --obs and --nav")
    velocity = conventional_velocity(observations, ephemerides)
    write_velocity_csv(out, velocity)
    n_ok = int(velocity.valid.sum())
    typer.echo(f"{out}: {velocity.t_gps_s.size} epochs, {n_ok} with a velocity (>= 4 satellites)")


@app.command()
@known_errors
def simulate(
    out: Annotated[Path, typer.Option(help="Drive folder to create.")],
    scenario: Annotated[str, typer.Option(help="shinjuku (high-rise canyon) or open-sky.")] = "shinjuku",
    seed: Annotated[int, typer.Option(help="Random seed; the same seed gives identical files.")] = 0,
    length_m: Annotated[float | None, typer.Option(help="Course length, m (default 500).")] = None,
    camera_scale: Annotated[float, typer.Option(help="Image size relative to 1280x960.")] = 1.0,
    trajectory: Annotated[Path | None, typer.Option(help="Drive along this trajectory file.")] = None,
    nav: Annotated[Path | None, typer.Option(help="Real RINEX nav file instead of the nominal one.")] = None,
    no_camera: Annotated[bool, typer.Option("--no-camera", help="Skip rendering images.")] = False,
    camera_focal_error: Annotated[
        float, typer.Option(help="Focal-length calibration error written to dataset.toml (0.005: 0.5 %).")
    ] = 0.0,
    gyro_scale_error: Annotated[
        float, typer.Option(help="Scale-factor error of the CAN yaw rate (0.01: it reads 1 % high).")
    ] = 0.0,
    antenna_lever_arm: Annotated[
        str | None,
        typer.Option(help="GNSS antenna in the body frame, 'x,y,z' in m (default 0,0,1.5)."),
    ] = None,
    can_latency: Annotated[
        float, typer.Option(help="How late the CAN stamps run against GPS time, s (0.05: 50 ms).")
    ] = 0.0,
    gnss_rate: Annotated[float, typer.Option(help="GNSS observation rate, Hz (0.2-50).")] = 20.0,
) -> None:
    """Simulate an urban-canyon drive in the dr-fg/1 format."""
    from dr_fg.sim import simulate as run_simulation

    path = run_simulation(
        scenario,
        out,
        seed=seed,
        length_m=length_m,
        camera_scale=camera_scale,
        trajectory=trajectory,
        nav=nav,
        camera=not no_camera,
        camera_focal_error=camera_focal_error,
        gyro_scale_error=gyro_scale_error,
        antenna_lever_arm_m=None if antenna_lever_arm is None else antenna_lever_arm.split(","),
        can_latency_s=can_latency,
        gnss_rate_hz=gnss_rate,
    )
    typer.echo(f"wrote {path}")


def _parse_methods(text: str) -> tuple[str, ...]:
    """Method names from a comma-separated list (``all`` is resolved against the drive by the run)."""
    return tuple(m.strip() for m in text.split(",") if m.strip())


def config_values(path: Path | None) -> dict:
    """Run settings from a TOML file: RunConfig fields at the top level, or a run.toml's [config]."""
    import tomllib

    from dr_fg.errors import ConfigError

    if path is None:
        return {}
    try:
        values = tomllib.loads(path.read_text())
    except OSError as err:
        raise ConfigError(f"{path}: cannot read the configuration ({err.strerror})") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML ({err})") from None
    return values.get("config", values) if "dr_fg_version" in values else values


def _run(
    drive: Path,
    methods: tuple[str, ...] | None,
    out: Path,
    config_file: Path | None = None,
    no_vo: bool = False,
):
    """Run the pipeline with progress bars and print the results table."""
    from rich.progress import Progress as Bars

    from dr_fg.errors import ConfigError
    from dr_fg.pipeline import ALL, Pipeline, RunConfig

    values = config_values(config_file)
    if methods is not None:
        values["methods"] = methods
    values.setdefault("methods", (ALL,))
    if no_vo:
        graph = values.setdefault("graph", {})
        graph.setdefault("camera", {})["enabled"] = False
    try:
        config = RunConfig.build(**values)
    except ConfigError as err:
        raise (ConfigError(f"{config_file}: {err}") if config_file is not None else err) from None
    with Bars(transient=True) as bars:
        tasks: dict[str, int] = {}

        def progress(step: str, i: int, n: int) -> None:
            if step not in tasks:
                tasks[step] = bars.add_task(step, total=n)
            bars.update(tasks[step], completed=i + 1)

        output = Pipeline(drive, config, progress=progress).run(out)
    _print_table(output.metrics)
    typer.echo(f"results: {output.out_dir}")
    return output


# A mounting found this far (deg) from the dataset's is worth a line under the table: with an exact
# mounting the VO's crab angle came out at 0.12 deg on the CLI test's 120 m drive at 160 x 120, and a
# joint graph holding the mounting fixed is already hurt by 0.08 deg (README, miscalibrated camera).
MOUNTING_NOTE_DEG = 0.2


# A focal length found this far (%) from the dataset's is worth a line under the table: on the ten
# exactly calibrated seeds the joint graph's estimates stayed within 0.23 % of it (README).
FOCAL_NOTE_PCT = 0.3


def _fmt(value, spec: str) -> str:
    """A figure for the table; n/a where it has no value (a drive shorter than one 100 m piece)."""
    return "n/a" if value is None else format(value, spec)


def _print_table(metrics: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"drive {metrics['drive']['name']}")
    for col in ("method", "error / 100 m [m]", "final error [m]", "heading RMS [deg]"):
        table.add_column(col, justify="right" if col != "method" else "left")
    scored = metrics.get("methods", {})
    for name in metrics.get("diagnostics", scored):  # every method that ran, scored or not
        m = scored.get(name)
        if m is None:
            table.add_row(name, "no reference", "", "")
            continue
        if "error" in m:
            table.add_row(name, m["error"], "", "")
            continue
        table.add_row(
            name,
            _fmt(m["error_per_100m_m"], ".3f"),
            _fmt(m["final_error_m"], ".2f"),
            _fmt(m["heading_rms_deg"], ".2f"),
        )
    console = Console()
    console.print(table)
    for source, per_n in metrics.get("availability", {}).items():
        cells = ", ".join(
            f"{n}: {100 * v['fraction']:.0f}%" for n, v in per_n.items() if v["epochs"] and int(n) > 0
        )
        console.print(f"heading availability ({source}) by visible satellites: {cells}")
    diagnostics = metrics.get("diagnostics", {})
    notes = _reference_notes(metrics) + _skipped_notes(metrics) + _mounting_notes(diagnostics)
    notes += _focal_notes(diagnostics)
    notes += _calibration_notes(metrics)
    for line in notes + _timing_notes(metrics) + _camera_clock_notes(metrics) + _gap_notes(metrics):
        console.print(line, markup=False)  # notes name config sections in [brackets]


def _reference_notes(metrics: dict) -> list[str]:
    """A line when methods ran on a drive without reference.csv (nothing to score them against)."""
    if not metrics.get("diagnostics") or "reference_path_length_m" in metrics["drive"]:
        return []
    return [
        "note: the drive has no reference.csv: the trajectories are written, not scored "
        "(dr-fg evaluate scores TUM files against a drive that has one)"
    ]


def _skipped_notes(metrics: dict) -> list[str]:
    """A line per reason for the methods that 'all' left out on this drive."""
    by_reason: dict[str, list[str]] = {}
    for name, reason in metrics.get("skipped_methods", {}).items():
        by_reason.setdefault(reason, []).append(name)
    return [f"note: not run: {', '.join(names)} ({reason})" for reason, names in by_reason.items()]


def _gap_notes(metrics: dict) -> list[str]:
    """A line when the CAN log has gaps (the methods interpolate across them)."""
    gaps = metrics.get("can_gaps")
    if not gaps or not gaps["count"]:
        return []
    return [
        f"note: can.csv has {gaps['count']} gap(s) longer than {gaps['threshold_s']:.2f} s "
        f"({gaps['total_s']:.2f} s in all, the longest {gaps['longest_s']:.2f} s from t = "
        f"{gaps['longest_start_t_s']:.2f}); every method interpolates the wheel speed and yaw rate "
        "across them"
    ]


def _timing_notes(metrics: dict) -> list[str]:
    """A line when CAN stamps were moved, or when they run significantly late (or early) and were not."""
    timing = metrics.get("can_timing")
    if not timing:
        return []
    applied = timing["applied_offset_s"]
    if applied:
        return [f"note: the CAN stamps were moved {-1e3 * applied:+.0f} ms (can_time_offset)"]
    if timing["significant"]:
        return [
            f"note: the CAN stamps run {1e3 * timing['estimated_offset_s']:+.0f} +- "
            f"{1e3 * timing['estimated_sigma_s']:.0f} ms late against the Doppler headings in "
            f"{len(timing['turns'])} turns; correct can.csv's times, or set can_time_offset = 'estimate' "
            f"(or the offset in s) in a --config file. The same would come from "
            f"{_lever_text(timing['lever_x_equivalent_m'])}"
        ]
    return []


CAMERA_LAG_NOTE_S = 0.05
"""A camera clock lag below a second is noted from this size up (at 0.3 rad/s, 0.9 deg of yaw between
a frame and the gyro), where it fits clearly better than the stamps (1.5 times)."""


def _camera_clock_notes(metrics: dict) -> list[str]:
    """A line when the frame stamps were moved, or when they run a sub-second lag off the CAN's that
    fits clearly better than the stamps (seconds off stop the run)."""
    clock = metrics.get("camera_clock")
    if not clock:
        return []
    if clock["applied_offset_s"]:
        how = ", estimated from the images' turns" if clock["estimate"] else ""
        out = clock["n_frames_left_out"]
        left = f"; {out} frame(s) it moved past the CAN log's ends left out" if out else ""
        moved = -clock["applied_offset_s"]
        return [f"note: the frame stamps were moved {moved:+.3f} s (camera_time_offset{how}){left}"]
    lag, best, stamped = clock["lag_s"], clock["mismatch_degps"], clock["mismatch_as_stamped_degps"]
    if lag is None or abs(lag) < CAMERA_LAG_NOTE_S or not stamped >= 1.5 * best:
        return []
    return [
        f"note: the camera's frames match the gyro best {1e3 * lag:+.0f} ms from their stamps (mean "
        f"mismatch {best:.2f} against {stamped:.2f} deg/s as stamped); correct camera/frames.csv's times, "
        "or give camera_time_offset in s in a --config file"
    ]


# A fit locked out by its own history turns away nearly every late reference (Nagoya, 19 minutes: the
# gyro-bias fit 750 of the last 750); an urban drive's reflections alone turn away far fewer.
LOCKOUT_SHARE = 0.5
LOCKOUT_MIN_REJECTED = 20


def _calibration_notes(metrics: dict) -> list[str]:
    """A line for each staged calibration that found too few references (its metrics entry is the
    reason instead of a number): the staged methods then use that CAN stream uncorrected. A line for
    each fit that turned away most of its late references (locked out by its own history)."""
    cal = metrics.get("calibration", {})
    notes = []
    for key, what, stream in (
        ("wheel_scale", "wheel scale", "speed"),
        ("gyro_bias_radps", "gyro bias", "yaw rate"),
    ):
        if isinstance(cal.get(key), str):
            refined = key == "wheel_scale" and cal.get("wheel_scale_tc") is not None
            uses = "the scale the TC windows give (below)" if refined else f"the CAN {stream} as it is"
            notes.append(f"note: the staged {what} is {cal[key]}; the staged methods use {uses}")
    for key, what, remedy in (
        ("wheel_scale", "wheel-scale", "dr-fg info compares the CAN speed with the Doppler speed"),
        ("gyro_bias", "gyro-bias", "[gyro_bias] bias_walk_radps = 1.75e-5 in a --config file tracks it"),
    ):
        late, candidates = cal.get(f"{key}_late_rejected", 0), cal.get(f"{key}_late_candidates", 0)
        if late >= LOCKOUT_MIN_REJECTED and late >= LOCKOUT_SHARE * candidates:
            notes.append(
                f"note: the staged {what} fit turned away {late} of the last {candidates} Doppler references "
                "as off its growing-history fit: what it calibrates has probably drifted since, and the fit "
                f"reports the old value ({remedy}; README, long drives)"
            )
    return notes + _refinement_notes(cal) + _tc_cn0_notes(metrics) + _receiver_track_notes(metrics)


def _receiver_track_notes(metrics: dict) -> list[str]:
    """With ``receiver_track = "dead-reckoning"``: how far the first pass moved the receiver positions
    the line of sight is computed from, or why the fixes' track stands."""
    r = metrics.get("receiver_track")
    if r is None:
        return []
    if r["source"] != "dead-reckoning":
        return [f"note: the receiver track through the fixes stands: {r['reason']} (receiver_track)"]
    shift = r["pseudorange_shift"]
    if "reason" in shift:
        by_pseudoranges = f", not shifted by the pseudoranges: {shift['reason']}"
    else:
        size = math.hypot(*shift["shift_enu_m"])
        by_pseudoranges = (
            f", then shifted {size:.1f} m by the pseudoranges ({shift['n_inliers']} of "
            f"{shift['n_pseudoranges']} consistent with it)"
        )
    notes = [
        f"note: the line of sight is computed on a first imu+gps-tc pass, moved onto {r['n_fixes_used']} "
        f"of {r['n_fixes']} single-point fixes{by_pseudoranges}: {r['change_median_m']:.1f} m from the "
        f"fixes' track at the median, {r['change_max_m']:.0f} m at most (receiver_track; metrics.json "
        "receiver_track)"
    ]
    long = r.get("long_pseudoranges")  # only with exclude_long_pseudoranges
    if long is not None and "reason" in long:
        notes.append(f"note: no Doppler was left out by its pseudorange: {long['reason']}")
    elif long is not None:
        notes.append(
            f"note: {long['n_dopplers_excluded']} of {long['n_dopplers']} Dopplers left out of the TC "
            "heading and the joint graph, their pseudoranges too long for the track: likely reflected "
            "(exclude_long_pseudoranges)"
        )
    return notes


def _tc_cn0_notes(metrics: dict) -> list[str]:
    """With ``[tc] nlos_cn0_deficit_db``: how many signals the TC heading left out by their C/N0."""
    c = metrics.get("tc_cn0")
    if c is None:
        return []
    share = 100.0 * c["n_signals_excluded"] / max(c["n_signals"], 1)
    return [
        f"note: the TC heading left out {c['n_signals_excluded']} of {c['n_signals']} signals "
        f"({share:.0f} %) as likely reflected, from {c['in_force_s']:.0f} s on: more than "
        f"{c['deficit_db']:g} dB below the C/N0 of a direct signal at their elevation "
        "([tc] nlos_cn0_deficit_db; metrics.json tc_cn0)"
    ]


def _refinement_notes(cal: dict) -> list[str]:
    """With ``[wheel_scale] refine_with_tc``: the refined scale against the paper's fit, or that too
    few TC windows were accepted for it (the paper's fit then stands)."""
    if "wheel_scale_tc_windows" not in cal:
        return []
    n, refined, paper = cal["wheel_scale_tc_windows"], cal.get("wheel_scale_tc"), cal.get("wheel_scale")
    if refined is None:
        return [
            f"note: [wheel_scale] refine_with_tc found {n} accepted TC windows, fewer than tc_min_windows: "
            "the staged wheel scale is the paper's fit"
        ]
    against = (
        f"the paper's fit {paper:.5f}, {100.0 * (refined / paper - 1.0):+.3f} %"
        if isinstance(paper, float)
        else "the paper's fit had no references"
    )
    passes = cal.get("wheel_scale_tc_passes", 1)
    windows = f"{n} TC windows" + (f" (the last of {passes} passes)" if passes > 1 else "")
    return [
        f"note: the staged wheel scale is refined by {windows} to {refined:.5f} ({against}), in force "
        f"from {cal['wheel_scale_tc_in_force_s']:.1f} s ([wheel_scale] refine_with_tc)"
    ]


def _mounting_notes(diagnostics: dict) -> list[str]:
    """A line for each estimator (the VO, from its crab angle; the joint graph) whose camera mounting
    came out ``MOUNTING_NOTE_DEG`` or more in yaw off the dataset's ``T_body_camera``."""
    notes = []
    for name, d in diagnostics.items():
        yaw = d.get("mounting_yaw_change_deg")
        if yaw is not None and abs(yaw) >= MOUNTING_NOTE_DEG:
            notes.append(
                f"note: {name} estimated the camera mounting {yaw:+.2f} deg about body z from "
                f"T_body_camera ({d['mounting_rotation_change_deg']:.2f} deg in all; "
                f"diagnostics.{name}.T_body_camera in metrics.json)"
            )
    return notes


def _focal_notes(diagnostics: dict) -> list[str]:
    """A line for each joint method whose estimated focal length came out ``FOCAL_NOTE_PCT`` or more
    off the dataset's ``fx``."""
    notes = []
    for name, d in diagnostics.items():
        change = d.get("focal_length_change_pct")
        if change is not None and abs(change[0]) >= FOCAL_NOTE_PCT:
            notes.append(
                f"note: {name} estimated the focal length {change[0]:+.2f} % from dataset.toml's "
                f"(fx {d['fx_px']:.1f} px, fy {d['fy_px']:.1f} px; diagnostics.{name} in metrics.json)"
            )
    return notes


@app.command()
@known_errors
def run(
    drive: Annotated[Path, typer.Argument(help="Drive folder in the dr-fg/1 format.")],
    method: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated method names, or 'all': every method the drive can run "
            "(default: the config's, else all)."
        ),
    ] = None,
    out: Annotated[Path, typer.Option(help="Results root; a timestamped folder is made inside.")] = Path(
        "results"
    ),
    config: Annotated[
        Path | None,
        typer.Option(help="TOML file of run settings (RunConfig fields, or a run.toml written by a run)."),
    ] = None,
    no_vo: Annotated[
        bool, typer.Option("--no-vo", help="Run the joint methods without the camera (ablation).")
    ] = False,
) -> None:
    """Run methods on a drive; write trajectories, metrics.json and run.toml; print the table."""
    _run(drive, None if method is None else _parse_methods(method), out, config, no_vo)


@app.command()
@known_errors
def demo(
    out: Annotated[Path, typer.Option(help="Results root.")] = Path("results"),
) -> None:
    """Simulate the built-in Shinjuku drive (once; cached) and run every method on it."""
    from dr_fg.sim import demo_drive

    typer.echo("preparing the demo drive (generated once, then cached) ...")
    drive = demo_drive()
    typer.echo(f"demo drive: {drive}")
    _run(drive, None, out)


@app.command()
@known_errors
def evaluate(
    drive: Annotated[Path, typer.Argument(help="Drive folder with reference.csv.")],
    results: Annotated[list[Path], typer.Argument(help="Results folder(s) or TUM trajectory file(s).")],
    json_out: Annotated[
        Path | None,
        typer.Option(
            "--json",
            help="Also write every figure (per piece: error, along- and cross-track) to this JSON file.",
        ),
    ] = None,
    time_offset: Annotated[
        float,
        typer.Option(
            help="Seconds added to every time of the TUM files, e.g. the drive's first GPS second for "
            "times counted from its start."
        ),
    ] = 0.0,
    align_start: Annotated[
        bool,
        typer.Option(
            "--align-start",
            help="Move each trajectory onto the reference's position and yaw at its first compared time "
            "(for one held in its own level frame, z up).",
        ),
    ] = False,
) -> None:
    """Score TUM trajectories (from dr-fg or any other tool) against a drive's reference."""
    from dr_fg.evaluate import (
        align_at_reference_start,
        evaluate_trajectory,
        overlap_problem,
        reference_trajectory,
        shift_time,
    )
    from dr_fg.io import load_drive, read_tum
    from dr_fg.io.results import write_json
    from dr_fg.trajectory import Trajectory

    loaded = load_drive(drive)
    if loaded.reference is None:
        raise DataError("no reference.csv: nothing to evaluate against", loaded.path)
    files: list[Path] = []
    for item in results:
        found = sorted(item.glob("trajectory_*.tum")) if item.is_dir() else [item]
        if not found:
            raise DataError("no trajectory_*.tum files in the folder", item)
        files += found
    ref = reference_trajectory(loaded.reference)
    scored = {}
    for f in files:
        est = shift_time(Trajectory(*read_tum(f)), time_offset)
        problem = overlap_problem(est, ref)
        if problem is not None:
            raise DataError(problem, f)
        if align_start:
            est = align_at_reference_start(est, ref)
        scored[f.stem.removeprefix("trajectory_")] = evaluate_trajectory(est, ref)
    _print_table({"drive": {"name": loaded.name}, "methods": scored})
    for line in _coverage_notes(scored):
        typer.echo(line)
    if json_out is not None:
        drive_info = {"name": loaded.name, "path": str(loaded.path)}
        options = {"time_offset_s": time_offset, "align_start": align_start}
        write_json(json_out, {"drive": drive_info, "options": options, "methods": scored})
        typer.echo(f"wrote {json_out}")


COVERAGE_NOTE_M = 1.0
"""A trajectory that leaves more reference path than this unscored (m) is noted under the table."""


def _coverage_notes(scored: dict) -> list[str]:
    """A line per trajectory whose span leaves part of the reference unscored."""
    return [
        f"note: {name} is scored on {m['path_length_m']:.1f} m of the reference's "
        f"{m['path_length_m'] + m['ref_outside_path_m']:.1f} m: its "
        f"times leave {m['ref_outside_path_m']:.1f} m ({m['n_ref_outside']} reference samples) outside"
        for name, m in scored.items()
        if m["ref_outside_path_m"] > COVERAGE_NOTE_M
    ]


@app.command()
@known_errors
def view(
    results: Annotated[Path, typer.Argument(help="A run folder written by dr-fg run.")],
    drive: Annotated[Path | None, typer.Option(help="The drive (default: the one in run.toml).")] = None,
    save: Annotated[Path | None, typer.Option(help="Write a .rrd file instead of opening a viewer.")] = None,
) -> None:
    """Inspect a run in rerun: trajectories, camera tracks, sky plot, heading error and sensor states."""
    from dr_fg.viz import view as show

    written = show(results, drive, save)
    typer.echo(f"wrote {written} (open it with: rerun {written})" if written else "viewer started")


@app.command()
@known_errors
def report(
    results: Annotated[Path, typer.Argument(help="A run folder written by dr-fg run.")],
    drive: Annotated[Path | None, typer.Option(help="The drive (default: the one in run.toml).")] = None,
    out: Annotated[Path | None, typer.Option(help="Folder for the PNGs (default RESULTS/figures).")] = None,
) -> None:
    """The paper's figures (Figs. 11-13) and a trajectory map, as PNGs."""
    from dr_fg.io import load_drive
    from dr_fg.io.results_reader import read_results
    from dr_fg.viz import make_report

    run_results = read_results(results)
    drive_path = drive or run_results.drive_path
    loaded = load_drive(drive_path) if drive_path is not None else None
    for path in make_report(run_results, loaded, out):
        typer.echo(f"wrote {path}")
