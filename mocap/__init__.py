"""mocap: markerless motion capture from sparse handheld video cameras.

Pipeline, one subpackage per stage: body -> cameras -> render (``renderers``) -> appearance ->
energy -> optimize -> track -> evaluate.
"""

__version__ = "0.1.0"
