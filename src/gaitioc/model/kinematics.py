"""Planar forward kinematics from a description, for CasADi symbols and plain numbers alike.

A body's pose is (x, y, θ) of its frame origin in ground. Each joint maps the parent's joint frame
(at ``location_in_parent``) to the child's (at ``location_in_child``): a pin rotates by q about z;
a planar joint (OpenSim's PlanarJoint: rz, tx, ty) translates by (tx, ty) in the parent frame and
rotates by rz; a weld does nothing.
"""
from __future__ import annotations

from typing import Any, Mapping

import casadi as ca

from gaitioc.model.description import ModelDescription

Pose = tuple[Any, Any, Any]


def rotate(theta, p) -> tuple[Any, Any]:
    """Rotate the planar vector ``p`` by ``theta``."""
    c, s = ca.cos(theta), ca.sin(theta)
    return c * p[0] - s * p[1], s * p[0] + c * p[1]


def body_poses(desc: ModelDescription, q: Mapping[str, Any]) -> dict[str, Pose]:
    """Poses of all bodies for coordinate values ``q`` (name → value; missing ones are 0)."""
    poses: dict[str, Pose] = {"ground": (0.0, 0.0, 0.0)}
    for j in desc.joints:
        px, py, pth = poses[j.parent]
        jx, jy = rotate(pth, j.location_in_parent)
        jx, jy = px + jx, py + jy
        values = [q.get(c.name, 0.0) for c in j.coordinates]
        if j.type == "planar":
            tilt, tx, ty = values
            jx, jy = rotate(pth, (tx, ty))[0] + jx, rotate(pth, (tx, ty))[1] + jy
            th = pth + tilt
        elif j.type == "pin":
            th = pth + values[0]
        else:
            th = pth
        cx, cy = rotate(th, j.location_in_child)
        poses[j.child] = (jx - cx, jy - cy, th)
    return poses


def point_position(poses: Mapping[str, Pose], body: str, location) -> tuple[Any, Any]:
    """Ground position of a point fixed at ``location`` in ``body``."""
    x, y, th = poses[body]
    dx, dy = rotate(th, location)
    return x + dx, y + dy
