"""The residual-model contract seen from Python: the feature layout and residual models written in Python."""

import numpy as np
import pytest

import lbmpc
from lbmpc.reference import circle_reference, horizon_window


def test_feature_layout_matches_the_documented_columns():
    paper = lbmpc.FeatureLayout.of("paper", 8)
    assert (paper.x_column, paper.dx_column, paper.u_column, paper.width) == (-1, 0, 8, 10)
    assert not paper.has_state
    state = lbmpc.FeatureLayout.of("state", 8)
    assert (state.x_column, state.dx_column, state.u_column, state.width) == (0, 8, 16, 18)
    assert lbmpc.FEATURE_SETS == ("paper", "state")
    with pytest.raises(ValueError, match='feature_set: expected "paper" or "state", got "rows"'):
        lbmpc.FeatureLayout.of("rows", 8)


class Recorder:
    """A "state" residual model in Python that records its windows and predicts a constant."""

    feature_set = "state"
    window = 2
    nx = 8
    dt = 0.01
    nominal_fingerprint = lbmpc.ArmParams().fingerprint()

    def __init__(self, value=0.0):
        self.windows = []
        self.value = value

    def predict(self, window):
        self.windows.append(np.array(window))
        return np.full(8, self.value)


def test_controller_feeds_a_python_model_the_measured_state_in_its_last_row():
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    model = Recorder()
    controller = lbmpc.Controller(nominal=arm, settings=lbmpc.MpcSettings(horizon=4), residual=model)
    x = np.linspace(0.0, 0.07, 8)
    controller.reset(x, np.zeros(2))
    controller.step(x, horizon_window(circle_reference(), 0, 4))
    assert len(model.windows) == 4  # one window per stage
    first = model.windows[0]
    assert first.shape == (2, 18)
    np.testing.assert_array_equal(first[-1, :8], x)  # x_k in the layout's state columns
    np.testing.assert_array_equal(first[0, :8], x)  # the rest row of reset


def test_python_model_errors_name_the_problem():
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())

    class NoWindow(Recorder):
        window = None

    with pytest.raises(ValueError, match="attribute 'window'"):
        lbmpc.Controller(nominal=arm, residual=NoWindow())

    class WrongShape(Recorder):
        def predict(self, window):
            return np.zeros(3)

    controller = lbmpc.Controller(nominal=arm, settings=lbmpc.MpcSettings(horizon=3), residual=WrongShape())
    controller.reset(np.zeros(8), np.zeros(2))
    with pytest.raises(ValueError, match=r"predict\(window\): expected shape \(8,\), got \(3,\)"):
        controller.step(np.zeros(8), horizon_window(circle_reference(), 0, 3))

    class Failing(Recorder):
        def predict(self, window):
            raise RuntimeError("model broke")

    controller = lbmpc.Controller(nominal=arm, settings=lbmpc.MpcSettings(horizon=3), residual=Failing())
    controller.reset(np.zeros(8), np.zeros(2))
    with pytest.raises(RuntimeError, match="model broke"):
        controller.step(np.zeros(8), horizon_window(circle_reference(), 0, 3))
    with pytest.raises(TypeError, match=r"residual: expected an lbmpc\.Lstm or a residual model"):
        lbmpc.Controller(nominal=arm, residual=42)
