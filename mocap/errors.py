"""Error types that the command line turns into one clear line and a non-zero exit.

Every problem a user can cause (bad file, bad config, bad tensor) raises a subclass of
:class:`MocapError` whose message names the problem in one line.
"""


class MocapError(Exception):
    """Base of all user-facing errors: the message is one line that names the problem."""


class ConfigError(MocapError):
    """An unknown config key, a wrong type or an invalid value."""


class CalibrationError(MocapError):
    """A calibration file that is missing, malformed, NaN or singular."""


class InputError(MocapError):
    """Bad input data: a missing or unreadable video, mismatched frame counts, a bad tensor shape."""


class MotionError(MocapError):
    """A motion file (BVH) that cannot be read or mapped onto the skeleton."""
