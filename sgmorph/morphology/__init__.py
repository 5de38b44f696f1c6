"""Morphology graphs, design spaces and robot families (loaded from JSON data)."""

from sgmorph.morphology.graph import (
    BODY_FEATURES,
    EDGE_FEATURES,
    TORSO,
    DesignSpace,
    MorphGraph,
    Morphology,
    NodeSpec,
    Param,
    design_id,
)
from sgmorph.morphology.resolve import find_family
from sgmorph.morphology.spec import Family, family_names, get_morphology, load_family, load_family_file

__all__ = [
    "BODY_FEATURES",
    "EDGE_FEATURES",
    "TORSO",
    "DesignSpace",
    "Family",
    "MorphGraph",
    "Morphology",
    "NodeSpec",
    "Param",
    "design_id",
    "family_names",
    "find_family",
    "get_morphology",
    "load_family",
    "load_family_file",
]
