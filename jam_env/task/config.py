"""The control task on top of the drag model: scenes, controls, observation and reward.

``TaskConfig`` turns the environment's keyword arguments into validated numbers;
``env.py`` and ``vector.py`` share it and the batched kernels in ``batch.py``.

Time is measured in the paper's units (``dt = 1`` steps of the paper's figures).
One *decision* lasts ``decision_time`` time units; inside it the engine takes
``n`` sub-steps chosen from the current ``K`` and ``v`` so that the compression
per sub-step ``dU = K*v*dt/(k_t+K)`` stays at most ``max_compression_per_step``
(docs/model.md, "Resolving the loading").  Quiet sub-steps cost nothing.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ..engine.failure_queue import queue_parameters
from ..engine.fast import rebase_point
from ..engine.kernels_common import loading_compression
from ..engine.params import DragParams, check_scale
from ..errors import reject_unknown_kwargs
from ..validation import check_int, check_range, check_real

CONTROLS = ("stiffness", "velocity", "both")
#: Codes of the controls in the config vector (``C_CONTROL``): their index in ``CONTROLS``.
CONTROL_STIFFNESS, CONTROL_VELOCITY, CONTROL_BOTH = (float(i) for i in range(len(CONTROLS)))

#: Named scenes.  ``default`` is the RL task; the ``paper_*`` ones are Fig. 2 and 3b.
SCENES: dict[str, dict[str, Any]] = {
    "default": dict(d=1, H=100),
    "paper_fig2a": dict(d=2, H=1000),
    "paper_fig2b": dict(d=1, H=1000),
    "paper_fig2c": dict(d=1, H=500),
    "paper_fig3b_soft": dict(d=1, H=1000, k0=1e-6),
}

#: Reward terms, in the order of ``info["reward_terms"]`` and of the weights.
REWARD_TERMS = ("force", "slip", "size", "progress", "work")

#: How the ``progress`` term counts the advance: ``"relative"`` the medium's advance
#: relative to the cylinder (loading compression plus slips), ``"medium"`` the medium's
#: own advance ``v*decision_time`` (what v0 counted; a cylinder that rides along earns it too).
PROGRESS_MEASURES = ("relative", "medium")

#: Default reward weights: drag work and slips per unit of relative advance, plus progress.
DEFAULT_REWARD_WEIGHTS = (0.0, 25.0, 0.0, 1.0, 1.0)

#: Default half-stroke of the stop (cells): how far a change of ``K`` may move it from home.
DEFAULT_STOP_STROKE = 50.0

# Layout of the float config vector handed to the kernels.
(C_K_MIN, C_K_MAX, C_V_MIN, C_V_MAX, C_K_FIXED, C_V_FIXED, C_DECISION_TIME, C_MAX_DU,
 C_FORCE_SCALE, C_SLIP_SCALE, C_W_FORCE, C_W_SLIP, C_W_SIZE, C_W_PROGRESS, C_V_REF,
 C_CONTROL, C_MAX_SUBSTEPS, C_TERMINATE_SPANNING, C_K0, C_THETA_LOW, C_THETA_SPAN,
 C_DEPTH_SUM, C_F0, C_REBASE_AT, C_EXACT, C_N_SPRINGS, C_BURN_IN, C_BUCKETS, C_N_BUCKETS,
 C_INV_W, C_W_WORK, C_STOP_STROKE, C_PROGRESS_RELATIVE) = range(33)
CONFIG_LEN = 33


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """Validated task settings (see ``JamDragEnv`` for the meaning of each)."""

    params: DragParams
    control: str = "stiffness"
    decision_time: float = 2.0
    history_length: int = 16
    K_range: tuple[float, float] = (1.0, 100.0)
    v_range: tuple[float, float] = (0.0, 2.0)
    max_compression_per_step: float | None = None
    max_substeps: int = 10**9
    reward_weights: tuple[float, ...] = DEFAULT_REWARD_WEIGHTS
    burn_in: float = 3.0
    terminate_on_spanning: bool = False
    stop_stroke: float | None = DEFAULT_STOP_STROKE
    progress: str = "relative"

    # ------------------------------------------------------------------ build
    @classmethod
    @reject_unknown_kwargs
    def from_kwargs(cls, *, control: str = "stiffness", scene: str = "default",
                    params: DragParams | dict[str, Any] | None = None,
                    decision_time: float = 2.0, history_length: int = 16,
                    K_range: tuple[float, float] = (1.0, 100.0),
                    v_range: tuple[float, float] = (0.0, 2.0),
                    max_compression_per_step: float | None = None,
                    reward_weights: dict[str, float] | None = None,
                    burn_in: float = 3.0, terminate_on_spanning: bool = False,
                    stop_stroke: float | None = DEFAULT_STOP_STROKE,
                    progress: str = "relative") -> TaskConfig:
        if control not in CONTROLS:
            raise ValueError(f"control must be one of {CONTROLS}; got {control!r}")
        if not isinstance(scene, str) or scene not in SCENES:
            raise ValueError(f"scene must be one of {sorted(SCENES)}; got {scene!r}")
        base = DragParams.paper(**SCENES[scene])
        if isinstance(params, DragParams):
            base = params
        elif isinstance(params, dict):
            base = base.replace(**params)
        elif params is not None:
            raise ValueError(f"params must be a DragParams, a dict of DragParams overrides or None; "
                             f"got {type(params).__name__}")
        decision_time = check_real("decision_time", decision_time, 0.0, 1e12, low_open=True)
        history_length = check_int("history_length", history_length, 1, 4096)
        K_range = check_range("K_range", K_range, 0.0, 1e12, open_low=True)
        v_range = check_range("v_range", v_range, 0.0, 1e12, open_low=False)
        if max_compression_per_step is None:
            # 1/4000 of the threshold span: far below it (docs/model.md, "Resolving the loading").
            width = base.theta_span if base.theta_span > 0 else base.theta_low
            max_compression_per_step = width / 4000.0
        max_compression_per_step = check_real("max_compression_per_step", max_compression_per_step,
                                               0.0, 1e12, low_open=True)
        weights = dict(zip(REWARD_TERMS, cls.reward_weights))
        if reward_weights is not None:
            if not isinstance(reward_weights, dict):
                raise ValueError(f"reward_weights must be a dict with keys from {REWARD_TERMS}")
            unknown = set(reward_weights) - set(REWARD_TERMS)
            if unknown:
                raise ValueError(f"reward_weights has unknown terms {sorted(unknown)}; "
                                 f"allowed: {REWARD_TERMS}")
            for name, value in reward_weights.items():
                weights[name] = check_real(f"reward_weights[{name!r}]", value, -1e12, 1e12,
                                            low_open=False)
        burn_in = check_real("burn_in", burn_in, 0.0, 1e6, low_open=False)
        if not isinstance(terminate_on_spanning, bool):
            raise ValueError(f"terminate_on_spanning must be a bool; got {terminate_on_spanning!r}")
        if stop_stroke is not None:
            stop_stroke = check_real("stop_stroke", stop_stroke, 0.0, 1e300, low_open=False)
        if not isinstance(progress, str) or progress not in PROGRESS_MEASURES:
            raise ValueError(f"progress must be one of {PROGRESS_MEASURES}; got {progress!r}")
        return cls(params=base, control=control, decision_time=decision_time,
                   history_length=history_length, K_range=K_range, v_range=v_range,
                   max_compression_per_step=max_compression_per_step,
                   reward_weights=tuple(weights[name] for name in REWARD_TERMS),
                   burn_in=burn_in, terminate_on_spanning=terminate_on_spanning,
                   stop_stroke=stop_stroke, progress=progress)

    def to_kwargs(self) -> dict[str, Any]:
        """Plain keyword arguments that ``from_kwargs`` turns back into this config."""
        return {"control": self.control, "params": self.params.as_dict(),
                "decision_time": self.decision_time, "history_length": self.history_length,
                "K_range": list(self.K_range), "v_range": list(self.v_range),
                "max_compression_per_step": self.max_compression_per_step,
                "reward_weights": dict(zip(REWARD_TERMS, self.reward_weights)),
                "burn_in": self.burn_in, "terminate_on_spanning": self.terminate_on_spanning,
                "stop_stroke": self.stop_stroke, "progress": self.progress}

    # ---------------------------------------------------------------- derived
    @property
    def action_dim(self) -> int:
        return 2 if self.control == "both" else 1

    @property
    def obs_dim(self) -> int:
        """Force history, mean force of the last decision, the two control settings, the stop's position."""
        return self.history_length + 4

    def __post_init__(self) -> None:
        """Refuse settings whose derived scales overflow or whose decisions cannot be honoured
        (``check_derived_scales``, ``check_decision_cost``); ``from_kwargs`` fills the defaults first."""
        if self.max_compression_per_step is not None:
            check_derived_scales(self)
            check_decision_cost(self)

    @property
    def force_scale(self) -> float:
        """Force unit of the observation: ``0.5*k_t*(g1-f0)/k0``; a sawtooth spans about [0, 1]."""
        p = self.params
        return 0.5 * p.k_t * (p.theta_low + p.theta_span)

    @property
    def v_ref(self) -> float:
        """Reference velocity of the progress term and of lengths per decision: the scene's ``v``, or 1 if 0."""
        return self.params.v if self.params.v > 0 else 1.0

    @property
    def max_normalised_force(self) -> float:
        """Upper bound of ``(F-F0)/force_scale``: every spring at its largest threshold."""
        p = self.params
        return p.k_t * (p.theta_low + p.theta_span) / self.force_scale

    def config_vector(self) -> np.ndarray:
        """The float64 constants the kernels read (indices ``C_*``)."""
        p = self.params
        c = np.zeros(CONFIG_LEN)
        c[C_K_MIN], c[C_K_MAX] = self.K_range
        c[C_V_MIN], c[C_V_MAX] = self.v_range
        c[C_K_FIXED], c[C_V_FIXED] = p.K, p.v
        c[C_DECISION_TIME] = self.decision_time
        c[C_MAX_DU] = self.max_compression_per_step
        c[C_FORCE_SCALE] = self.force_scale
        # A slip D moves the stop's force by K*D; measured in force units at the scene's own K.
        c[C_SLIP_SCALE] = p.K / self.force_scale
        w = dict(zip(REWARD_TERMS, self.reward_weights))
        c[C_W_FORCE], c[C_W_SLIP], c[C_W_SIZE] = w["force"], w["slip"], w["size"]
        c[C_W_PROGRESS], c[C_W_WORK] = w["progress"], w["work"]
        c[C_STOP_STROKE] = np.inf if self.stop_stroke is None else self.stop_stroke
        c[C_PROGRESS_RELATIVE] = float(self.progress == "relative")
        c[C_V_REF] = self.v_ref
        c[C_CONTROL] = CONTROLS.index(self.control)
        c[C_MAX_SUBSTEPS] = self.max_substeps
        c[C_TERMINATE_SPANNING] = float(self.terminate_on_spanning)
        c[C_K0], c[C_THETA_LOW], c[C_THETA_SPAN] = p.k0, p.theta_low, p.theta_span
        c[C_DEPTH_SUM], c[C_F0] = p.depth_sum, p.ambient_force
        c[C_REBASE_AT] = rebase_point(p.theta_low, p.theta_span)
        c[C_EXACT] = float(p.exact)
        c[C_N_SPRINGS] = p.n_springs
        c[C_BURN_IN] = self.burn_in
        # The engine's failure queue (engine/failure_queue.py).
        buckets, c[C_N_BUCKETS], c[C_INV_W] = queue_parameters(p.theta_low, p.theta_span, p.n_springs)
        c[C_BUCKETS] = float(buckets)
        return c


# ------------------------------------------------------------------ derived-scale validation
#: Largest ratio ``K_range[1]/K_range[0]`` and largest progress term ``v/v_ref``:
#: their logarithms and squares stay finite.
MAX_RATIO = 1e100
#: Largest slip of one sub-step in force units, ``K_lo*D/force_scale`` with the
#: scene's ``K`` (the slip term squares it and sums it over up to 1e9 sub-steps).
MAX_NORMALISED_SLIP = 1e50
#: Refuse settings whose decision is estimated to reset more springs than this.  The
#: estimate runs 1.6-1.7x above the resets counted (d=1, H=100 or 1000, K=100, 2e4-1e5
#: time units per decision), and a decision costs about 75 ns per counted reset: the
#: bound is about 5 s per decision.
MAX_RESETS_PER_DECISION = 1e8
#: Same for ``reset()``: burn-in plus ``history_length`` neutral decisions (about 45 s).
MAX_RESETS_PER_RESET = 1e9
#: Cost per estimated reset used in the messages (an upper figure).
NS_PER_RESET = 50.0
#: Largest number of burn-in sub-steps (the count is an int64 in the kernels).
MAX_BURN_IN_STEPS = 2**62


def control_bounds(config: TaskConfig) -> tuple[float, float, float, float]:
    """``(K_lo, K_hi, v_lo, v_hi)``: the range the actions can reach (the scene's value if fixed)."""
    p = config.params
    K_lo, K_hi = config.K_range if config.control in ("stiffness", "both") else (p.K, p.K)
    v_lo, v_hi = config.v_range if config.control in ("velocity", "both") else (p.v, p.v)
    return K_lo, K_hi, v_lo, v_hi


def loading_per_decision(config: TaskConfig, K: float, v: float) -> float:
    """Compression of one decision at ``(K, v)``: ``K*v*decision_time/(k_t+K)`` (eq. 3: ``/k_t``)."""
    p = config.params
    return float(loading_compression.py_func(K, v, config.decision_time, p.k_t, p.exact))  # as plain Python


def estimated_resets(config: TaskConfig, K: float, v: float) -> float:
    """Estimated spring resets of one decision at ``(K, v)``.

    About 2N resets per sawtooth cycle and a cycle per loading of the mean failure
    compression (4N per mean compression leaves a margin), and never more than N
    per sub-step.
    """
    p = config.params
    loading = loading_per_decision(config, K, v)
    n_sub = max(1.0, math.ceil(loading / config.max_compression_per_step))
    mean_theta = p.theta_low + 0.5 * p.theta_span
    return min(n_sub * p.n_springs, 4.0 * p.n_springs * loading / mean_theta)


def check_derived_scales(config: TaskConfig) -> None:
    """``ValueError`` unless the observation and reward scales are finite and their terms bounded."""
    p = config.params
    K_lo, K_hi, v_lo, v_hi = control_bounds(config)
    names = f"g1={p.g1!r}, f0={p.f0!r}, d={p.d}, H={p.H}"
    scale = check_scale("force_scale = (g1 - f0)*d*H*(H+1)/4", config.force_scale, names)
    check_scale("max_normalised_force", config.max_normalised_force, names)
    check_scale("the slip scale K/force_scale", p.K / scale, f"K={p.K!r}, {names}")
    check_scale("K_range[1]/K_range[0]", K_hi / K_lo, f"K_range={config.K_range!r}", low=1.0, high=MAX_RATIO)
    check_scale("the progress term v/v_ref (v_ref: the scene's v, or 1 if 0)", v_hi / config.v_ref,
                f"v_range={config.v_range!r}, v={p.v!r}", low=0.0, high=MAX_RATIO)
    # A sub-step compresses at most du: springs hold at most W + du, the slip is at most k_t*(W+du)/K.
    du = min(config.max_compression_per_step, loading_per_decision(config, K_hi, v_hi))
    window = p.theta_low + p.theta_span
    slip = p.k_t * (window + du) / K_lo
    check_scale("the largest slip of a sub-step in force units, k_t*((g1-f0)/k0 + dU)/K_min * K/force_scale",
                slip * p.K / scale, f"K_min={K_lo!r}, K={p.K!r}, max_compression_per_step="
                f"{config.max_compression_per_step!r}, {names}", low=0.0, high=MAX_NORMALISED_SLIP)
    burn_steps = (config.burn_in + 1.0) * window / config.max_compression_per_step
    if not burn_steps <= MAX_BURN_IN_STEPS:
        raise ValueError(f"burn-in needs (burn_in + 1)*(g1-f0)/k0/max_compression_per_step = {burn_steps:.3g} "
                         f"sub-steps, more than {MAX_BURN_IN_STEPS:.3g}; raise max_compression_per_step "
                         f"(got {config.max_compression_per_step!r}) or lower burn_in")


def check_decision_cost(config: TaskConfig) -> None:
    """``ValueError`` if a decision cannot keep its sub-step guarantee or would take too long.

    * The largest compression of one decision, ``K_max*v_max*decision_time/(k_t+K_max)``
      (eq. 3: ``/k_t``), divided by ``max_compression_per_step`` must be at most
      ``max_substeps``: otherwise ``plan_decision`` would cap the sub-steps and
      ``dU`` would exceed ``max_compression_per_step``.
    * The estimated spring resets of the most expensive decision must be at most
      ``MAX_RESETS_PER_DECISION``, and those of ``reset()`` at most ``MAX_RESETS_PER_RESET``.
    """
    p = config.params
    K_lo, K_hi, v_lo, v_hi = control_bounds(config)
    loading = loading_per_decision(config, K_hi, v_hi)
    needed = loading / config.max_compression_per_step
    if not needed <= config.max_substeps:
        raise ValueError(
            f"a decision needs {needed:.3g} sub-steps to keep dU <= max_compression_per_step: the largest "
            f"compression per decision K_max*v_max*decision_time/({'k_t+K_max' if p.exact else 'k_t'}) = "
            f"{loading:.3g} (K_max={K_hi!r}, v_max={v_hi!r}, decision_time={config.decision_time!r}, "
            f"k_t={p.k_t:.3g}) over max_compression_per_step={config.max_compression_per_step!r} must be at "
            f"most max_substeps={config.max_substeps}; lower decision_time, K_range[1] or v_range[1], or "
            f"raise max_compression_per_step (default (g1-g0)/k0/4000)")
    resets = estimated_resets(config, K_hi, v_hi)
    if not resets <= MAX_RESETS_PER_DECISION:
        raise ValueError(
            f"a decision at K_max={K_hi!r}, v_max={v_hi!r} is estimated to reset {resets:.3g} springs (about "
            f"{resets * NS_PER_RESET * 1e-9:.3g} s at {NS_PER_RESET:g} ns each), more than "
            f"{MAX_RESETS_PER_DECISION:.0e}; lower decision_time (got {config.decision_time!r}), K_range[1], "
            f"v_range[1] or the number of springs d*H={p.n_springs}")
    # reset(): burn-in over (burn_in + 1) widths at the neutral K, then history_length neutral decisions.
    K_mid = K_lo * (K_hi / K_lo) ** 0.5 if config.control in ("stiffness", "both") else p.K
    v_mid = 0.5 * (v_lo + v_hi) if config.control in ("velocity", "both") else p.v
    mean_theta = p.theta_low + 0.5 * p.theta_span
    window = p.theta_low + p.theta_span
    burn = 4.0 * p.n_springs * (config.burn_in + 1.0) * window / mean_theta
    resets = burn + config.history_length * estimated_resets(config, K_mid, v_mid)
    if not resets <= MAX_RESETS_PER_RESET:
        raise ValueError(
            f"reset() (burn_in={config.burn_in!r} widths, then history_length={config.history_length} "
            f"decisions at the neutral action) is estimated to reset {resets:.3g} springs (about "
            f"{resets * NS_PER_RESET * 1e-9:.3g} s), more than {MAX_RESETS_PER_RESET:.0e}; lower burn_in, "
            f"history_length, decision_time or d*H={p.n_springs}")
