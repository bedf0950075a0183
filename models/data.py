"""Where the shared reference data lives (never copied into the repository): the
recorded probing sets and the external organ mesh, found by name."""

import os

_REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def data_dir():
    """The shared data folder: ``$PALPATION_DATA``, else ``../shared/data`` beside the repo."""
    return os.environ.get("PALPATION_DATA") or os.path.normpath(
        os.path.join(_REPO, "..", "shared", "data")
    )


def robot_data_path(name):
    """Path of a recorded probing set by its stem (it may not exist)."""
    return os.path.join(data_dir(), "robot-palpation-data", name + ".mat")
