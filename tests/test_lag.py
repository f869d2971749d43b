"""The sampled first-order lag equals scipy.signal.lfilter's first-order filter to the bit."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import lfilter

from msmatool.control.lag import first_order_lag

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(driving=st.lists(finite, min_size=1, max_size=300),
       decay=st.one_of(st.floats(min_value=0.0, max_value=1.0), st.sampled_from([0.0, 1.0])),
       start=finite)
def test_the_lag_is_lfilter_to_the_bit(driving, decay, start):
    driving = np.array(driving)
    expected, _ = lfilter([0.0, 1.0 - decay], [1.0, -decay], driving, zi=[start])
    ours = first_order_lag(driving, decay, start)
    np.testing.assert_array_equal(ours.view(np.int64), expected.view(np.int64))


def test_a_nan_propagates_as_lfilter_s_does():
    driving = np.array([1.0, np.nan, 2.0, 3.0])
    expected, _ = lfilter([0.0, 0.5], [1.0, -0.5], driving, zi=[1.0])
    np.testing.assert_array_equal(first_order_lag(driving, 0.5, 1.0), expected)


def test_the_lag_settles_on_a_constant_input_from_its_start():
    out = first_order_lag(np.full(2000, 3.0), np.exp(-0.01), -1.0)
    assert out[0] == -1.0 and out[1] == -1.0 * np.exp(-0.01) + 3.0 * (1 - np.exp(-0.01))
    assert abs(out[-1] - 3.0) < 1e-8
