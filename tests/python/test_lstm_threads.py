"""MpcSettings.lstm_threads: the residual LSTM's worker threads change no result, and bad counts are rejected."""

import numpy as np
import pytest

import lbmpc


def closed_loop_inputs(settings, lstm, steps=15):
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    controller = lbmpc.Controller(nominal=arm, settings=settings, residual=lstm)
    x = np.zeros(arm.nx)
    controller.reset(x, np.zeros(2))
    inputs = []
    for k in range(steps):
        angle = 0.02 * k + 0.01 * np.arange(20)
        reference = np.column_stack([1.9 + 0.1 * np.cos(angle), 0.1 * np.sin(angle)])
        u = controller.step(x, reference)
        inputs.append(np.array(u))
        x = arm.step(x, u, 0.01)
    return np.array(inputs)


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_two_lstm_threads_give_the_inputs_of_one(precision):
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    lstm = lbmpc.Lstm.random(nx=arm.nx, hidden=96, nominal_fingerprint=arm.params.fingerprint(), seed=4,
                             output_scale=1e-3, precision=precision)  # fmt: skip
    one = closed_loop_inputs(lbmpc.MpcSettings(lstm_threads=1), lstm)
    two = closed_loop_inputs(lbmpc.MpcSettings(lstm_threads=2), lstm)
    without = closed_loop_inputs(lbmpc.MpcSettings(lstm_threads=1), None)
    np.testing.assert_array_equal(two, one)
    assert np.max(np.abs(one - without)) > 1e-9  # the residual model does take part


@pytest.mark.parametrize("threads", [0, -2, 65])
def test_bad_thread_counts_are_rejected_naming_the_field(threads):
    with pytest.raises(ValueError, match=r"MpcSettings\.lstm_threads"):
        lbmpc.MpcSettings(lstm_threads=threads)
    settings = lbmpc.MpcSettings()
    settings.lstm_threads = threads  # attributes are checked when used
    with pytest.raises(ValueError, match=r"MpcSettings\.lstm_threads"):
        settings.validate()
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    lstm = lbmpc.Lstm.random(nx=arm.nx, hidden=16, nominal_fingerprint=arm.params.fingerprint())
    with pytest.raises(ValueError, match=r"MpcSettings\.lstm_threads"):
        lbmpc.Controller(nominal=arm, settings=settings, residual=lstm)
