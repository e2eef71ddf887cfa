"""[model] Reading and writing arm descriptions as TOML.

Layout::

    [arm]                       # optional table
    modes = 2                   # int or one per link
    damping_ratio = 0.0
    mode_boundary = "payload"   # or "carried", "servo"
    hub_inertia = [0.0, 0.0]    # kg m^2, one per joint: rigid body clamped to the link root
    rotor_inertia = [0.0, 0.0]  # kg m^2, motor rotor J_m of each joint's drive (on the carrier)
    gear_ratio = [1.0, 1.0]     # N of each joint's gearbox (J_m N^2 reflected to the joint)
    gravity = [0.0, -9.81]      # m/s^2, omit for a horizontal arm
    geometric_nonlinearity = false  # foreshortening and geometric stiffening (docs/model.md)

    [[link]]                    # one table per link, base outwards
    length = 2.0                # m
    density = 10.0              # kg/m
    rigidity = 5184.0           # N m^2
    tip_mass = 10.0             # kg
    tip_inertia = 0.0           # kg m^2

Unknown keys are rejected with a message naming them; so are tables of the wrong
shape (``arm = 5``, ``link = [1, 2]``), files that are not UTF-8 TOML (named by path)
and unreadable files.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from .arm import FlexibleArm, Link

__all__ = ["load_arm", "arm_from_dict", "arm_to_toml", "save_arm", "read_toml"]

_ARM_KEYS = {"modes", "damping_ratio", "mode_boundary", "hub_inertia", "gravity", "rotor_inertia", "gear_ratio",
             "geometric_nonlinearity"}
_LINK_KEYS = {"length", "density", "rigidity", "tip_mass", "tip_inertia"}


def arm_from_dict(data: dict) -> FlexibleArm:
    """Build a :class:`FlexibleArm` from the TOML layout (see module docstring)."""
    if not isinstance(data, dict):
        raise ValueError(f"an arm description must be a table with [arm] and [[link]], got {type(data).__name__}")
    unknown = set(data) - {"arm", "link"}
    if unknown:
        raise ValueError(f"unknown top-level key(s) {sorted(unknown)}: allowed are 'arm' and 'link'")
    arm_table = data.get("arm", {})
    if not isinstance(arm_table, dict):
        raise ValueError(f"arm = {arm_table!r} is not allowed: must be a table [arm] (keys {sorted(_ARM_KEYS)})")
    arm_table = dict(arm_table)
    unknown = set(arm_table) - _ARM_KEYS
    if unknown:
        raise ValueError(f"unknown key(s) {sorted(unknown)} in [arm]: allowed are {sorted(_ARM_KEYS)}")
    links = data.get("link")
    if not isinstance(links, list) or not links:
        raise ValueError(f"link = {links!r} is not allowed: at least one [[link]] table is required")
    built = []
    for i, table in enumerate(links):
        if not isinstance(table, dict):
            raise ValueError(f"link {i + 1} = {table!r} is not allowed: each [[link]] must be a table with keys "
                             f"{sorted(_LINK_KEYS)}")
        unknown = set(table) - _LINK_KEYS
        if unknown:
            raise ValueError(f"unknown key(s) {sorted(unknown)} in link {i + 1}: allowed are {sorted(_LINK_KEYS)}")
        missing = {"length", "density", "rigidity"} - set(table)
        if missing:
            raise ValueError(f"link {i + 1}: missing required key(s) {sorted(missing)}")
        try:
            built.append(Link(**table))
        except ValueError as exc:
            raise ValueError(f"link {i + 1}: {exc}") from None
    try:
        return FlexibleArm(links=built, **arm_table)
    except ValueError as exc:
        raise ValueError(f"[arm]: {exc}") from None


def read_toml(path, what: str = "file") -> dict:
    """Parse a TOML file; a missing file or invalid TOML is a ``ValueError`` naming ``what`` and the path."""
    if not isinstance(path, (str, Path)):
        raise ValueError(f"{what} = {path!r} is not allowed: must be the path of a .toml file")
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what} = {str(path)!r} is not allowed: must be an existing .toml file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{what} = {str(path)!r} cannot be read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML (not UTF-8 text: byte {exc.start} is {raw[exc.start]:#04x})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None


def load_arm(path) -> FlexibleArm:
    """Load an arm from a TOML file; any problem is a ``ValueError`` naming the file and the field."""
    data = read_toml(path, "arm file")
    try:
        return arm_from_dict(data)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return repr(value)


def arm_to_toml(arm: FlexibleArm) -> str:
    """TOML text of an arm, readable by :func:`load_arm`."""
    if not isinstance(arm, FlexibleArm):
        raise ValueError(f"arm must be a flexarm.FlexibleArm, got {type(arm).__name__}")
    d = arm.to_dict()
    lines = ["[arm]"] + [f"{k} = {_fmt(v)}" for k, v in d["arm"].items()]
    for link in d["link"]:
        lines += ["", "[[link]]"] + [f"{k} = {_fmt(v)}" for k, v in link.items()]
    return "\n".join(lines) + "\n"


def save_arm(arm: FlexibleArm, path) -> None:
    """Write an arm to a TOML file."""
    Path(path).write_text(arm_to_toml(arm))
