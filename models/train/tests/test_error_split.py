"""error_split.py's along/cross split and its per-keyframe table, by hand."""

import numpy as np

from error_split import by_keyframe, split_errors, summary


def test_split_errors_by_hand():
    # A straight path along +x; the prediction is 2 px behind and 1 px to the side at
    # the first keyframe, 3 px ahead at the second.
    gt = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    pred = np.array([[-2.0, 1.0], [1.0, 0.0], [5.0, 0.0]])
    rows = split_errors(pred, gt, np.array([1, 0, 1], np.uint8))
    np.testing.assert_allclose(rows, [[-2.0, 1.0], [3.0, 0.0]])
    s = summary([rows])
    assert s["keyframes"] == 2 and s["mean_along"] == 0.5 and s["mean_abs_along"] == 2.5
    np.testing.assert_allclose(s["mean_distance"], (np.sqrt(5.0) + 3.0) / 2)


def test_by_keyframe_counts_only_trajectories_that_have_the_keyframe():
    a = np.array([[-3.0, 4.0], [1.0, 0.0]])   # distances 5 and 1
    b = np.array([[0.0, 2.0]])                # one keyframe: distance 2, along 0
    table = by_keyframe([a, b])
    assert [r["trajectories"] for r in table] == [2, 1]
    assert table[0]["mean_distance"] == 3.5 and table[0]["mean_along"] == -1.5
    assert table[1]["mean_distance"] == 1.0 and table[1]["mean_along"] == 1.0
    assert by_keyframe([]) == []
