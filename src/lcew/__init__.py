"""LCEW: interaction-aware lane-change early warnings in congested traffic."""

__version__ = "0.1.0"
