"""Why pd-strain's default zeta = 0.3 is refused on liu2018 and reached on geared_two_link (issue 13).

Usage: ``python scripts/pd_strain_reach.py [--trials 200] [--seed 0]``.  For each arm, straight, with the
paper's joint PD (poles 2.5: ``K_P = 6.25 M_ii``, ``K_D = 5 M_ii``) and true deflection rates, prints the
free-joint and locked-joint flexible frequencies, the oscillatory modes of the joint-PD loop (frequency,
damping), the most damping pd-strain's own direction reaches on the mode it targets (``strain_mode`` 1..nq),
and, per loop mode, the most damping found over ``--trials`` random rank-one deflection-rate feedbacks
``tau = -g b' c'^T q'`` (``b'`` random, ``c'`` the loop mode's own deflection-rate shape at a random phase),
each along its root locus ``g`` = 1e-3 .. 1e6 until the loop turns unstable.  docs/reliability.md quotes it.
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.linalg

import flexarm
from flexarm.control import strain_feedback as sf
from flexarm.model.timescale import inverse_mass_blocks


def _follow(A0, A1, lam, gains):
    best = -lam.real / abs(lam)
    for g in gains:
        ev = np.linalg.eigvals(A0 + g * A1)
        lam = ev[np.argmin(np.abs(ev - lam))]
        if ev.real.max() >= 0.0:
            break
        best = max(best, -lam.real / abs(lam))
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    for name in ("liu2018", "geared_two_link"):
        arm = getattr(flexarm.cases, name)()
        n, nq = arm.n_joints, arm.n_modes
        N = n + nq
        th = np.zeros(n)
        M = arm.mass_matrix(arm.configuration(th))
        K = arm.arrays.stiff[n:, n:]
        S = M[n:, n:] - M[n:, :n] @ np.linalg.solve(M[:n, :n], M[:n, n:])
        print(f"{name}: free-joint {np.sqrt(scipy.linalg.eigh(K, S, eigvals_only=True)).round(2)} rad/s, "
              f"locked-joint {np.sqrt(scipy.linalg.eigh(K, M[n:, n:], eigvals_only=True)).round(2)} rad/s")
        Md = np.diag(inverse_mass_blocks(arm, th).M_tt)
        kp, kd = 6.25 * Md, 5.0 * Md
        A0, _ = sf._loop_matrices(arm, th, kp, kd, np.zeros((n, nq)), None)
        ev, V = np.linalg.eig(A0)
        for mode in range(1, nq + 1):
            try:
                sf.design_strain_rate_feedback(arm, kp, kd, th, zeta=0.999, mode=mode, h0=None)
                print(f"  strain_mode {mode}: reaches 0.999")
            except ValueError as exc:
                print(f"  strain_mode {mode}: {exc}")
        rng = np.random.default_rng(args.seed)
        gains = np.geomspace(1e-3, 1e6, 150)
        for j in sorted((j for j in range(len(ev)) if ev[j].imag > 1.0), key=lambda j: abs(ev[j])):
            best = -ev[j].real / abs(ev[j])
            for _ in range(args.trials):
                b = rng.normal(size=n)
                c = np.real(V[N + n:2 * N, j] * np.exp(2j * np.pi * rng.uniform()))
                _, A1 = sf._loop_matrices(arm, th, kp, kd, np.outer(b, c), None)
                best = max(best, _follow(A0, A1, ev[j], gains))
            print(f"  PD-loop mode {abs(ev[j]):8.2f} rad/s, damping {-ev[j].real / abs(ev[j]):.4f}: best of "
                  f"{args.trials} random rank-one rate feedbacks {best:.3f}")


if __name__ == "__main__":
    main()
