"""boomsim's orchestrator: scenes, the co-simulation master, results, the command line.

For Python users, `simulate` (from `orchestrator.api`) runs a scene and returns its columns by name.
"""
from .api import simulate

__all__ = ["simulate"]
