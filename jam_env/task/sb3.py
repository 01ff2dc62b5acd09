"""Adapter: train stable-baselines3 directly on the native ``JamDragVectorEnv``.

SB3 expects its own ``VecEnv`` protocol with same-step autoreset (the
observation returned for a finished env is already the next episode's, the
last one is in ``info["terminal_observation"]``) and ``info["TimeLimit.truncated"]``
for bootstrapping.  ``JamDragSB3VecEnv`` provides that on top of the native
vector env in ``AutoresetMode.SAME_STEP``, so it composes with ``VecMonitor`` and
``VecNormalize`` and gives the trajectories of a ``DummyVecEnv`` of
``gym.make(env_id, **kwargs)`` with the same seeds.

It builds a registered task by id, ``JamDrag-v0`` unless ``env_id`` says otherwise, with the
keywords on top (as ``gym.make`` takes them): ``JamDragSB3VecEnv(8)`` trains ``JamDrag-v0``,
``JamDragSB3VecEnv(8, env_id="JamDragStroke-v0", control="velocity")`` the fixed scene under
velocity control.  ``env_id=None`` builds ``JamDragVectorEnv``'s own defaults (those of
``JamDragStroke-v0``) with the keywords on top, for callers that pass a task's whole settings.

``reset`` takes the options ``VecEnv.set_options`` gives it, for each sub-environment as
``JamDragEnv.reset`` takes them: ``set_options({"medium": {"k0": 2.0}})`` fixes the medium of the
next ``reset`` (e.g. for an evaluation), and ``env_method("reset", indices=[1], options={"medium":
...})`` that of the given sub-environments only.  Autoresets draw from the prior again.

Per-sub-environment access (``get_attr``, ``set_attr``, ``env_method`` with
``indices``) follows ``DummyVecEnv`` where a sub-environment of the native batch
has its own value, and refuses what it cannot honour:

* ``get_attr``: ``np_random``, ``force``, ``action_space`` and ``observation_space``
  (the single-env spaces) per sub-environment; the shared settings ``config`` and
  ``render_mode`` (the same value for every index); anything else (e.g.
  ``num_envs``, which a single env does not have) raises ``AttributeError``;
* ``set_attr``: ``np_random`` (a numpy ``Generator``) per sub-environment, and
  ``max_episode_steps``, shared by the whole native vector env, for all indices at once (a subset
  raises ``ValueError``), checked as the constructor checks it; anything else raises
  ``AttributeError`` (the other settings are fixed at construction);
* ``env_method``: ``reset`` (only the given sub-environments, through the vector
  env's ``reset_mask``; ``seed`` and ``options={"medium": ...}`` as ``gym.Env.reset`` takes them;
  returns ``(obs, info)`` per index like ``gym.Env.reset``),
  ``compression`` and ``render``; each call reaches the vector env once, whatever
  the number of indices.  Other methods raise ``AttributeError``.

Indices are ints (a negative one counts from the end, as in a list); one outside the
sub-environments raises ``InvalidArgumentError`` naming it, before anything changes.
"""

from __future__ import annotations

import numbers
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from .._extras import require

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices
except ImportError:
    require("train", "jam_env.task.sb3", ("stable_baselines3",))
    raise

from ..errors import InvalidArgumentError, unexpected_keyword
from .common import RESET_INFO_KEYS, check_options, check_seed, medium_option
from .vector import JamDragVectorEnv, check_episode_limit

#: The infos the adapter reads of the vector env (its step infos and the reset infos it keeps): the vector
#: env builds only these, not its whole info table, at every step.
SB3_INFO_KEYS = tuple(dict.fromkeys(("force", "mean_force", *RESET_INFO_KEYS)))

#: Attributes with one value per sub-environment: ``name -> (vector env, index) -> value``.
PER_ENV_ATTRS = {
    "np_random": lambda venv, e: venv._rngs[e],
    "force": lambda venv, e: venv._batch.force(e),
    "action_space": lambda venv, e: venv.single_action_space,
    "observation_space": lambda venv, e: venv.single_observation_space,
}
#: Attributes of the whole native vector env that a single env has too (same value per index).
SHARED_ATTRS = ("config", "render_mode")
#: Attributes of the whole native vector env that ``set_attr`` may change (for every index at once).
SETTABLE_ATTRS = ("max_episode_steps",)
PER_ENV_METHODS = ("reset", "compression", "render")
#: The task the adapter builds unless ``env_id`` names another.
DEFAULT_ENV_ID = "JamDrag-v0"
#: The reset options a sub-environment takes (``JamDragEnv.reset``'s).
RESET_OPTIONS = ("medium",)
#: The entry point of the registered ids the adapter builds.
ENTRY_POINT = "jam_env.task.env:JamDragEnv"


class JamDragSB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over ``num_envs`` sub-environments of the registered task ``env_id`` with ``kwargs`` on top.

    ``env_id``: a registered id of a ``JamDragEnv`` task (default ``"JamDrag-v0"``; ``jam_env.TASK_IDS``),
    whose registered keywords ``kwargs`` update (as ``gym.make(env_id, **kwargs)``: a keyword replaces the
    registered value whole, e.g. ``reward_weights``); ``None``: ``JamDragVectorEnv``'s own defaults (the
    settings of ``JamDragStroke-v0``) with ``kwargs`` on top.  ``max_episode_steps``: the decisions per
    episode (None: the registration's, ``jam_env.MAX_EPISODE_STEPS``).

    ``seed`` seeds sub-environment ``e`` with ``seed + e`` at the first ``reset`` (like
    ``VecEnv.seed``); later resets continue each sub-environment's stream.

    Threads: the adapter sets nothing global.  The vector env's default ``parallel="auto"``
    runs whichever kernel is measured faster beside the learner (see ``jam_env.task.kernel_choice``);
    give torch one thread on a shared machine (``torch.set_num_threads(1)``,
    ``benchmarks/ppo_profile.py`` measures 1 against 2).
    """

    def __init__(self, num_envs: int = 8, *, env_id: str | None = DEFAULT_ENV_ID, max_episode_steps: int | None = None,
                 seed: int | None = None, **kwargs: Any) -> None:
        if "autoreset_mode" in kwargs:
            raise InvalidArgumentError("JamDragSB3VecEnv() got an unexpected keyword argument 'autoreset_mode' "
                                       "(SB3 uses same-step autoreset)")
        if "info_keys" in kwargs:
            raise InvalidArgumentError("JamDragSB3VecEnv() got an unexpected keyword argument 'info_keys' "
                                       "(its infos are SB3's: force, mean_force and the episode's end)")
        seed = check_seed(seed)
        registered, limit = _registered(env_id)
        if max_episode_steps is None:
            max_episode_steps = limit
        #: The registered id built (None: the class defaults) and the keywords given on top of its own.
        self.env_id, self.env_kwargs = env_id, dict(kwargs)
        self.venv = JamDragVectorEnv(num_envs, max_episode_steps=_episode_limit(max_episode_steps),
                                     autoreset_mode=AutoresetMode.SAME_STEP, info_keys=list(SB3_INFO_KEYS),
                                     **{**registered, **kwargs})
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self._actions: np.ndarray | None = None
        self.render_mode = None
        if seed is not None:
            self.seed(seed)

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed sub-environment ``e`` with ``seed + e`` at the next ``reset`` (``VecEnv.seed``); the seed is
        checked now (``InvalidArgumentError``)."""
        return super().seed(check_seed(seed))

    def reset(self) -> np.ndarray:
        """Reset every sub-environment with the seeds of ``seed`` and the options of ``set_options`` (each
        sub-environment's as ``JamDragEnv.reset(options=...)`` takes them: ``{"medium": {"k0": x}}``); one
        vector-env call per distinct options, all of them checked before anything changes."""
        groups: list[tuple[dict[str, Any], list[int]]] = []
        for e, options in enumerate(self._options):
            options = self._check_reset_options(options, "set_options")
            for known, members in groups:
                if _same_options(known, options):
                    members.append(e)
                    break
            else:
                groups.append((options, [e]))
        self.reset_infos = [{} for _ in range(self.num_envs)]
        for options, members in groups:
            mask = np.zeros(self.num_envs, dtype=np.bool_)
            mask[members] = True
            obs, infos = self.venv.reset(seed=[s if mask[e] else None for e, s in enumerate(self._seeds)],
                                         options={**options, "reset_mask": mask})
            for e in members:
                self.reset_infos[e] = _reset_info(infos, e)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions  # checked by the vector env's step, as every action is

    def step_wait(self):
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        dones = terminated | truncated
        force, mean_force = infos["force"].tolist(), infos["mean_force"].tolist()
        info_list = [{"force": force[e], "mean_force": mean_force[e]} for e in range(self.num_envs)]
        if dones.any():
            final = infos["final_info"]
            for e in np.flatnonzero(dones):
                info_list[e] = {"force": float(final["force"][e]), "mean_force": float(final["mean_force"][e]),
                                "terminal_observation": infos["final_obs"][e],
                                "TimeLimit.truncated": bool(truncated[e] and not terminated[e])}
                self.reset_infos[e] = _reset_info(infos, e)
        return obs, rewards.astype(np.float32), dones, info_list

    def close(self) -> None:
        self.venv.close()

    # ------------------------------------------------ per-sub-environment access
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        targets = list(self._get_indices(indices))
        if attr_name in PER_ENV_ATTRS:
            get = PER_ENV_ATTRS[attr_name]
            return [get(self.venv, e) for e in targets]
        if attr_name in SHARED_ATTRS:
            value = getattr(self.venv, attr_name)
            return [value for _ in targets]
        raise AttributeError(f"{attr_name!r} is not an attribute of a JamDrag sub-environment; per "
                             f"sub-environment: {sorted(PER_ENV_ATTRS)}, shared: {list(SHARED_ATTRS)}")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        targets = list(self._get_indices(indices))
        if attr_name == "np_random":
            if not isinstance(value, np.random.Generator):
                raise InvalidArgumentError(f"np_random must be a numpy Generator; got {type(value).__name__}")
            for e in targets:
                self.venv._rngs[e] = value
            return
        if attr_name not in SETTABLE_ATTRS:
            raise AttributeError(f"{attr_name!r} of a JamDrag sub-environment cannot be set (settings are fixed at "
                                 f"construction); settable: 'np_random' per sub-environment, "
                                 f"{', '.join(map(repr, SETTABLE_ATTRS))} for all of them")
        if sorted(set(targets)) != list(range(self.num_envs)):
            raise ValueError(f"{attr_name!r} is shared by all sub-environments of the native vector env: set it "
                             f"for all of them (indices=None), not for {targets}")
        self.venv.max_episode_steps = _episode_limit(value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        targets = list(self._get_indices(indices))
        if method_name not in PER_ENV_METHODS:
            raise AttributeError(f"{method_name!r} is not a per-sub-environment method of JamDragSB3VecEnv; "
                                 f"supported: {list(PER_ENV_METHODS)}")
        if method_name == "reset":
            return self._reset_some(targets, *method_args, **method_kwargs)
        if method_args or method_kwargs:
            raise unexpected_keyword(method_name, list(method_kwargs) or ["<positional>"])
        if method_name == "compression":
            return [self.venv._batch.compression(e) for e in targets]
        if self.venv._renderers is None:  # render
            return [None for _ in targets]
        return [self.venv._renderers[e].frame(self.venv._batch, e) for e in targets]

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def _get_indices(self, indices: VecEnvIndices) -> list[int]:
        """``indices`` (None: all, an int, or ints) as a list of sub-environment indices in ``[0, num_envs)``;
        a negative index counts from the end, as in a list.  ``InvalidArgumentError`` naming a bad one."""
        n = self.num_envs
        if indices is None:
            return list(range(n))
        items = [indices] if isinstance(indices, (numbers.Integral, np.integer)) else indices
        try:
            items = list(items)
        except TypeError:
            raise InvalidArgumentError(f"indices must be None, an int or ints; got {indices!r}") from None
        out = []
        for i in items:
            if isinstance(i, (bool, np.bool_)) or not isinstance(i, (numbers.Integral, np.integer)):
                raise InvalidArgumentError(f"indices must be ints; got {i!r} of type {type(i).__name__}")
            if not -n <= i < n:
                raise InvalidArgumentError(f"indices: {int(i)} is out of range for {n} sub-environments "
                                           f"(valid: 0 to {n - 1}, or -{n} to -1 from the end)")
            out.append(int(i) % n)
        return out

    def _reset_some(self, targets: list[int], *args: Any, seed: int | None = None,
                    options: dict[str, Any] | None = None, **kwargs: Any) -> list[tuple[np.ndarray, dict]]:
        """``reset`` of the ``targets`` only (the others keep their episodes); one vector-env call.

        Like ``DummyVecEnv.env_method("reset")``, it leaves ``reset_infos`` alone.
        """
        if args or kwargs:
            raise unexpected_keyword("reset", list(kwargs) or ["<positional>"])
        options = self._check_reset_options(options, "options")
        mask = np.zeros(self.num_envs, dtype=np.bool_)
        mask[targets] = True
        obs, infos = self.venv.reset(seed=[seed if mask[e] else None for e in range(self.num_envs)],
                                     options={**options, "reset_mask": mask})
        return [(obs[e].copy(), _reset_info(infos, e)) for e in targets]

    def _check_reset_options(self, options: Any, name: str) -> dict[str, Any]:
        """A sub-environment's reset options as ``JamDragEnv.reset`` takes them (``{"medium": {field: number}}``,
        inside the prior); ``InvalidArgumentError`` naming ``name`` otherwise."""
        try:
            options = check_options(options, RESET_OPTIONS)
            medium_option(self.venv.config, options)  # one medium per sub-environment, as a single env's
        except InvalidArgumentError as err:
            raise InvalidArgumentError(f"JamDragSB3VecEnv {name}: {err}") from None
        return options


def _registered(env_id: str | None) -> tuple[dict[str, Any], int | None]:
    """The registered keywords and episode limit of ``env_id`` (``({}, None)`` for None: the class defaults);
    ``InvalidArgumentError`` naming it for an id that is not a registered ``JamDragEnv`` task."""
    if env_id is None:
        return {}, None
    from .. import TASK_IDS

    if not isinstance(env_id, str):
        raise InvalidArgumentError(f"env_id must be None or a registered id (a str), one of {sorted(TASK_IDS)}; "
                                   f"got {env_id!r}")
    spec = gym.spec(env_id)  # Gymnasium's NameNotFound / VersionNotFound for an id that is not registered
    if spec.entry_point != ENTRY_POINT:
        raise InvalidArgumentError(f"env_id must be None or the registered id of a JamDragEnv task, one of "
                                   f"{sorted(TASK_IDS)}; got {env_id!r}")
    return dict(spec.kwargs), spec.max_episode_steps


def _same_options(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two sub-environments' reset options are the same (one vector-env reset serves both)."""
    if a.keys() != b.keys():
        return False
    return all(a[key] == b[key] for key in a)  # {"medium": {field: number}}: plain values


def _episode_limit(value: Any) -> int:
    """The adapter's ``max_episode_steps``: ``jam_env.MAX_EPISODE_STEPS`` for None, else checked as the vector
    env checks it (an int in ``[1, 2**62]``)."""
    if value is None:
        from .. import MAX_EPISODE_STEPS

        return MAX_EPISODE_STEPS
    return check_episode_limit(value)


def _reset_info(infos: dict[str, Any], e: int) -> dict[str, float]:
    """Sub-environment ``e``'s reset info, as ``JamDragEnv.reset`` returns it."""
    return {key: float(infos[key][e]) for key in RESET_INFO_KEYS}
