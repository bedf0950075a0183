"""Names and units defined once for the whole toolkit (no imports: the command
line reads them at start-up without loading numpy or Drake)."""

# SI inside everything; the paper, the recorded data and the command line
# speak millimetres. Multiply mm by this to get m, divide m by it to get mm.
MM = 1e-3

# The probing strategies (``systems.estimation.acquisition.STRATEGIES``).
STRATEGY_NAMES = ("ei", "ei_plugin", "grid", "joint", "lse", "maxvar", "ucb", "uniform")

# The GP's hyperparameters (``systems.estimation.loop.EstimatorConfig``): the
# paper's fixed values, or type-II maximum likelihood refitted on a schedule.
GP_HYPERPARAMETERS = ("fixed", "ml")

# What the GP models (``systems.estimation.gp.StiffnessGP(output=)``): the
# stiffness (the paper) or its log.
GP_OUTPUTS = ("stiffness", "log")

# What the GP models when a configuration does not say
# (``EstimatorConfig.gp_output`` None), by strategy: level-set estimation on
# log stiffness (fewer probes to the stiff region on all six targets of the
# strategy statistics, analysis/paper/strategies_log/table.md) and so the
# joint strategy, whose map probes are level-set estimation's; every other
# strategy on the stiffness, as the paper's.
STRATEGY_GP_OUTPUT = {"lse": "log", "joint": "log"}


def default_gp_output(strategy):
    """What the GP models for ``strategy`` (a name) when nothing says."""
    return STRATEGY_GP_OUTPUT.get(strategy, "stiffness")


# The GP as the command line and the sweep files name it (``--gp``, a
# sweep's ``gp:``): its hyperparameters and what it models in one name.
GP_MODELS = {
    "fixed": ("fixed", "stiffness"),
    "ml": ("ml", "stiffness"),
    "log": ("fixed", "log"),
    "log_ml": ("ml", "log"),
}


def gp_model(name):
    """(gp_hyperparameters, gp_output) of a GP model's name (``GP_MODELS``)."""
    if name not in GP_MODELS:
        raise ValueError(f"GP {name!r} is not one of {', '.join(GP_MODELS)}")
    return GP_MODELS[name]


# The palpation station's fidelities (``diagrams.station``): the controlled
# robot simulated, or each probe answered by posed contact queries.
FIDELITIES = ("dynamic", "quasistatic")

# The hardware interface's levels (``models.scenarios.HardwareConfig``; README:
# "The hardware interface"): probe, the robot's controller carries out the
# paper's four steps; servo, the station's sequencer and force controller
# exchange Cartesian setpoints and the measured pose and wrench with it.
HARDWARE_LEVELS = ("probe", "servo")

# The servo level's clocks (``systems.servo.LcmServoInterface``): wall, the
# robot streams in wall time; lockstep, it steps once per command.
SERVO_CLOCKS = ("wall", "lockstep")

# The CMU's depth models (``systems.estimation.registration.cmu_register``):
# d = (F - b) / c from the set's whole line fit, or the paper's d = F / c.
DEFORMATIONS = ("affine", "linear")

# The registration methods (``systems.estimation.registration.register``):
# the robust point-to-plane method on the probes' touches, and the paper's CMU.
REGISTRATION_METHODS = ("robust", "cmu")
# The robust registration's answer among its multi-start's minima: their
# posterior mean, or the best-fitting one (``register(estimate=)``).
POSE_ESTIMATES = ("mean", "mode")
DEFAULT_POSE_ESTIMATE = "mean"

# The touch bias's prior standard deviation, m per e-fold of stiffness
# (``point_to_plane.touch_bias_regressor``): wide against what was measured (0.24-0.30
# mm at the paper's noise on the livers), so the data decide wherever the
# stiffness varies; where it hardly does, the prior keeps the term from
# trading against the pose.
DEFAULT_TOUCH_BIAS_PRIOR_M = 1e-3
# ... and the log stiffness spread (standard deviation) below which it is
# not estimated (``point_to_plane.register_touches``): a uniform tissue's
# stiffness readings spread a few percent, one with inclusions about 1.
TOUCH_BIAS_MIN_SPREAD = 0.2
# How far the robust registration may take the CAD from its initial guess: the
# rotation (deg) and the shift of the touches' centroid (m). A solution beyond
# is no answer to a misalignment of a few millimetres and degrees, however
# well it fits: an ellipsoidal organ fits its touches as well upside down
# (seen in session, 167 deg from the identity, 33.7 mm off, residual 0.10 mm).
DEFAULT_MAX_MISALIGNMENT_DEG = 45.0
DEFAULT_MAX_MISALIGNMENT_M = 0.03


def gp_model_name(hyperparameters, output):
    """The ``GP_MODELS`` name of (gp_hyperparameters, gp_output)."""
    return {v: k for k, v in GP_MODELS.items()}[(hyperparameters, output)]


def default_gp_model(strategy):
    """The ``GP_MODELS`` name of what ``strategy`` runs with when nothing says:
    the paper's fixed hyperparameters on its default output ("log" for lse)."""
    return gp_model_name("fixed", default_gp_output(strategy))
