"""Urban-canyon drive simulator writing the ``dr-fg/1`` dataset format.

:func:`simulate` generates one drive of a named scenario (see :mod:`dr_fg.sim.scenarios`);
:func:`demo_drive` returns the cached demo drive, generating it on first use.
"""

from __future__ import annotations

import inspect
from pathlib import Path

from dr_fg.errors import ConfigError
from dr_fg.io.cache import cache_dir

DEMO_SCENARIO = "shinjuku"
DEMO_SEED = 0
DEMO_CAMERA_SCALE = 0.5


def simulate(scenario: str, out_dir: str | Path, **options) -> Path:
    """Simulate one drive and write it as a ``dr-fg/1`` folder.

    Parameters
    ----------
    scenario
        ``"shinjuku"`` (high-rise canyon) or ``"open-sky"`` (no buildings).
    out_dir
        The drive folder to create (it must not exist, or be empty).
    **options
        The keyword arguments of :func:`dr_fg.sim.scenarios.scenario`: ``seed`` (the same seed gives
        byte-identical files), ``length_m``, ``camera_scale`` (0.5 gives 640 x 480), ``trajectory``,
        ``nav``, ``camera``, ``camera_focal_error`` (``dataset.toml`` gets (1 + e) times the rendered
        focal length), ``gyro_scale_error``, ``antenna_lever_arm_m``, ``can_latency_s``,
        ``gnss_rate_hz``; what they do is documented there.

    Returns
    -------
    Path
        The drive folder.

    Raises
    ------
    ConfigError, DataError
        Bad or unknown arguments, or unusable input files (one-line messages).
    """
    from dr_fg.sim.drive import generate
    from dr_fg.sim.scenarios import scenario as make_scenario
    from dr_fg.sim.writer import write_drive

    unknown = sorted(set(options) - set(inspect.signature(make_scenario).parameters) - {"name"})
    if unknown:
        raise ConfigError(f"simulate: unknown option(s) {', '.join(unknown)}")
    return write_drive(out_dir, generate(make_scenario(scenario, **options)))


def demo_drive() -> Path:
    """The demo drive (``shinjuku``, seed 0, 640 x 480 camera) in ``cache_dir()/drives``.

    Generated on the first call (written under a temporary name, then renamed), reused afterwards while
    the simulator's code and data are unchanged (the folder name carries their hash).
    """
    from dr_fg.sim.writer import publish_once, source_fingerprint

    name = f"{DEMO_SCENARIO}-{source_fingerprint()[:12]}"

    def make(out: Path) -> None:
        simulate(DEMO_SCENARIO, out, seed=DEMO_SEED, camera_scale=DEMO_CAMERA_SCALE)

    return publish_once(cache_dir() / "drives" / name, make)
