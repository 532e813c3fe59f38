"""Status arrays: the fast counts and masks agree with numpy's element-wise comparisons."""

from __future__ import annotations

import numpy as np
import pytest

from allocation.problem import SampleStatus, status_array, status_count, status_not


@pytest.mark.parametrize("bad", [0, 1, 37, 2001])
def test_counts_and_masks_are_those_of_element_wise_comparison(bad):
    rng = np.random.default_rng(bad)
    status = status_array(2001)
    others = [s for s in SampleStatus if s is not SampleStatus.OK]
    for k in rng.choice(2001, size=bad, replace=False):
        status[k] = others[int(rng.integers(len(others)))]
    for value in SampleStatus:
        assert status_count(status, value) == int(np.sum(status == value))
        np.testing.assert_array_equal(status_not(status, value), status != value)
    assert status_count(status, SampleStatus.OK) == 2001 - bad


def test_an_equal_string_counts_as_its_member():
    """A status read back from a file is a plain string; == tells it as the member."""
    status = np.array([SampleStatus.OK, "ok", "infeasible"], dtype=object)
    assert status_count(status, SampleStatus.OK) == 2
    np.testing.assert_array_equal(status_not(status, SampleStatus.OK), [False, False, True])
