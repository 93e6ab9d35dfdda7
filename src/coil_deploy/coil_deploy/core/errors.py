"""The one error of an invalid scenario: it names the parameter, its value and the rule."""


class ScenarioError(ValueError):
    """An invalid scenario or parameter; the message names what is wrong (exit code 2)."""
