"""One model definition that every solver reads: ``design(config) -> Model``."""
from timesim.model.family import FAMILIES, Model, design

__all__ = ["FAMILIES", "Model", "design"]
