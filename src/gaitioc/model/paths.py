"""Smooth muscle–tendon paths: multivariate polynomials of the spanned coordinates.

The monomial order matches OpenSim's ``MultivariatePolynomialFunction`` (exponents of the first
coordinate outermost, total degree ≤ order), so one coefficient list defines both our CasADi path
and the exported ``FunctionBasedPath``. Moment arms are r = −∂l/∂q and the lengthening velocity is
v = (∂l/∂q)·q̇, both exact derivatives of the same polynomial.
"""
from __future__ import annotations

from functools import lru_cache
from math import comb

import numpy as np


def n_monomials(dimension: int, order: int) -> int:
    """Number of monomials of total degree ≤ order in ``dimension`` variables."""
    return comb(dimension + order, order)


@lru_cache(maxsize=None)
def exponents(dimension: int, order: int) -> tuple[tuple[int, ...], ...]:
    """Exponent tuples in OpenSim's MultivariatePolynomialFunction order."""

    def rec(dim: int, remaining: int) -> list[tuple[int, ...]]:
        if dim == 0:
            return [()]
        return [(e,) + rest for e in range(remaining + 1) for rest in rec(dim - 1, remaining - e)]

    return tuple(rec(dimension, order))


def design_matrix(q: np.ndarray, order: int) -> np.ndarray:
    """Monomials of ``q`` (samples × dimension) as columns, in coefficient order."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    cols = [np.prod(q ** np.array(e), axis=1) for e in exponents(q.shape[1], order)]
    return np.stack(cols, axis=1)


def polynomial(q, coefficients, order: int):
    """Evaluate the polynomial on a vector of symbols or numbers ``q`` (CasADi or NumPy)."""
    terms = 0
    for c, e in zip(coefficients, exponents(len(q), order)):
        if c == 0.0:
            continue
        term = c
        for qi, ei in zip(q, e):
            if ei:
                term = term * qi**ei
        terms = terms + term
    return terms


def fit(q: np.ndarray, length: np.ndarray, order: int) -> np.ndarray:
    """Least-squares polynomial coefficients for path lengths sampled at coordinates ``q``."""
    a = design_matrix(q, order)
    coef, *_ = np.linalg.lstsq(a, np.asarray(length, dtype=float), rcond=None)
    return coef
