"""Assisted-gait direct collocation (thesis Ch. 5.2): natural, passive and active cases under eq. 5.1.

Cost (eq. 5.1): the human's terms of eq. 4.13 with the subject's weights — effort (10 Σu³/n),
passive (the human's ligament torques only; the device's friction and ankle supports are not the
human's), torso effort (lumbar actuator), CoM acceleration, slide, stability — plus ω_e Σ(τ_α/200)²
over the motors (ω_e = 0.1), all divided by the distance walked. Speed fixed (0.2 scaled speed by
default, eq. 4.12), final time free, symmetry and the bounds of Ch. 4.

Cases: ``natural`` (the human model alone), ``passive`` (the device attached, motors off:
mass, inertia, friction, ankle supports), ``active`` (motors free within ±200 N·m).

Per-% gait-cycle outputs start at the right heel strike (vertical GRF of the right foot rising
through 20 N) of the mirrored full cycle.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Mapping, Optional

import numpy as np

from gaitioc.analysis.gait import STANCE_THRESHOLD_N, gait_checks
from gaitioc.errors import GaitiocError
from gaitioc.exo.controller import COORDINATE, JOINTS, DeviceProfile, motor_map, profile_from_solution
from gaitioc.exo.device import ExoDescription, attach
from gaitioc.model.description import ModelDescription
from gaitioc.model.dynamics import GaitModel
from gaitioc.ocp.problem import Guess
from gaitioc.ocp.solution import Solution
from gaitioc.ocp.solve import gait_model, predict
from gaitioc.ocp.task import GaitTask, Transcription
from gaitioc.units import speed_from_dimensionless

CASES = ("natural", "passive", "active")
HUMAN_TERMS = ("effort", "passive", "torso_effort", "com_acc", "slide", "stability")
EXO_TERM = "exo_effort"
OMEGA_E = 0.1
DEFAULT_SCALED_SPEED = 0.2
DEFAULT_NODES = 50
HALF_CYCLE_BOUNDS = (0.3, 1.0)
SIDE_JOINTS = ("hip_flexion", "knee_angle", "ankle_angle")
#: Walking criteria at the slow speed of Ch. 5 (0.59 m/s): peak vertical GRF and stance fraction fall
#: with speed (the criteria of the inner-loop tests, 1.0–1.5 BW and 55–68 % stance, are for ~1.2 m/s).
SLOW_PEAK_BW, SLOW_STANCE = (0.9, 1.5), (0.55, 0.75)
#: Mid stance, % of the gait cycle from the right heel strike.
MIDSTANCE = (15, 45)


def case_model(human: ModelDescription, exo: ExoDescription, case: str) -> ModelDescription:
    if case not in CASES:
        raise GaitiocError(f"unknown case '{case}' ({', '.join(CASES)})")
    if case == "natural":
        return human
    return attach(human, exo, powered=case == "active")


def case_terms(model: GaitModel) -> tuple[str, ...]:
    """Eq. 5.1's terms that apply to ``model`` (no torso effort without a lumbar actuator, no exo term without motors)."""
    from gaitioc.ocp.terms import TERMS

    terms = tuple(t for t in HUMAN_TERMS if TERMS[t]().applies_to(model))
    return terms + ((EXO_TERM,) if TERMS[EXO_TERM]().applies_to(model) else ())


def assisted_task(human: ModelDescription, scaled_speed: float = DEFAULT_SCALED_SPEED,
                  stride_time: Optional[float] = None) -> GaitTask:
    """Speed fixed to ``scaled_speed`` (eq. 4.12, with the human's leg length); free final time by default."""
    if not (scaled_speed > 0 and math.isfinite(scaled_speed)):
        raise GaitiocError(f"scaled speed must be positive, got {scaled_speed}")
    leg = human.anthropometry.leg_length if human.anthropometry else 0.9
    return GaitTask(speed=speed_from_dimensionless(scaled_speed, leg), stride_time=stride_time,
                    half_cycle_bounds=HALF_CYCLE_BOUNDS).validate()


def warm_start(model: GaitModel, sol: Solution) -> Guess:
    """A Guess for ``model`` from a solution of another model with the same coordinates and muscles:
    actuator controls matched by name, the others zero."""
    if sol.coordinate_names != model.coordinate_names or sol.muscle_names != model.muscle_names:
        raise GaitiocError("a warm start needs the same coordinates and muscles")
    n = len(sol.time)
    ea = np.zeros((n, model.n_actuators))
    for j, name in enumerate(model.actuator_names):
        if name in sol.actuator_names:
            ea[:, j] = sol.actuator_controls[:, sol.actuator_names.index(name)]
    return Guess(sol.time - sol.time[0], sol.q, sol.qdot, sol.qddot, sol.activation, sol.excitation, ea)


def case_weights(weights: Mapping[str, float], model: GaitModel, omega_e: float = OMEGA_E) -> dict[str, float]:
    terms = case_terms(model)
    w = {k: float(v) for k, v in weights.items() if k in terms}
    if EXO_TERM in terms:
        w[EXO_TERM] = float(omega_e)
    return w


#: IPOPT options of a warm-started solve. IPOPT's default initial barrier parameter (μ0 = 0.1) first
#: moves a converged guess far from it (the objective rises 100×), and at 50 intervals the active
#: case then lands in another local optimum; μ0 = 1e-5 keeps it in the guess's basin.
WARM_IPOPT = {"mu_init": 1e-5}
#: Iteration cap of the cold fixed-time solve; when it fails, the free-time NLP goes on from its last iterate.
COLD_ITERATIONS = 500
#: Stride-time search: first step and tolerance (s).
STRIDE_STEP, STRIDE_TOL = 0.05, 5e-3
#: Iteration cap of each search solve: a solve warm-started from a neighbouring stride time needs
#: 5–80 iterations; one far beyond cycles in the flat optimum (the natural case at 50 intervals ran
#: 3000 once) and is counted as failed, so the search goes on without it.
SEARCH_ITERATIONS = 300


def rescaled(guess: Guess, half_cycle: float, i_tx: int) -> Guess:
    """``guess`` stretched in time to a half cycle of ``half_cycle`` s at the same speed: the joint
    trajectories keep their shape per % of the cycle; pelvis_tx (coordinate ``i_tx``) stretches with
    the distance."""
    k = half_cycle / float(guess.time[-1] - guess.time[0])
    q, qd, qdd = guess.q.copy(), guess.qdot / k, guess.qddot / k ** 2
    q[:, i_tx] = (guess.q[:, i_tx] - guess.q[0, i_tx]) * k + guess.q[0, i_tx]
    qd[:, i_tx], qdd[:, i_tx] = guess.qdot[:, i_tx], guess.qddot[:, i_tx] / k
    return Guess((guess.time - guess.time[0]) * k, q, qd, qdd, guess.activation, guess.excitation,
                 guess.actuator_controls)


def optimise(human: ModelDescription, exo: ExoDescription, case: str, weights: Mapping[str, float],
             task: Optional[GaitTask] = None, nodes: int = DEFAULT_NODES, guess: Optional[Solution] = None,
             omega_e: float = OMEGA_E, ipopt: Optional[Mapping] = None, path_constraints=(),
             free_time: str = "search", log: Optional[list] = None) -> tuple[Solution, GaitModel]:
    """Solve one case of Ch. 5.2; returns the half-cycle Solution and its model.

    A task with a free final time is solved at a fixed stride time first — cold (the built-in cold
    start on the 15-interval mesh, then this mesh from its optimum; when that fails, the free-time
    NLP from its last iterate) or from ``guess`` — and then,
    ``free_time="search"`` (default), by minimising the optimum over the stride time
    (:func:`stride_search`: fixed-time solves, each from the nearest one solved), or,
    ``free_time="nlp"``, as one NLP with the final time a variable. ``log`` (a list) receives one
    record per solve: stride time, iterations, status, objective, wall and CPU seconds.
    """
    if free_time not in ("search", "nlp"):
        raise GaitiocError(f"free_time must be 'search' or 'nlp', got '{free_time}'")
    desc = case_model(human, exo, case)
    model = gait_model(desc)
    task = task or assisted_task(human)
    w, terms, mesh = case_weights(weights, model, omega_e), case_terms(model), Transcription(nodes)
    warm = dict(WARM_IPOPT) | dict(ipopt or {})
    i_tx = model.coordinate_names.index("pelvis_tx")

    def solve(t: GaitTask, start: Optional[Guess], opts) -> Solution:
        c0, p0 = time.perf_counter(), time.process_time()
        sol = predict(model, t, w, guess=start, terms=terms, transcription=mesh, ipopt=opts,
                      path_constraints=path_constraints, continuation=start is None)
        if log is not None:
            log.append({"stride_time_s": None if t.stride_time is None else float(t.stride_time),
                        "free_time_nlp": t.stride_time is None, "iterations": sol.iterations, "status": sol.status,
                        "objective": sol.objective, "wall_s": time.perf_counter() - c0,
                        "cpu_s": time.process_time() - p0})
        return sol

    def at_stride(stride: float, start: Optional[Solution], opts) -> Solution:
        g = None if start is None else rescaled(warm_start(model, start), stride / 2, i_tx)
        return solve(GaitTask(**{**task.to_dict(), "stride_time": stride}), g, opts)

    if task.stride_time is not None:
        return solve(task, None if guess is None else warm_start(model, guess), ipopt if guess is None else warm), model
    lo, hi = 2 * task.half_cycle_bounds[0], 2 * task.half_cycle_bounds[1]
    if guess is None:  # cold: the separable fixed-time NLP (exact per-point Hessian) from the cold start
        first = at_stride(initial_stride_time(human, task.speed), None, {"max_iter": COLD_ITERATIONS} | dict(ipopt or {}))
        if not first.success:  # (the natural case at 10 intervals) the free-time NLP from its last iterate
            first = solve(task, warm_start(model, first), ipopt)
    else:
        first = at_stride(float(np.clip(2 * guess.duration, lo, hi)), guess, warm)
    if free_time == "nlp":
        return solve(task, warm_start(model, first), warm), model
    capped = {"max_iter": SEARCH_ITERATIONS} | warm
    return stride_search(lambda stride, start: at_stride(stride, start, capped), first, (lo, hi)), model


def stride_search(solve_at, first: Solution, bounds: tuple[float, float], step: float = STRIDE_STEP,
                  tol: float = STRIDE_TOL) -> Solution:
    """The free-final-time optimum as min over the stride time T of the fixed-time optimum J*(T).

    ``solve_at(T, start)`` solves at stride time T from the Solution ``start``; each new T starts
    from the converged solution nearest to it. The minimum is bracketed by steps from ``first``'s T
    (doubling while J* falls), then refined by Brent's method to ``tol`` seconds; a minimum at a
    bound of ``bounds`` (stride times, s) is returned there. Returns the best converged solution.
    (Why not the final time as an NLP variable: in the active case at 50 intervals that NLP cycles
    between nearby local optima for thousands of iterations; see docs/exo.md.)
    """
    from scipy.optimize import minimize_scalar

    lo, hi = bounds
    sols: dict[float, Solution] = {round(2 * first.duration, 9): first}

    def f(T: float) -> float:
        T = round(float(np.clip(T, lo, hi)), 9)
        if T not in sols:
            done = [s for s in sols if sols[s].success] or list(sols)
            sols[T] = solve_at(T, sols[min(done, key=lambda s: abs(s - T))])
        return sols[T].objective if sols[T].success else math.inf

    def best() -> Solution:
        ok = [s for s in sols.values() if s.success]
        return min(ok, key=lambda s: s.objective) if ok else first

    T0 = round(2 * first.duration, 9)
    f0 = f(T0)
    if not math.isfinite(f0):
        return first
    if f(T0 + step) < f0:
        a, b, d = T0, T0 + step, step
    elif f(T0 - step) < f0:
        a, b, d = T0, T0 - step, -step
    else:
        a, b, c, d = T0 - step, T0, T0 + step, 0.0
    while d:  # march downhill, doubling the step, until J* rises
        d *= 2
        c = float(np.clip(b + d, lo, hi))
        if c == b:
            return best()  # the minimum is at a bound
        if f(c) >= f(b):
            break
        a, b = b, c
    try:
        x1, x3 = sorted((a, c))
        minimize_scalar(f, bracket=(x1, b, x3), method="brent", options={"xtol": tol / b, "maxiter": 20})
    except ValueError:  # J* equal at two bracket points: keep the best found
        pass
    return best()


def initial_stride_time(human: ModelDescription, speed: float) -> float:
    """A stride time to start from: stride length 1.57 l √v̂ (an assumption that gives ~1.05 s at
    the 0.2 scaled speed of Ch. 5 and ~1.1 s at 1.3 m/s for l = 0.9 m)."""
    leg = human.anthropometry.leg_length if human.anthropometry else 0.9
    v_hat = speed / math.sqrt(leg * 9.81)
    return float(np.clip(1.57 * leg * math.sqrt(v_hat) / speed, 2 * HALF_CYCLE_BOUNDS[0] + 0.05,
                         2 * HALF_CYCLE_BOUNDS[1] - 0.05))


# -- what a solution says, per % gait cycle ------------------------------------------------------------
def heel_strike_time(full: Solution) -> float:
    """Time (s from the start) of the right heel strike in a full cycle: vertical GRF rising through 20 N."""
    fy = full.grf["r"][:, 1]
    t = full.time - full.time[0]
    up = np.flatnonzero((fy[:-1] <= STANCE_THRESHOLD_N) & (fy[1:] > STANCE_THRESHOLD_N))
    if not len(up):
        return 0.0
    k = int(up[0])
    return float(t[k] + (STANCE_THRESHOLD_N - fy[k]) / (fy[k + 1] - fy[k]) * (t[k + 1] - t[k]))


def human_joint_torques(model: GaitModel, sol: Solution) -> np.ndarray:
    """(N, nq) net torque of the human's muscles and ligaments on each coordinate (N·m)."""
    n = len(sol.time)
    r = [np.asarray(model.moment_arms(q)) for q in sol.q]
    F = np.asarray(model.muscle_forces.map(n)(sol.activation.T, sol.q.T, sol.qdot.T)).T
    tau = np.stack([r[k].T @ F[k] for k in range(n)])
    passive = np.asarray(model.passive_torques.map(n)(sol.q.T, sol.qdot.T)).T
    for i, t in enumerate(model.desc.passive_torques):
        if t.owner == "human":
            tau[:, model.coordinate_names.index(t.coordinate)] += passive[:, i]
    return tau


@dataclass
class CycleTable:
    """Per-% gait-cycle series (0..100, from the right heel strike): name → (101,)."""

    percent: np.ndarray
    columns: dict[str, np.ndarray]

    def csv(self) -> str:
        names = list(self.columns)
        lines = [",".join(["percent_gait_cycle"] + names)]
        for k, p in enumerate(self.percent):
            lines.append(",".join(f"{v:.6g}" for v in [p] + [self.columns[c][k] for c in names]))
        return "\n".join(lines) + "\n"


def _rotated(full: Solution, t_hs: float, values: np.ndarray, percent: np.ndarray) -> np.ndarray:
    t = full.time - full.time[0]
    T = float(t[-1])
    return np.interp((percent / 100.0 * T + t_hs) % T, t, values)


def cycle_table(model: GaitModel, sol: Solution) -> CycleTable:
    """Joint angles (deg), GRF (N), activations, human joint torques and motor torques (N·m) of both legs."""
    full = sol.full_cycle()
    t_hs = heel_strike_time(full)
    percent = np.linspace(0.0, 100.0, 101)
    human = human_joint_torques(model, full)
    cols: dict[str, np.ndarray] = {}
    for side in ("r", "l"):
        for j in SIDE_JOINTS:
            i = full.coordinate_names.index(f"{j}_{side}")
            cols[f"{j}_{side}_deg"] = np.degrees(_rotated(full, t_hs, full.q[:, i], percent))
    for side in ("r", "l"):
        cols[f"grf_x_{side}_N"] = _rotated(full, t_hs, full.grf[side][:, 0], percent)
        cols[f"grf_y_{side}_N"] = _rotated(full, t_hs, full.grf[side][:, 1], percent)
    for i, m in enumerate(full.muscle_names):
        cols[f"activation_{m}"] = _rotated(full, t_hs, full.activation[:, i], percent)
    for side in ("r", "l"):
        for j in SIDE_JOINTS:
            i = full.coordinate_names.index(f"{j}_{side}")
            cols[f"human_torque_{j}_{side}_Nm"] = _rotated(full, t_hs, human[:, i], percent)
    for i, a in enumerate(model.desc.actuators):
        if a.role == "exoskeleton":
            cols[f"motor_torque_{a.name}_Nm"] = _rotated(full, t_hs, a.optimal_force * full.actuator_controls[:, i],
                                                         percent)
    return CycleTable(percent, cols)


def device_profile(model: GaitModel, sol: Solution) -> tuple[DeviceProfile, float]:
    """Reference angles and feedforward torques per % gait cycle (from the right heel strike), and the
    phase (fraction of the cycle) of the solution's first point in it.

    Feedforward = the motor torques where the model has motors (the active case), else the human's
    own net joint torques (the natural case: the 'human' feedforward of Trials 4–5).
    """
    full = sol.full_cycle()
    t_hs = heel_strike_time(full)
    try:
        motors = motor_map(model)
        torques = {j: model.desc.actuators[i].optimal_force * full.actuator_controls[:, i] for j, i in motors.items()}
    except GaitiocError:
        human = human_joint_torques(model, full)
        torques = {j: human[:, full.coordinate_names.index(COORDINATE[j])] for j in JOINTS}
    raw = profile_from_solution(full, torques)
    percent = raw.percent
    T = raw.stride_time
    t = percent / 100.0 * T
    angle = {j: np.interp((t + t_hs) % T, t, raw.angle[j]) for j in JOINTS}
    torque = {j: np.interp((t + t_hs) % T, t, raw.torque[j]) for j in JOINTS}
    return DeviceProfile(percent, angle, torque, T), -t_hs / T


def summary(model: GaitModel, sol: Solution, case: str) -> dict:
    """Does it walk, ROMs (deg), stance knee flexion, peak motor torques, summed activation integral."""
    table = cycle_table(model, sol)
    checks = gait_checks(sol, model)
    c = table.columns
    stance = c["grf_y_r_N"] > STANCE_THRESHOLD_N
    rom = {j: float(np.ptp(c[f"{j}_r_deg"])) for j in SIDE_JOINTS}
    out = {
        "case": case, "model": model.desc.name, "success": sol.success, "status": sol.status,
        "iterations": sol.iterations, "solve_time_s": sol.solve_time_s,
        "max_constraint_violation": sol.max_constraint_violation,
        "speed_m_s": sol.task["speed"], "stride_time_s": 2 * sol.duration, "nodes": sol.task.get("nodes"),
        "walking": checks.is_walking(peak_bw=SLOW_PEAK_BW, stance=SLOW_STANCE), "gait_checks": checks.to_dict(),
        "rom_deg": rom,
        # knee_angle is negative in flexion (OpenSim): stance knee flexion = −min over stance
        "stance_knee_flexion_deg": float(-np.min(c["knee_angle_r_deg"][stance])) if stance.any() else float("nan"),
        # after the loading response: the stance knee flexion of Fig. 5.2's discussion
        "midstance_knee_flexion_deg": float(-np.min(c["knee_angle_r_deg"][MIDSTANCE[0]:MIDSTANCE[1] + 1])),
        "ankle_rom_deg": rom["ankle_angle"],
        "activation_integral": activation_integrals(sol),
        "cost_vector": sol.cost_vector, "weights": sol.weights, "total_mass_kg": model.desc.total_mass,
    }
    motors = {k: float(np.max(np.abs(v))) for k, v in c.items() if k.startswith("motor_torque_")}
    out["peak_motor_torque_Nm"] = motors
    return out


def activation_integrals(sol: Solution) -> dict[str, float]:
    """∫ a dt over the full gait cycle per muscle (right side; by symmetry the left is the same), s."""
    full = sol.full_cycle()
    t = full.time - full.time[0]
    return {m: float(np.trapezoid(full.activation[:, i], t)) for i, m in enumerate(full.muscle_names)
            if m.endswith("_r")}
