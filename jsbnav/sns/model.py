"""The fault-aware SNS error model of Bolelov, Shitnev & Shalupin (2014), equations (4)-(10).

The measured value of a navigation parameter is the true value plus an error (5)

    W_m(k) = W(k) + eps(k)
    eps(k) = lambda(k) * m(k) + xi(k)                                  (7)
    xi(k)  = f * xi(k-1) + gamma(k-1) * n_c(k-1),  f = exp(-dt / tau)  (8)
    gamma(k) = sqrt(theta(k) * (1 - f^2))                              (8)
    m(k)   = 0 when lambda(k) = 0; m(k-1) + r * n_m(k-1) at onset;
             m(k-1) while the failure lasts                            (9)

with lambda(k) in {0, 1} a two-state Markov chain (7) and theta(k) in {theta_1..theta_N} an N-state
Markov chain (10). With N = 1 and no failures xi reduces to the Gauss-Markov error (4)/(6).

Units: the model is the same for every channel; magnitudes are in the channel's SI unit U
(m/s for ground speed): ``variance_states`` in U^2, ``jump_intensity`` and errors in U. Times are
seconds; sample k is at t = k * sample_period_s.

Randomness: one independent stream per noise source (:class:`NoiseSource`), derived from the seed
and the channel name, so that a seed fully determines a run and changing one source's parameters
never changes another source's draws. Every source consumes exactly one draw per step: draw k of
the failure and variance streams decides the state at step k (draw 0: the initial state); draw 0 of
the fluctuation stream starts xi, draw k >= 1 is n_c(k-1); draw k of the jump stream is n_m(k-1)
(draw 0 serves a failure present at k = 0). A batch of R realizations draws, at each step, R
numbers from each stream (realization-minor), so a batch of 1 equals the streaming model.

Scheduled faults override the chains where given: the chains keep running underneath at every
step, and inside a window the scheduled value replaces the chain's. Outside the windows lambda and
theta are exactly what the chains alone would give.
"""

from __future__ import annotations

import math
import sys
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Union

import numpy as np

from ..errors import ConfigError
from ..samples import ErrorSample
from . import markov

__all__ = [
    "NoiseSource",
    "MarkovChainParams",
    "ScheduledFailure",
    "ScheduledVariance",
    "SNSErrorParams",
    "ErrorTrace",
    "SNSErrorModel",
    "simulate",
    "iter_simulate",
    "noise_generators",
    "NO_FAILURES",
    "FIXED_VARIANCE",
]


class NoiseSource(IntEnum):
    """The model's independent random streams. The values are part of the seed contract."""

    FAILURE = 0  # uniforms stepping lambda (7)
    VARIANCE = 1  # uniforms stepping theta (10)
    FLUCTUATION = 2  # standard normals n_c (8)
    JUMP = 3  # standard normals n_m (9)


def noise_generators(seed: int, channel: str) -> dict[NoiseSource, np.random.Generator]:
    """One PCG64 generator per noise source, keyed by (seed, channel, source).

    The channel name enters through its CRC-32, so every channel (ground speed, vertical speed,
    altitude: :mod:`jsbnav.sns.channels`) has its own streams, and adding one leaves the others unchanged.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError("seed", f"must be a non-negative integer, got {seed!r}")
    channel_key = zlib.crc32(channel.encode("utf-8"))
    return {
        source: np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(channel_key, int(source)))))
        for source in NoiseSource
    }



MAX_ERROR = 1e4
"""The largest error the model takes, in the channel's unit (m/s, m): 10 km/s or 10 km. Beyond it
nothing is a navigation error any more, and 1e300 would overflow the arithmetic downstream
(squares, MAVLink's integers) into inf."""

@dataclass(frozen=True)
class MarkovChainParams:
    """A chain's per-step transition matrix and initial distribution (None: the stationary one)."""

    transition_matrix: tuple[tuple[float, ...], ...]
    initial_distribution: tuple[float, ...] | None = None

    def __post_init__(self):
        try:
            matrix = tuple(tuple(float(x) for x in row) for row in self.transition_matrix)
        except (TypeError, ValueError):
            raise ConfigError("transition_matrix", f"must be a square matrix of numbers, got {self.transition_matrix!r}") from None
        object.__setattr__(self, "transition_matrix", matrix)
        if self.initial_distribution is not None:
            try:
                initial = tuple(float(x) for x in self.initial_distribution)
            except (TypeError, ValueError):
                raise ConfigError("initial_distribution", f"must be a list of probabilities, got {self.initial_distribution!r}") from None
            object.__setattr__(self, "initial_distribution", initial)

    @property
    def n_states(self) -> int:
        return len(self.transition_matrix)

    @classmethod
    def from_dwell_times(cls, mean_dwell_s, sample_period_s: float, jump_matrix=None,
                         initial_distribution=None) -> "MarkovChainParams":
        """A chain given by the mean time in each state, discretised exactly for the sample period
        (:func:`jsbnav.sns.markov.transition_matrix_from_dwell_times`)."""
        matrix = markov.transition_matrix_from_dwell_times(mean_dwell_s, sample_period_s, "mean_dwell_s", jump_matrix)
        return cls(tuple(map(tuple, matrix.tolist())), initial_distribution)

    @classmethod
    def failures(cls, mean_time_between_failures_s: float, mean_time_to_recover_s: float, sample_period_s: float,
                 initial_distribution=None) -> "MarkovChainParams":
        """The failure chain (7) from its mean normal stretch and mean failure, in seconds."""
        return cls.from_dwell_times((mean_time_between_failures_s, mean_time_to_recover_s), sample_period_s,
                                    initial_distribution=initial_distribution)


NO_FAILURES = MarkovChainParams(((1.0, 0.0), (1.0, 0.0)))
"""A failure chain that never fails and leaves a (scheduled) failure at once."""

FIXED_VARIANCE = MarkovChainParams(((1.0,),))
"""The one-state variance chain: theta fixed, xi reduces to (6)."""


@dataclass(frozen=True)
class ScheduledFailure:
    """Force lambda = 1 over [start_s, end_s).

    ``jump`` is the mean m during the window (in the channel's unit); None draws it at onset as
    (9) does, r * n_m, from the jump stream.
    """

    start_s: float
    end_s: float
    jump: float | None = None


@dataclass(frozen=True)
class ScheduledVariance:
    """Force the variance state (0-based index into ``variance_states``) over [start_s, end_s)."""

    start_s: float
    end_s: float
    state: int


Scheduled = Union[ScheduledFailure, ScheduledVariance]


@dataclass(frozen=True)
class SNSErrorParams:
    """Parameters of one channel's error model, validated on construction.

    sample_period_s: receiver sample period dt (s).
    tau_s: time constant T of the fluctuation, alpha = 1 / tau_s (2)-(3).
    variance_states: theta_1..theta_N, the stationary variances of xi (U^2) (8), (10).
    variance_chain: the theta chain's transition matrix pi_ij and initial distribution (10).
    failure_chain: the lambda chain's 2x2 matrix Pi_lambda and initial distribution (7).
    jump_intensity: r, the standard deviation of the jump of the mean at onset (U) (9).
    initial_fluctuation: xi(0) (U); None draws it from N(0, theta(0)), the stationary start (6).
    schedule: scheduled faults (:class:`ScheduledFailure`, :class:`ScheduledVariance`).
    """

    sample_period_s: float
    tau_s: float
    variance_states: tuple[float, ...]
    variance_chain: MarkovChainParams = FIXED_VARIANCE
    failure_chain: MarkovChainParams = NO_FAILURES
    jump_intensity: float = 0.0
    initial_fluctuation: float | None = None
    schedule: tuple[Scheduled, ...] = field(default=())

    def __post_init__(self):
        _positive_finite(self.sample_period_s, "sample_period_s")
        _positive_finite(self.tau_s, "tau_s")
        states = _float_tuple(self.variance_states, "variance.states")
        if not 1 <= len(states) <= 127:
            raise ConfigError("variance.states", f"must list 1 to 127 variances, got {len(states)}")
        for i, v in enumerate(states):
            if not math.isfinite(v) or v < 0.0:
                raise ConfigError("variance.states", f"entry {i} must be a finite variance >= 0, got {v!r}")
            if v > MAX_ERROR**2:
                raise ConfigError("variance.states", f"entry {i} must be <= {MAX_ERROR**2:g} (a std of {MAX_ERROR:g}), got {v!r}")
        object.__setattr__(self, "variance_states", states)
        n = len(states)
        pv = markov.validate_transition_matrix(self.variance_chain.transition_matrix, "variance.transition_matrix", n_states=n)
        pf = markov.validate_transition_matrix(self.failure_chain.transition_matrix, "failure.transition_matrix", n_states=2)
        for chain, p, name in ((self.variance_chain, pv, "variance"), (self.failure_chain, pf, "failure")):
            if chain.initial_distribution is None:
                markov.stationary_distribution(p, f"{name}.transition_matrix")
            else:
                markov.validate_distribution(chain.initial_distribution, f"{name}.initial_distribution", p.shape[0])
        if not _is_number(self.jump_intensity) or not math.isfinite(self.jump_intensity) or self.jump_intensity < 0.0:
            raise ConfigError("failure.jump_std", f"must be a finite number >= 0, got {self.jump_intensity!r}")
        if self.jump_intensity > MAX_ERROR:
            raise ConfigError("failure.jump_std", f"must be <= {MAX_ERROR:g}, got {self.jump_intensity!r}")
        if self.initial_fluctuation is not None and not (_is_number(self.initial_fluctuation) and math.isfinite(self.initial_fluctuation)):
            raise ConfigError("initial_error", f"must be finite, got {self.initial_fluctuation!r}")
        if self.initial_fluctuation is not None and abs(self.initial_fluctuation) > MAX_ERROR:
            raise ConfigError("initial_error", f"must be within +-{MAX_ERROR:g}, got {self.initial_fluctuation!r}")
        object.__setattr__(self, "schedule", tuple(self.schedule))
        _validate_schedule(self.schedule, n, self.sample_period_s)

    @property
    def nominal_std(self) -> float:
        """sqrt(theta_1): the standard deviation of the first variance state (U), the accuracy a
        receiver reports while nothing is wrong."""
        return math.sqrt(self.variance_states[0])

    @property
    def f(self) -> float:
        """f = exp(-alpha * dt), alpha = 1 / tau_s (4), (6), (8)."""
        return math.exp(-self.sample_period_s / self.tau_s)

    def stationary_variance_distribution(self) -> np.ndarray:
        return markov.stationary_distribution(np.array(self.variance_chain.transition_matrix), "variance.transition_matrix")

    def stationary_failure_probability(self) -> float:
        """P(lambda = 1) = p01 / (p01 + p10) of the failure chain alone."""
        return float(markov.stationary_distribution(np.array(self.failure_chain.transition_matrix), "failure.transition_matrix")[1])


def _positive_finite(value, name: str) -> None:
    if not _is_number(value) or not math.isfinite(value) or value <= 0:
        raise ConfigError(name, f"must be > 0, got {value!r}")


def _float_tuple(values, name: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ConfigError(name, f"must be a list of numbers, got {values!r}") from None


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _validate_schedule(schedule: Sequence[Scheduled], n_states: int, dt: float) -> None:
    for w in schedule:
        if not isinstance(w, (ScheduledFailure, ScheduledVariance)):
            raise ConfigError("schedule", f"entries must be ScheduledFailure or ScheduledVariance, got {type(w).__name__}")
        label = "scheduled_failure" if isinstance(w, ScheduledFailure) else "scheduled_variance"
        for name in ("start_s", "end_s"):
            if not _is_number(getattr(w, name)):
                raise ConfigError(f"{label}.{name}", f"must be a number of seconds, got {getattr(w, name)!r}")
        if isinstance(w, ScheduledFailure) and w.jump is not None and not _is_number(w.jump):
            raise ConfigError(f"{label}.jump", f"must be a number or None (drawn), got {w.jump!r}")
    for kind in (ScheduledFailure, ScheduledVariance):
        windows = sorted((w for w in schedule if isinstance(w, kind)), key=lambda w: w.start_s)
        label = "scheduled_failure" if kind is ScheduledFailure else "scheduled_variance"
        for w in windows:
            if not (math.isfinite(w.start_s) and w.start_s >= 0.0):
                raise ConfigError(f"{label}.start_s", f"must be a finite time >= 0 s, got {w.start_s!r}")
            if math.isnan(w.end_s) or w.end_s <= w.start_s:
                raise ConfigError(f"{label}.end_s", f"must be > start_s ({w.start_s!r}), got {w.end_s!r}")
            if kind is ScheduledFailure and w.jump is not None and not math.isfinite(w.jump):
                raise ConfigError(f"{label}.jump", f"must be finite, got {w.jump!r}")
            if kind is ScheduledFailure and w.jump is not None and abs(w.jump) > MAX_ERROR:
                raise ConfigError(f"{label}.jump", f"must be within +-{MAX_ERROR:g}, got {w.jump!r}")
            if kind is ScheduledVariance and (isinstance(w.state, bool) or not isinstance(w.state, (int, np.integer)) or not 0 <= w.state < n_states):
                raise ConfigError(f"{label}.state", f"must be a variance state index in 0..{n_states - 1}, got {w.state!r}")
            if math.isfinite(w.end_s) and math.ceil(w.start_s / dt - 1e-9) >= math.ceil(w.end_s / dt - 1e-9):
                raise ConfigError(label, f"window [{w.start_s}, {w.end_s}) holds no sample at a period of {dt!r} s")
        for a, b in zip(windows, windows[1:]):
            if b.start_s < a.end_s:
                raise ConfigError(label, f"windows [{a.start_s}, {a.end_s}) and [{b.start_s}, {b.end_s}) overlap")


@dataclass(frozen=True)
class ErrorTrace:
    """Steps ``start_step`` .. ``start_step + n - 1`` of R realizations; 2-D arrays are (n, R)."""

    start_step: int
    failure_indicator: np.ndarray  # int8
    mean_jump: np.ndarray
    variance_state: np.ndarray  # int8
    variance: np.ndarray
    fluctuation: np.ndarray
    error: np.ndarray
    failure_scheduled: np.ndarray  # (n,) bool, the same for every realization
    variance_scheduled: np.ndarray  # (n,) bool

    @property
    def n_steps(self) -> int:
        return self.error.shape[0]


class _Tables:
    """What stepping needs, derived once from validated params and shared by stream and batch."""

    def __init__(self, params: SNSErrorParams):
        dt = params.sample_period_s
        self.f = params.f
        theta = np.array(params.variance_states)
        self.theta = theta
        self.std = np.sqrt(theta)  # xi(0) ~ N(0, theta(0)) (6)
        self.gamma = np.sqrt(theta * (1.0 - self.f * self.f))  # gamma = sqrt(theta (1 - f^2)) (8)
        pv = np.array(params.variance_chain.transition_matrix)
        pf = np.array(params.failure_chain.transition_matrix)
        p0v = params.variance_chain.initial_distribution or markov.stationary_distribution(pv)
        p0f = params.failure_chain.initial_distribution or markov.stationary_distribution(pf)
        self.variance_thresholds = markov.thresholds(pv)  # (N, N-1)
        self.variance_initial_thresholds = markov.thresholds(np.asarray(p0v, dtype=float))[0]
        self.failure_thresholds = markov.thresholds(pf)[:, 0]  # (2,): P00 and P10
        self.failure_initial_threshold = float(markov.thresholds(np.asarray(p0f, dtype=float))[0][0])
        self.jump_intensity = params.jump_intensity
        self.initial_fluctuation = params.initial_fluctuation
        self.n_states = theta.size

        def window(w) -> tuple[int, int]:
            k0 = math.ceil(w.start_s / dt - 1e-9)
            k1 = sys.maxsize if math.isinf(w.end_s) else math.ceil(w.end_s / dt - 1e-9)
            return k0, k1

        # Windows as sample ranges [k0, k1): sample k is at k * dt, inside when start <= t < end.
        self.failure_windows = sorted(
            (*window(w), math.nan if w.jump is None else float(w.jump)) for w in params.schedule if isinstance(w, ScheduledFailure)
        )
        self.variance_windows = sorted((*window(w), int(w.state)) for w in params.schedule if isinstance(w, ScheduledVariance))

    def schedule_rows(self, k0: int, n: int):
        """Per-step overrides for steps k0..k0+n-1: forced failure, forced jump (nan: drawn), state (-1: none)."""
        forced = np.zeros(n, dtype=bool)
        jump = np.full(n, np.nan)
        state = np.full(n, -1, dtype=np.int64)
        for a, b, value in self.failure_windows:
            lo, hi = max(a, k0) - k0, min(b, k0 + n) - k0
            if lo < hi:
                forced[lo:hi] = True
                jump[lo:hi] = value
        for a, b, value in self.variance_windows:
            lo, hi = max(a, k0) - k0, min(b, k0 + n) - k0
            if lo < hi:
                state[lo:hi] = value
        return forced, jump, state


_BUFFER = 1024  # draws fetched at a time by the streaming model; any size gives the same numbers


class SNSErrorModel:
    """The streaming form: one realization, one :meth:`step` per receiver sample.

    Gives exactly the numbers of :func:`simulate` with one realization and the same seed.
    """

    def __init__(self, params: SNSErrorParams, seed: int, channel: str = "ground_speed"):
        self.params = params
        self.channel = channel
        self._t = _Tables(params)
        self._generators = noise_generators(seed, channel)
        self._uf = self._uv = self._nc = self._nm = ()
        self._pos = _BUFFER
        self._k = 0
        self._latent_failure = 0
        self._latent_state = 0
        self._lam = 0
        self._state = 0
        self._m = 0.0
        self._xi = 0.0
        self._f_win = 0  # index of the next failure window not yet over
        self._v_win = 0
        # Plain Python numbers: the per-step path runs in the simulation loop.
        self._failure_thr = self._t.failure_thresholds.tolist()
        self._variance_thr = self._t.variance_thresholds.tolist()
        self._gamma = self._t.gamma.tolist()
        self._theta = self._t.theta.tolist()

    @property
    def step_index(self) -> int:
        """Index k of the sample the next :meth:`step` returns."""
        return self._k

    def _refill(self) -> None:
        g = self._generators
        self._uf = g[NoiseSource.FAILURE].random(_BUFFER).tolist()
        self._uv = g[NoiseSource.VARIANCE].random(_BUFFER).tolist()
        self._nc = g[NoiseSource.FLUCTUATION].standard_normal(_BUFFER).tolist()
        self._nm = g[NoiseSource.JUMP].standard_normal(_BUFFER).tolist()
        self._pos = 0

    def step(self) -> ErrorSample:
        """Advance to sample k and return its error with the ground truth."""
        if self._pos == _BUFFER:
            self._refill()
        i = self._pos
        self._pos = i + 1
        uf, uv, nc, nm = self._uf[i], self._uv[i], self._nc[i], self._nm[i]
        k = self._k
        t = self._t

        # lambda(k) and theta(k) of the chains alone (7), (10): next state = number of thresholds u reaches.
        if k == 0:
            latent_f = 1 if uf >= t.failure_initial_threshold else 0
            latent_s = sum(1 for thr in t.variance_initial_thresholds if uv >= thr)
        else:
            latent_f = 1 if uf >= self._failure_thr[self._latent_failure] else 0
            latent_s = sum(1 for thr in self._variance_thr[self._latent_state] if uv >= thr)
        self._latent_failure, self._latent_state = latent_f, latent_s

        # Scheduled overrides on top of the chains.
        fw = t.failure_windows
        while self._f_win < len(fw) and k >= fw[self._f_win][1]:
            self._f_win += 1
        failure_window = fw[self._f_win] if self._f_win < len(fw) and k >= fw[self._f_win][0] else None
        vw = t.variance_windows
        while self._v_win < len(vw) and k >= vw[self._v_win][1]:
            self._v_win += 1
        variance_window = vw[self._v_win] if self._v_win < len(vw) and k >= vw[self._v_win][0] else None
        lam = 1 if failure_window is not None else latent_f
        state = variance_window[2] if variance_window is not None else latent_s

        # xi(k) = f xi(k-1) + gamma(k-1) n_c(k-1) (8); xi(0) ~ N(0, theta(0)) (6) unless given.
        if k == 0:
            xi = t.initial_fluctuation if t.initial_fluctuation is not None else float(t.std[state]) * nc
        else:
            xi = t.f * self._xi + self._gamma[self._state] * nc

        # m(k) by (9); m(k) = 0 whenever lambda(k) = 0 (recovery included, MODEL.md).
        if lam:
            if failure_window is not None and not math.isnan(failure_window[2]):
                m = failure_window[2]
            elif k == 0 or not self._lam:
                m = t.jump_intensity * nm + 0.0  # onset: m(k-1) + r n_m(k-1), with m(k-1) = 0 (+0.0: no -0.0 when r = 0)
            else:
                m = self._m
        else:
            m = 0.0

        self._k = k + 1
        self._lam, self._state, self._m, self._xi = lam, state, m, xi
        # eps(k) = lambda(k) m(k) + xi(k) (7), written m + xi because m = 0 whenever lambda = 0.
        return ErrorSample(lam, m, state, self._theta[state], xi, m + xi, failure_window is not None, variance_window is not None)


def _chunk_steps(n_realizations: int) -> int:
    # About 2^20 elements per array: the per-chunk working set stays in the tens of MB.
    return max(1, min(4096, (1 << 20) // max(1, n_realizations)))


def iter_simulate(
    params: SNSErrorParams,
    n_steps: int,
    n_realizations: int = 1,
    seed: int = 0,
    channel: str = "ground_speed",
    chunk_steps: int | None = None,
    seeds: Sequence[int] | None = None,
) -> Iterator[ErrorTrace]:
    """The batch form: R independent realizations, vectorised across them, yielded in time chunks.

    The chunk size changes nothing but memory: the numbers are those of one long run.
    With ``seeds``, realization j is exactly the run of seed ``seeds[j]`` (what :class:`SNSErrorModel`
    or a batch of one with that seed gives), and ``n_realizations`` and ``seed`` are ignored: a
    Monte Carlo over seeds, vectorised, whose every column is the flight of that seed.
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
        raise ConfigError("n_steps", f"must be an integer >= 0, got {n_steps!r}")
    if seeds is not None:
        streams = [noise_generators(s, channel) for s in seeds]
        if not streams:
            raise ConfigError("seeds", "must list at least one seed")
        n_realizations = len(streams)
    if isinstance(n_realizations, bool) or not isinstance(n_realizations, (int, np.integer)) or n_realizations < 1:
        raise ConfigError("n_realizations", f"must be an integer >= 1, got {n_realizations!r}")
    r = int(n_realizations)
    chunk = int(chunk_steps) if chunk_steps else _chunk_steps(r)
    if chunk < 1:
        raise ConfigError("chunk_steps", f"must be >= 1, got {chunk_steps!r}")
    batch = _Batch(_Tables(params), r, chunk, noise_generators(seed, channel) if seeds is None else None,
                   streams if seeds is not None else None)
    k0 = 0
    while k0 < n_steps:
        n = min(chunk, n_steps - k0)
        yield batch.chunk(k0, n)
        k0 += n


class _Batch:
    """The state of :func:`iter_simulate` between chunks, and its scratch arrays: each chunk draws
    its noise, steps the chains (7), (10), holds the jumps (9) and filters the fluctuation (8)."""

    def __init__(self, t: _Tables, r: int, chunk: int, generators, per_seed):
        self._t, self._r = t, r
        self._generators, self._per_seed = generators, per_seed
        n_states = t.n_states
        # Scratch reused across chunks: fresh multi-MB temporaries would cost a page fault per 4 KiB.
        self._uf = np.empty((chunk, r))
        self._uv = np.empty((chunk, r))
        self._nc = np.empty((chunk, r))
        self._nm = np.empty((chunk, r))
        self._to_failed = np.empty((chunk, r), dtype=bool)  # from lambda = 0: fail when u >= P00
        self._stay_failed = np.empty((chunk, r), dtype=bool)  # from lambda = 1: stay when u >= P10
        self._next_state = np.empty((chunk, n_states, r), dtype=np.int8)  # next theta index from each origin
        self._reached = np.empty((chunk, r), dtype=bool)
        self._enters = np.empty((chunk, r), dtype=bool)
        self._normal = np.empty((chunk, r), dtype=bool)
        self._state_index = np.empty((chunk, r), dtype=np.intp)
        self._gathered = np.empty((chunk, r))
        self._flat_index = np.empty(r, dtype=np.intp)
        self._column = np.arange(r, dtype=np.intp)
        self._lam_prev = np.zeros(r, dtype=bool)  # the schedule-overridden values of the last step
        self._state_prev = np.zeros(r, dtype=np.int8)
        self._latent_f = np.zeros(r, dtype=bool)  # the chains alone
        self._latent_s = np.zeros(r, dtype=np.int8)
        self._m_prev = np.zeros(r)
        self._xi_prev = np.zeros(r)

    def chunk(self, k0: int, n: int) -> ErrorTrace:
        """Steps k0 .. k0 + n - 1 of every realization."""
        self._draw(n)
        forced, forced_jump, forced_state = self._t.schedule_rows(k0, n)
        lam, state = self._chains(k0, n)
        # The schedule on top of the chains; the chains themselves ran untouched.
        lam[forced] = True
        overridden = forced_state >= 0
        state[overridden] = forced_state[overridden][:, None]
        m = self._jumps(n, lam, forced_jump)
        index = self._state_index[:n]
        np.copyto(index, state)
        xi = self._fluctuation(k0, n, index)
        variance = np.empty((n, self._r))
        np.take(self._t.theta, index, out=variance, mode="clip")
        error = np.empty((n, self._r))
        np.add(m, xi, out=error)  # eps = lambda m + xi (7); m = 0 whenever lambda = 0 (9)
        self._lam_prev, self._state_prev, self._m_prev, self._xi_prev = lam[-1].copy(), state[-1].copy(), m[-1].copy(), xi[-1].copy()
        return ErrorTrace(
            start_step=k0,
            failure_indicator=lam.view(np.int8),
            mean_jump=m,
            variance_state=state,
            variance=variance,
            fluctuation=xi,
            error=error,
            failure_scheduled=forced,
            variance_scheduled=overridden,
        )

    def _draw(self, n: int) -> None:
        """The chunk's uniforms and normals, one stream per noise source."""
        uf, uv, nc, nm = self._uf, self._uv, self._nc, self._nm
        if self._generators is not None:
            g = self._generators
            g[NoiseSource.FAILURE].random(out=uf[:n])
            g[NoiseSource.VARIANCE].random(out=uv[:n])
            g[NoiseSource.FLUCTUATION].standard_normal(out=nc[:n])
            g[NoiseSource.JUMP].standard_normal(out=nm[:n])
            return
        for j, gj in enumerate(self._per_seed):  # each column from its own seed's streams, n draws at a time as a batch of one takes them
            uf[:n, j] = gj[NoiseSource.FAILURE].random(n)
            uv[:n, j] = gj[NoiseSource.VARIANCE].random(n)
            nc[:n, j] = gj[NoiseSource.FLUCTUATION].standard_normal(n)
            nm[:n, j] = gj[NoiseSource.JUMP].standard_normal(n)

    def _chains(self, k0: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """lambda(k) and theta's index of the chains alone (7), (10), before the schedule."""
        t, r, uf, uv = self._t, self._r, self._uf, self._uv
        n_states = t.n_states
        to_failed, stay_failed, next_state, reached = self._to_failed, self._stay_failed, self._next_state, self._reached
        # Transition outcomes for every step and origin at once; stepping then only selects (7), (10).
        np.greater_equal(uf[:n], t.failure_thresholds[0], out=to_failed[:n])
        np.greater_equal(uf[:n], t.failure_thresholds[1], out=stay_failed[:n])
        if n_states > 1:
            for j in range(n_states):
                next_state[:n, j] = 0
                for c in t.variance_thresholds[j]:
                    np.greater_equal(uv[:n], c, out=reached[:n])
                    next_state[:n, j] += reached[:n]
        lam = np.empty((n, r), dtype=bool)
        state = np.zeros((n, r), dtype=np.int8)
        latent_f, latent_s = self._latent_f, self._latent_s
        start = 0
        if k0 == 0:
            # Initial states from the initial distributions (7), (10).
            np.greater_equal(uf[0], t.failure_initial_threshold, out=latent_f)
            latent_s[:] = 0
            for c in t.variance_initial_thresholds:
                latent_s += uv[0] >= c
            lam[0] = latent_f
            state[0] = latent_s
            start = 1
        flat_index, column = self._flat_index, self._column
        for i in range(start, n):
            np.copyto(lam[i], to_failed[i])
            np.copyto(lam[i], stay_failed[i], where=latent_f)
            latent_f = lam[i]
            if n_states > 1:
                np.multiply(latent_s, r, out=flat_index, dtype=np.intp)  # in intp: int8 * R would overflow
                flat_index += column
                np.take(next_state[i].reshape(-1), flat_index, out=state[i], mode="clip")
                latent_s = state[i]
        self._latent_f, self._latent_s = latent_f.copy(), latent_s.copy()
        return lam, state

    def _jumps(self, n: int, lam: np.ndarray, forced_jump: np.ndarray) -> np.ndarray:
        """m(k) by (9): a value enters at an onset (r n_m, or a scheduled jump) and is held while
        lambda = 1; m = 0 whenever lambda = 0."""
        enters = self._enters
        given = ~np.isnan(forced_jump)
        candidate = self._nm[:n]
        candidate *= self._t.jump_intensity
        candidate += 0.0  # as the streaming form: no -0.0 when r = 0
        candidate[given] = forced_jump[given][:, None]
        np.greater(lam[0], self._lam_prev, out=enters[0])
        np.greater(lam[1:], lam[:-1], out=enters[1:n])
        enters[:n][given] = True
        m = np.empty((n, self._r))
        np.copyto(m[0], self._m_prev)
        np.copyto(m[0], candidate[0], where=enters[0])
        for i in range(1, n):
            np.copyto(m[i], m[i - 1])
            np.copyto(m[i], candidate[i], where=enters[i])
        np.logical_not(lam, out=self._normal[:n])
        np.copyto(m, 0.0, where=self._normal[:n])
        return m

    def _fluctuation(self, k0: int, n: int, index: np.ndarray) -> np.ndarray:
        """xi(k) = f xi(k-1) + gamma(k-1) n_c(k-1) (8), with gamma(k-1) from theta(k-1); ``index``: theta's index."""
        t = self._t
        drive = self._nc[:n]
        if n > 1:
            drive[1:] *= np.take(t.gamma, index[:-1], out=self._gathered[: n - 1], mode="clip")
        xi = np.empty((n, self._r))
        if k0 == 0:
            if t.initial_fluctuation is not None:
                xi[0] = t.initial_fluctuation
            else:
                xi[0] = np.take(t.std, index[0]) * drive[0]  # xi(0) ~ N(0, theta(0)) (6)
        else:
            drive[0] *= np.take(t.gamma, self._state_prev.astype(np.intp))
            xi[0] = t.f * self._xi_prev + drive[0]
        for i in range(1, n):
            np.multiply(xi[i - 1], t.f, out=xi[i])
            xi[i] += drive[i]
        return xi


def simulate(
    params: SNSErrorParams,
    n_steps: int,
    n_realizations: int = 1,
    seed: int = 0,
    channel: str = "ground_speed",
    seeds: Sequence[int] | None = None,
) -> ErrorTrace:
    """All of :func:`iter_simulate` in one :class:`ErrorTrace` (mind the memory: 6 arrays n x R)."""
    chunks = list(iter_simulate(params, n_steps, n_realizations, seed, channel, seeds=seeds))
    n_realizations = len(seeds) if seeds is not None else n_realizations
    if not chunks:
        empty = np.zeros((0, n_realizations))
        return ErrorTrace(0, empty.astype(np.int8), empty, empty.astype(np.int8), empty, empty, empty, np.zeros(0, bool), np.zeros(0, bool))
    return ErrorTrace(
        start_step=0,
        failure_indicator=np.concatenate([c.failure_indicator for c in chunks]),
        mean_jump=np.concatenate([c.mean_jump for c in chunks]),
        variance_state=np.concatenate([c.variance_state for c in chunks]),
        variance=np.concatenate([c.variance for c in chunks]),
        fluctuation=np.concatenate([c.fluctuation for c in chunks]),
        error=np.concatenate([c.error for c in chunks]),
        failure_scheduled=np.concatenate([c.failure_scheduled for c in chunks]),
        variance_scheduled=np.concatenate([c.variance_scheduled for c in chunks]),
    )
