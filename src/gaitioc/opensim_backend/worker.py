"""OpenSim worker process: ``python -m gaitioc.opensim_backend.worker IN.pkl OUT.pkl``.

IN is a pickled dict ``{"task": name, **payload}``; the result dict (NumPy arrays allowed) is
pickled to OUT. On failure OUT holds ``{"error": "<one line>"}`` and the exit code is 1.

This is one of the only two modules that import ``opensim`` (with :mod:`.export`); it must never
import casadi (the opensim wheel bundles a clashing libcasadi).

Tasks (see :mod:`gaitioc.opensim_backend.client` for the calling side):

``export``       {description, path, paths} -> {"path"}
``evaluate``     {osim, coordinates, muscles, q, qdot, qddot, activation} -> arrays per sample
``simulate``     {osim, coordinates, muscles, q0, qdot0, activation0, excitation, t_final,
                  accuracy, report_dt} -> {"time", "q", "qdot", "activation"}
``path_lengths`` {osim, coordinates, q, muscles} -> {"length", "moment_arm"}
``moco_predict`` {osim, speed, half_stride_time, nodes, out_dir, effort_weight, effort_exponent,
                  symmetry, guess_states_sto, max_iterations, tolerance, ...} -> solution dict
``moco_track``   {osim, speed, half_stride_time, nodes, out_dir, reference, tracking_weight,
                  effort_weight, ...} -> solution dict (see :mod:`.moco`)
``moco_guess_from_arrays`` {osim, path, time, coordinates, q, qdot, muscles, activation, excitation}
                  -> {"path", "columns"} (a states .sto usable as a Moco guess)
``actuator_forces`` {osim, coordinates, actuators, q, qdot, actuation} -> {"generalized_force" (n, n_act, nq)}
``forward_dynamics`` {osim, coordinates, muscles, q, qdot, activation, excitation} -> {"qddot" (n, nq),
                  "activation_dot" (n, nm)} (``Model.realizeAcceleration``, OpenSim's own forward dynamics)
``metabolics``   {osim, coordinates, muscles, q, qdot, activation, excitation, muscle_masses,
                  ratio_slow_twitch} -> {"rate" (n, nm), "total", ...} (Bhargava2004SmoothedMuscleMetabolics)

Conventions (all arrays in the caller's coordinate / muscle order):

* ``inverse_dynamics``: τ = M(q) q̈ + c(q, q̇) − G(q), the generalized forces that actuators must
  supply to produce q̈ with only gravity and inertia acting (standing still: τ_ty = +m g).
* ``generalized_force_all``: F(q, q̇, a), the generalized force applied by every model force
  (muscles at the given activations, passive torques, contacts; torque actuators at zero control;
  gravity excluded), so that M q̈ + c − G = F + τ_actuators.
* ``moment_arm``: OpenSim's r = −∂l/∂q (a muscle of tension T applies r·T).
* ``contact_force``: force exerted by the floor ON each sphere, in ground, [Fx, Fy, Fz]
  (Fy > 0 when pressed into the floor).
* ``passive_torque``: the generalized force each ExpressionBasedCoordinateForce applies.
"""
from __future__ import annotations

import pickle
import sys
import traceback

import numpy as np
import opensim as osim

osim.Logger.removeFileSink()  # no opensim.log in the caller's directory
osim.Logger.setLevelString("error")


# -- helpers -----------------------------------------------------------------------------------
class _Model:
    """A loaded model with index maps from our coordinate names to OpenSim's Q and U slots."""

    def __init__(self, path: str, coordinates=None, muscles=(), strip_forces: bool = False,
                 excitation=None):
        self.model = osim.Model(str(path))
        if strip_forces:
            self.model.updForceSet().clearAndDestroy()
        if excitation is not None:
            ctrl = osim.PrescribedController()
            ctrl.setName("constant_excitation")
            for name, e in zip(muscles, excitation):
                ctrl.addActuator(self._muscle(name))
                ctrl.prescribeControlForActuator(name, osim.Constant(float(e)))
            self.model.addController(ctrl)
        self.state = self.model.initSystem()
        cs = self.model.getCoordinateSet()
        names = [cs.get(i).getName() for i in range(cs.getSize())]
        self.coordinates = list(coordinates) if coordinates is not None else names
        unknown = [c for c in self.coordinates if c not in names]
        if unknown:
            raise ValueError(f"model has no coordinate(s) {unknown}")
        self.coord_objs = [cs.get(c) for c in self.coordinates]
        self.q_index, self.u_index = self._index_maps()
        self.muscles = [self._muscle(m) for m in muscles]

    def _muscle(self, name: str):
        """A muscle by name, in the force set or anywhere in the model (e.g. ``<components>``)."""
        fs = self.model.getForceSet()
        if fs.getIndex(name) >= 0:
            mus = osim.Muscle.safeDownCast(fs.get(name))
            if mus is not None:
                return mus
        paths = [m.getAbsolutePathString() for m in self.model.getMuscleList() if m.getName() == name]
        if paths:
            return osim.Muscle.safeDownCast(self.model.getComponent(paths[0]))
        raise ValueError(f"model has no muscle '{name}'")

    def _index_maps(self):
        """Find each coordinate's Q and U slot by perturbing it (robust to mobility order)."""
        s = self.state
        nq, nu = s.getNQ(), s.getNU()
        qi, ui = [], []
        for c in self.coord_objs:
            q0 = np.array([s.getQ().get(i) for i in range(nq)])
            u0 = np.array([s.getU().get(i) for i in range(nu)])
            v = c.getValue(s)
            c.setValue(s, v + 0.125, False)
            c.setSpeedValue(s, 1.0)
            q1 = np.array([s.getQ().get(i) for i in range(nq)])
            u1 = np.array([s.getU().get(i) for i in range(nu)])
            c.setValue(s, v, False)
            c.setSpeedValue(s, 0.0)
            dq, du = np.flatnonzero(q1 != q0), np.flatnonzero(u1 != u0)
            if len(dq) != 1 or len(du) != 1:
                raise RuntimeError(f"coordinate {c.getName()} does not map to one Q and U slot")
            qi.append(int(dq[0]))
            ui.append(int(du[0]))
        return np.array(qi), np.array(ui)

    def set_qu(self, q, u=None):
        """Write q (and u) in our order into the state; untouched slots keep their values."""
        s = self.state
        Q = s.getQ()
        qv = osim.Vector(Q)
        for i, v in zip(self.q_index, q):
            qv.set(int(i), float(v))
        s.setQ(qv)
        if u is not None:
            uv = osim.Vector(s.getU())
            for i, v in zip(self.u_index, u):
                uv.set(int(i), float(v))
            s.setU(uv)

    def set_muscle_state(self, q, u, activation, excitation=None) -> None:
        """q, u, the muscles' activations and (optionally) excitations in the state and the model's
        controls (every other control 0), realized to velocity; the caller realizes further."""
        s, model = self.state, self.model
        self.set_qu(q, u)
        for mus, a in zip(self.muscles, activation):
            mus.setActivation(s, float(a))
        model.realizeVelocity(s)
        controls = osim.Vector(model.getNumControls(), 0.0)
        if excitation is not None:
            for mus, e in zip(self.muscles, excitation):
                mus.setControls(osim.Vector(1, float(e)), controls)
        model.setControls(s, controls)

    def zero_state(self):
        s = self.state
        s.setQ(osim.Vector(s.getNQ(), 0.0))
        s.setU(osim.Vector(s.getNU(), 0.0))

    def udot_vector(self, qddot):
        udot = osim.Vector(self.state.getNU(), 0.0)
        for i, v in zip(self.u_index, qddot):
            udot.set(int(i), float(v))
        return udot

    def from_u(self, vec):
        """A SimTK Vector in mobility order -> NumPy array in our order."""
        return np.array([vec.get(int(i)) for i in self.u_index])


def _arr(x, shape_name, ncols=None):
    a = np.atleast_2d(np.asarray(x, dtype=float))
    if ncols is not None and a.shape[1] != ncols:
        raise ValueError(f"{shape_name} must have {ncols} columns, got shape {a.shape}")
    return a


# -- tasks -------------------------------------------------------------------------------------
def task_export(description, path, paths="polynomial"):
    from gaitioc.model.description import ModelDescription
    from gaitioc.opensim_backend.export import export

    desc = description if isinstance(description, ModelDescription) else ModelDescription.from_dict(description)
    desc.validate()
    out = export(desc, path, paths)
    return {"path": str(out)}


def task_evaluate(osim_path, coordinates, muscles, q, qdot, qddot, activation):
    full = _Model(osim_path, coordinates, muscles)
    bare = _Model(osim_path, coordinates, (), strip_forces=True)  # gravity and inertia only
    nq, nm = len(coordinates), len(muscles)
    q = _arr(q, "q", nq)
    n = q.shape[0]
    qdot = _arr(qdot, "qdot", nq)
    qddot = _arr(qddot, "qddot", nq)
    activation = _arr(activation, "activation", nm) if nm else np.zeros((n, 0))
    if not (qdot.shape[0] == qddot.shape[0] == activation.shape[0] == n):
        raise ValueError("q, qdot, qddot and activation must have the same number of samples")

    model = full.model
    fs = model.getForceSet()
    passive, spheres = [], []
    for i in range(fs.getSize()):
        f = fs.get(i)
        if f.getConcreteClassName() == "ExpressionBasedCoordinateForce":
            passive.append(osim.ExpressionBasedCoordinateForce.safeDownCast(f))
        elif f.getConcreteClassName() == "SmoothSphereHalfSpaceForce":
            spheres.append(osim.SmoothSphereHalfSpaceForce.safeDownCast(f))

    out = {
        "mass_matrix": np.zeros((n, nq, nq)),
        "inverse_dynamics": np.zeros((n, nq)),
        "mt_length": np.zeros((n, nm)),
        "mt_lengthening_speed": np.zeros((n, nm)),
        "moment_arm": np.zeros((n, nm, nq)),
        "muscle_force": np.zeros((n, nm)),
        "passive_torque": np.zeros((n, len(passive))),
        "contact_force": np.zeros((n, len(spheres), 3)),
        "generalized_force_all": np.zeros((n, nq)),
        "passive_torque_names": [f.getName() for f in passive],
        "contact_force_names": [f.getName() for f in spheres],
    }
    id_full = osim.InverseDynamicsSolver(model)
    id_bare = osim.InverseDynamicsSolver(bare.model)
    matter = bare.model.getMatterSubsystem()
    M = osim.Matrix()
    zero_udot = osim.Vector(full.state.getNU(), 0.0)
    ix = np.ix_(bare.u_index, bare.u_index)
    for k in range(n):
        # Gravity + inertia only.
        bare.set_qu(q[k], qdot[k])
        bare.model.realizeVelocity(bare.state)
        matter.calcM(bare.state, M)
        Mnp = np.array([[M.get(i, j) for j in range(M.ncol())] for i in range(M.nrow())])
        out["mass_matrix"][k] = Mnp[ix]
        tau = id_bare.solve(bare.state, bare.udot_vector(qddot[k]))
        out["inverse_dynamics"][k] = bare.from_u(tau)
        tau0_bare = bare.from_u(id_bare.solve(bare.state, zero_udot))

        # All forces.
        s = full.state
        full.set_qu(q[k], qdot[k])
        for mus, a in zip(full.muscles, activation[k]):
            mus.setActivation(s, float(a))
        model.realizeDynamics(s)
        for j, mus in enumerate(full.muscles):
            out["mt_length"][k, j] = mus.getLength(s)
            out["mt_lengthening_speed"][k, j] = mus.getLengtheningSpeed(s)
            out["muscle_force"][k, j] = mus.getTendonForce(s)
            for i, c in enumerate(full.coord_objs):
                out["moment_arm"][k, j, i] = mus.computeMomentArm(s, c)
        for j, f in enumerate(passive):
            out["passive_torque"][k, j] = f.getForceMagnitude(s)
        for j, f in enumerate(spheres):
            rec = f.getRecordValues(s)
            out["contact_force"][k, j] = [rec.get(0), rec.get(1), rec.get(2)]
        tau0_full = full.from_u(id_full.solve(s, zero_udot))
        # residual(F) = M u̇ + c − G − F  =>  F = residual(no forces) − residual(all forces).
        out["generalized_force_all"][k] = tau0_bare - tau0_full
    return out


def task_actuator_forces(osim_path, coordinates, actuators, q, qdot, actuation):
    """Generalised force (n, n_act, nq) of each named ScalarActuator applying ``actuation`` (n, n_act)
    (N·m, its overridden actuation) alone, all other forces as they are: the difference of two
    inverse-dynamics residuals."""
    full = _Model(osim_path, coordinates, ())
    model, s = full.model, full.state
    fs = model.getForceSet()
    acts = [osim.ScalarActuator.safeDownCast(fs.get(name)) for name in actuators]
    q, qdot = _arr(q, "q", len(coordinates)), _arr(qdot, "qdot", len(coordinates))
    actuation = _arr(actuation, "actuation", len(actuators))
    n = q.shape[0]
    solver = osim.InverseDynamicsSolver(model)
    zero_udot = osim.Vector(s.getNU(), 0.0)
    out = np.zeros((n, len(acts), len(coordinates)))
    for k in range(n):
        full.set_qu(q[k], qdot[k])
        for act in acts:
            act.overrideActuation(s, True)
            act.setOverrideActuation(s, 0.0)
        model.realizeVelocity(s)
        base = full.from_u(solver.solve(s, zero_udot))
        for j, act in enumerate(acts):
            act.setOverrideActuation(s, float(actuation[k, j]))
            model.realizeVelocity(s)
            out[k, j] = base - full.from_u(solver.solve(s, zero_udot))
            act.setOverrideActuation(s, 0.0)
    return {"generalized_force": out}


def task_simulate(osim_path, coordinates, muscles, q0, qdot0, activation0, excitation, t_final,
                  accuracy=1e-8, report_dt=0.01, integrator="CPodes"):
    nq, nm = len(coordinates), len(muscles)
    excitation = np.asarray(excitation, dtype=float).reshape(-1)
    if excitation.shape[0] != nm:
        raise ValueError(f"excitation must have {nm} entries")
    wm = _Model(osim_path, coordinates, muscles, excitation=excitation if nm else None)
    model, s = wm.model, wm.state
    wm.set_qu(np.asarray(q0, dtype=float).reshape(nq), np.asarray(qdot0, dtype=float).reshape(nq))
    for mus, a in zip(wm.muscles, np.asarray(activation0, dtype=float).reshape(nm)):
        mus.setActivation(s, float(a))
    s.setTime(0.0)
    manager = osim.Manager(model)
    method = {"CPodes": osim.Manager.IntegratorMethod_CPodes,
              "RungeKuttaMerson": osim.Manager.IntegratorMethod_RungeKuttaMerson}[integrator]
    manager.setIntegratorMethod(method)
    manager.setIntegratorAccuracy(float(accuracy))
    manager.initialize(s)
    n_steps = max(1, int(round(float(t_final) / float(report_dt))))
    times = np.linspace(0.0, float(t_final), n_steps + 1)
    T = len(times)
    qs, us, acts = np.zeros((T, nq)), np.zeros((T, nq)), np.zeros((T, nm))

    def record(k, st):
        Q, U = st.getQ(), st.getU()
        qs[k] = [Q.get(int(i)) for i in wm.q_index]
        us[k] = [U.get(int(i)) for i in wm.u_index]
        acts[k] = [m.getActivation(st) for m in wm.muscles]

    model.realizeVelocity(s)
    record(0, s)
    for k in range(1, T):
        st = manager.integrate(float(times[k]))
        model.realizeVelocity(st)
        record(k, st)
    return {"time": times, "q": qs, "qdot": us, "activation": acts, "integrator": integrator}


def task_path_lengths(osim_path, coordinates, q, muscles):
    """Lengths and moment arms r = −∂l/∂q of the muscles at the given coordinate values.

    Moment arms come from the path's lengthening speed with a unit speed on one coordinate
    (r_j = −dl/dt at q̇ = e_j), which is the exact velocity-level derivative of the path and much
    faster than ``computeMomentArm`` for thousands of samples.
    """
    wm = _Model(osim_path, coordinates, muscles)
    k = len(coordinates)
    q = _arr(q, "q", k)
    n, nm = q.shape[0], len(muscles)
    model, s = wm.model, wm.state
    wm.zero_state()
    length = np.zeros((n, nm))
    arm = np.zeros((n, nm, k))
    nu = s.getNU()
    unit = []
    for j in range(k):
        u = osim.Vector(nu, 0.0)
        u.set(int(wm.u_index[j]), 1.0)
        unit.append(u)
    for i in range(n):
        wm.set_qu(q[i])
        model.realizePosition(s)
        for m, mus in enumerate(wm.muscles):
            length[i, m] = mus.getLength(s)
        for j in range(k):
            s.setU(unit[j])
            model.realizeVelocity(s)
            for m, mus in enumerate(wm.muscles):
                arm[i, m, j] = -mus.getLengtheningSpeed(s)
    return {"length": length, "moment_arm": arm}


def task_moco_predict(osim_path, **kwargs):
    from gaitioc.opensim_backend import moco

    return moco.predict(osim_path, **kwargs)


def task_moco_track(osim_path, **kwargs):
    from gaitioc.opensim_backend import moco

    return moco.track(osim_path, **kwargs)


def task_moco_guess_from_arrays(osim_path, path, time, coordinates, q, qdot=None, muscles=(),
                                activation=None, excitation=None):
    from gaitioc.opensim_backend import moco

    return moco.write_states_sto(osim_path, path, time, coordinates, q, qdot, muscles, activation, excitation)


def task_load_states(osim_path, states):
    """Load a states .sto onto the model as OpenSim's GUI does (StatesTrajectory from the table)."""
    model = osim.Model(osim_path)
    model.initSystem()
    table = osim.TimeSeriesTable(states)
    traj = osim.StatesTrajectory.createFromStatesTable(model, table, False, False)
    coords = model.getCoordinateSet()
    first = traj.get(0)
    model.realizePosition(first)
    values = {coords.get(i).getName(): coords.get(i).getValue(first) for i in range(coords.getSize())}
    return {"n_states": traj.getSize(), "n_columns": table.getNumColumns(), "first_coordinates": values}


def task_metabolics(osim_path, coordinates, muscles, q, qdot, activation, excitation,
                    muscle_masses=None, ratio_slow_twitch=0.5, velocity_smoothing=10.0,
                    power_smoothing=10.0, heat_rate_smoothing=10.0):
    """Per-muscle metabolic rates of OpenSim's Bhargava2004SmoothedMuscleMetabolics (W).

    A ``Bhargava2004SmoothedMuscleMetabolics`` with every listed muscle is added to the model
    (use_smoothing = true, tanh smoothing, other properties at their defaults); muscle masses are
    given explicitly when ``muscle_masses`` is set, else OpenSim's (F_iso/σ)·ρ·l_opt rule is used.
    Per sample: coordinates and speeds, activations (``setActivation``) and excitations
    (``Model.setControls`` after realizing Velocity) are set, the model is realized to Dynamics.
    Returns ``rate`` (n, nm) (``getMuscleMetabolicRate``), ``total`` (n,) (``getTotalMetabolicRate``,
    basal rate included), ``basal`` (n,), ``activation_rate``, ``maintenance_rate``,
    ``shortening_rate``, ``mechanical_work_rate`` (n,) (the totals over muscles), ``muscle_mass``
    (nm,) as OpenSim uses them and the read-back ``control``/``activation`` (n, nm).
    """
    nq, nm = len(coordinates), len(muscles)
    q, qdot = _arr(q, "q", nq), _arr(qdot, "qdot", nq)
    activation, excitation = _arr(activation, "activation", nm), _arr(excitation, "excitation", nm)
    n = q.shape[0]
    if not (qdot.shape[0] == activation.shape[0] == excitation.shape[0] == n):
        raise ValueError("q, qdot, activation and excitation must have the same number of samples")
    ratio = np.broadcast_to(np.asarray(ratio_slow_twitch, dtype=float), (nm,))
    wm = _Model(osim_path, coordinates, muscles)
    model = wm.model
    met = osim.Bhargava2004SmoothedMuscleMetabolics()
    met.setName("metabolics")
    met.set_use_smoothing(True)
    met.set_smoothing_type("tanh")
    met.set_velocity_smoothing(float(velocity_smoothing))
    met.set_power_smoothing(float(power_smoothing))
    met.set_heat_rate_smoothing(float(heat_rate_smoothing))
    for j, (name, mus) in enumerate(zip(muscles, wm.muscles)):
        mass = float("nan") if muscle_masses is None else float(np.asarray(muscle_masses)[j])
        met.addMuscle(name, mus, float(ratio[j]), 0.25e6, mass)
    model.addComponent(met)
    wm.state = s = model.initSystem()
    wm.muscles = [wm._muscle(m) for m in muscles]
    paths = [mus.getAbsolutePathString() for mus in wm.muscles]
    masses = np.array([met.get_muscle_parameters(j).getMuscleMass() for j in range(nm)])
    out = {k: np.zeros(n) for k in ("total", "basal", "activation_rate", "maintenance_rate",
                                     "shortening_rate", "mechanical_work_rate")}
    out.update(rate=np.zeros((n, nm)), control=np.zeros((n, nm)), activation=np.zeros((n, nm)),
               muscle_mass=masses)
    mass_total = model.getTotalMass(s)
    for k in range(n):
        wm.set_muscle_state(q[k], qdot[k], activation[k], excitation[k])
        model.realizeDynamics(s)
        for j, (mus, path) in enumerate(zip(wm.muscles, paths)):
            out["rate"][k, j] = met.getMuscleMetabolicRate(s, path)
            out["control"][k, j] = mus.getControl(s)
            out["activation"][k, j] = mus.getActivation(s)
        out["total"][k] = met.getTotalMetabolicRate(s)
        out["basal"][k] = met.get_basal_coefficient() * mass_total ** met.get_basal_exponent()
        out["activation_rate"][k] = met.getTotalActivationRate(s)
        out["maintenance_rate"][k] = met.getTotalMaintenanceRate(s)
        out["shortening_rate"][k] = met.getTotalShorteningRate(s)
        out["mechanical_work_rate"][k] = met.getTotalMechanicalWorkRate(s)
    return out


def task_forward_dynamics(osim_path, coordinates, muscles, q, qdot, activation, excitation=None):
    """OpenSim's forward dynamics at n samples: every force of the model acting (muscles at the given
    activations, torque actuators at zero control), ``realizeAcceleration``; returns ``qddot`` (n, nq) and
    ``activation_dot`` (n, nm; the muscles' activation derivatives at ``excitation``, NaN without it)."""
    nq, nm = len(coordinates), len(muscles)
    q, qdot, activation = _arr(q, "q", nq), _arr(qdot, "qdot", nq), _arr(activation, "activation", nm)
    n = q.shape[0]
    excitation = None if excitation is None else _arr(excitation, "excitation", nm)
    if not (qdot.shape[0] == activation.shape[0] == n) or (excitation is not None and excitation.shape[0] != n):
        raise ValueError("q, qdot, activation and excitation must have the same number of samples")
    wm = _Model(osim_path, coordinates, muscles)
    model, s = wm.model, wm.state
    out = {"qddot": np.zeros((n, nq)), "activation_dot": np.full((n, nm), np.nan)}
    for k in range(n):
        wm.set_muscle_state(q[k], qdot[k], activation[k], None if excitation is None else excitation[k])
        model.realizeAcceleration(s)
        out["qddot"][k] = wm.from_u(s.getUDot())
        if excitation is not None:
            out["activation_dot"][k] = [mus.getStateVariableDerivativeValue(s, "activation") for mus in wm.muscles]
    return out


TASKS = {
    "load_states": task_load_states,
    "export": task_export,
    "evaluate": task_evaluate,
    "simulate": task_simulate,
    "path_lengths": task_path_lengths,
    "moco_predict": task_moco_predict,
    "moco_track": task_moco_track,
    "moco_guess_from_arrays": task_moco_guess_from_arrays,
    "metabolics": task_metabolics,
    "actuator_forces": task_actuator_forces,
    "forward_dynamics": task_forward_dynamics,
}


def run(request: dict) -> dict:
    request = dict(request)
    task = request.pop("task", None)
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r} (known: {', '.join(TASKS)})")
    if "osim" in request:
        request["osim_path"] = str(request.pop("osim"))
    return TASKS[task](**request)


def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split()) or type(exc).__name__
    return f"{type(exc).__name__}: {msg}"[:2000]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python -m gaitioc.opensim_backend.worker IN.pkl OUT.pkl", file=sys.stderr)
        return 2
    in_path, out_path = argv
    try:
        with open(in_path, "rb") as fh:
            request = pickle.load(fh)
        result = run(request)
        code = 0
    except Exception as exc:  # report every failure as one line
        traceback.print_exc(file=sys.stderr)
        result, code = {"error": _one_line(exc)}, 1
    with open(out_path, "wb") as fh:
        pickle.dump(result, fh, protocol=pickle.HIGHEST_PROTOCOL)
    return code


if __name__ == "__main__":
    sys.exit(main())
