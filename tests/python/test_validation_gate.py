"""The validation gate: it refuses a wrong learned model, accepts a right one, and follows its documented rule."""

import numpy as np
import pytest

import lbmpc
from lbmpc.plant import ActualPlant
from lbmpc.reference import circle_reference, lemniscate_reference
from lbmpc.tracking import PathTracker
from lbmpc.validation_gate import NOMINAL, GateWarning, decide, gate

SETTINGS = lbmpc.MpcSettings()
NOMINAL_ARM = lbmpc.FlexibleArm(lbmpc.ArmParams())
ACTUAL = lbmpc.ArmParams().perturbed(0.2, seed=0)  # a parametric plant: only its parameters differ
# Two validation paths unlike the evaluation paths (4 s of each is run).
PATHS = [
    circle_reference(20.0, 0.01, 0.15, 0.3, 1.7),
    lemniscate_reference(20.0, 0.01, 0.2, 0.1, 0.3, 1.7),
]
RUN_TIME = 4.0


def make_plant(i: int) -> ActualPlant:
    return ActualPlant(ACTUAL, dt=0.01, noise_variance=0.2, seed=100 + i)


def model_of(params: lbmpc.ArmParams):
    """LB-MPC of the arm of ``params`` with its own reference motion (as LearnedModel.tracker of kind parametric)."""
    arm = lbmpc.FlexibleArm(params)
    return lambda path, motion: PathTracker(arm, path, SETTINGS, alternative_start=motion.inputs)


def wrong_params() -> lbmpc.ArmParams:
    params = ACTUAL.perturbed(0.0, 0)
    params.J_L1 = 3.0 * ACTUAL.J_L1
    return params


# The wrong (heavier) arm's reference motion needs more than the input bounds to stop at the end of the run's part.
@pytest.mark.filterwarnings("ignore::lbmpc.feasible_reference.ReferenceBoundWarning")
def test_a_wrong_model_is_refused_with_a_warning_and_the_right_one_is_chosen():
    with pytest.warns(GateWarning, match=r"refused wrong: mean validation tip RMSE .* nominal model is used"):
        refused = gate({"wrong": model_of(wrong_params())}, NOMINAL_ARM, PATHS, make_plant, SETTINGS,
                       run_time=RUN_TIME)  # fmt: skip
    assert refused.chosen == NOMINAL and not refused.passed["wrong"]
    assert refused.mean_rmse("wrong") > refused.mean_rmse(NOMINAL)
    both = gate({"wrong": model_of(wrong_params()), "right": model_of(ACTUAL)}, NOMINAL_ARM, PATHS, make_plant,
                SETTINGS, run_time=RUN_TIME)  # fmt: skip
    assert both.chosen == "right" and both.passed == {"wrong": False, "right": True}
    # The right model tracks this plant several times better than nominal MPC on every path.
    assert all(r < 0.5 * n for r, n in zip(both.rmse["right"], both.nominal_rmse, strict=True))
    # Each path's plant had the same noise for every controller: nominal MPC's RMSEs repeat exactly.
    assert both.nominal_rmse == refused.nominal_rmse
    record = both.as_dict()
    assert record["chosen"] == "right" and len(record["rmse"]["right"]) == len(PATHS)
    assert record["mean_rmse"]["nominal"] == pytest.approx(np.mean(both.nominal_rmse))


def test_the_nominal_model_itself_does_not_pass_even_with_no_margin():
    # Nominal MPC as a candidate gives the same runs: its mean is not strictly below nominal MPC's.
    same = lambda path, motion: PathTracker(NOMINAL_ARM, path, SETTINGS, motion=motion)  # noqa: E731
    with pytest.warns(GateWarning):
        decision = gate({"same": same}, NOMINAL_ARM, PATHS[:1], make_plant, SETTINGS, run_time=2.0, margin=0.0)
    assert decision.chosen == NOMINAL and decision.rmse["same"] == decision.nominal_rmse


def test_margin_ties_and_max_ratio_follow_the_rule():
    nominal = (2.0, 2.0)
    assert decide({"a": (1.0, 1.0)}, nominal, margin=0.49).chosen == "a"  # 1.0 < 0.51 x 2.0
    with pytest.warns(GateWarning, match="refused a"):
        assert decide({"a": (1.0, 1.0)}, nominal, margin=0.5).chosen == NOMINAL  # 1.0 is not below 1.0
    # A tie between passing candidates goes to the first; the lowest mean wins otherwise.
    assert decide({"a": (1.0, 1.0), "b": (1.0, 1.0)}, nominal).chosen == "a"
    assert decide({"a": (1.0, 1.0), "b": (0.5, 1.0)}, nominal).chosen == "b"
    # Better on average but worse than nominal MPC on one path: refused at max_ratio 1, accepted at 1.1.
    with pytest.warns(GateWarning, match="worst path 1.05 x"):
        assert decide({"a": (0.1, 2.1)}, nominal).chosen == NOMINAL
    assert decide({"a": (0.1, 2.1)}, nominal, max_ratio=1.1).chosen == "a"
    # A diverged run (NaN or inf) fails.
    with pytest.warns(GateWarning):
        decision = decide({"a": (0.1, float("nan"))}, nominal)
    assert decision.chosen == NOMINAL and decision.as_dict()["rmse"]["a"] == [0.1, None]


def test_bad_arguments_name_themselves():
    good = {"right": model_of(ACTUAL)}
    cases = [
        (({}, NOMINAL_ARM, PATHS, make_plant, SETTINGS), {}, "candidates: expected a non-empty mapping"),
        (({"nominal": model_of(ACTUAL)}, NOMINAL_ARM, PATHS, make_plant, SETTINGS), {}, "candidates: expected names"),
        (({"x": 3}, NOMINAL_ARM, PATHS, make_plant, SETTINGS), {}, r"candidates\['x'\]: expected a callable"),
        ((good, ACTUAL, PATHS, make_plant, SETTINGS), {}, "nominal: expected an lbmpc.FlexibleArm"),
        ((good, NOMINAL_ARM, [], make_plant, SETTINGS), {}, "paths: expected a non-empty list"),
        ((good, NOMINAL_ARM, [np.zeros((5, 3))], make_plant, SETTINGS), {}, r"paths\[0\]: expected a finite \(n, 2\)"),
        ((good, NOMINAL_ARM, PATHS, None, SETTINGS), {}, "make_plant: expected a callable"),
        ((good, NOMINAL_ARM, PATHS, make_plant, None), {}, "settings: expected an lbmpc.MpcSettings"),
        ((good, NOMINAL_ARM, PATHS, make_plant, SETTINGS), {"run_time": 0.0}, "run_time: expected None or"),
        ((good, NOMINAL_ARM, PATHS, make_plant, SETTINGS), {"margin": 1.0}, r"margin: expected a value in \[0, 1\)"),
        ((good, NOMINAL_ARM, PATHS, make_plant, SETTINGS), {"max_ratio": -1.0}, "max_ratio: expected a finite"),
        ((good, NOMINAL_ARM, PATHS, make_plant, SETTINGS), {"reference": "x"}, "reference: expected 'model'"),
    ]
    for args, kwargs, message in cases:
        with pytest.raises(ValueError, match=message):
            gate(*args, **kwargs)
    with pytest.raises(ValueError, match=r"candidates\['bad'\]: expected a PathTracker"):
        gate({"bad": lambda path, motion: None}, NOMINAL_ARM, PATHS[:1], make_plant, SETTINGS, run_time=0.5)
    with pytest.raises(ValueError, match="rmse: expected at least one candidate with one value per path"):
        decide({"a": (1.0,)}, (1.0, 2.0))
