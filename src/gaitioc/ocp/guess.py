"""A built-in initial guess that already walks, so a cold ``predict`` converges.

Joint angles follow smooth, periodic approximations of normal sagittal gait kinematics (hip
flexion ≈ 25° at heel strike falling to −10° at toe-off of the other side; knee flexion ≈ 15° in
loading response and 60° in swing; ankle plantarflexion at push-off), the left leg half a cycle
behind the right. The half cycle starts at right heel strike. The pelvis height is set at every
instant so that the lowest contact sphere just touches the floor (1 mm indentation): no sinking and
no two-footed hop. Speeds and accelerations are the exact derivatives of these curves.
"""
from __future__ import annotations

import numpy as np

from gaitioc.model.dynamics import GaitModel
from gaitioc.ocp.problem import Guess


def _bump(phase, centre, width):
    """A periodic Gaussian bump on the gait-cycle phase in [0, 1)."""
    d = (phase - centre + 0.5) % 1.0 - 0.5
    return np.exp(-0.5 * (d / width) ** 2)


REFERENCE_STEP = 0.6  # m: step length of the template (1.2 m/s, 1 s stride)


def leg_angles_deg(phase: np.ndarray, step_scale: float = 1.0) -> dict[str, np.ndarray]:
    """Hip flexion, knee angle (negative = flexion), ankle and mtp angles over the gait cycle.

    ``step_scale`` stretches the sagittal excursions for longer or shorter steps than the
    template's 0.6 m (the step length of 1.2 m/s at a 1 s stride).
    """
    k = float(np.clip(step_scale, 0.6, 1.6))
    hip = k * (7.5 + 17.5 * np.cos(2 * np.pi * phase))
    knee = -(4.0 + k * 14.0 * _bump(phase, 0.15, 0.07) + 55.0 * np.sqrt(k) * _bump(phase, 0.72, 0.10))
    ankle = k * (-4.0 * _bump(phase, 0.06, 0.04) + 10.0 * _bump(phase, 0.43, 0.10)
                 - 18.0 * _bump(phase, 0.62, 0.05))
    mtp = 15.0 * _bump(phase, 0.55, 0.05)
    return {"hip_flexion": hip, "knee_angle": knee, "ankle_angle": ankle, "mtp_angle": mtp}


def walking_guess(model: GaitModel, speed: float, half_cycle_time: float, n: int = 101,
                  activation: float = 0.1) -> Guess:
    """Trajectories of a plausible half gait cycle on ``n`` samples."""
    t = np.linspace(0.0, half_cycle_time, n)
    names = model.coordinate_names
    q = np.zeros((n, model.nq))

    def angles(tt):
        out = np.zeros((len(tt), model.nq))
        for side, shift in (("r", 0.0), ("l", 0.5)):
            phase = (tt / (2 * half_cycle_time) + shift) % 1.0
            for key, deg in leg_angles_deg(phase, speed * half_cycle_time / REFERENCE_STEP).items():
                name = f"{key}_{side}"
                if name in names:
                    out[:, names.index(name)] = np.radians(deg)
        out[:, names.index("pelvis_tx")] = speed * tt
        return out

    q = angles(t)
    q[:, names.index("pelvis_ty")] = _standing_height(model, q)
    # exact derivatives of the smooth curves by central differences on a fine grid
    dt = 1e-4
    qp, qm = angles(t + dt), angles(t - dt)
    qp[:, names.index("pelvis_ty")] = _standing_height(model, qp)
    qm[:, names.index("pelvis_ty")] = _standing_height(model, qm)
    qdot = (qp - qm) / (2 * dt)
    qddot = (qp - 2 * q + qm) / dt**2
    a = np.full((n, model.nm), activation)
    return Guess(t, q, qdot, qddot, a, a.copy(), np.zeros((n, model.n_actuators)))


def _standing_height(model: GaitModel, q: np.ndarray, indentation: float = 1e-3) -> np.ndarray:
    """Pelvis height that puts the lowest contact sphere ``indentation`` into the floor."""
    names = model.coordinate_names
    i_ty = names.index("pelvis_ty")
    q0 = q.copy()
    q0[:, i_ty] = 0.0
    desc = model.desc
    from gaitioc.model.kinematics import body_poses, point_position

    heights = np.empty(len(q))
    for k, row in enumerate(q0):
        poses = body_poses(desc, dict(zip(names, row)))
        heights[k] = min(float(point_position(poses, s.body, s.location)[1]) - s.radius for s in desc.contacts)
    return -heights - indentation
