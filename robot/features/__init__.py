"""Visual features beyond the paper's points: each with its interaction matrix and its depth-like state.

``points`` (depth ``z``) and ``lines`` (``(rho, theta)`` and the plane ``(a, b, c, d)`` holding each line).
"""

from robot.features.base import Feature
from robot.features.lines import Lines, image_line, interpretation_normal, line_of_normal
from robot.features.points import Points

FEATURES: dict[str, type[Feature]] = {"points": Points, "lines": Lines}


def get(name_or_feature="points") -> Feature:
    """A feature by name (``"points"``, ``"lines"``) or a :class:`Feature` instance as is."""
    if isinstance(name_or_feature, Feature):
        return name_or_feature
    if name_or_feature not in FEATURES:
        raise ValueError(f"unknown features {name_or_feature!r}; valid names: {', '.join(sorted(FEATURES))}")
    return FEATURES[name_or_feature]()


__all__ = ["FEATURES", "Feature", "Lines", "Points", "get", "image_line", "interpretation_normal", "line_of_normal"]
