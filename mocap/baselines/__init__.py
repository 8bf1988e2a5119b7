"""Baselines of the paper's Fig. 15, on the project's body, cameras, rasterizer and optimizers.

* ``posecut``: Bray, Kohli and Torr, "PoseCut" (ECCV 2006), :mod:`mocap.baselines.posecut`;
* ``hasler``: Hasler, Rosenhahn, Thormählen, Wand, Gall and Seidel (CVPR 2009),
  :mod:`mocap.baselines.hasler`.

``METHODS`` maps a method name to ``(ConfigClass, track)``, ``track(req: TrackRequest, cfg) -> dict``
writing the same result folder as the tracker (``mocap.track.run.track``).
"""

from mocap.baselines.hasler import HaslerConfig
from mocap.baselines.hasler import track as hasler_track
from mocap.baselines.posecut import PoseCutConfig
from mocap.baselines.posecut import track as posecut_track

METHODS = {"posecut": (PoseCutConfig, posecut_track), "hasler": (HaslerConfig, hasler_track)}

__all__ = ["METHODS", "HaslerConfig", "PoseCutConfig", "hasler_track", "posecut_track"]
