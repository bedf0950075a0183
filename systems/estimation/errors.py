"""Errors of the estimation core that more than one module raises."""


class RegistrationError(ValueError):
    """The registration cannot be computed from this input; says why."""


def check_wavelength_range(values, name):
    """Raise ValueError unless ``values`` is [shortest, longest], 0 < shortest <= longest (m)."""
    lo, hi = (list(values) + [0, 0])[:2]
    if len(values) != 2 or not 0 < lo <= hi:
        raise ValueError(
            f"{name}: {values} must be [shortest, longest] with 0 < shortest <= longest (m)"
        )
