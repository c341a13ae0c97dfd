"""Random training paths: where they start and stay, reproducibility, and never the evaluation paths."""

import numpy as np
import pytest

import lbmpc
from lbmpc.reference import circle_reference, lemniscate_reference
from lbmpc.training_paths import TrainingPathSettings, check_not_evaluation, training_paths

ARM = lbmpc.FlexibleArm(lbmpc.ArmParams())
EVALUATION = {"circle": circle_reference(), "eight": lemniscate_reference()}


def min_distance_brute_force(a: np.ndarray, b: np.ndarray) -> float:
    """Hausdorff distance over every sample (the module subsamples)."""
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return max(d.min(axis=1).max(), d.min(axis=0).max())


@pytest.fixture(scope="module")
def paths():
    return training_paths(6, 11, ARM, exclude=EVALUATION)


def test_paths_start_and_end_at_rest_at_the_zero_state_tip_and_stay_in_the_annulus(paths):
    assert len(paths) == 6
    start = np.array([2.0, 0.0])
    for p in paths:
        np.testing.assert_allclose(p[0], start, atol=1e-12)
        np.testing.assert_allclose(p[-1], start, atol=1e-9)
        np.testing.assert_allclose(p[1] - p[0], 0.0, atol=1e-6)  # at rest: quintic time scaling
        radius = np.linalg.norm(p, axis=1)
        assert radius.max() <= 2.0 + 1e-12 and radius.min() >= 1.4 + 0.2


def test_never_the_evaluation_paths(paths):
    for p in paths:
        for other in EVALUATION.values():
            assert min_distance_brute_force(p, other) > 0.03 - 0.005  # subsampling error of the 5-sample stride
    check_not_evaluation(paths, EVALUATION, 0.025)
    with pytest.raises(AssertionError, match="evaluation path 'circle'"):
        check_not_evaluation([EVALUATION["circle"]], EVALUATION, 0.03)


def test_same_seed_same_paths_other_seed_other_paths(paths):
    again = training_paths(6, 11, ARM, exclude=EVALUATION)
    for a, b in zip(paths, again, strict=True):
        np.testing.assert_array_equal(a, b)
    other = training_paths(1, 12, ARM, exclude=EVALUATION)[0]
    assert other.shape != paths[0].shape or not np.allclose(other, paths[0])


def test_bad_arguments_name_themselves():
    with pytest.raises(ValueError, match="count"):
        training_paths(-1, 0, ARM)
    with pytest.raises(ValueError, match="seed"):
        training_paths(1, -3, ARM)
    with pytest.raises(ValueError, match="duration_max: expected >= duration_min"):
        TrainingPathSettings(duration_min=20.0, duration_max=10.0)
    with pytest.raises(ValueError, match="only 0 of 1 paths"):
        training_paths(1, 0, ARM, settings=TrainingPathSettings(peak_torque_min=90.0, peak_torque_max=99.0),
                       max_draws=20)  # fmt: skip


def test_closed_loop_training_data_never_contain_the_evaluation_paths():
    """The tips of the measured training trajectories (the MPC tracking a training path on the noisy perturbed
    plant) stay away from the evaluation paths too, not only the paths they were asked to follow."""
    from lbmpc.data_sources import closed_loop_data
    from lbmpc.experiments import load_config
    from lbmpc.training_paths import hausdorff_distance

    config = load_config(None, quick=True).with_values({"data": {"source": "closed_loop", "training_paths": 1}})
    data = closed_loop_data(config, lbmpc.ArmParams().perturbed(0.2, 0), seed=0, round_index=0)
    assert len(data) == 1
    x, u = data[0]
    assert x.shape == (u.shape[0] + 1, 8) and np.all(np.isfinite(x))
    tips = np.array([ARM.tip_position(xk) for xk in x])
    for name, other in EVALUATION.items():
        assert hausdorff_distance(tips, other) > 0.02, name
