"""Stiffness of one probe: the slope of force against depth along its normal."""

from dataclasses import dataclass

import numpy as np

# Two depths closer than this are the same depth: 1 um is far below any robot's
# position resolution, so a probe whose depths all agree this well never moved.
_DEPTH_RESOLUTION_M = 1e-6


@dataclass(frozen=True)
class StiffnessFit:
    """The line F = slope * depth + intercept fitted to one probe.

    Attributes:
        slope_N_per_m: Fitted stiffness c (the paper's L(depth, force)).
        intercept_N: Force at zero depth. A Hertz-like contact (F ~ d^2 for a
            sphere in a linear pressure field) gives a negative intercept.
        rms_residual_N: Root mean square of the fit's force residuals.
        r_squared: Coefficient of determination of the fit.
        n_samples: Number of samples used.
        valid: False if the probe was rejected; then ``reason`` says why and
            the numbers are NaN.
        reason: Empty for a valid fit, otherwise why the probe was rejected.
        slope_stderr_N_per_m: Standard error of the slope (NaN with fewer
            than 3 samples): ``slope / slope_stderr`` is the t statistic of
            "the force rises with depth".
    """

    slope_N_per_m: float
    intercept_N: float
    rms_residual_N: float
    r_squared: float
    n_samples: int
    valid: bool = True
    reason: str = ""
    slope_stderr_N_per_m: float = float("nan")

    @property
    def slope_t(self):
        """t statistic of the slope; +inf for a noiseless rising line."""
        if self.slope_stderr_N_per_m == 0.0:
            return float(np.sign(self.slope_N_per_m) * np.inf)
        return self.slope_N_per_m / self.slope_stderr_N_per_m

    @classmethod
    def rejected(cls, reason, n_samples=0):
        nan = float("nan")
        return cls(nan, nan, nan, nan, n_samples, valid=False, reason=reason)


def probe_depths(positions, contact_point, normal):
    """Depth of each sample below the contact point along the outward normal.

    Args:
        positions: (k, 3) measured surface points during the probe, m.
        contact_point: (3,) zero-force contact point, m.
        normal: (3,) outward unit surface normal at the contact.

    Returns:
        (k,) depths in m, positive into the tissue.
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    return (np.asarray(contact_point, float) - positions) @ np.asarray(normal, float)


def normal_forces(forces, normal):
    """Normal force magnitude F of each sample.

    Args:
        forces: (k,) magnitudes in N, or (k, 3) force vectors exerted by the
            tissue on the probe (pointing out of the tissue), N.
        normal: (3,) outward unit normal.

    Returns:
        (k,) normal forces in N, positive when the tissue pushes back.
    """
    forces = np.asarray(forces, dtype=float)
    if forces.ndim == 2:
        return forces @ np.asarray(normal, dtype=float)
    return forces.reshape(-1)


def fit_stiffness(depths, forces, min_samples=3):
    """Least-squares line of force against depth (the paper's eq. 6).

    A degenerate probe is not an exception: the returned fit has
    ``valid=False`` and a ``reason``, so a caller going through recorded data
    can report it and move on.

    Args:
        depths: (k,) depths in m.
        forces: (k,) normal forces in N.
        min_samples: Fewest distinct depths accepted.

    Returns:
        StiffnessFit.
    """
    d = np.asarray(depths, dtype=float).reshape(-1)
    f = np.asarray(forces, dtype=float).reshape(-1)
    if d.shape != f.shape:
        return StiffnessFit.rejected(
            f"{d.size} depths but {f.size} forces: give one force per depth", d.size
        )
    if d.size == 0:
        return StiffnessFit.rejected("no samples", 0)
    finite = np.isfinite(d) & np.isfinite(f)
    if not finite.all():
        return StiffnessFit.rejected(
            f"{(~finite).sum()} of {d.size} samples are NaN or infinite", d.size
        )
    distinct = np.unique(np.round(d / _DEPTH_RESOLUTION_M)).size
    if distinct < min_samples:
        return StiffnessFit.rejected(
            f"{distinct} distinct depths (need at least {min_samples}): "
            "the probe did not move into the tissue",
            d.size,
        )
    d_mean = d.mean()
    f_mean = f.mean()
    sdd = np.sum((d - d_mean) ** 2)
    slope = np.sum((d - d_mean) * (f - f_mean)) / sdd
    intercept = f_mean - slope * d_mean
    residual = f - (slope * d + intercept)
    sff = np.sum((f - f_mean) ** 2)
    r_squared = 1.0 - np.sum(residual**2) / sff if sff > 0 else 0.0
    dof = d.size - 2
    stderr = np.sqrt(np.sum(residual**2) / dof / sdd) if dof > 0 else np.nan
    return StiffnessFit(
        slope_N_per_m=float(slope),
        intercept_N=float(intercept),
        rms_residual_N=float(np.sqrt(np.mean(residual**2))),
        r_squared=float(r_squared),
        n_samples=int(d.size),
        slope_stderr_N_per_m=float(stderr),
    )


def fit_probe_stiffness(positions, forces, contact_point, normal, min_samples=3):
    """Stiffness of one probe from its measured points and forces.

    Args:
        positions: (k, 3) measured surface points, m.
        forces: (k,) or (k, 3) forces, N (see ``normal_forces``).
        contact_point: (3,) zero-force contact point, m.
        normal: (3,) outward unit normal.
        min_samples: Fewest distinct depths accepted.

    Returns:
        StiffnessFit.
    """
    for name, value in (("contact point", contact_point), ("normal", normal)):
        if not np.all(np.isfinite(np.asarray(value, dtype=float))):
            return StiffnessFit.rejected(f"the {name} is NaN", len(positions))
    return fit_stiffness(
        probe_depths(positions, contact_point, normal),
        normal_forces(forces, normal),
        min_samples=min_samples,
    )


# The stiffness a palpation probe reads on soft tissue: from fat (about
# 10 N/m under a 9 mm ball) to a stiff tumour or silicone (about 1e4 N/m).
# A log whose median is 100 times outside is in other units.
PLAUSIBLE_STIFFNESS_N_PER_M = (1.0, 1e5)


def stiffness_units_problem(slopes):
    """What the median of probes' stiffnesses (N/m) says of a log's units, or None.

    Returns:
        A sentence naming the likely mistake (depths in mm, or forces in mN)
        when the median is outside ``PLAUSIBLE_STIFFNESS_N_PER_M``.
    """
    slopes = np.asarray([k for k in slopes if np.isfinite(k) and k > 0], dtype=float)
    if len(slopes) == 0:
        return None
    median = float(np.median(slopes))
    lo, hi = PLAUSIBLE_STIFFNESS_N_PER_M
    if median < lo:
        return (
            f"the probes' median stiffness is {median:.3g} N/m, below the {lo:g} N/m of the "
            "softest tissue: are the positions in mm? A probe log is in m and N"
        )
    if median > hi:
        return (
            f"the probes' median stiffness is {median:.3g} N/m, above the {hi:g} N/m of the "
            "stiffest palpated tissue: are the forces in mN? A probe log is in m and N"
        )
    return None
