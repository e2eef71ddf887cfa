"""[experiments] Numbers printed in the paper (Liu, Liu & Meng 2018, section 4), for the side-by-side tables.

Only what the text states is here; what it does not state is ``None``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PERFORMANCE", "DESIGN", "K_F_T", "K_F", "TD", "NPD", "LQR_Q", "LQR_R"]

#: Overshoot (%) and settling time (s) of (theta_1, theta_2) at the initial payload,
#: keyed by (maneuver speed rad/s, controller); section 4.2 (omega = 2) and 4.3 (omega = 50).
PERFORMANCE = {
    (2.0, "adrc-pd"): {"overshoot": (4.75, 4.82), "settling_time": (2.49, 2.29)},
    (2.0, "pd"): {"overshoot": (8.76, 13.20), "settling_time": (2.99, 3.17)},
    (2.0, "adrc-npd"): {"overshoot": (4.74, 3.54), "settling_time": (2.05, 1.79)},
    (50.0, "adrc-npd"): {"overshoot": (3.60, 7.24), "settling_time": (0.94, 0.74)},
    (50.0, "pd"): {"overshoot": (11.25, 22.08), "settling_time": (2.14, 2.35)},
    (50.0, "adrc-pd"): {"overshoot": (None, None), "settling_time": (None, None)},
}

#: Design quantities of section 4.1.
DESIGN = {
    "mu_s": 0.0167,
    "omega_min_rad_s": 59.81,
    "poles": -2.5,
    "kp": 6.25,
    "kd": 5.0,
    "slow_bandwidth_rad_s": 6.20,
    "eso_omega0": 20.0,
    "eso_gains": (60.0, 1200.0, 8000.0),  # 3 w0, 3 w0^2, w0^3
    "dt_s": 0.0005,
}

#: Tracking-differentiator parameters (r1, h10, r2, h20) per joint, section 4.1.
TD = {1: (3000.0, 0.04, 1500.0, 0.03), 2: (3000.0, 0.04, 2000.0, 0.04)}
#: NPD parameters (alpha_p, alpha_d, delta_p, delta_d) per joint, section 4.1.
NPD = {1: (0.3, 0.5, 0.2, 0.7), 2: (0.2, 0.4, 0.2, 0.9)}
LQR_Q = (100.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0)
LQR_R = (100.0, 10.0)

#: The paper's printed K_f^T (8 x 2); rows follow x_f = [z_f; dz_f/dsigma].
K_F_T = np.array([
    [-0.0342, 0.0465],
    [0.0558, -0.0827],
    [-0.0401, -0.0331],
    [-0.0065, 0.0774],
    [-0.5934, 0.6302],
    [0.2086, -0.2054],
    [-0.3642, -0.3492],
    [-0.1114, 0.2933],
])
#: The same as a 2 x 8 matrix (K_f itself).
K_F = K_F_T.T.copy()
