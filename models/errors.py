"""Errors of the model layer, importable without pydrake (the command line catches them)."""


class ScenarioError(ValueError):
    """An invalid scenario; names the scenario, the field and what to change."""
