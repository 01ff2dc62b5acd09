"""JamDrag: the Kahng et al. (2001) granular drag model as a Gymnasium environment."""

from .physics import AVALANCHE_DTYPE, ENGINES, DragParams, RunResult, Simulator, simulate

__version__ = "0.1.0"
__all__ = ["AVALANCHE_DTYPE", "ENGINES", "DragParams", "RunResult", "Simulator", "simulate"]
