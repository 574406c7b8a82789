"""A human-readable summary of a model description."""
from __future__ import annotations

from gaitioc.model.description import ModelDescription


def summary(desc: ModelDescription) -> str:
    """DoFs, muscles, contacts, actuators, masses and fit errors, as plain text."""
    a = desc.anthropometry
    lines = [f"model {desc.name}"]
    if a is not None:
        lines.append(f"  subject: {a.mass:.1f} kg, {a.height:.2f} m, leg length {a.leg_length:.3f} m")
    lines.append(f"  total mass: {desc.total_mass:.2f} kg in {len(desc.bodies)} bodies")
    lines.append(f"  degrees of freedom ({len(desc.coordinates)}): {', '.join(desc.coordinate_names)}")
    lines.append(f"  muscles ({len(desc.muscles)}):")
    for m in desc.muscles:
        p = m.path_polynomial
        fit = (f"path poly order {p.order} in {','.join(p.coordinates)}, max fit error {p.fit_max * 1e3:.2f} mm"
               if p else "geometric path (no polynomial fit)")
        lines.append(f"    {m.name:<14} F_iso {m.max_isometric_force:7.0f} N  l_opt {m.optimal_fiber_length:.4f} m"
                     f"  l_ts {m.tendon_slack_length:.4f} m  {fit}")
    lines.append(f"  contact spheres ({len(desc.contacts)}): "
                 + ", ".join(f"{c.name}@{c.body}(r={c.radius:.3f})" for c in desc.contacts))
    lines.append(f"  passive torques ({len(desc.passive_torques)}): "
                 + ", ".join(f"{t.coordinate}[{t.kind}]" for t in desc.passive_torques))
    if desc.actuators:
        lines.append("  actuators: " + ", ".join(f"{t.name} on {t.coordinate} (±{t.optimal_force:g} N·m)"
                                                 for t in desc.actuators))
    return "\n".join(lines)
