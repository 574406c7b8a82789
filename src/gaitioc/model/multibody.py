"""Planar multibody equations of motion from a description: M(q) q̈ + c(q, q̇) = τ.

Kane's method on the sagittal-plane kinematics of :mod:`gaitioc.model.kinematics`: for each body
i with COM p_i(q) (x, y of ``Body.com`` only; z offsets do not act in the plane), J_i = ∂p_i/∂q,
orientation θ_i(q), J_θi = ∂θ_i/∂q and in-plane inertia Izz_i (third component of
``Body.inertia``, about the COM; products of inertia are zero):

    M = Σ m_i J_iᵀ J_i + Izz_i J_θiᵀ J_θi
    c = Σ m_i J_iᵀ (J̇_i q̇) + Izz_i J_θiᵀ (J̇_θi q̇) − m_i J_iᵀ g,   g = (0, −gravity)

with J̇ q̇ = ∂(J q̇)/∂q · q̇ (exact CasADi derivatives). Generalised coordinates and speeds are the
description's coordinates in tree order (q̇ = u for pin and planar joints, as in Simbody), so M
and c are those of the OpenSim model built from the same description.

A force F (in ground, planar) applied at the ground point p on body b maps to generalised forces
τ = J_oᵀ F + J_θᵀ ((p − o) × F)_z, o the body origin: the Jacobian-transpose of the body-fixed
station coinciding with p (Simbody's applyForceToBodyPoint).
"""
from __future__ import annotations

import casadi as ca

from gaitioc.model.description import ModelDescription
from gaitioc.model.kinematics import body_poses, point_position


class PlanarMultibody:
    """Symbolic (SX) planar rigid-body dynamics of a description.

    Attributes ``q``, ``qdot``, ``qddot`` are the SX symbols the expressions are built on;
    :meth:`functions` wraps them in casadi Functions.
    """

    def __init__(self, desc: ModelDescription):
        self.desc = desc
        self.coordinate_names = desc.coordinate_names
        self.nq = nq = len(self.coordinate_names)
        self.q = ca.SX.sym("q", nq)
        self.qdot = ca.SX.sym("qdot", nq)
        self.qddot = ca.SX.sym("qddot", nq)
        self.gravity = desc.gravity
        self.poses = body_poses(desc, {n: self.q[i] for i, n in enumerate(self.coordinate_names)})
        self.body_names = [b.name for b in desc.bodies]
        self.total_mass = desc.total_mass

        M = ca.SX.zeros(nq, nq)
        c = ca.SX.zeros(nq)
        g = ca.vertcat(0.0, -self.gravity)
        com_sum = ca.SX.zeros(2)
        comv_sum = ca.SX.zeros(2)
        coma_sum = ca.SX.zeros(2)
        potential = 0
        self.com_positions = {}
        for b in desc.bodies:
            p = ca.vertcat(*point_position(self.poses, b.name, b.com[:2]))
            th = self.poses[b.name][2]
            J = ca.jacobian(p, self.q)
            Jt = ca.jacobian(th, self.q)
            Jdqd = ca.jtimes(ca.mtimes(J, self.qdot), self.q, self.qdot)
            Jtdqd = ca.jtimes(ca.mtimes(Jt, self.qdot), self.q, self.qdot)
            izz = b.inertia[2]
            M += b.mass * ca.mtimes(J.T, J) + izz * ca.mtimes(Jt.T, Jt)
            c += b.mass * ca.mtimes(J.T, Jdqd) + izz * ca.mtimes(Jt.T, Jtdqd) - b.mass * ca.mtimes(J.T, g)
            com_sum += b.mass * p
            comv_sum += b.mass * ca.mtimes(J, self.qdot)
            coma_sum += b.mass * (ca.mtimes(J, self.qddot) + Jdqd)
            potential += b.mass * self.gravity * p[1]
            self.com_positions[b.name] = p
        self.M = M
        self.c = c
        self.com = com_sum / self.total_mass
        self.com_velocity = comv_sum / self.total_mass
        self.com_acceleration = coma_sum / self.total_mass
        self.kinetic_energy = 0.5 * ca.mtimes([self.qdot.T, M, self.qdot])
        self.potential_energy = potential

    # -- point kinematics and forces -------------------------------------------------------------
    def point(self, body: str, location):
        """Ground position (2) of a point fixed at ``location`` (x, y used) in ``body``."""
        return ca.vertcat(*point_position(self.poses, body, location[:2]))

    def point_velocity(self, body: str, location):
        """Ground velocity (2) of a body-fixed point."""
        return ca.jtimes(self.point(body, location), self.q, self.qdot)

    def angle(self, body: str):
        return self.poses[body][2]

    def angular_velocity(self, body: str):
        return ca.jtimes(self.poses[body][2], self.q, self.qdot)

    def point_force_generalised(self, body: str, point, force):
        """Generalised forces (nq) of the planar force ``force`` (2) applied at ground ``point`` (2)."""
        x, y, th = self.poses[body]
        o = ca.vertcat(x, y)
        Jo = ca.jacobian(o, self.q)
        Jt = ca.jacobian(th, self.q)
        moment = (point[0] - x) * force[1] - (point[1] - y) * force[0]
        return ca.mtimes(Jo.T, force[:2]) + Jt.T * moment

    # -- functions --------------------------------------------------------------------------------
    def mass_matrix_function(self) -> ca.Function:
        return ca.Function("mass_matrix", [self.q], [self.M], ["q"], ["M"])

    def bias_function(self) -> ca.Function:
        return ca.Function("bias", [self.q, self.qdot], [self.c], ["q", "qdot"], ["c"])

    def inverse_dynamics_function(self) -> ca.Function:
        tau = ca.mtimes(self.M, self.qddot) + self.c
        return ca.Function("inverse_dynamics", [self.q, self.qdot, self.qddot], [tau],
                           ["q", "qdot", "qddot"], ["tau"])

    def forward_dynamics_function(self) -> ca.Function:
        """Function('forward_dynamics', [q, qdot, tau], [qddot]) = M⁻¹(τ − c)."""
        tau = ca.SX.sym("tau", self.nq)
        return ca.Function("forward_dynamics", [self.q, self.qdot, tau], [ca.solve(self.M, tau - self.c)],
                           ["q", "qdot", "tau"], ["qddot"])

    def energy_function(self) -> ca.Function:
        """Function('energy', [q, qdot], [kinetic, potential]) (potential = Σ m g y_com)."""
        return ca.Function("energy", [self.q, self.qdot], [self.kinetic_energy, self.potential_energy],
                           ["q", "qdot"], ["kinetic", "potential"])

    def point_force_function(self, body: str) -> ca.Function:
        """Function('point_force_<body>', [q, point(2), force(2)], [tau(nq)])."""
        p, f = ca.SX.sym("point", 2), ca.SX.sym("force", 2)
        return ca.Function(f"point_force_{body}", [self.q, p, f], [self.point_force_generalised(body, p, f)],
                           ["q", "point", "force"], ["tau"])
