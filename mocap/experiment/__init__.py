"""``mocap experiment FILE``: grids of takes x config variants, cached runs, tables and plots.

An experiment file (YAML/TOML, :mod:`mocap.experiment.schema`) names takes (folders, or a
benchmark suite tier generated on demand), variants (a method and overrides of its config), track
options and metrics. :func:`run_experiment` runs each (take, variant) once, caches finished runs by
a hash of what decides them, evaluates them and writes ``OUT/table.md``, ``OUT/table.csv`` and
plots. Methods come from :mod:`mocap.experiment.methods` (ours, and the baselines when present).
"""

from mocap.experiment.methods import Method, available_methods, code_version, get_method, register_method
from mocap.experiment.runner import ExperimentResult, Job, execute, plan, run_experiment
from mocap.experiment.schema import (
    ExperimentSpec,
    TakesSpec,
    TrackOptions,
    Variant,
    VariantSpec,
    load_experiment,
    resolve_variants,
)

__all__ = [
    "ExperimentResult", "ExperimentSpec", "Job", "Method", "TakesSpec", "TrackOptions", "Variant",
    "VariantSpec", "available_methods", "code_version", "execute", "get_method", "load_experiment",
    "plan", "register_method", "resolve_variants", "run_experiment",
]
