"""Physical parameters of the drag model (Kahng et al., PRE 64, 051303, 2001).

Symbols follow the paper: a ``d x H`` grid of grain springs, spring constant
``k_ij = k0*j``, ambient force ``f_ij(0) = f0*j``, thresholds
``g_ij ~ Uniform[g0*j, g1*j]``, external spring ``K``, pulling velocity ``v``
and time step ``dt``.  Units are the paper's dimensionless ones: forces in units
of the ambient force scale, lengths in cell units, time in steps of ``dt``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ..errors import InvalidArgumentError
from ..validation import check_int, check_real
from .kernels_common import loading_compression

#: Largest number of springs an engine will allocate (d*H); far above any
#: physics run and below what exhausts memory (a few bytes x 8 arrays each).
MAX_SPRINGS = 50_000_000

#: Range every derived scale must lie in (the largest failure compression
#: ``(g1-f0)/k0``, the force scale ``(g1-f0)*sum j``, the largest slip per step
#: ``k_t*(g1-f0)/k0/K``).  Squares of these, summed over up to 2**62 steps,
#: stay finite in float64, and their inverses (bucket widths) stay normal.
SCALE_RANGE = (1e-100, 1e100)
#: Smallest non-zero compression per step: below it ``K*v*dt/(k_t+K)`` would
#: round to zero (or a subnormal) and the medium would silently stop loading.
MIN_COMPRESSION_PER_STEP = 1e-300


def check_scale(description: str, value: float, names: str, *, low: float = SCALE_RANGE[0],
                high: float = SCALE_RANGE[1]) -> float:
    """``ValueError`` unless ``low <= value <= high`` (and finite); names the parameters involved."""
    if not (math.isfinite(value) and low <= value <= high):
        raise InvalidArgumentError(f"{description} must lie in [{low:g}, {high:g}]; got {value!r} from {names}")
    return value


@dataclasses.dataclass(frozen=True)
class DragParams:
    """Parameters of one drag-model scene, validated on construction.

    Attributes:
        d: cylinder width in cells (``i = 1..d``), integer >= 1.
        H: insertion depth in cells (``j = 1..H``), integer >= 1.
        f0: ambient force per unit depth, ``f_ij(0) = f0*j``; >= 0.
        g0: lower threshold per unit depth; must satisfy ``g0 >= f0``.
        g1: upper threshold per unit depth; ``g1 >= g0`` and ``g1 > f0``.
        K: stiffness of the external spring to the fixed stop; > 0.
        k0: grain-spring constant per unit depth, ``k_ij = k0*j``; > 0.
        v: pulling velocity of the medium (cells per unit time); >= 0.
        dt: time step; > 0.
        exact: ``True`` loads with eqs. 1-2, ``df = k0*j*K*v*dt/(k_t+K)``;
            ``False`` uses eq. 3, the ``k_t >> K`` approximation
            ``df = k0*j*K*v*dt/k_t``.

    Choices the paper leaves open:

    * ``g0 < f0`` is rejected: a fresh threshold could then lie below the
      ambient force, so a spring would be over threshold the moment it is
      reset, and the model would have no well-defined relaxed state.
    * ``g1 == g0`` (deterministic thresholds) is allowed when ``g0 > f0``.
    * ``v == 0`` is allowed: nothing loads and nothing ever fails.

    Every field has its own range, and the derived scales must be usable in
    float64 too (``check_derived``): the largest failure compression
    ``(g1-f0)/k0``, the force scale ``(g1-f0)*d*H*(H+1)/2`` and the largest
    slip per step ``(g1-f0)*d*H*(H+1)/(2K)`` must lie in ``SCALE_RANGE``
    (1e-100 to 1e100), and for ``v > 0`` the compression per step must be at
    least 1e-300.  Otherwise a ``ValueError`` names the parameters involved.
    """

    d: int = 1
    H: int = 1000
    f0: float = 0.5
    g0: float = 0.5
    g1: float = 0.7
    K: float = 1.0
    k0: float = 1.0
    v: float = 1.0
    dt: float = 1.0
    exact: bool = True

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "d", check_int("d", self.d, 1, MAX_SPRINGS))
        set_(self, "H", check_int("H", self.H, 1, MAX_SPRINGS))
        if self.d * self.H > MAX_SPRINGS:
            raise InvalidArgumentError(
                f"d*H (the number of springs) must be at most {MAX_SPRINGS}; got {self.d * self.H}"
            )
        set_(self, "f0", check_real("f0", self.f0, 0.0, 1e12, low_open=False))
        set_(self, "g0", check_real("g0", self.g0, self.f0, 1e12, low_open=False))
        set_(self, "g1", check_real("g1", self.g1, self.g0, 1e12, low_open=False))
        if not self.g1 > self.f0:
            raise InvalidArgumentError(
                f"g1 must be greater than f0 (springs need positive strength); "
                f"got g1={self.g1!r}, f0={self.f0!r}"
            )
        set_(self, "K", check_real("K", self.K, 0.0, 1e15, low_open=True))
        set_(self, "k0", check_real("k0", self.k0, 0.0, 1e15, low_open=True))
        set_(self, "v", check_real("v", self.v, 0.0, 1e15, low_open=False))
        set_(self, "dt", check_real("dt", self.dt, 0.0, 1e15, low_open=True))
        if not isinstance(self.exact, bool):
            raise InvalidArgumentError(f"exact must be a bool (True: eqs. 1-2, False: eq. 3); got {self.exact!r}")
        self.check_derived()

    def check_derived(self, K: float | None = None, v: float | None = None, dt: float | None = None) -> None:
        """``ValueError`` unless every derived scale is finite and in range (``SCALE_RANGE``).

        Run at construction and by ``Simulator.set_controls`` for new controls:
        the largest failure compression ``(g1-f0)/k0`` (it sets the engine's
        bucket widths and rebase offsets), the force scale ``(g1-f0)*sum j``,
        the largest slip per step ``k_t*(g1-f0)/k0/K`` and, for ``v > 0``, a
        compression per step that does not underflow.
        """
        K = self.K if K is None else K
        v = self.v if v is None else v
        dt = self.dt if dt is None else dt
        check_scale("the largest failure compression (g1 - f0)/k0", (self.g1 - self.f0) / self.k0,
                    f"g1={self.g1!r}, f0={self.f0!r}, k0={self.k0!r}")
        force = check_scale("the force scale (g1 - f0)*d*H*(H+1)/2", (self.g1 - self.f0) * self.depth_sum,
                            f"g1={self.g1!r}, f0={self.f0!r}, d={self.d}, H={self.H}")
        check_scale("the largest slip per step (g1 - f0)*d*H*(H+1)/2/K", force / K,
                    f"g1={self.g1!r}, f0={self.f0!r}, d={self.d}, H={self.H}, K={K!r}")
        dU = self.compression_per_step(K, v, dt)
        if v > 0 and not dU >= MIN_COMPRESSION_PER_STEP:
            raise InvalidArgumentError(f"the compression per step K*v*dt/(k_t+K) (eq. 3: /k_t) must be 0 (v = 0) or at "
                             f"least {MIN_COMPRESSION_PER_STEP:g}; got {dU!r} from K={K!r}, v={v!r}, dt={dt!r}, "
                             f"k_t={self.k_t!r}")

    # ----------------------------------------------------------------- presets
    @classmethod
    def paper(cls, **overrides: Any) -> DragParams:
        """The paper's Fig. 2 parameters: ``f0=g0=0.5, g1=0.7, K=k0=v=dt=1``, ``d=1, H=1000``."""
        unknown = set(overrides) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise InvalidArgumentError(f"unknown DragParams field(s): {sorted(unknown)}")
        return cls(**overrides)

    def replace(self, **changes: Any) -> DragParams:
        """A validated copy with ``changes`` applied."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise InvalidArgumentError(f"unknown DragParams field(s): {sorted(unknown)}")
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    # ------------------------------------------------------- derived constants
    @property
    def n_springs(self) -> int:
        """``N = d*H``."""
        return self.d * self.H

    @property
    def depth_sum(self) -> int:
        """``sum_ij j = d*H*(H+1)/2`` (exact integer)."""
        return self.d * self.H * (self.H + 1) // 2

    def spring_depths(self) -> np.ndarray:
        """Depth ``j`` of every spring ``n`` (int64, springs ordered by depth, ``d`` per row)."""
        return np.arange(self.n_springs, dtype=np.int64) // self.d + 1

    @property
    def k_t(self) -> float:
        """Collective stiffness ``k_t = k0*d*H*(H+1)/2`` (text after eq. 1)."""
        return self.k0 * self.depth_sum

    @property
    def ambient_force(self) -> float:
        """``F0 = sum_ij f0*j``, the drag force with every spring relaxed."""
        return self.f0 * self.depth_sum

    @property
    def theta_low(self) -> float:
        """Smallest failure compression ``(g0 - f0)/k0`` (independent of depth)."""
        return (self.g0 - self.f0) / self.k0

    @property
    def theta_span(self) -> float:
        """Width of the failure-compression interval, ``(g1 - g0)/k0``."""
        return (self.g1 - self.g0) / self.k0

    def compression_per_step(self, K: float | None = None, v: float | None = None,
                             dt: float | None = None) -> float:
        """Compression ``dU`` every spring gains per loading step (eq. 1-2 or 3)."""
        K = self.K if K is None else K
        v = self.v if v is None else v
        dt = self.dt if dt is None else dt
        # The kernel's own formula, run as plain Python (a compiled call would load numba's compiler here).
        return float(loading_compression.py_func(K, v, dt, self.k_t, self.exact))

    def loading_slope(self, K: float | None = None) -> float:
        """``(1/v) dF/dt`` during loading: ``k_t*K/(k_t+K)`` (exact) or ``K`` (eq. 3)."""
        K = self.K if K is None else K
        return self.k_t * K / (self.k_t + K) if self.exact else K

    def period_estimate(self, K: float | None = None, v: float | None = None) -> float:
        """Sawtooth period of eq. 4: the time to load through the threshold span.

        ``T = (g1-g0)/k0 / (dU/dt)``, i.e. ``k_t (g1-g0)/(k0 K v)`` under eq. 3 and
        ``(k_t+K)(g1-g0)/(k0 K v)`` under eqs. 1-2.  ``inf`` when ``v == 0``.  In time
        units: divide by ``dt`` for steps.  The measured period is about 0.39 of it
        (the cascade spans before the springs reach ``g1``; ``docs/reproduce.md``).
        """
        rate = self.compression_per_step(K=K, v=v, dt=1.0)
        return math.inf if rate == 0 else self.theta_span / rate
