"""Validation: the planar flexible arm rebuilt in EXUDYN (ANCF cable elements), an engine flexarm did not write.

Where it sits: outside the pipeline (model -> control -> simulation -> analysis ->
experiments -> report); it is the reference the *model* and the *simulation* are
checked against, used by ``tests/test_exudyn_validation.py`` and by
``scripts/validation_exudyn.py`` (which writes the tables of
``docs/validation_exudyn.md``).  It needs the optional extra
``pip install "flexarm[validation]"`` (EXUDYN, https://github.com/jgerstmayr/EXUDYN).

The EXUDYN model shares no mechanics with flexarm: it reads only the physical
parameters of an arm (:class:`ArmSpec`, lengths, densities, rigidities, masses and
inertias) and builds, for each link ``i``,

* a hub ``H_i`` (``ObjectRigidBody2D``, inertia ``hub_inertia[i]``, no mass)
  joined to its carrier ``C_i`` (ground for joint 1, the tip body of link
  ``i-1`` otherwise) by a revolute joint (``ObjectJointGeneric`` constraining the
  two in-plane translations; also the rotation for ``joints="locked"``);
* the link, ``elements`` geometrically exact ANCF cable elements
  (``ObjectANCFCable2D``, Gerstmayr's cubic position/slope element: axial strain
  ``|r'| - 1`` and curvature, so large deflections and the shortening of the
  chord are modelled) of mass per length ``rho_i``, bending stiffness ``EI_i`` and
  a penalty axial stiffness ``EA_i = axial_factor EI_i / l_i^2`` (inextensible
  in the limit), clamped at its root to ``H_i`` (``ObjectJointGeneric``: both
  translations and the rotation of the cable's tangent);
* the tip body ``T_i`` (``ObjectRigidBody2D``: the lumped mass ``m_i`` and rotary
  inertia ``J_i``) clamped to the cable's tip in the same way;
* optionally a geared rotor ``R_i`` on the carrier (``rotor_inertia[i]`` =
  ``J_m``, ``gear_ratio[i]`` = ``N``): a rigid body pinned to the carrier at the
  joint whose rotation relative to the carrier is ``N`` times the joint angle
  (``ObjectConnectorCoordinate`` between two relative-rotation markers), i.e.
  it turns at ``omega_carrier + N dtheta_i``.

Joint torques ``tau_i`` act on ``H_i`` with the reaction on ``C_i``
(``LoadTorqueVector`` with a load user function); with a rotor the same virtual
work ``tau_i dtheta_i`` is the motor torque ``tau_i / N`` between rotor and
carrier, so the joint-side torque is applied.

Outputs are defined as in flexarm: ``theta_i`` = rotation of ``H_i`` minus
rotation of ``C_i`` (the root tangent of link ``i`` relative to the tip tangent of
link ``i-1``); the tip deflection of link ``i`` is the tip position relative to
the root, projected on the normal of the root tangent (flexarm: ``sum_j q_ij``).
The modal coordinates seen by a controller are the least-squares fit of the
design model's mode shapes to the transverse deflection of the cable at its
material points (as :func:`flexarm.simulation.measurement_matrix` does between
two assumed-modes models).

Numerics: natural frequencies from ``ComputeODE2Eigenvalues`` (dense, projected
on the null space of the constraint Jacobian) about the undeformed
configuration; time responses from EXUDYN's implicit generalized-alpha solver
(index-3 constraints) with a fixed step, spectral radius ``rho_inf`` (< 1 as
EXUDYN requires for index 3; 0.98 by default: numerical damping of a mode of
frequency ``omega`` is O((omega h)^3)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

try:  # the optional extra; callers decide whether a missing EXUDYN skips or fails
    import exudyn as exu
    from exudyn import itemInterface as ii
except ImportError:  # pragma: no cover - exercised only without the extra
    exu = None
    ii = None

__all__ = ["ArmSpec", "ExudynArm", "ModalFit", "SolverStopped", "available", "closed_loop", "flexarm_open_loop",
           "matched_bending_damping", "stiffness_proportional_plant", "torque_pulse"]


class SolverStopped(RuntimeError):
    """EXUDYN's implicit solver gave up (e.g. a diverging closed loop); ``.time`` is the last recorded instant."""

    def __init__(self, message, time):
        super().__init__(message)
        self.time = time


def available() -> bool:
    """True when EXUDYN can be imported."""
    return exu is not None


def _per_link(name, value, n, default):
    if value is None:
        return (float(default),) * n
    vals = tuple(float(v) for v in value)
    if len(vals) != n:
        raise ValueError(f"{name} must have one entry per link ({n}), got {len(vals)}")
    return vals


@dataclass(frozen=True)
class ArmSpec:
    """Physical parameters of a planar arm (SI units), one entry per link.

    ``rotor_inertia`` ``J_m`` and ``gear_ratio`` ``N`` describe a geared rotor on
    each joint's carrier (zero inertia: no rotor).  ``bending_damping`` ``d_K``
    (N m^2 s, default 0) is the cable's material damping: bending moment
    ``EI kappa + d_K dkappa/dt``, i.e. damping proportional to the bending
    stiffness with factor ``d_K / EI`` (:func:`matched_bending_damping`).
    """

    length: tuple
    density: tuple
    rigidity: tuple
    tip_mass: tuple
    tip_inertia: tuple
    hub_inertia: tuple
    rotor_inertia: tuple = field(default=None)
    gear_ratio: tuple = field(default=None)
    bending_damping: tuple = field(default=None)

    def __post_init__(self):
        n = len(self.length)
        for name in ("density", "rigidity", "tip_mass", "tip_inertia", "hub_inertia"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name} must have one entry per link ({n}), got {len(getattr(self, name))}")
        object.__setattr__(self, "rotor_inertia", _per_link("rotor_inertia", self.rotor_inertia, n, 0.0))
        object.__setattr__(self, "gear_ratio", _per_link("gear_ratio", self.gear_ratio, n, 1.0))
        object.__setattr__(self, "bending_damping", _per_link("bending_damping", self.bending_damping, n, 0.0))
        if any(not (d >= 0.0 and math.isfinite(d)) for d in self.bending_damping):
            raise ValueError(f"bending_damping must be finite and >= 0, got {self.bending_damping}")

    @property
    def n(self) -> int:
        return len(self.length)

    @classmethod
    def from_flexarm(cls, arm, rotor_inertia=None, gear_ratio=None, bending_damping=None) -> "ArmSpec":
        """The parameters of a :class:`flexarm.FlexibleArm` (its public fields only).

        Rotors are read from ``arm.rotor_inertia`` / ``arm.gear_ratio`` when the arm
        has them, unless given here.  The cable is undamped unless
        ``bending_damping`` is given (flexarm's modal damping has no ANCF
        counterpart; :func:`matched_bending_damping` gives the closest one).
        """
        if rotor_inertia is None:
            rotor_inertia = getattr(arm, "rotor_inertia", None)
        if gear_ratio is None:
            gear_ratio = getattr(arm, "gear_ratio", None)
        return cls(
            length=tuple(k.length for k in arm.links), density=tuple(k.density for k in arm.links),
            rigidity=tuple(k.rigidity for k in arm.links), tip_mass=tuple(k.tip_mass for k in arm.links),
            tip_inertia=tuple(k.tip_inertia for k in arm.links), hub_inertia=tuple(float(h) for h in arm.hub_inertia),
            rotor_inertia=rotor_inertia, gear_ratio=gear_ratio, bending_damping=bending_damping,
        )


def matched_bending_damping(arm, zeta=None) -> tuple:
    """Cable damping ``d_K`` per link that damps each link's first assumed mode as flexarm does.

    flexarm damps mode ``j`` of link ``i`` by ``D_jj = 2 zeta omega_ij m_ij``
    (its clamped-mass frequency and modal mass); the cable's bending damping
    adds ``(d_K / EI) K``, i.e. ``D_jj = (d_K / EI) omega_ij^2 m_ij``.  Equal on
    the first mode of every link: ``d_K,i = 2 zeta EI_i / omega_i1``; higher
    modes then get ``zeta omega_ij / omega_i1`` (stiffness-proportional, more
    than flexarm's constant ``zeta``).  ``zeta`` defaults to the arm's damping ratio.
    """
    zeta = arm.damping_ratio if zeta is None else float(zeta)
    return tuple(2.0 * zeta * link.rigidity / w[0] for link, w in zip(arm.links, arm.mode_frequencies()))


def stiffness_proportional_plant(arm, bending_damping):
    """A copy of ``arm`` whose viscous damping is the cable's: ``D = (d_K,i / EI_i) K`` on link i's modes.

    The damping model of :class:`ExudynArm` with ``bending_damping`` (to the order
    of the assumed-modes model: the dissipated power ``d_K ∫ (w'')_t^2 ds``), in
    place of flexarm's modal ``2 zeta omega m``.  ``K`` is diagonal for
    clamped-mass and Ritz ("servo") shapes, so ``D`` fits flexarm's diagonal damping
    array; built by replacing that array of the copy (flexarm has no such option).
    """
    import dataclasses

    plant = arm.replace(damping_ratio=0.0)
    a = plant.arrays
    K = a.stiff
    n = plant.n_joints
    Kq = K[n:, n:]
    if np.abs(Kq - np.diag(np.diag(Kq))).max() > 1e-9 * np.abs(Kq).max():
        raise ValueError("the arm's stiffness matrix is not diagonal: D = beta K does not fit a diagonal damping")
    damping = np.zeros_like(a.damping)
    for i, (link, d) in enumerate(zip(plant.links, bending_damping)):
        o, m = a.off[i], a.nmodes[i]
        damping[o:o + m] = d / link.rigidity * np.diag(K)[o:o + m]
    plant.__dict__["arrays"] = dataclasses.replace(a, damping=damping)  # the cached property's slot
    return plant


def torque_pulse(amplitude, duration):
    """Smooth torque pulse ``tau(t) = A sin(2 pi t / T)`` on ``[0, T]`` (one period: zero net impulse), 0 after.

    Returns a function of ``t`` giving the ``(n,)`` torques.
    """
    amp = np.asarray(amplitude, dtype=float)

    def tau(t):
        if t >= duration or t <= 0.0:
            return np.zeros_like(amp)
        return amp * math.sin(2.0 * math.pi * t / duration)

    return tau


class ExudynArm:
    """The arm built in EXUDYN with ANCF cable elements, in a configuration ``theta``.

    Parameters
    ----------
    spec : ArmSpec
        Physical parameters.
    theta : sequence of float
        Joint angles of the (undeformed, straight-link) initial configuration (rad).
    elements : int
        ANCF cable elements per link (>= 1).
    joints : {"free", "locked"}
        Revolute joints, or joints welded at ``theta`` (locked-joint frequencies).
    axial_factor : float
        Penalty axial stiffness ``EA = axial_factor EI / l^2`` (> 0).
    dtheta : sequence of float, optional
        Initial joint rates (rad/s); default at rest.
    """

    def __init__(self, spec: ArmSpec, theta, elements: int = 8, joints: str = "free", axial_factor: float = 1e7,
                 dtheta=None):
        if not available():
            raise ImportError("EXUDYN is not installed: pip install 'flexarm[validation]'")
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (spec.n,):
            raise ValueError(f"theta must have shape ({spec.n},), got {theta.shape}")
        if int(elements) != elements or elements < 1:
            raise ValueError(f"elements must be an integer >= 1, got {elements!r}")
        if joints not in ("free", "locked"):
            raise ValueError(f"joints = {joints!r} must be 'free' or 'locked'")
        if not axial_factor > 0:
            raise ValueError(f"axial_factor must be > 0, got {axial_factor!r}")
        self.spec = spec
        self.theta0 = theta
        self.elements = int(elements)
        self.joints = joints
        self.axial_factor = float(axial_factor)
        self._torque = np.zeros(spec.n)
        self._profile = None
        self._build(np.zeros(spec.n) if dtheta is None else np.asarray(dtheta, dtype=float))

    # ------------------------------------------------------------------ model
    def _build(self, dtheta):
        sp, ne = self.spec, self.elements
        self.SC = exu.SystemContainer()
        mbs = self.mbs = self.SC.AddSystem()
        ground = mbs.AddObject(ii.ObjectGround())
        carrier_body, carrier_pos, carrier_angle = ground, np.zeros(2), 0.0
        carrier_node = None
        carrier_omega, carrier_vel = 0.0, np.zeros(2)
        self.hub_nodes, self.tip_nodes, self.cable_nodes, self.cables, self.rotor_nodes = [], [], [], [], []
        self.carrier_nodes = []
        alpha, omega = 0.0, 0.0
        for i in range(sp.n):
            alpha += self.theta0[i]
            omega += dtheta[i]
            t = np.array([math.cos(alpha), math.sin(alpha)])
            nrm = np.array([-t[1], t[0]])
            o = carrier_pos
            vo = carrier_vel
            # hub of joint i: turns with link i's root
            nh = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[o[0], o[1], alpha],
                                                initialVelocities=[vo[0], vo[1], omega]))
            bh = mbs.AddObject(ii.ObjectRigidBody2D(nodeNumber=nh, mass=0.0, inertia=sp.hub_inertia[i]))
            m_c = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=carrier_body, localPosition=self._local(carrier_body, ground, o, carrier_pos, carrier_angle)))
            m_h = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=bh, localPosition=[0.0, 0.0, 0.0]))
            mbs.AddObject(ii.ObjectJointGeneric(markerNumbers=[m_c, m_h],
                                                constrainedAxes=[1, 1, 0, 0, 0, 1 if self.joints == "locked" else 0]))
            # joint torque on the hub, reaction on the carrier
            mbs.AddLoad(ii.LoadTorqueVector(markerNumber=m_h, loadVector=[0.0, 0.0, 0.0],
                                            loadVectorUserFunction=self._torque_function(i, +1.0)))
            if carrier_body != ground:
                mbs.AddLoad(ii.LoadTorqueVector(markerNumber=m_c, loadVector=[0.0, 0.0, 0.0],
                                                loadVectorUserFunction=self._torque_function(i, -1.0)))
            if sp.rotor_inertia[i] > 0.0:
                self.rotor_nodes.append(self._add_rotor(i, carrier_body, o, vo, carrier_angle,
                                                        carrier_omega + sp.gear_ratio[i] * dtheta[i], bh, m_c))
            else:
                self.rotor_nodes.append(None)
            # the link: ANCF cable elements, straight at alpha
            L, h = sp.length[i], sp.length[i] / ne
            EA = self.axial_factor * sp.rigidity[i] / L**2
            nodes = []
            for k in range(ne + 1):
                p = o + k * h * t
                v = vo + omega * k * h * nrm  # rigid rotation about the root
                nodes.append(mbs.AddNode(ii.NodePoint2DSlope1(referenceCoordinates=[p[0], p[1], t[0], t[1]],
                                                              initialVelocities=[v[0], v[1], -omega * t[1], omega * t[0]])))
            cables = [mbs.AddObject(ii.ObjectANCFCable2D(nodeNumbers=[nodes[k], nodes[k + 1]], length=h,
                                                         massPerLength=sp.density[i], bendingStiffness=sp.rigidity[i],
                                                         axialStiffness=EA, bendingDamping=sp.bending_damping[i]))
                      for k in range(ne)]
            m_root = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=cables[0], localPosition=[0.0, 0.0, 0.0]))
            mbs.AddObject(ii.ObjectJointGeneric(markerNumbers=[m_h, m_root], constrainedAxes=[1, 1, 0, 0, 0, 1]))
            # tip body: lumped mass and rotary inertia, clamped to the cable's tip
            tip = o + L * t
            vt = vo + omega * L * nrm
            nt = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[tip[0], tip[1], alpha],
                                                initialVelocities=[vt[0], vt[1], omega]))
            bt = mbs.AddObject(ii.ObjectRigidBody2D(nodeNumber=nt, mass=sp.tip_mass[i], inertia=sp.tip_inertia[i]))
            m_tipc = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=cables[-1], localPosition=[h, 0.0, 0.0]))
            m_tipb = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=bt, localPosition=[0.0, 0.0, 0.0]))
            mbs.AddObject(ii.ObjectJointGeneric(markerNumbers=[m_tipb, m_tipc], constrainedAxes=[1, 1, 0, 0, 0, 1]))
            self.hub_nodes.append(nh)
            self.tip_nodes.append(nt)
            self.carrier_nodes.append(carrier_node)
            self.cable_nodes.append(nodes)
            self.cables.append(cables)
            carrier_body, carrier_pos, carrier_angle, carrier_node = bt, tip, alpha, nt
            carrier_omega, carrier_vel = omega, vt
        mbs.Assemble()
        self._ref = np.array(mbs.systemData.GetODE2Coordinates(exu.ConfigurationType.Reference))
        self._index = {}

    @staticmethod
    def _local(body, ground, point, body_pos, body_angle):
        """Body-fixed position of a global ``point`` (ground: global coordinates)."""
        if body == ground:
            return [float(point[0]), float(point[1]), 0.0]
        c, s = math.cos(body_angle), math.sin(body_angle)
        d = np.asarray(point) - body_pos
        return [c * d[0] + s * d[1], -s * d[0] + c * d[1], 0.0]

    def _add_rotor(self, i, carrier_body, o, vo, carrier_angle, omega_r, hub_body, m_c):
        """Geared rotor on the carrier: rotation relative to the carrier = N x joint angle."""
        mbs, sp = self.mbs, self.spec
        N = sp.gear_ratio[i]
        nr = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[o[0], o[1], carrier_angle],
                                            initialVelocities=[vo[0], vo[1], omega_r]))
        br = mbs.AddObject(ii.ObjectRigidBody2D(nodeNumber=nr, mass=0.0, inertia=sp.rotor_inertia[i]))
        m_r = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=br, localPosition=[0.0, 0.0, 0.0]))
        mbs.AddObject(ii.ObjectJointGeneric(markerNumbers=[m_c, m_r], constrainedAxes=[1, 1, 0, 0, 0, 0]))
        # relative rotations about z, with continuation nodes for angles beyond +-pi
        nd_r = mbs.AddNode(ii.NodeGenericData(initialCoordinates=[0.0], numberOfDataCoordinates=1))
        nd_h = mbs.AddNode(ii.NodeGenericData(initialCoordinates=[0.0], numberOfDataCoordinates=1))
        rel_r = mbs.AddMarker(ii.MarkerBodiesRelativeRotationCoordinate(bodyNumbers=[carrier_body, br], nodeNumber=nd_r,
                                                                         axis0=[0.0, 0.0, 1.0]))
        rel_h = mbs.AddMarker(ii.MarkerBodiesRelativeRotationCoordinate(bodyNumbers=[carrier_body, hub_body],
                                                                         nodeNumber=nd_h, axis0=[0.0, 0.0, 1.0],
                                                                         offset=float(self.theta0[i])))
        # factor1 * rel_h - rel_r = 0
        mbs.AddObject(ii.ObjectConnectorCoordinate(markerNumbers=[rel_r, rel_h], factor1=N, offset=0.0))
        return nr

    def _torque_function(self, i, sign):
        def f(mbs, t, load):
            tau = self._torque[i] if self._profile is None else float(self._profile(t)[i])
            return [0.0, 0.0, sign * tau]
        return f

    # ------------------------------------------------------------------ state
    def _idx(self, node):
        if node not in self._index:
            self._index[node] = self.mbs.GetNodeODE2Index(node)
        return self._index[node]

    def state(self):
        """Current ``theta, dtheta`` (n,) and the node coordinates (absolute) of every cable, per link."""
        sd = self.mbs.systemData
        q = self._ref + np.asarray(sd.GetODE2Coordinates())
        v = np.asarray(sd.GetODE2Coordinates_t())
        return q, v

    def joint_angles(self, q, v):
        """``theta_i`` and ``dtheta_i``: hub rotation minus carrier rotation."""
        th, dth = np.empty(self.spec.n), np.empty(self.spec.n)
        for i in range(self.spec.n):
            a = self._idx(self.hub_nodes[i]) + 2
            c = self.carrier_nodes[i]
            th[i] = q[a] - (q[self._idx(c) + 2] if c is not None else 0.0)
            dth[i] = v[a] - (v[self._idx(c) + 2] if c is not None else 0.0)
        return th, dth

    def link_frame(self, i, q):
        """Root position ``o``, root angle ``alpha`` of link ``i`` (from its hub)."""
        a = self._idx(self.hub_nodes[i])
        return q[a:a + 2], q[a + 2]

    def _cable_columns(self, i):
        key = ("cable", i)
        if key not in self._index:
            idx = np.array([self._idx(nd) for nd in self.cable_nodes[i]])
            self._index[key] = idx[:, None] + np.arange(4)[None, :]
        return self._index[key]

    def link_points(self, i, q, v, s):
        """Position and velocity of material points at arc lengths ``s`` of link ``i``, in its root frame.

        Cubic Hermite interpolation of the nodal positions and slopes (the ANCF
        cable's own shape functions), ``(len(s), 2)`` each.
        """
        ne, L = self.elements, self.spec.length[i]
        h = L / ne
        s = np.asarray(s, dtype=float)
        k = np.minimum((s / h).astype(int), ne - 1)
        xi = s / h - k
        N1 = 1 - 3 * xi**2 + 2 * xi**3
        N2 = h * (xi - 2 * xi**2 + xi**3)
        N3 = 3 * xi**2 - 2 * xi**3
        N4 = h * (-xi**2 + xi**3)
        o, alpha = self.link_frame(i, q)
        ao = self._idx(self.hub_nodes[i])
        vo, om = v[ao:ao + 2], v[ao + 2]
        c, sn = math.cos(alpha), math.sin(alpha)
        R = np.array([[c, -sn], [sn, c]])
        cols = self._cable_columns(i)
        P, V = q[cols], v[cols]  # (ne + 1, 4): x, y, x', y' of every node
        pos = N1[:, None] * P[k, :2] + N2[:, None] * P[k, 2:] + N3[:, None] * P[k + 1, :2] + N4[:, None] * P[k + 1, 2:]
        vel = N1[:, None] * V[k, :2] + N2[:, None] * V[k, 2:] + N3[:, None] * V[k + 1, :2] + N4[:, None] * V[k + 1, 2:]
        d = pos - o
        local = d @ R  # R^T d
        # velocity in the rotating root frame: R^T (v - vo) - omega x local
        vrel = (vel - vo) @ R
        local_v = vrel - om * np.stack([-local[:, 1], local[:, 0]], axis=1)
        return local, local_v

    def tip_deflections(self, q):
        """Tip deflection of every link: tip position relative to the root, normal to the root tangent (m)."""
        out = np.empty(self.spec.n)
        for i in range(self.spec.n):
            o, alpha = self.link_frame(i, q)
            b = self._idx(self.tip_nodes[i])
            d = q[b:b + 2] - o
            out[i] = -math.sin(alpha) * d[0] + math.cos(alpha) * d[1]
        return out

    def tip_positions(self, q):
        """Position of every link's tip in the base frame, (n, 2)."""
        return np.array([q[self._idx(nd):self._idx(nd) + 2] for nd in self.tip_nodes])

    # ------------------------------------------------------------------ analysis
    def frequencies(self, count=None) -> np.ndarray:
        """Natural frequencies of the flexible motion about the initial configuration (rad/s, sorted).

        For free joints the ``n`` rigid-body (zero) eigenvalues are dropped.
        """
        ev, _ = self.mbs.ComputeODE2Eigenvalues()
        w = np.sort(np.sqrt(np.abs(np.asarray(ev))))
        if self.joints == "free":
            w = w[self.spec.n:]
        return w if count is None else w[:count]

    def simulate(self, duration, step, torque=None, record_every=1, controller=None, control_every=1,
                 spectral_radius=0.98):
        """Fixed-step generalized-alpha run from the initial state.

        Parameters
        ----------
        duration, step : float
            End time and fixed step (s).
        torque : callable, optional
            ``torque(t) -> (n,)`` open-loop joint torques (N m).
        record_every : int
            Record every this many steps.
        controller : callable, optional
            ``controller(model, q, v) -> tau``, called every ``control_every``
            steps (at the step's start, from EXUDYN's pre-step user function);
            its torque is held until the next call (zero-order hold).
        spectral_radius : float
            Generalized-alpha ``rho_inf`` in (0, 1).

        Returns
        -------
        dict with ``t`` (k,), ``theta``, ``dtheta``, ``tip_deflection`` (k, n), ``tip`` (k, n, 2),
        ``tau`` (k, n) (torque applied from that instant on).
        """
        n_steps = int(round(duration / step))
        if abs(n_steps * step - duration) > 1e-9 * duration:
            raise ValueError(f"duration {duration} must be a multiple of step {step}")
        rows = {k: [] for k in ("t", "theta", "dtheta", "tip_deflection", "tip", "tau")}
        counter = {"k": 0}

        def record(t, q, v):
            th, dth = self.joint_angles(q, v)
            rows["t"].append(t)
            rows["theta"].append(th)
            rows["dtheta"].append(dth)
            rows["tip_deflection"].append(self.tip_deflections(q))
            rows["tip"].append(self.tip_positions(q))
            rows["tau"].append(self._torque.copy())

        def pre_step(mbs, t):
            try:
                return _pre_step(t)
            except Exception as exc:  # EXUDYN would only report "terminated": keep the cause
                counter["error"] = exc
                return False

        def _pre_step(t):
            k = counter["k"]
            q = v = None
            if controller is not None and k % control_every == 0:
                q, v = self.state()
                self._torque[:] = controller(self, q, v)
            elif torque is not None:
                self._torque[:] = torque(t)  # recorded only; the loads evaluate the profile themselves
            if k % record_every == 0:
                if q is None:
                    q, v = self.state()
                record(t, q, v)
            counter["k"] = k + 1
            return True

        # an open-loop profile is evaluated by the load user functions at EXUDYN's own load instants
        self._profile = torque if controller is None else None
        self.mbs.SetPreStepUserFunction(pre_step)
        ss = exu.SimulationSettings()
        ti = ss.timeIntegration
        ti.numberOfSteps = n_steps
        ti.endTime = n_steps * step
        ti.verboseMode = getattr(self, "verbose", 0)
        ti.generalizedAlpha.spectralRadius = spectral_radius
        # the Newton residual has a round-off floor of ~4e-15 EA (N) from the penalty axial forces
        ti.newton.relativeTolerance = 1e-8
        ti.newton.maxIterations = 50
        ti.newton.absoluteTolerance = 1e-13 * self.axial_factor * max(
            e / l**2 for e, l in zip(self.spec.rigidity, self.spec.length))
        ti.newton.useModifiedNewton = True  # the same result as full Newton to 1e-8 (checked on liu2018)
        ti.adaptiveStep = False
        ss.solution.file.write = False
        try:
            ok = self.mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha)
        except Exception as exc:
            if "error" in counter:
                raise counter["error"] from exc
            last = rows["t"][-1] if rows["t"] else 0.0
            raise SolverStopped(f"EXUDYN's solver stopped (Newton failed) after t = {last:.4f} s", last) from exc
        if "error" in counter:
            raise counter["error"]
        if not ok:
            raise RuntimeError("EXUDYN dynamic solver did not converge")
        if counter["k"] % record_every == 0:
            q, v = self.state()
            record(n_steps * step, q, v)
        return {k: np.array(val) for k, val in rows.items()}


# ---------------------------------------------------------------------- closed loop
class ModalFit:
    """The design model's modal coordinates and rates fitted to the ANCF deflection.

    Least squares along each link, ``q_d = (∫ Phi Phi^T ds)^-1 ∫ Phi w ds``, with
    ``w(s)`` the transverse coordinate, in the root frame, of the cable's material
    point at arc length ``s`` (the fit :func:`flexarm.simulation.measurement_matrix`
    makes between two assumed-modes models), on the design shapes' quadrature.
    """

    def __init__(self, design):
        self.rows = []
        for shapes in design.mode_shapes:
            s, w = shapes.quadrature()
            phi = shapes.shape(s)
            self.rows.append((s, np.linalg.solve((phi * w) @ phi.T, phi * w)))

    def __call__(self, model: ExudynArm, q, v):
        """``(q_d, dq_d)`` of the design model for EXUDYN coordinates ``q, v``."""
        qd, dqd = [], []
        for i, (s, P) in enumerate(self.rows):
            local, local_v = model.link_points(i, q, v, s)
            qd.append(P @ local[:, 1])
            dqd.append(P @ local_v[:, 1])
        return np.concatenate(qd), np.concatenate(dqd)


def closed_loop(design, controller, trajectory, duration, spec: ArmSpec, elements=8, substeps=1, dt=5e-4,
                axial_factor=1e7, spectral_radius=0.98, record_every=1):
    """A flexarm controller (plain-Python :class:`flexarm.simulation._reference.ReferenceController`) on the EXUDYN arm.

    The controller runs every ``dt`` (0.5 ms, the paper's period) at EXUDYN's
    pre-step instants and sees the joint angles and rates and the design model's
    modal coordinates fitted to the cable (:func:`modal_fit`); its torque is
    held over the ``substeps`` EXUDYN steps of the period.  The arm starts at
    rest, undeformed, at the trajectory's initial angles.

    Returns the dict of :meth:`ExudynArm.simulate` (recorded every
    ``record_every`` control periods).
    """
    from flexarm.simulation._reference import ReferenceController
    from flexarm.simulation.loop import prepare

    setup = prepare(design, controller, trajectory, duration, dt=dt)
    ctrl = ReferenceController(setup)
    theta0 = np.asarray(setup.arg("x"), dtype=float)[: design.n_joints]
    model = ExudynArm(spec, theta0, elements=elements, joints="free", axial_factor=axial_factor)

    fit = ModalFit(design)

    def law(m, q, v):
        th, dth = m.joint_angles(q, v)
        qd, dqd = fit(m, q, v)
        return ctrl.step(th, dth, qd, dqd)

    return model.simulate(duration, dt / substeps, controller=law, control_every=substeps,
                          record_every=substeps * record_every, spectral_radius=spectral_radius)


def flexarm_open_loop(arm, torque, duration, step, record_every=1, theta0=None):
    """flexarm's response to an open-loop torque profile: classical RK4 on ``FlexibleArm.accelerations``.

    The torque is evaluated at the RK4 stages' times.  Returns a dict with ``t``,
    ``theta``, ``dtheta``, ``tip_deflection`` and ``tip`` like :meth:`ExudynArm.simulate`.
    """
    n_steps = int(round(duration / step))
    n = arm.n_joints
    x = arm.configuration(np.zeros(n) if theta0 is None else theta0)
    xd = np.zeros_like(x)
    rows = {k: [] for k in ("t", "theta", "dtheta", "tip_deflection", "tip")}

    def record(t):
        rows["t"].append(t)
        rows["theta"].append(x[:n].copy())
        rows["dtheta"].append(xd[:n].copy())
        rows["tip_deflection"].append(arm.tip_deflections(x))
        rows["tip"].append(arm.tip_positions(x))

    h = step
    for k in range(n_steps):
        if k % record_every == 0:
            record(k * h)
        t = k * h
        tm = torque(t + 0.5 * h)
        a1 = arm.accelerations(x, xd, torque(t))
        v2 = xd + 0.5 * h * a1
        a2 = arm.accelerations(x + 0.5 * h * xd, v2, tm)
        v3 = xd + 0.5 * h * a2
        a3 = arm.accelerations(x + 0.5 * h * v2, v3, tm)
        v4 = xd + h * a3
        a4 = arm.accelerations(x + h * v3, v4, torque(t + h))
        x = x + h / 6.0 * (xd + 2.0 * v2 + 2.0 * v3 + v4)
        xd = xd + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    if n_steps % record_every == 0:
        record(n_steps * h)
    return {k: np.array(v) for k, v in rows.items()}
