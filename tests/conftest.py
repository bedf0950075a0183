import numpy as np
import pytest

from models.organs import phantom_organ
from systems.estimation.domain import RegionOfInterest
from systems.estimation.pose import invert, pose_from_parameters, transform_points
from systems.estimation.registration import SurfaceModel

# The paper's Table II, Examples 1-3: (5, 10, -15) mm, (11.46, -11.46, 5.73) deg.
PAPER_X_CR = pose_from_parameters([5e-3, 10e-3, -15e-3, 0.2, -0.2, 0.1])


@pytest.fixture(scope="session")
def phantom():
    return SurfaceModel(phantom_organ())


def roi_on_top(X_CR, half_width=0.02):
    """A square ROI in the tool frame centred over the organ's apex."""
    c = transform_points(invert(X_CR), np.zeros((1, 3)))[0]
    return RegionOfInterest.rectangle(
        c[0] - half_width, c[0] + half_width, c[1] - half_width, c[1] + half_width
    )


def paper_targets(roi, n_total=119, seed=0):
    """The 19-probe initial design then uniform targets, 119 in all."""
    rng = np.random.default_rng(seed)
    lo, hi = roi.bounds
    extra = rng.uniform(lo, hi, size=(n_total - 19, 2))
    return np.vstack([roi.initial_design(), extra])
