"""OpenSim Moco baseline tasks (run in the OpenSim worker process)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gaitioc.model import load_preset
from gaitioc.opensim_backend import client

pytestmark = [
    pytest.mark.oracle,
    pytest.mark.slow,
    pytest.mark.skipif(not client.is_available(), reason="opensim is not importable"),
]

D = math.pi / 180


def walking_reference(names, speed=1.2, T=0.5, n=51):
    """A crude half-stride walking-like pattern that satisfies the left/right symmetry."""
    t = np.linspace(0.0, T, n)
    ph = np.pi * t / T

    def leg(p):
        return {"hip_flexion": 20 * D + 20 * D * np.cos(p), "knee_angle": -25 * D - 20 * D * np.cos(2 * p),
                "ankle_angle": 5 * D + 10 * D * np.sin(p)}

    cols = {"pelvis_tilt": np.full_like(t, -5 * D), "pelvis_tx": speed * t,
            "pelvis_ty": 0.92 + 0.01 * np.cos(2 * ph)}
    for side, p in (("r", ph), ("l", ph + np.pi)):
        cols.update({f"{k}_{side}": v for k, v in leg(p).items()})
    return {"time": t, "coordinates": list(names), "q": np.column_stack([cols[c] for c in names])}


def test_moco_track_runs_end_to_end(tmp_path):
    desc = load_preset("gait9dof18musc")
    osim_path = client.export_osim(desc, tmp_path / "model.osim")
    names = desc.coordinate_names
    ref = walking_reference(names)
    nodes = 5
    res = client.moco_track(osim_path, speed=1.2, half_stride_time=0.5, nodes=nodes,
                            out_dir=tmp_path / "moco", reference=ref, max_iterations=30,
                            coordinates=names, timeout=300)
    n = 2 * nodes + 1  # Hermite–Simpson: mesh points plus midpoints
    assert res["time"].shape == (n,)
    assert res["time"][0] == pytest.approx(0.0) and res["time"][-1] == pytest.approx(0.5)
    assert res["q"].shape == (n, len(names))
    assert res["qdot"].shape == (n, len(names))
    assert res["activation"].shape == (n, len(desc.muscles))
    assert res["excitation"].shape == (n, len(desc.muscles))
    assert np.all(np.isfinite(res["q"]))
    assert isinstance(res["wall_s"], float) and 0 < res["wall_s"] < 300
    assert isinstance(res["iterations"], int) and 0 < res["iterations"] <= 30
    assert math.isfinite(res["objective"])
    assert isinstance(res["success"], bool)
    if not res["success"]:
        assert res["status"]  # e.g. "Maximum_Iterations_Exceeded"
    assert (tmp_path / "moco" / "moco_track_solution.sto").exists()
    # The symmetry pairs mirror the sides and skip the pelvis_tx value.
    pairs = dict(map(tuple, res["symmetry_state_pairs"]))
    assert pairs["/jointset/hip_r/hip_flexion_r/value"] == "/jointset/hip_l/hip_flexion_l/value"
    assert pairs["/forceset/soleus_l/activation"] == "/forceset/soleus_r/activation"
    assert "/jointset/ground_pelvis/pelvis_tx/value" not in pairs
    # Bounds hold on the solution (pelvis_tx starts at 0).
    q = dict(zip(names, res["q"].T))
    assert q["pelvis_tx"][0] == pytest.approx(0.0, abs=1e-6)
    assert np.all(q["knee_angle_r"] <= 5 * D + 1e-6) and np.all(q["knee_angle_r"] >= -70 * D - 1e-6)


def test_moco_guess_from_arrays(tmp_path):
    desc = load_preset("gait9dof18musc")
    osim_path = client.export_osim(desc, tmp_path / "model.osim")
    ref = walking_reference(desc.coordinate_names, n=11)
    out = client.moco_guess_from_arrays(osim_path, tmp_path / "guess.sto", ref["time"],
                                        ref["coordinates"], ref["q"], muscles=desc.muscle_names,
                                        activation=np.full((11, len(desc.muscles)), 0.05),
                                        excitation=np.full((11, len(desc.muscles)), 0.25))
    text = out.read_text()
    assert "/jointset/knee_r/knee_angle_r/value" in text and "/forceset/vasti_l/activation" in text
    header = next(line for line in text.splitlines() if line.startswith("time"))
    assert "/forceset/vasti_l" in header.split("\t")  # the muscle's control, read by Moco's guess
