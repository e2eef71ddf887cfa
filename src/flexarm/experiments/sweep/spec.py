"""[experiments] Sweep specs, the facade: every name of the former single-module ``spec`` from where it is imported today.

The sweep spec is split by concept (one module each):

* :mod:`.parameters` -- the typed parameter table (:func:`parameter_table`, :class:`Param`) and the value checks;
* :mod:`.axes` -- grid axes (:func:`parse_values`, the lazy :class:`LinearRange`) and Monte Carlo draws
  (:class:`Distribution`, :func:`draw_values`);
* :mod:`.case_ids` -- canonical JSON, case-id hashes and :func:`noise_seed`;
* :mod:`.sweepspec` -- the :class:`SweepSpec` object (the TOML layout is in its docstring), :class:`Case` and the
  case enumeration;
* :mod:`.loading` -- :func:`load_spec` (a TOML file) and :func:`build_spec` (the command line's spec).

``from flexarm.experiments.sweep.spec import build_spec`` (and every other name below) keeps working; new code
imports from the module of the concept.
"""

from __future__ import annotations

from .axes import MATERIALIZE_LIMIT, Distribution, LinearRange, draw_values, parse_values
from .case_ids import noise_seed
from .loading import build_spec, load_spec
from .parameters import Param, parameter_table
from .sweepspec import DEFAULT_VARIABLES, ENGINES, METRIC_NAMES, TIMESERIES_VARIABLES, Case, SweepSpec

# the private names of the former single module, for code written against it (e.g. on other branches)
from .axes import _DISTRIBUTIONS, _RANGE, _number, _product  # noqa: F401,E402
from .case_ids import _canonical, _hash, _jsonable  # noqa: F401,E402
from .parameters import (_OVERRIDE_PARAMS, _angle_list, _band, _boolean, _choice, _damping, _dt,  # noqa: F401,E402
                         _encoder_counts, _err, _finite, _float_list, _fmt, _int_at_least, _int_in, _limit,
                         _nonnegative, _override_names, _parameter_table, _per_joint_or_scalar, _positive, _ranged,
                         _real, _unit_open, _unknown, _weight_list)
from .sweepspec import (_ACTUATOR_KEYS, _ARM_KEYS, _EXECUTION_KEYS, _OFF, _OUTPUT_DEFAULTS,  # noqa: F401,E402
                        _REALISM_ORDER, _RESERVED_COLUMNS, _SECTION_ORDER, _SECTIONS, _SENSOR_KEYS, _SIM_DEFAULTS,
                        _case_names, _joint_list)

__all__ = [
    "SweepSpec",
    "Case",
    "Distribution",
    "load_spec",
    "build_spec",
    "parse_values",
    "LinearRange",
    "noise_seed",
    "METRIC_NAMES",
    "TIMESERIES_VARIABLES",
    "DEFAULT_VARIABLES",
    "ENGINES",
    "MATERIALIZE_LIMIT",
    "Param",
    "parameter_table",
    "draw_values",
]
