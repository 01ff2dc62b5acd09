"""The drag model: parameters, counter RNG, reference and fast engines."""

from .params import DragParams
from .simulator import AVALANCHE_DTYPE, ENGINES, RunResult, Simulator, simulate

__all__ = ["AVALANCHE_DTYPE", "ENGINES", "DragParams", "RunResult", "Simulator", "simulate"]
