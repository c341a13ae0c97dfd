import matplotlib

matplotlib.use("Agg")

import pytest

import lbmpc
from lbmpc.feasible_reference import feasible_reference
from lbmpc.reference import circle_reference


@pytest.fixture(scope="session")
def arm():
    """The nominal arm (default ArmParams)."""
    return lbmpc.FlexibleArm(lbmpc.ArmParams())


@pytest.fixture(scope="session")
def feasible(arm):
    """The feasible reference of the default circle for the nominal arm."""
    return feasible_reference(arm, circle_reference())
