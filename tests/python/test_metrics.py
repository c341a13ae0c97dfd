import numpy as np
import pytest

from lbmpc.metrics import tip_rmse


def test_tip_rmse_against_hand_computed_values():
    reference = np.zeros((4, 2))
    tip = np.array([[3.0, 0.0], [0.0, 4.0], [-3.0, 0.0], [0.0, 0.0]])
    metrics = tip_rmse(tip, reference)
    # x errors 3, 0, -3, 0: mean square 18/4 = 4.5; y errors 0, 4, 0, 0: mean square 16/4 = 4
    assert metrics["rmse_x"] == pytest.approx(np.sqrt(4.5))
    assert metrics["rmse_y"] == pytest.approx(2.0)
    assert metrics["rmse"] == pytest.approx(np.sqrt(8.5))
    assert metrics["max_err"] == pytest.approx(4.0)


def test_tip_rmse_rejects_mismatched_shapes_and_reports_divergence():
    with pytest.raises(ValueError, match="tip"):
        tip_rmse(np.zeros((3, 2)), np.zeros((4, 2)))
    diverged = tip_rmse(np.array([[np.nan, 0.0]]), np.zeros((1, 2)))
    assert diverged["rmse"] == float("inf")
