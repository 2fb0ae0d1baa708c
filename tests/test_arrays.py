"""Tests of cdsp._arrays: the array helpers the value types and fits share."""

from __future__ import annotations

import numpy as np

from cdsp._arrays import map_rows_of_each, readonly_copy


def test_a_row_wise_map_of_each_array_is_one_call_with_the_same_results():
    calls = []

    def doubled(rows):
        calls.append(len(rows))
        return 2.0 * rows

    arrays = [np.ones((3, 2)), np.zeros((0, 2)), np.arange(4.0).reshape(2, 2)]
    mapped = map_rows_of_each(doubled, arrays)
    assert calls == [5] and [m.shape for m in mapped] == [(3, 2), (0, 2), (2, 2)]
    for out, given in zip(mapped, arrays, strict=True):
        np.testing.assert_array_equal(out, 2.0 * given)
    assert map_rows_of_each(doubled, []) == [] and calls == [5]


def test_a_readonly_copy_is_a_float_copy_that_cannot_be_written():
    source = np.array([1, 2, 3])
    copy = readonly_copy(source)
    assert copy.dtype == np.float64 and not copy.flags.writeable and not np.shares_memory(copy, source)
