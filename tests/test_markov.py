"""Tests of jsbnav.sns.markov: validation, stationary distributions, dwell-time discretisation.

Everything here is deterministic linear algebra, so the tolerances are numerical (1e-12), not
statistical.
"""

import math

import numpy as np
import pytest

from jsbnav.errors import ConfigError
from jsbnav.sns.markov import (
    ROW_SUM_TOLERANCE,
    stationary_distribution,
    thresholds,
    transition_matrix_from_dwell_times,
    transition_matrix_from_generator,
    validate_distribution,
    validate_transition_matrix,
)

FIELD = "failure.transition_matrix"


def two_state(p01, p10):
    return np.array([[1.0 - p01, p01], [p10, 1.0 - p10]])


# --- validate_transition_matrix -------------------------------------------------------------


def test_valid_matrix_is_returned_as_float_array():
    p = validate_transition_matrix([[0.9, 0.1], [0.2, 0.8]], FIELD)
    assert p.dtype == float
    np.testing.assert_array_equal(p, [[0.9, 0.1], [0.2, 0.8]])


def test_row_sum_within_tolerance_is_accepted():
    assert ROW_SUM_TOLERANCE == 1e-9
    validate_transition_matrix([[0.5, 0.5 + 1e-10], [0.0, 1.0]], FIELD)
    validate_transition_matrix([[0.5, 0.5 - 1e-10], [0.0, 1.0]], FIELD)


@pytest.mark.parametrize("excess", [1e-8, -1e-8])
def test_row_sum_beyond_tolerance_names_the_field(excess):
    with pytest.raises(ConfigError) as e:
        validate_transition_matrix([[0.5, 0.5 + excess], [0.0, 1.0]], FIELD)
    assert e.value.field == FIELD


@pytest.mark.parametrize(
    "matrix",
    [
        [[0.5, 0.5]],  # 1x2
        [[1.0], [1.0]],  # 2x1
        [[0.5, 0.5], [1.0]],  # ragged
        [],  # empty
        [0.5, 0.5],  # 1-D
    ],
    ids=["1x2", "2x1", "ragged", "empty", "1-D"],
)
def test_non_square_matrix_names_the_field(matrix):
    with pytest.raises(ConfigError) as e:
        validate_transition_matrix(matrix, FIELD)
    assert e.value.field == FIELD


@pytest.mark.parametrize(
    "matrix",
    [[[1.5, -0.5], [0.0, 1.0]], [[-0.1, 1.1], [0.0, 1.0]], [[math.nan, 1.0], [0.0, 1.0]], [[math.inf, 0.0], [0.0, 1.0]]],
    ids=["above-1", "below-0", "nan", "inf"],
)
def test_entry_outside_unit_interval_names_the_field(matrix):
    # The rows of the first two sum to exactly 1: only the entry check can reject them.
    with pytest.raises(ConfigError) as e:
        validate_transition_matrix(matrix, FIELD)
    assert e.value.field == FIELD


def test_wrong_number_of_states_names_the_field():
    with pytest.raises(ConfigError) as e:
        validate_transition_matrix([[0.9, 0.1], [0.2, 0.8]], "variance.transition_matrix", n_states=3)
    assert e.value.field == "variance.transition_matrix"


# --- validate_distribution ------------------------------------------------------------------


def test_valid_distribution_is_accepted():
    np.testing.assert_array_equal(validate_distribution([0.25, 0.75], "d", 2), [0.25, 0.75])


@pytest.mark.parametrize(
    "dist",
    [[1.0], [0.2, 0.3, 0.5], [0.5, 0.5 + 1e-8], [1.5, -0.5], [[0.5, 0.5]]],
    ids=["too-short", "too-long", "sum", "range", "2-D"],
)
def test_bad_distribution_names_the_field(dist):
    with pytest.raises(ConfigError) as e:
        validate_distribution(dist, "failure.initial_distribution", 2)
    assert e.value.field == "failure.initial_distribution"


# --- stationary_distribution ----------------------------------------------------------------


@pytest.mark.parametrize("p01, p10", [(0.05, 0.2), (0.001, 0.5), (0.3, 0.3), (1.0, 1.0)])
def test_two_state_stationary_failure_probability_is_p01_over_p01_plus_p10(p01, p10):
    p = stationary_distribution(two_state(p01, p10))
    np.testing.assert_allclose(p, [p10 / (p01 + p10), p01 / (p01 + p10)], rtol=0, atol=1e-12)


def test_three_state_stationary_distribution_is_a_fixed_point_summing_to_one():
    m = np.array([[0.9, 0.08, 0.02], [0.1, 0.85, 0.05], [0.3, 0.0, 0.7]])
    p = stationary_distribution(m)
    np.testing.assert_allclose(p @ m, p, rtol=0, atol=1e-12)
    assert abs(p.sum() - 1.0) <= 1e-12
    assert np.all(p > 0)


def test_absorbing_state_gets_all_the_stationary_mass():
    np.testing.assert_allclose(stationary_distribution([[1.0, 0.0], [0.1, 0.9]]), [1.0, 0.0], rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "matrix",
    [np.eye(2), np.eye(3), [[1.0, 0.0, 0.0], [0.0, 0.5, 0.5], [0.0, 0.5, 0.5]]],
    ids=["identity-2", "identity-3", "two-classes"],
)
def test_reducible_chain_has_no_unique_stationary_distribution(matrix):
    with pytest.raises(ConfigError) as e:
        stationary_distribution(matrix, "variance.transition_matrix")
    assert e.value.field == "variance.transition_matrix"


# --- transition_matrix_from_dwell_times -----------------------------------------------------


@pytest.mark.parametrize("t0_s, t1_s, dt_s", [(50.0, 5.0, 0.1), (2.0, 3.0, 0.2), (0.05, 0.3, 1.0)])
def test_two_state_dwell_times_give_the_closed_form_matrix(t0_s, t1_s, dt_s):
    # Two-state CTMC with rates a = 1/T0, b = 1/T1: P01(dt) = a/(a+b) (1 - exp(-(a+b) dt)).
    a, b = 1.0 / t0_s, 1.0 / t1_s
    decay = 1.0 - math.exp(-(a + b) * dt_s)
    p01, p10 = a / (a + b) * decay, b / (a + b) * decay
    p = transition_matrix_from_dwell_times([t0_s, t1_s], dt_s, FIELD)
    np.testing.assert_allclose(p, two_state(p01, p10), rtol=0, atol=1e-12)


JUMPS_3 = [[0.0, 0.7, 0.3], [0.5, 0.0, 0.5], [0.9, 0.1, 0.0]]


def test_dwell_time_matrix_is_a_semigroup_in_the_sample_period():
    # 5 Hz is the 10 Hz chain seen every second step: P(0.2) = P(0.1) @ P(0.1).
    dwell = [20.0, 3.0, 0.7]
    p1 = transition_matrix_from_dwell_times(dwell, 0.1, FIELD, jump_matrix=JUMPS_3)
    p2 = transition_matrix_from_dwell_times(dwell, 0.2, FIELD, jump_matrix=JUMPS_3)
    np.testing.assert_allclose(p2, p1 @ p1, rtol=0, atol=1e-12)


def test_dwell_time_matrix_stationary_distribution_does_not_depend_on_the_rate():
    dwell = [20.0, 3.0, 0.7]
    at_10hz = stationary_distribution(transition_matrix_from_dwell_times(dwell, 0.1, FIELD, jump_matrix=JUMPS_3))
    at_5hz = stationary_distribution(transition_matrix_from_dwell_times(dwell, 0.2, FIELD, jump_matrix=JUMPS_3))
    np.testing.assert_allclose(at_5hz, at_10hz, rtol=0, atol=1e-12)


def test_two_state_dwell_time_stationary_distribution_is_proportional_to_dwell_times():
    p = stationary_distribution(transition_matrix_from_dwell_times([40.0, 10.0], 0.1, FIELD))
    np.testing.assert_allclose(p, [0.8, 0.2], rtol=0, atol=1e-12)


def test_dwell_time_matrix_rows_sum_to_one_and_pass_validation():
    for dwell, jumps in (([20.0, 3.0, 0.7], JUMPS_3), ([0.01, 0.02, 0.05, 1e4], None), ([1.0], None)):
        for dt_s in (0.01, 0.1, 0.2, 5.0):
            p = transition_matrix_from_dwell_times(dwell, dt_s, FIELD, jump_matrix=jumps)
            np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=0, atol=1e-12)
            validate_transition_matrix(p, FIELD, n_states=len(dwell))


def test_default_jump_matrix_leaves_to_each_other_state_equally():
    p = transition_matrix_from_dwell_times([2.0, 2.0, 2.0], 0.1, FIELD)
    # Symmetric rates: every off-diagonal entry is the same.
    off = p[~np.eye(3, dtype=bool)]
    np.testing.assert_allclose(off, off[0], rtol=0, atol=1e-15)


@pytest.mark.parametrize("t0_s, t1_s", [(10.0, 10.0), (50.0, 5.0), (5.0, 50.0)])
def test_mean_dwell_in_steps_tends_to_the_dwell_time(t0_s, t1_s):
    # Two-state chain, a = 1/T0, b = 1/T1, x = (a+b) dt: the mean dwell in seconds is
    # dt / P01 = (1/a) (a+b) dt / (1 - e^-x) = T0 + (a+b) dt / (2a) + (a+b)^2 dt^2 / (12a) + O(dt^3),
    # so it tends to T0, exceeding it by (1 + T0/T1) dt / 2 (dt/2 only when T0 << T1).
    dt_s = 0.01
    a, b = 1.0 / t0_s, 1.0 / t1_s
    p = transition_matrix_from_dwell_times([t0_s, t1_s], dt_s, FIELD)
    mean_s = dt_s / (1.0 - p[0, 0])
    first_order = t0_s + (1.0 + t0_s / t1_s) * dt_s / 2
    assert abs(mean_s - first_order) <= 1.01 * (a + b) ** 2 * dt_s**2 / (12 * a)


def test_infinite_dwell_gives_an_absorbing_state():
    p = transition_matrix_from_dwell_times([math.inf, 2.0], 0.1, FIELD)
    np.testing.assert_array_equal(p[0], [1.0, 0.0])
    assert 0.0 < p[1, 0] < 1.0


def test_all_infinite_dwell_gives_the_identity():
    np.testing.assert_array_equal(transition_matrix_from_dwell_times([math.inf, math.inf, math.inf], 0.1, FIELD), np.eye(3))


@pytest.mark.parametrize("dwell", [[0.0, 1.0], [-1.0, 1.0], [math.nan, 1.0], [], [[1.0, 2.0]], ["x", 1.0]])
def test_bad_dwell_times_name_the_field(dwell):
    with pytest.raises(ConfigError) as e:
        transition_matrix_from_dwell_times(dwell, 0.1, "variance.mean_dwell_s")
    assert e.value.field == "variance.mean_dwell_s"


def test_jump_matrix_with_nonzero_diagonal_names_the_jump_matrix():
    with pytest.raises(ConfigError) as e:
        transition_matrix_from_dwell_times([1.0, 2.0], 0.1, "variance.mean_dwell_s", jump_matrix=[[0.5, 0.5], [1.0, 0.0]])
    assert e.value.field == "variance.jump_matrix"


def test_jump_matrix_rows_not_summing_to_one_names_the_jump_matrix():
    with pytest.raises(ConfigError) as e:
        transition_matrix_from_dwell_times([1.0, 2.0, 3.0], 0.1, "variance.mean_dwell_s", jump_matrix=[[0, 0.5, 0.4], [0.5, 0, 0.5], [0.5, 0.5, 0]])
    assert e.value.field == "variance.jump_matrix"


# --- transition_matrix_from_generator -------------------------------------------------------


def test_zero_generator_gives_the_identity():
    np.testing.assert_array_equal(transition_matrix_from_generator(np.zeros((3, 3)), 0.1), np.eye(3))


def test_generator_exponential_matches_eigendecomposition():
    # A symmetric generator has a real orthogonal eigendecomposition: expm(Q dt) = V diag(e^(w dt)) V^T.
    q = np.array([[-0.5, 0.3, 0.2], [0.3, -0.4, 0.1], [0.2, 0.1, -0.3]])
    w, v = np.linalg.eigh(q)
    for dt_s in (0.1, 3.0, 50.0):
        expected = v @ np.diag(np.exp(w * dt_s)) @ v.T
        np.testing.assert_allclose(transition_matrix_from_generator(q, dt_s), expected, rtol=0, atol=1e-12)


# --- thresholds -----------------------------------------------------------------------------


def test_thresholds_are_cumulative_rows_without_the_last_entry():
    np.testing.assert_allclose(thresholds([[0.2, 0.3, 0.5], [0.0, 0.0, 1.0]]), [[0.2, 0.5], [0.0, 0.0]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(thresholds([0.25, 0.75]), [[0.25]], rtol=0, atol=0)
