"""[simulation] Sensor models of the closed loop: encoder quantisation, white noise, measurement delay.

The paper (section 3.2) assumes ideal measurements: joint angles from encoders
on the motor shafts, link deflections from strain gauges, both exact and
instantaneous.  :class:`Sensors` describes departures from that, applied at
every control instant ``k`` (period ``T_c``) in this order:

1. encoder quantisation of the joint angles to ``Delta = 2 pi / counts``,
   ``theta_q = Delta * floor(theta / Delta + 1/2)`` (nearest count);
2. additive zero-mean white Gaussian noise, ``theta_m = theta_q + n_theta``
   with standard deviation ``angle_noise`` (rad), and on the strain-gauge
   reconstruction of the design model's modal coordinates,
   ``q_m = C_q q + n_q`` with standard deviation ``deflection_noise`` (m; the
   design modes are normalised to unit tip deflection, so this is the noise on
   each modal tip-deflection amplitude);
3. a pure measurement delay of ``delay`` control samples: the controller at
   instant ``k`` receives the measurement taken at ``k - delay`` (before the
   first ``delay`` samples have passed, the one taken at ``k = 0``).

Joint *rates* (used only by the PD baseline and by ``rate_source="true"``) come
from tachometers: delayed like the other measurements, neither quantised nor
noisy.  The noise sequences are drawn once, before the run, from
``numpy.random.default_rng(seed)`` (angles first, then deflections), so a run is
reproducible and the compiled and reference loops see the same samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validation import integer_in, physical

__all__ = ["Sensors", "MAX_DELAY"]

#: Longest measurement delay (control samples); the run must also be longer than it.
MAX_DELAY = 10**6


@dataclass(frozen=True, kw_only=True)
class Sensors:
    """Non-ideal measurements (all off by default: the paper's ideal sensors).

    Parameters
    ----------
    encoder_counts : int or None
        Encoder counts per revolution on every joint angle (``None``: no
        quantisation); 4 to 2^32.
    angle_noise : float
        Standard deviation of additive white noise on the joint angles (rad), in [0, pi].
    deflection_noise : float
        Standard deviation of additive white noise on the measured modal
        coordinates (m), in [0, 10].
    delay : int
        Measurement delay in control samples, 0 to 10^6 (and shorter than the run:
        :func:`flexarm.simulation.check_run_settings`).
    seed : int
        Seed of the noise generator, 0 to 2^63 - 1.
    """

    encoder_counts: int | None = None
    angle_noise: float = 0.0
    deflection_noise: float = 0.0
    delay: int = 0
    seed: int = 0

    def __post_init__(self):
        if self.encoder_counts is not None:
            object.__setattr__(self, "encoder_counts", integer_in("encoder_counts", self.encoder_counts, 4, 2**32,
                                                                  "a 32-bit encoder at most"))
        object.__setattr__(self, "angle_noise", physical("angle_noise", self.angle_noise))
        object.__setattr__(self, "deflection_noise", physical("deflection_noise", self.deflection_noise))
        object.__setattr__(self, "delay", integer_in("delay", self.delay, 0, MAX_DELAY, "samples held in memory"))
        object.__setattr__(self, "seed", integer_in("seed", self.seed, 0, 2**63 - 1, "a 63-bit seed"))

    @property
    def ideal(self) -> bool:
        """True when every option is off."""
        return (self.encoder_counts is None and self.angle_noise == 0.0 and self.deflection_noise == 0.0
                and self.delay == 0)

    @property
    def angle_quantum(self) -> float:
        """Encoder resolution ``2 pi / counts`` (rad); 0 without quantisation."""
        return 0.0 if self.encoder_counts is None else 2.0 * math.pi / self.encoder_counts

    def noise(self, n_samples: int, n_joints: int, n_modes: int) -> tuple[np.ndarray, np.ndarray]:
        """The noise samples of a run: ``(n_theta, n_q)`` of shapes ``(n_samples, n_joints)``, ``(n_samples, n_modes)``.

        Arrays with zero rows when the corresponding noise is off.
        """
        rng = np.random.default_rng(self.seed)
        nt = (self.angle_noise * rng.standard_normal((n_samples, n_joints)) if self.angle_noise > 0
              else np.zeros((0, n_joints)))
        nq = (self.deflection_noise * rng.standard_normal((n_samples, n_modes)) if self.deflection_noise > 0
              else np.zeros((0, n_modes)))
        return np.ascontiguousarray(nt), np.ascontiguousarray(nq)

    def to_dict(self) -> dict:
        return {"encoder_counts": self.encoder_counts, "angle_noise": self.angle_noise,
                "deflection_noise": self.deflection_noise, "delay": self.delay, "seed": self.seed}
