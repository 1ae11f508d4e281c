"""Discrete-time Markov chains as the paper uses them: (7) for the failure indicator lambda(k),
(10) for the variance state theta(k).

Pure functions over plain arrays: validation that names the offending parameter, the stationary
distribution, and the conversion of mean dwell times in seconds into a per-step transition matrix.

Conversion from dwell times. A chain given by mean dwell times T_i (s) and, for N > 2 states,
the probabilities J_ij of where it goes when it leaves state i, is read as a continuous-time chain
with generator Q_ii = -1/T_i, Q_ij = J_ij / T_i. Its exact discretisation for the sample period dt
is P(dt) = expm(Q dt). That makes a scenario mean the same at every receiver rate: the chain
sampled at 5 Hz is the 10 Hz chain observed every second step (P(0.2) = P(0.1)^2), the
stationary distribution is the same, and the mean dwell measured in steps, dt / (1 - P_ii), tends to
T_i as dt -> 0 (for two states it exceeds T_0 by about (1 + T_0/T_1) dt/2: the discrete chain misses
the excursions shorter than a step).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError

__all__ = [
    "ROW_SUM_TOLERANCE",
    "validate_transition_matrix",
    "validate_distribution",
    "stationary_distribution",
    "transition_matrix_from_dwell_times",
    "transition_matrix_from_generator",
    "thresholds",
]

ROW_SUM_TOLERANCE = 1e-9


def validate_transition_matrix(matrix, field: str, n_states: int | None = None) -> np.ndarray:
    """Return ``matrix`` as a float array after checking it is a stochastic matrix.

    Square, finite, entries in [0, 1], each row summing to 1 within ``ROW_SUM_TOLERANCE``, and with
    ``n_states`` rows when given. Raises :class:`ConfigError` naming ``field``.
    """
    try:
        p = np.array(matrix, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(field, "must be a square matrix of numbers (a list of equal-length rows)") from None
    if p.ndim != 2 or p.shape[0] != p.shape[1] or p.shape[0] == 0:
        raise ConfigError(field, f"must be a non-empty square matrix, got shape {p.shape}")
    if n_states is not None and p.shape[0] != n_states:
        raise ConfigError(field, f"must be {n_states}x{n_states} to match the states, got {p.shape[0]}x{p.shape[1]}")
    if not np.all(np.isfinite(p)):
        raise ConfigError(field, "must contain only finite numbers")
    bad = np.argwhere((p < 0.0) | (p > 1.0))
    if bad.size:
        i, j = bad[0]
        raise ConfigError(field, f"entry [{i}][{j}] must be a probability in [0, 1], got {float(p[i, j])!r}")
    sums = p.sum(axis=1)
    for i, s in enumerate(sums):
        if abs(s - 1.0) > ROW_SUM_TOLERANCE:
            raise ConfigError(field, f"row {i} must sum to 1 (within {ROW_SUM_TOLERANCE:g}), got {float(s)!r}")
    return p


def validate_distribution(dist, field: str, n_states: int) -> np.ndarray:
    """Return ``dist`` as a float vector of ``n_states`` probabilities summing to 1."""
    try:
        p = np.array(dist, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(field, "must be a list of probabilities") from None
    if p.ndim != 1 or p.shape[0] != n_states:
        raise ConfigError(field, f"must have {n_states} entries to match the states, got shape {p.shape}")
    if not np.all(np.isfinite(p)) or np.any((p < 0.0) | (p > 1.0)):
        raise ConfigError(field, f"entries must be probabilities in [0, 1], got {p.tolist()}")
    if abs(p.sum() - 1.0) > ROW_SUM_TOLERANCE:
        raise ConfigError(field, f"must sum to 1 (within {ROW_SUM_TOLERANCE:g}), got {float(p.sum())!r}")
    return p


def stationary_distribution(matrix: np.ndarray, field: str = "transition_matrix") -> np.ndarray:
    """The unique p with p = p P and sum(p) = 1.

    Raises :class:`ConfigError` when the chain has more than one stationary distribution (it is
    reducible, e.g. the identity), because then "start stationary" means nothing and the caller
    must give the initial distribution.
    """
    p = np.ascontiguousarray(matrix, dtype=float)
    return _stationary(p.tobytes(), p.shape[0], field).copy()  # a fresh array: the caller may change it


@functools.lru_cache(maxsize=256)  # a scenario's few chains, asked for by its loader, its model and its summary
def _stationary(matrix_bytes: bytes, n: int, field: str) -> np.ndarray:
    p = np.frombuffer(matrix_bytes, dtype=float).reshape(n, n)
    # Solve (P^T - I) x = 0 together with 1^T x = 1 as one least-squares system.
    a = np.vstack([p.T - np.eye(n), np.ones((1, n))])
    b = np.zeros(n + 1)
    b[-1] = 1.0
    if np.linalg.matrix_rank(p.T - np.eye(n), tol=1e-12) < n - 1:
        raise ConfigError(
            field,
            "has more than one stationary distribution (the chain is reducible); "
            "give initial_distribution explicitly",
        )
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    x = np.clip(x, 0.0, None)
    return x / x.sum()


def transition_matrix_from_generator(generator: np.ndarray, sample_period_s: float) -> np.ndarray:
    """P = expm(Q * dt) for a generator Q (rows summing to 0), by scaling and squaring.

    A Taylor series of order 18 on Q dt / 2^s with ||Q dt / 2^s|| <= 1/4 has a truncation error
    below 1e-22, far under double rounding; the result is clipped at 0 and its rows renormalised so
    that it passes :func:`validate_transition_matrix` exactly.
    """
    a = np.asarray(generator, dtype=float) * sample_period_s
    n = a.shape[0]
    norm = np.abs(a).sum(axis=1).max()
    if not np.isfinite(norm) or norm > 1e12:
        return np.full((n, n), np.nan)  # beyond any meaningful rate: the caller reports it
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0 else 0
    a = a / (2.0**squarings)
    result = np.eye(n)
    term = np.eye(n)
    for order in range(1, 19):
        term = term @ a / order
        result = result + term
    for _ in range(squarings):
        result = result @ result
    result = np.clip(result, 0.0, 1.0)
    return result / result.sum(axis=1, keepdims=True)


def transition_matrix_from_dwell_times(
    mean_dwell_s: Sequence[float],
    sample_period_s: float,
    field: str,
    jump_matrix=None,
) -> np.ndarray:
    """Per-step transition matrix of the chain with these mean dwell times (module docstring).

    ``mean_dwell_s[i]`` may be ``inf`` (state i is never left). ``jump_matrix[i][j]`` is the
    probability of going to j when leaving i (zero diagonal, rows summing to 1); by default the
    chain leaves to each other state with equal probability.
    """
    try:
        dwell = np.array(mean_dwell_s, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(field, "must be a list of numbers (seconds)") from None
    if dwell.ndim != 1 or dwell.size == 0:
        raise ConfigError(field, "must be a non-empty list of mean dwell times in seconds")
    if np.any(np.isnan(dwell)) or np.any(dwell <= 0.0):
        raise ConfigError(field, f"mean dwell times must be > 0 s (inf for a state never left), got {dwell.tolist()}")
    n = dwell.size
    if jump_matrix is None:
        jumps = np.full((n, n), 1.0 / (n - 1)) if n > 1 else np.zeros((1, 1))
        np.fill_diagonal(jumps, 0.0)
    else:
        jump_field = field.rsplit(".", 1)[0] + ".jump_matrix" if "." in field else "jump_matrix"
        jumps = validate_transition_matrix(jump_matrix, jump_field, n_states=n)
        if np.any(np.diag(jumps) != 0.0):
            raise ConfigError(jump_field, "must have a zero diagonal (it says where the chain goes when it leaves a state)")
    with np.errstate(all="ignore"):  # overflow for absurdly short dwell times is caught below
        rates = 1.0 / dwell  # 0 for inf
        generator = jumps * rates[:, None]
        np.fill_diagonal(generator, -rates)
        matrix = transition_matrix_from_generator(generator, sample_period_s) if np.all(np.isfinite(generator)) else None
    if matrix is None or not np.all(np.isfinite(matrix)):
        raise ConfigError(field, f"mean dwell times are too short to convert for a sample period of {sample_period_s!r} s, got {dwell.tolist()}")
    return matrix


def thresholds(matrix: np.ndarray) -> np.ndarray:
    """Inverse-CDF thresholds for stepping a chain with one uniform u in [0, 1) per step.

    ``thresholds(P)[i]`` is the cumulative sum of row i without its last entry; the next state
    from i is the number of thresholds that u reaches: ``sum(u >= thresholds(P)[i])``. The same
    table and rule serve the streaming and the batch model, so both give identical states.
    """
    p = np.atleast_2d(np.asarray(matrix, dtype=float))
    return np.cumsum(p, axis=1)[:, :-1]
