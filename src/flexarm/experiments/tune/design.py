"""[experiments] A controller design as a TOML file: ``[arm]`` + ``[controller]`` (name and parameters).

The file is a valid sweep spec (``flexarm sweep design.toml --speed 2,50 --payload 0,24.75``), an experiment
file of ``flexarm simulate`` (``flexarm simulate design.toml --speed 50``), and :func:`load_design` gives the
name and parameters to any other command (``--set NAME=VALUE`` pairs: :func:`set_arguments`)::

    # flexarm tune: trial 17 of out/tune (...)
    [arm]
    case = "geared_two_link"

    [controller]
    name = "adrc-npd"
    poles = 3.1
    eso_omega0 = [24.0, 31.5]
"""

from __future__ import annotations

import json
import math
from pathlib import Path

__all__ = ["write_design", "load_design", "set_arguments", "toml_value"]


def toml_value(value) -> str:
    """A TOML literal of a number, boolean, string or list of them (floats round-trip exactly)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if hasattr(value, "item"):  # numpy scalar
        return toml_value(value.item())
    raise TypeError(f"cannot write {type(value).__name__} {value!r} to TOML")


def write_design(path, arm: dict, name: str, params: dict, comment: str = "") -> Path:
    """Write the design file; ``arm`` is ``{"case": NAME}`` or ``{"file": PATH}`` (plus ``modes``)."""
    path = Path(path)
    lines = [f"# {line}" for line in comment.splitlines()] if comment else []
    lines += ["", "[arm]"] + [f"{k} = {toml_value(v)}" for k, v in arm.items()]
    lines += ["", "[controller]", f"name = {toml_value(name)}"]
    lines += [f"{k} = {toml_value(v)}" for k, v in params.items()]
    text = "\n".join(lines).lstrip("\n") + "\n"
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


def load_design(path) -> dict:
    """``{"arm": {...}, "name": str, "params": {...}}`` of a design file (checked: name registered)."""
    from ...control.composite import controller_names
    from ...model.io import read_toml

    data = read_toml(Path(path), "design file")
    for key in data:
        if key not in ("arm", "controller"):
            raise ValueError(f"unknown table [{key}] in the design file {path}: allowed are [arm], [controller]")
    ctrl = dict(data.get("controller", {}))
    name = ctrl.pop("name", None)
    if name not in controller_names():
        raise ValueError(f"controller.name = {name!r} in {path} is not a registered controller: one of "
                         f"{', '.join(controller_names())}")
    return {"arm": dict(data.get("arm", {})), "name": name, "params": ctrl}


def set_arguments(params: dict) -> list[str]:
    """``["--set", "NAME=JSON", ...]`` for ``flexarm simulate`` (and any command taking ``--set``)."""
    out = []
    for k, v in params.items():
        out += ["--set", f"{k}={json.dumps(v)}"]
    return out
