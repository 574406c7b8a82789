"""Smooth sphere–floor contact, written to match Simbody's SmoothSphereHalfSpaceForce exactly.

Source: simbody ``Simbody/src/SmoothSphereHalfSpaceForce.cpp`` (``calcForce``), wrapped by
opensim-core ``OpenSim/Simulation/Model/SmoothSphereHalfSpaceForce.cpp`` (property mapping:
``constant_contact_force`` → cf, ``hertz_smoothing`` → bd, ``hunt_crossley_smoothing`` → bv; our
:class:`~gaitioc.model.description.ContactSphere` calls cf ``derivative_smoothing``).

The floor is the ground half-space y ≤ 0 (OpenSim ContactHalfSpace rotated by −π/2 about z, so
its frame x axis, Simbody's contact ``normal``, is (0, −1, 0), pointing from the sphere into the
floor). With centre c and radius R:

* indentation δ = R − c_y;
* contact point p = c + R·n − ½δ·n = (c_x, −δ/2, c_z): midway between the sphere's lowest point
  and the plane (equal material stiffness, Sherman et al. 2011);
* v = velocity of the sphere-body station at p = v_c + ω × (p − c); v_n = v·n = −v_y,
  v_t = v − v_n n;
* k = ½·E^(2/3), f_H = (4/3)·k·sqrt(R k)·(sqrt(δ² + cf))^(3/2)·(½ + ½ tanh(bd·δ));
* f_HC = f_H·(1 + (3/2)·c·v_n)·(½ + ½ tanh(bv·(v_n + 2/(3c))));
* v_slip = sqrt(|v_t|² + cf), v_r = v_slip/v_trans,
  f_f = f_HC·(min(v_r, 1)·(μ_d + 2(μ_s − μ_d)/(1 + v_r²)) + μ_v·v_slip);
* Simbody's ``force`` = f_HC·n + f_f·v_t/v_slip is applied to the floor; the sphere body gets
  −force at the station coinciding with p. Here we return the force ON THE SPHERE:
  F = (−f_f·v_tx/v_slip, f_HC, −f_f·v_tz/v_slip) (z = 0 for in-plane motion).

Note ``min(v_r, 1)`` is kept as in Simbody (continuous, with a kink at v_r = 1).
"""
from __future__ import annotations

import casadi as ca

from gaitioc.model.description import ContactSphere


def sphere_floor_force(center, center_velocity, omega_z, sphere: ContactSphere):
    """Force on the sphere (3) and its application point (3) in ground.

    ``center``, ``center_velocity``: 3-vectors (z may be 0); ``omega_z``: angular velocity of the
    sphere's body about z (needed because the force acts at the contact point, not the centre).
    Works on CasADi symbols and numbers.
    """
    R = sphere.radius
    cf = sphere.derivative_smoothing
    bd, bv = sphere.hertz_smoothing, sphere.hunt_crossley_smoothing
    c = sphere.dissipation
    cx, cy, cz = center[0], center[1], center[2]
    indentation = R - cy
    # contact point: centre + R n − ½ δ n with n = (0, −1, 0)
    px, py, pz = cx, cy - R + 0.5 * indentation, cz
    # velocity of the body station at p: v_c + ω ẑ × (p − c)
    rx, ry = px - cx, py - cy
    vx = center_velocity[0] - omega_z * ry
    vy = center_velocity[1] + omega_z * rx
    vz = center_velocity[2]
    vnormal = -vy  # dot(v, n)
    vtx, vtz = vx, vz  # v − vnormal n (y component cancels)
    k = 0.5 * sphere.stiffness ** (2.0 / 3.0)
    fh_pos = (4.0 / 3.0) * k * ca.sqrt(R * k) * ca.power(ca.sqrt(indentation**2 + cf), 1.5)
    fh_smooth = fh_pos * (0.5 + 0.5 * ca.tanh(bd * indentation))
    fhc_pos = fh_smooth * (1.0 + 1.5 * c * vnormal)
    fhc_smooth = fhc_pos * (0.5 + 0.5 * ca.tanh(bv * (vnormal + 2.0 / (3.0 * c))))
    vslip = ca.sqrt(vtx**2 + vtz**2 + cf)
    vrel = vslip / sphere.transition_velocity
    ud, us, uv = sphere.dynamic_friction, sphere.static_friction, sphere.viscous_friction
    ff = fhc_smooth * (ca.fmin(vrel, 1.0) * (ud + 2.0 * (us - ud) / (1.0 + vrel**2)) + uv * vslip)
    # Simbody: force = fhc n + ff v_t/v_slip on the half-space; −force on the sphere.
    force = ca.vertcat(-ff * vtx / vslip, fhc_smooth, -ff * vtz / vslip)
    point = ca.vertcat(px, py, pz)
    return force, point


def sphere_floor_function(sphere: ContactSphere) -> ca.Function:
    """Function('contact_<name>', [c(3), v_c(3), omega_z], [force_on_sphere(3), point(3)])."""
    c, v, w = ca.SX.sym("c", 3), ca.SX.sym("v", 3), ca.SX.sym("omega_z")
    f, p = sphere_floor_force(c, v, w, sphere)
    return ca.Function(f"contact_{sphere.name}", [c, v, w], [f, p], ["c", "v", "omega_z"], ["force", "point"])
