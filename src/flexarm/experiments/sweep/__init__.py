"""[experiments] Sweeps at scale: experiment specs, parallel and distributed execution, a result store that resumes.

>>> from flexarm.experiments.sweep import build_spec, run_sweep, load_results      # doctest: +SKIP
>>> spec = build_spec(controller="pd,adrc-pd,adrc-npd", speed="1:50:50",
...                   payload="0,8.25,16.5,24.75", duration=8.0)
>>> summary = run_sweep(spec, "out/speeds")          # all local cores; scheduler="tcp://..." for Dask
>>> df = load_results("out/speeds")                  # one row per case

See ``docs/sweeps.md`` for the TOML layout and the store format.
"""

from .runner import SweepInterrupted, SweepSummary, auto_chunk_size, default_workers, run_sweep
from .axes import Distribution, parse_values
from .case_ids import noise_seed
from .loading import build_spec, load_spec
from .sweepspec import DEFAULT_VARIABLES, METRIC_NAMES, TIMESERIES_VARIABLES, Case, SweepSpec
from .store import StoreLocked, StoreWarning, load_results, load_timeseries, read_store_spec

__all__ = [
    "SweepSpec",
    "Case",
    "Distribution",
    "load_spec",
    "build_spec",
    "parse_values",
    "noise_seed",
    "run_sweep",
    "SweepSummary",
    "SweepInterrupted",
    "auto_chunk_size",
    "default_workers",
    "load_results",
    "load_timeseries",
    "read_store_spec",
    "StoreLocked",
    "StoreWarning",
    "METRIC_NAMES",
    "TIMESERIES_VARIABLES",
    "DEFAULT_VARIABLES",
]
