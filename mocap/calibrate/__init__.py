"""Moving-camera calibration of a take (``mocap calibrate``): structure from motion with pycolmap.

``calibrate_take(TAKE)`` samples frames of every video, keeps the moving person out of the features
(:mod:`.masks`), reconstructs all sampled frames together with one intrinsic model per video
(:mod:`.sfm`), registers every other frame by tracking + PnP (:mod:`.register`), sets the world
frame from the ground plane and the actor's height or a known distance (:mod:`.world`) and writes
``TAKE/cameras.json`` with a side report ``TAKE/calibration_report.json``. ``import_take_calibration``
converts an existing calibration instead; :mod:`.benchmark` measures against synthetic takes.
"""

from .convert import import_take_calibration
from .pipeline import REPORT_NAME, CalibrateOptions, calibrate_take
from .sfm import SfmOptions

__all__ = ["CalibrateOptions", "SfmOptions", "calibrate_take", "import_take_calibration", "REPORT_NAME"]
