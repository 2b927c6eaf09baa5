"""The paper's staged method, step by step, as functions of arrays.

- :mod:`~dr_fg.staged.conventional`: acceptance of conventional Doppler fixes (headings, references).
- :mod:`~dr_fg.staged.calibration`: wheel-speed scale (3.3); :mod:`~dr_fg.staged.gyro_bias`: gyro bias
  (3.4) and scale correction; both screen their references with :mod:`~dr_fg.staged.screening`.
- :mod:`~dr_fg.staged.tc_heading`: time-series tightly coupled heading from Doppler, wheel and gyro (3.5),
  its windows solved by :mod:`~dr_fg.staged.tc_window`; :mod:`~dr_fg.staged.tc_scale` refines the wheel
  scale by the windows' own scale errors (beyond the paper, off by default).
- :mod:`~dr_fg.staged.correction`: heading correction of a relative trajectory (3.6).
- :mod:`~dr_fg.staged.dead_reckoning`: wheel + gyro dead reckoning.
- :mod:`~dr_fg.staged.methods`: the baselines ``vo``, ``vo+gps``, ``imu+gps-tc``, ``vo+gps-tc``.
"""
