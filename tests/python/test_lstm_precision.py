"""Reduced-precision weights change a trained model's one-step predictions by at most 1 % of the residual's
standard deviation on its test windows (issue 11, criterion (a); the paper's 2 x 512 model: lbmpc.lstm_precision)."""

import numpy as np

import lbmpc
from lbmpc.config import Config
from lbmpc.learning import fit
from lbmpc.lstm_precision import TOLERANCE, fit_test_windows, precision_change


def test_bfloat16_predictions_of_a_trained_model_stay_within_one_percent_of_the_residual_spread(tmp_path):
    config = Config().with_values(
        {"model": {"hidden": 64}, "training": {"epochs": 2, "batch_size": 64}, "data": {"duration": 30.0}}
    )
    result = fit(config, tmp_path, progress=False)
    windows, targets = fit_test_windows(config)
    # The regenerated windows are fit's: the float32 model reproduces its test RMSE.
    predicted = np.array([lbmpc.Lstm.load(result.model_path, precision="float32").predict(w) for w in windows])
    rmse = np.sqrt(np.mean((predicted - targets) ** 2, axis=0))
    np.testing.assert_allclose(rmse, result.metrics["test"]["rmse"], rtol=1e-4)
    change = precision_change(result.model_path, windows, targets, "bfloat16")
    assert change["windows"] == len(windows) > 500
    assert 0.0 < change["worst"] <= TOLERANCE, change
    assert change["passes"]
