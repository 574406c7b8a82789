"""``predict`` and ``track``: the two collocation problems every other part of gaitioc solves.

Both build (or reuse) a :class:`GaitProblem`, start from a warm start (a previous Solution), a
reference, or the built-in walking guess, and return a :class:`Solution` whose ``success`` says
whether IPOPT converged — a failure is reported, never passed off as a solution.
"""
from __future__ import annotations

import json
from collections import OrderedDict
from functools import lru_cache
from typing import Mapping, Optional, Sequence

import numpy as np

from gaitioc.model.description import ModelDescription
from gaitioc.model.dynamics import GaitModel
from gaitioc.ocp.guess import walking_guess
from gaitioc.ocp.problem import GaitProblem, Guess, PathConstraint, default_solver_options
from gaitioc.ocp.reference import Reference
from gaitioc.ocp.solution import Solution
from gaitioc.ocp.task import GaitTask, Transcription
from gaitioc.ocp.terms import FIXED, TERMS, TUNABLE, CostTerm, make_terms
from gaitioc.ocp.terms.tracking import TrackGRF, TrackKinematics

INNER_TERMS = FIXED + TUNABLE


def inner_terms(model: GaitModel) -> tuple[str, ...]:
    """The terms of J_inner (eq. 4.1), plus the lumbar torque term of eq. 4.13 when the model has a
    lumbar actuator."""
    return INNER_TERMS + (("torso_effort",) if TERMS["torso_effort"]().applies_to(model) else ())


@lru_cache(maxsize=8)
def _model(desc_json: str, tendon: str) -> GaitModel:
    return GaitModel(ModelDescription.from_dict(json.loads(desc_json)), tendon=tendon)


def gait_model(desc: ModelDescription | GaitModel, tendon: str = "rigid") -> GaitModel:
    """A GaitModel for a description (cached by content: building one costs ~0.1 s); ``tendon``:
    ``"rigid"`` or ``"compliant"`` (ignored when ``desc`` is already a GaitModel)."""
    if isinstance(desc, GaitModel):
        return desc
    return _model(json.dumps(desc.to_dict(), sort_keys=True), tendon)


_problems: "OrderedDict[tuple, GaitProblem]" = OrderedDict()
MAX_CACHED_PROBLEMS = 16


def gait_problem(model: GaitModel, task: GaitTask, terms: Sequence[str | CostTerm],
                 transcription: Transcription = Transcription(),
                 path_constraints: Sequence[PathConstraint] = ()) -> GaitProblem:
    """A (cached) GaitProblem: the NLP is built once per model content, task, transcription, terms
    and path constraints."""
    terms = make_terms(terms)
    key = (model.content_key, json.dumps(task.to_dict(), sort_keys=True), transcription,
           tuple(t.key() for t in terms), tuple(c.key() for c in path_constraints))
    if key in _problems:
        _problems.move_to_end(key)
        return _problems[key]
    problem = GaitProblem(model, task, terms, transcription, path_constraints=path_constraints)
    _problems[key] = problem
    while len(_problems) > MAX_CACHED_PROBLEMS:
        _problems.popitem(last=False)
    return problem


def _initial_guess(model: GaitModel, task: GaitTask, guess, transcription: Transcription) -> Guess:
    if isinstance(guess, Guess):
        return guess
    if isinstance(guess, Solution):
        return Guess.from_solution(guess)
    return cold_start(model, task, transcription)


COLD_START_ITERATIONS = 500
COLD_START_TRACKING_WEIGHT = 0.1


def cold_start(model: GaitModel, task: GaitTask, transcription: Transcription = Transcription()) -> Guess:
    """A dynamically consistent walking guess: track the template joint angles (hip, knee, ankle).

    The kinematic template alone (``walking_guess``) is not dynamically consistent; predicting
    straight from it ends in hopping local optima on coarse meshes. Tracking its joint angles with
    minimal effort (J_t of eq. 4.11 without GRF) gives a walking trajectory the model can produce;
    its last iterate is used even when that small problem stops short of convergence. It is a guess,
    so it is solved with the predictive problems' solver settings
    (:func:`~gaitioc.ocp.problem.default_solver_options`): the tracking problems' objective scaling
    on fine meshes would move it, and with it every prediction that starts from it.
    """
    T = task.half_cycle_time or float(np.mean(task.half_cycle_bounds))
    template = walking_guess(model, task.speed, T)
    joints = {n: template.q[:, i] for i, n in enumerate(model.coordinate_names)
              if n.startswith(("hip_flexion", "knee_angle", "ankle_angle"))}
    ref = Reference(template.time, joints)
    fixed = GaitTask(**{**task.to_dict(), "stride_time": 2 * T})
    sol = track(model, fixed, {"track_kinematics": COLD_START_TRACKING_WEIGHT}, ref, guess=template,
                terms=("control", TrackKinematics(tuple(joints))), transcription=transcription,
                ipopt=default_solver_options(transcription) | {"max_iter": COLD_START_ITERATIONS})
    return Guess.from_solution(sol)


#: Mesh of the first solve of a mesh-refinement continuation (the 15 intervals of Ch. 4.2.1).
CONTINUATION_NODES = 15


def coarse_transcription(transcription: Transcription, continuation: bool) -> Optional[Transcription]:
    """The coarse mesh a continuation solves first, or None when ``transcription`` is no finer than it."""
    if not continuation or transcription.nodes <= CONTINUATION_NODES:
        return None
    return Transcription(CONTINUATION_NODES, transcription.scheme)


def predict(model: ModelDescription | GaitModel, task: GaitTask, weights: Mapping[str, float],
            guess: Optional[Solution | Guess] = None, terms: Optional[Sequence[str | CostTerm]] = None,
            transcription: Transcription = Transcription(), ipopt: Optional[Mapping] = None,
            path_constraints: Sequence[PathConstraint] = (), continuation: bool = False) -> Solution:
    """Predictive simulation: minimise J_inner(ω) = Σ ω_i C_i over a half gait cycle.

    ``terms`` default to :func:`inner_terms`; ``guess`` to the built-in cold start; ``ipopt``
    options apply to this solve only; ``path_constraints`` hold at every point. ``continuation``: on a
    mesh finer than :data:`CONTINUATION_NODES` intervals, first solve on that coarse mesh from ``guess``
    and start the fine solve from its optimum, interpolated (mesh refinement); a coarse solve that
    fails is ignored and the fine one starts from ``guess``.
    """
    model = gait_model(model)
    terms = tuple(terms) if terms is not None else inner_terms(model)
    coarse = coarse_transcription(transcription, continuation)
    if coarse is not None:
        first = predict(model, task, weights, guess, terms, coarse, ipopt, path_constraints)
        guess = first if first.success else guess
    problem = gait_problem(model, task, terms, transcription, path_constraints)
    return problem.solve(dict(weights), _initial_guess(model, task, guess, transcription), ipopt=ipopt)


def tracking_terms(model: GaitModel, reference: Reference) -> tuple[CostTerm, ...]:
    """Kinematic tracking of ``reference``'s coordinates that the model has (but pelvis_tx), and GRF
    tracking when the reference has GRF."""
    tracked = tuple(n for n in model.coordinate_names if n in reference.coordinates and n != "pelvis_tx")
    return (TrackKinematics(tracked),) + ((TrackGRF(),) if reference.grf else ())


def track(model: ModelDescription | GaitModel, task: GaitTask, weights: Mapping[str, float],
          reference: Reference, guess: Optional[Solution | Guess] = None,
          terms: Optional[Sequence[str | CostTerm]] = None, transcription: Transcription = Transcription(),
          ipopt: Optional[Mapping] = None, continuation: bool = False) -> Solution:
    """Tracking simulation Ĵ_t = J_inner(ω) + tracking (eq. 4.9–4.10) of ``reference``.

    ``terms`` defaults to J_inner's terms plus kinematic and GRF tracking; pass
    ``("control", "track_kinematics", "track_grf")`` for the reference-making problem J_t (eq. 4.11).
    A tracking term given by name tracks the reference's coordinates that the model has (pelvis_tx
    excluded); pass a :class:`TrackKinematics` instance to choose them. Without GRF in the
    reference, the default terms track kinematics only. ``continuation`` as in :func:`predict`.
    """
    model = gait_model(model)
    coarse = coarse_transcription(transcription, continuation)
    if coarse is not None:
        first = track(model, task, weights, reference, guess, terms, coarse, ipopt)
        guess = first if first.success else guess
    tracking = {t.name: t for t in tracking_terms(model, reference)}
    names = tuple(terms) if terms is not None else inner_terms(model) + tuple(tracking)
    chosen = [tracking.get(t, t) if isinstance(t, str) else t for t in names]
    problem = gait_problem(model, task, chosen, transcription)
    weights = {k: v for k, v in weights.items() if k in problem.term_names}
    if guess is None:
        guess = _guess_from_reference(model, task, reference)
    return problem.solve(weights, _initial_guess(model, task, guess, transcription), reference=reference, ipopt=ipopt)


def _guess_from_reference(model: GaitModel, task: GaitTask, reference: Reference) -> Guess:
    """The walking guess with the reference's joint angles where it has them."""
    T = task.half_cycle_time or float(np.clip(reference.duration, *task.half_cycle_bounds))
    g = walking_guess(model, task.speed, T)
    tt = reference.time - reference.time[0]
    for j, name in enumerate(model.coordinate_names):
        if name in reference.coordinates and name != "pelvis_tx":
            g.q[:, j] = np.interp(g.time, tt, reference.coordinates[name])
            g.qdot[:, j] = np.gradient(g.q[:, j], g.time)
            g.qddot[:, j] = np.gradient(g.qdot[:, j], g.time)
    return g
