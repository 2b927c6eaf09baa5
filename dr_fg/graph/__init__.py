"""The joint factor graph: all sensors in one graph, smoothed online (iSAM2, fixed lag) or in one batch.

- :mod:`~dr_fg.graph.config`: :class:`JointConfig` (``RunConfig.graph``).
- :mod:`~dr_fg.graph.inputs`: what the graph reads, and the CAN integrals between node times.
- :mod:`~dr_fg.graph.doppler`: which pseudorange rates are used and their noise.
- :mod:`~dr_fg.graph.heading_init`: the initial heading (grid search over the first window with motion).
- :mod:`~dr_fg.graph.builder`: the state layout (keys) and the factors of a node.
- :mod:`~dr_fg.graph.chord`: the wheel-speed factor along the chord of the driven arc.
- :mod:`~dr_fg.graph.landmarks`: VO landmarks and their projection factors.
- :mod:`~dr_fg.graph.online`: the online fixed-lag smoother (method ``joint``).
- :mod:`~dr_fg.graph.batch`: our Levenberg-Marquardt over the whole drive (method ``joint-batch``).
- :mod:`~dr_fg.graph.result`: per-node series, trajectories and NLOS rejections as arrays.
- :mod:`~dr_fg.graph.methods`: the run-pipeline methods ``joint``, ``joint-batch``, ``joint-novo``.
"""

from dr_fg.graph.batch import LmResult, levenberg_marquardt
from dr_fg.graph.config import JointConfig
from dr_fg.graph.inputs import JointInputs
from dr_fg.graph.online import OnlineResult, OnlineSmoother
from dr_fg.graph.result import NodeSeries, rejected_measurements

__all__ = [
    "JointConfig",
    "JointInputs",
    "LmResult",
    "NodeSeries",
    "OnlineResult",
    "OnlineSmoother",
    "levenberg_marquardt",
    "rejected_measurements",
]
