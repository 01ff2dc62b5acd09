"""The drag model: parameters, counter RNG, reference and fast engines."""

from .bed import LayeredBed
from .params import DragParams
from .simulator import AVALANCHE_DTYPE, ENGINES, RunResult, Simulator, simulate

__all__ = ["AVALANCHE_DTYPE", "ENGINES", "DragParams", "LayeredBed", "RunResult", "Simulator", "simulate"]
