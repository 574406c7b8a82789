"""GA baseline (Ch. 4.3.3): search the tunable weights of J_inner with a genetic algorithm.

Each individual is a vector of tunable weights (``setup.tunable`` order); its fitness is the sum of
the RMSEs of hip, knee, ankle angle and GRFx, GRFy between its predicted gait and the reference
(:func:`gaitioc.analysis.metrics.gait_metrics`). The first generation is sampled uniformly in
``bounds`` (thesis: [0, 4], population 40); later ones come from pymoo's GA (binary tournament,
SBX crossover, polynomial mutation, (μ+λ) survival, so the population's best never gets worse).

One generation = one ask/tell round of pymoo: its ``population`` individuals are solved in parallel
by a :class:`SolvePool`, all warm-started from the best solution so far (the reference before any
predict has converged). A failed predict (after its retry from the reference) gets the finite
``penalty`` fitness, is listed in the generation's history record and never becomes the best.

Checkpointing: after every generation ``state.pkl`` is replaced atomically. It holds the pymoo
algorithm pickled to bytes (population, fitness, generation counter and its ``numpy`` Generator,
so a resumed run draws exactly the offspring the uninterrupted run would have), the best weights,
fitness and solution, the history, the DC-evaluation count and the wall time.
"""
from __future__ import annotations

import pickle
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from gaitioc.analysis.metrics import gait_metrics
from gaitioc.ioc import checkpoint as ck
from gaitioc.ioc.arioc import IOCResult, start_run
from gaitioc.ioc.checkpoint import IOCError
from gaitioc.ioc.inner import InnerSetup, SolvePool


@dataclass
class GAConfig:
    """GA settings. pymoo's operators: SBX crossover, polynomial mutation (PM).

    ``population``: individuals per generation (the initial sample and the offspring of each later
    generation); ``bounds``: (lower, upper) of every tunable weight; ``generations``: the most
    generations, counting the initial one; ``seed``: pymoo's random seed; ``workers``: processes
    solving a generation's predicts (0: in this process). ``crossover_prob``: probability that a
    mating pair recombines; ``crossover_eta``: SBX distribution index (larger keeps children nearer
    their parents); ``mutation_prob``: probability that an offspring mutates (each weight then with
    probability 1/n); ``mutation_eta``: PM distribution index; ``eliminate_duplicates``: never
    evaluate a weight vector already in the population; ``penalty``: fitness of a failed predict
    (finite, far above any RMSE sum of a walking gait). Operator defaults are pymoo's.
    """

    population: int = 40
    bounds: tuple[float, float] = (0.0, 4.0)
    generations: int = 20
    seed: int = 1
    workers: int = 2
    crossover_prob: float = 0.9
    crossover_eta: float = 15.0
    mutation_prob: float = 0.9
    mutation_eta: float = 20.0
    eliminate_duplicates: bool = True
    penalty: float = 1e3

    def __post_init__(self) -> None:
        if isinstance(self.bounds, list):  # run.json stores the tuple as a list
            self.bounds = tuple(self.bounds)

    def validate(self) -> "GAConfig":
        b = self.bounds
        if not (isinstance(b, tuple) and len(b) == 2 and all(isinstance(v, (int, float)) for v in b)
                and np.all(np.isfinite(b)) and 0.0 <= b[0] < b[1]):
            raise IOCError(f"GA bounds must be finite (lower, upper) with 0 <= lower < upper, got {b!r}")
        self.bounds = (float(b[0]), float(b[1]))
        if self.population < 2 or self.generations < 1 or self.workers < 0:
            raise IOCError("GA needs population >= 2, generations >= 1 and workers >= 0")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise IOCError(f"GA seed must be a non-negative integer, got {self.seed!r}")
        if not (0.0 <= self.crossover_prob <= 1.0 and 0.0 <= self.mutation_prob <= 1.0):
            raise IOCError("GA crossover_prob and mutation_prob must be in [0, 1]")
        if not (self.crossover_eta > 0 and self.mutation_eta > 0):
            raise IOCError("GA crossover_eta and mutation_eta must be > 0")
        if not (np.isfinite(self.penalty) and self.penalty > 0):
            raise IOCError(f"GA penalty must be finite and > 0, got {self.penalty}")
        return self


def _tournament(pop, P, random_state=None, **kwargs):
    """pymoo's GA tournament comparison, as a module-level function so the algorithm pickles.

    pymoo 0.6.2 wraps ``comp_by_cv_and_fitness`` in a local closure (``default_random_state``),
    which ``pickle`` cannot store; the GA's default selection therefore makes it unpicklable.
    """
    from pymoo.algorithms.soo.nonconvex.ga import comp_by_cv_and_fitness

    return comp_by_cv_and_fitness(pop, P, random_state=random_state, **kwargs)


def _make_algorithm(config: GAConfig, n_var: int):
    from pymoo.algorithms.soo.nonconvex.ga import GA
    from pymoo.core.problem import Problem
    from pymoo.core.termination import NoTermination
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.operators.sampling.rnd import FloatRandomSampling
    from pymoo.operators.selection.tournament import TournamentSelection

    lo, hi = config.bounds
    problem = Problem(n_var=n_var, n_obj=1, xl=np.full(n_var, lo), xu=np.full(n_var, hi))
    algorithm = GA(pop_size=config.population, sampling=FloatRandomSampling(),
                   selection=TournamentSelection(func_comp=_tournament),
                   crossover=SBX(prob=config.crossover_prob, eta=config.crossover_eta),
                   mutation=PM(prob=config.mutation_prob, eta=config.mutation_eta),
                   eliminate_duplicates=config.eliminate_duplicates)
    # the generation limit is ours (it may grow on resume); pymoo's own would finalize the run
    algorithm.setup(problem, termination=NoTermination(), seed=config.seed)
    return algorithm


def _pymoo_version() -> str:
    import pymoo

    return pymoo.__version__


def _load_algorithm(state: dict, out_dir: Path):
    if state.get("pymoo_version") != _pymoo_version():
        raise IOCError(f"{out_dir}: the checkpoint was written with pymoo {state.get('pymoo_version')}, "
                       f"this is pymoo {_pymoo_version()}; a resumed run would not continue identically")
    try:
        return pickle.loads(state["algorithm"])
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, TypeError) as exc:
        raise IOCError(f"{out_dir}: the GA state in {ck.STATE_FILE} is unreadable ({exc})") from None


def init_weights(setup: InnerSetup, config: GAConfig) -> np.ndarray:
    """The ``init`` recorded in run.json: the middle of ``bounds`` for every weight (a GA has no start)."""
    return np.full(len(setup.tunable), 0.5 * (config.bounds[0] + config.bounds[1]))


def _fingerprint(setup: InnerSetup, config: GAConfig) -> str:
    cfg = {k: v for k, v in asdict(config).items() if k not in ("generations", "workers")}
    return ck.fingerprint("ga", *setup.identity(), cfg)


def run_ga(setup: InnerSetup, out_dir: Path | str, config: Optional[GAConfig] = None, resume: bool = False,
           desired: Optional[Sequence[float]] = None,
           progress: Optional[Callable[[dict], None]] = None) -> IOCResult:
    """Run the GA into ``out_dir`` and return the best weights found.

    ``resume``: continue the checkpoint in ``out_dir`` (same setup and settings except
    ``generations`` and ``workers``; a larger ``generations`` extends a finished run).
    ``desired``: the true weights of a synthetic experiment, recorded for the report.
    ``progress`` is called with each generation's history record.
    """
    from pymoo.problems.static import StaticProblem

    config = (config or GAConfig()).validate()
    out_dir = Path(out_dir)
    names = setup.tunable
    fp = _fingerprint(setup, config)
    if resume:
        state = ck.load_state(out_dir)
        if state.get("method") != "ga" or state.get("fingerprint") != fp:
            raise IOCError(f"{out_dir}: the checkpoint is of a different run (method, reference, task, "
                           "population, bounds, seed or GA settings differ)")
        algorithm = _load_algorithm(state, out_dir)
    else:
        if (out_dir / ck.STATE_FILE).exists():
            raise IOCError(f"{out_dir} already holds an IOC run; pass --resume to continue it or choose another --out")
        start_run(out_dir, "ga", setup, init_weights(setup, config), asdict(config), desired)
        algorithm = _make_algorithm(config, len(names))
        state = {"method": "ga", "fingerprint": fp, "pymoo_version": _pymoo_version(),
                 "algorithm": pickle.dumps(algorithm, protocol=pickle.HIGHEST_PROTOCOL),
                 "best_weights": None, "best_fitness": None, "best_generation": None, "best_solution": None,
                 "history": [], "dc_evaluations": 0, "wall_time_s": 0.0, "exhausted": False}
        ck.save_state(out_dir, state)

    with SolvePool(setup, config.workers) as pool:
        while len(state["history"]) < config.generations and not state["exhausted"]:
            t0 = time.perf_counter()
            generation = len(state["history"]) + 1
            pop = algorithm.ask()
            if pop is None or len(pop) == 0:  # mating found no new unique offspring
                state["exhausted"] = True
                state["algorithm"] = pickle.dumps(algorithm, protocol=pickle.HIGHEST_PROTOCOL)
                ck.save_state(out_dir, state)
                break
            X = pop.get("X")
            # guess None: solve_job starts from the reference once (not twice) until a predict converged
            results = pool.solve([("predict", x, state["best_solution"]) for x in X])
            F, record = _score(setup, config, X, results, state, generation)
            algorithm.evaluator.eval(StaticProblem(algorithm.problem, F=F[:, None]), pop)
            algorithm.tell(infills=pop)
            state["algorithm"] = pickle.dumps(algorithm, protocol=pickle.HIGHEST_PROTOCOL)
            state["wall_time_s"] += time.perf_counter() - t0
            record["dc_evaluations"] = state["dc_evaluations"]
            record["wall_time_s"] = state["wall_time_s"]
            state["history"].append(record)
            ck.save_state(out_dir, state)
            ck.write_json(out_dir / ck.HISTORY_FILE, state["history"])
            if state["best_solution"] is not None:
                ck.save_solution(out_dir / "last" / "predict", state["best_solution"])
            if progress:
                progress(record)
            if state["best_solution"] is None:
                raise IOCError(f"GA stopped: every predict of generation {generation} failed and none has "
                               f"converged yet; see {out_dir / ck.HISTORY_FILE}")
    return _finish(out_dir, state, names, config)


def _score(setup: InnerSetup, config: GAConfig, X: np.ndarray, results, state: dict, generation: int):
    """Fitness of a generation's predicts; updates the best-so-far and DC count in ``state``."""
    names = setup.tunable
    F = np.full(len(X), config.penalty)
    failures = []
    for i, (x, (sol, _)) in enumerate(zip(X, results)):
        fitness = gait_metrics(sol, setup.reference, setup.body_mass).fitness if sol.success else np.nan
        if np.isfinite(fitness):
            F[i] = fitness
        else:
            failures.append({"individual": i, "weights": dict(zip(names, x.tolist())), "status": sol.status,
                             "message": sol.message})
    ok = [i for i in range(len(X)) if results[i][0].success and F[i] < config.penalty]
    if ok:
        i = min(ok, key=lambda j: F[j])
        if state["best_fitness"] is None or F[i] < state["best_fitness"]:
            state.update(best_weights=dict(zip(names, X[i].tolist())), best_fitness=float(F[i]),
                         best_generation=generation, best_solution=results[i][0])
    attempts = [int(n) for _, n in results]
    state["dc_evaluations"] += sum(attempts)
    best = state["best_weights"]
    record = {"update": generation, "weights": dict(best) if best else None, "fitness": state["best_fitness"],
              "generation_best_fitness": float(F.min()), "population_weights": X.tolist(),
              "population_fitness": F.tolist(), "population_attempts": attempts,
              "failed": len(failures), "failures": failures,
              "solve_time_s": float(sum(sol.solve_time_s for sol, _ in results))}
    return F, record


def _finish(out_dir: Path, state: dict, names, config: GAConfig) -> IOCResult:
    n = len(state["history"])
    why = ("pymoo could not create new unique offspring" if state["exhausted"]
           else f"reached the generation limit ({config.generations})")
    best = (f"best fitness {state['best_fitness']:.4g} (sum of RMSEs) from generation {state['best_generation']}"
            if state["best_weights"] is not None else "no predict converged")
    message = f"GA finished after {n} generations: {why}; {best}"
    # a GA has no convergence test, so ``converged`` is always False
    result = IOCResult("ga", dict(state["best_weights"] or {}), False, n, state["dc_evaluations"],
                       state["wall_time_s"], message, predict=state["best_solution"])
    ck.write_json(out_dir / ck.RESULT_FILE, result.to_dict())
    return result
