"""Write the packaged nominal GPS navigation file ``dr_fg/data/gps_nominal.rnx``.

The file holds the nominal 31-satellite constellation (see :mod:`dr_fg.sim.constellation`) on the day
``NOMINAL_DAY``, one record per satellite every 2 h from 00:00 to 24:00 GPST. Run it once after changing
the constellation:

    python scripts/make_nominal_nav.py [--out PATH]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dr_fg.io.rinex_write import write_nav
from dr_fg.sim.constellation import NOMINAL_DAY, nominal_day_ephemerides

DEFAULT_OUT = Path(__file__).resolve().parents[1] / "dr_fg" / "data" / "gps_nominal.rnx"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output RINEX navigation file")
    args = parser.parse_args()
    eph = nominal_day_ephemerides(*NOMINAL_DAY)
    write_nav(args.out, eph)
    print(
        f"wrote {eph.n_records} records ({len(set(eph.prn.tolist()))} satellites, "
        f"{NOMINAL_DAY[0]:04d}-{NOMINAL_DAY[1]:02d}-{NOMINAL_DAY[2]:02d}) to {args.out}"
    )


if __name__ == "__main__":
    main()
