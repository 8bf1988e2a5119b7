"""Synthetic handheld takes with ground truth: real CMU motion on an anny actor, a photographic
set, 1 to 3 handheld phone cameras, changing light, sensor noise and H.264 (``mocap synth``).

Imports are lazy, so that the encoder child process (``python -m mocap.synth.video``) loads
nothing but PyAV and numpy.
"""

__all__ = ["SynthConfig", "synthesize"]


def __getattr__(name):
    if name in __all__:
        from mocap.synth import take

        return getattr(take, name)
    raise AttributeError(name)
