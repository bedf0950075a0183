import numpy as np
import pytest

from models.organs import phantom_organ
from systems.estimation.registration import SurfaceModel
from systems.estimation.synthetic import design_then_uniform


@pytest.fixture(scope="session")
def phantom():
    return SurfaceModel(phantom_organ())


def paper_targets(roi, n_total=119, seed=0):
    """The 19-probe initial design then uniform targets, 119 in all."""
    return design_then_uniform(roi, n_total, np.random.default_rng(seed))
