"""Errors of the estimation core that more than one module raises."""


class RegistrationError(ValueError):
    """The registration cannot be computed from this input; says why."""
