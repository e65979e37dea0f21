"""Object classes shared by every model: class groups and the types trained as another class.

A *class group* (params ``class_groups``) names the classes one stereo model, one cloud and one detector
handle together (the paper trains one model for cars and one for pedestrians and cyclists). The groups
are looked up here, and nowhere else, so a missing group or a malformed one is the same error in every
stage.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

# Types trained (and kept as foreground) as another class: PointRCNN's INCLUDE_SIMILAR_TYPE.
SIMILAR_TYPE: dict[str, str] = {"Van": "Car", "Person_sitting": "Pedestrian"}


class ClassGroupError(ValueError):
    """A class group that does not exist or is not a non-empty list of class names."""


def group_classes(groups: Mapping[str, Sequence[str]], group: str) -> list[str]:
    """The class names of ``group`` in ``groups`` (group name -> class names, params ``class_groups``)."""
    if group not in groups:
        raise ClassGroupError(f"class group {group!r} is not in params class_groups {sorted(groups)}")
    classes = groups[group]
    if isinstance(classes, str) or not classes or not all(isinstance(c, str) for c in classes):
        raise ClassGroupError(f"params key 'class_groups.{group}' must be a non-empty list of class names")
    return list(classes)


def foreground_classes(classes: Sequence[str]) -> list[str]:
    """The classes whose points are a group's foreground: ``classes`` and the types trained as one of
    them (:data:`SIMILAR_TYPE`), e.g. ``["Car"]`` -> ``["Car", "Van"]``."""
    return [*classes, *[t for t, c in SIMILAR_TYPE.items() if c in classes and t not in classes]]
