"""[simulation] Actuator model of the closed loop: torque saturation and torque-rate limits per joint.

The paper's torques are unlimited.  With :class:`Actuators`, the torque
commanded at control instant ``k``, ``tau_c = tau_s + tau_f``, passes a rate
limiter and a saturation before it is held on the plant for one control period:

``tau_a(k) = clip(tau_a(k-1) + clip(tau_c(k) - tau_a(k-1), -r T_c, r T_c), -tau_max, tau_max)``

with ``tau_a(-1) = 0``, ``r`` the rate limit (N m/s) and ``tau_max`` the torque
limit (N m).  The ESO of the ADRC schemes is then fed the virtual control that
was actually applied (the controller's ``eso_input="applied"``, the default):
``u_a = u + M_thetatheta,s^-1 (tau_a - tau_c)``, the torque difference mapped
back through the decoupling law of section 3.1, so the disturbance estimate
does not absorb the saturation and the observer does not wind up.  With
``eso_input="commanded"`` the observer is fed ``u`` as if the torque had been
applied (the naive implementation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validation import describe, is_number, physical

__all__ = ["Actuators"]


def _limit(name, value):
    if value is None:
        return None
    if is_number(value) or isinstance(value, (str, bytes, bool, np.bool_)):
        return physical(name, value)
    if not isinstance(value, (list, tuple, np.ndarray)) or np.ndim(value) != 1 or len(value) == 0:
        raise ValueError(f"{name} must be None, a number or a non-empty sequence of numbers (one per joint), "
                         f"got {describe(value)}")
    return tuple(physical(f"{name}[{i}]", v, name) for i, v in enumerate(value))


@dataclass(frozen=True, kw_only=True)
class Actuators:
    """Torque limits (off by default: the paper's ideal actuators).

    Parameters
    ----------
    torque_limit : float, sequence of float or None
        Saturation ``|tau_i| <= tau_max,i`` (N m), in [1e-6, 1e9]; a scalar applies to every joint.
    torque_rate_limit : float, sequence of float or None
        ``|d tau_i / dt| <= r_i`` (N m/s), in [1e-6, 1e12], enforced between control samples.
    """

    torque_limit: float | tuple | None = None
    torque_rate_limit: float | tuple | None = None

    def __post_init__(self):
        object.__setattr__(self, "torque_limit", _limit("torque_limit", self.torque_limit))
        object.__setattr__(self, "torque_rate_limit", _limit("torque_rate_limit", self.torque_rate_limit))

    @property
    def ideal(self) -> bool:
        return self.torque_limit is None and self.torque_rate_limit is None

    def arrays(self, n_joints: int) -> tuple[np.ndarray, np.ndarray]:
        """``(tau_max, rate_max)`` per joint; ``inf`` where there is no limit."""
        out = []
        for name, v in (("torque_limit", self.torque_limit), ("torque_rate_limit", self.torque_rate_limit)):
            if v is None:
                out.append(np.full(n_joints, math.inf))
            elif isinstance(v, tuple):
                if len(v) != n_joints:
                    raise ValueError(f"{name} must have {n_joints} entries (one per joint), got {len(v)}")
                out.append(np.array(v, dtype=float))
            else:
                out.append(np.full(n_joints, float(v)))
        return out[0], out[1]

    def to_dict(self) -> dict:
        return {"torque_limit": self.torque_limit, "torque_rate_limit": self.torque_rate_limit}
