"""The Gymnasium environments: :class:`ObjectNavEnv` and :class:`VectorEnv`."""

from __future__ import annotations

import operator
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from . import _sscnav

_OPTIONS = {"episode_index"}


def observation_space(width: int, height: int, egomap_cells: int = 64) -> spaces.Dict:
    """The observation space of one environment.

    - ``rgb``: ``height x width x 3`` uint8 colour.
    - ``depth``: ``height x width x 1`` float32 z-depth in metres (0 where nothing is hit).
    - ``semantic``: ``height x width x 1`` uint8 mpcat40 map channel per pixel (category
      index ``c`` is mpcat40 index ``c + 1``; 40 means no label), from the environment's
      semantics (ground truth or the segmentation network).
    - ``objectgoal``: ``(1,)`` int64 index of the target in :data:`sscnav.TARGETS`.
    - ``compass``: ``(1,)`` float32 heading relative to the start, radians in ``(-pi, pi]``.
    - ``gps``: ``(2,)`` float32 ``[forward, right]`` metres from the start in the start's
      frame (Habitat's episodic GPS).
    - ``egomap`` (when ``egomap_cells > 0``): ``cells x cells`` uint8 egocentric top-down map
      of the last 5 frames (6 m x 6 m ahead of the agent, map channels, 40 unknown).
    """
    d: Dict[str, spaces.Space] = {
        "rgb": spaces.Box(0, 255, (height, width, 3), np.uint8),
        "depth": spaces.Box(0.0, np.inf, (height, width, 1), np.float32),
        "semantic": spaces.Box(0, 40, (height, width, 1), np.uint8),
        "objectgoal": spaces.Box(0, len(_sscnav.TARGETS) - 1, (1,), np.int64),
        "compass": spaces.Box(-np.pi, np.pi, (1,), np.float32),
        "gps": spaces.Box(-np.inf, np.inf, (2,), np.float32),
    }
    if egomap_cells > 0:
        d["egomap"] = spaces.Box(0, 40, (egomap_cells, egomap_cells), np.uint8)
    return spaces.Dict(d)


def _path(p: "Optional[str | os.PathLike[str]]") -> Optional[str]:
    return None if p is None else os.fspath(p)


def _settings(**kw: Any) -> Dict[str, Any]:
    kw["episodes"] = _path(kw.get("episodes"))
    kw["segmentation_weights"] = _path(kw.get("segmentation_weights"))
    cam = kw.get("camera")
    if not (isinstance(cam, (tuple, list)) and len(cam) == 2):
        raise ValueError(f"camera must be (width, height), got {cam!r}")
    kw["camera"] = (operator.index(cam[0]), operator.index(cam[1]))
    cats = kw.get("categories")
    if isinstance(cats, str):
        kw["categories"] = [cats]
    elif cats is not None:
        kw["categories"] = list(cats)
    return kw


def _action(action: Any, n: int) -> int:
    a = np.asarray(action)
    if a.shape != ():
        raise ValueError(f"action has shape {a.shape}: expected one int in 0..{n}")
    if not np.issubdtype(a.dtype, np.integer):
        raise TypeError(f"action {action!r} is {a.dtype}: expected an int in 0..{n}")
    return int(a)


def _check_options(options: Optional[Dict[str, Any]]) -> Optional[int]:
    if not options:
        return None
    unknown = set(options) - _OPTIONS
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}: expected {sorted(_OPTIONS)}")
    i = options.get("episode_index")
    return None if i is None else operator.index(i)


class ObjectNavEnv(gym.Env):
    """ObjectNav in one procedurally generated house at a time, stepped in Rust.

    Episodes come from an episode file (``episodes="data/episodes/test.json"``: each reset
    draws one of its episodes, or ``options={"episode_index": i}`` picks one) or are sampled
    on each reset from a split's houses (``split="train"`` / ``"val"`` / ``"test"``, of
    ``house_size="default"`` or ``"large"``), as the training actors sample them.
    ``semantics`` is ``"ground-truth"`` or ``"estimated"`` (the segmentation network at
    ``segmentation_weights``). ``camera`` is ``(width, height)``; ``max_steps`` truncates.
    ``egomap`` adds the egocentric top-down map to the observations; ``stop_checker`` runs
    the project's stop checker before each action (as ``actor eval`` does), ending the
    episode when it sees the target within 1 m; ``categories`` keeps only those targets.
    ``actions="sparse"`` (default) is ``Discrete(9)``: ``k`` in ``0..8`` turns right
    ``k * 45`` degrees and moves 0.25 m, ``8`` stops; ``actions="spatial"`` is the paper's
    spatial action map, ``Discrete(64 * 64 + 1)``: pixel ``row * 64 + col`` of the 64 x 64
    egocentric window (row 0 farthest ahead, as in ``egomap``) to turn toward and move up to
    0.25 m to, and ``4096`` stops. ``stop_action`` is the stop index of either.

    ``reset(seed=s)`` is deterministic: the same seed gives the same episode and, after the
    same actions, byte-identical observations. ``info`` holds ``episode_id``, ``scene_id``,
    ``category``, ``geodesic_distance`` (the start's shortest path, what SPL divides by),
    ``distance_to_goal``, ``success``, ``spl`` and ``stop_reason`` (``None`` until the end;
    then ``"agent"``, ``"stop_checker"`` or ``"step_limit"``), ``steps``, ``collisions``,
    ``path_length``. ``step`` returns ``terminated`` on a stop and ``truncated`` at the limit.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        episodes: "Optional[str | os.PathLike[str]]" = None,
        split: Optional[str] = None,
        house_size: str = "default",
        semantics: str = "ground-truth",
        camera: Tuple[int, int] = (160, 120),
        max_steps: int = 500,
        *,
        segmentation_weights: "Optional[str | os.PathLike[str]]" = None,
        egomap: bool = True,
        stop_checker: bool = False,
        categories: Optional[Sequence[str]] = None,
        actions: str = "sparse",
        render_mode: Optional[str] = "rgb_array",
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: expected 'rgb_array' or None")
        self._core = _sscnav.CoreEnv(
            **_settings(
                episodes=episodes,
                split=split,
                house_size=house_size,
                semantics=semantics,
                segmentation_weights=segmentation_weights,
                camera=camera,
                max_steps=max_steps,
                egomap=egomap,
                stop_checker=stop_checker,
                categories=categories,
                actions=actions,
            )
        )
        w, h, cells = self._core.dims
        self._num_actions, self.stop_action = self._core.actions
        self.observation_space = observation_space(w, h, cells)
        self.action_space = spaces.Discrete(self._num_actions)
        self.render_mode = render_mode
        self._seeded = False

    @property
    def num_episodes(self) -> int:
        """Episodes of the file (after the category filter); 0 for a split."""
        return self._core.num_episodes

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[Dict[str, np.ndarray], Dict[str, Any]]:
        """Start an episode: ``(observation, info)``. ``seed`` restarts the episode stream."""
        super().reset(seed=seed)
        index = _check_options(options)
        if seed is None and not self._seeded:
            seed = int(self.np_random.integers(0, 2**63))
        if seed is not None:
            self._seeded = True
        return self._core.reset(seed=seed, index=index)

    def step(self, action: Any) -> Tuple[Dict[str, np.ndarray], float, bool, bool, Dict[str, Any]]:
        """One action: ``(observation, reward, terminated, truncated, info)``."""
        return self._core.step(_action(action, self._num_actions))

    def render(self) -> Optional[np.ndarray]:
        """The current colour frame, ``height x width x 3`` uint8 (``None`` without a render mode)."""
        if self.render_mode is None:
            return None
        return self._core.rgb()

    def close(self) -> None:
        """Free the houses; later calls raise ``RuntimeError``."""
        self._core.close()
        super().close()


def _stack_infos(infos: List[Dict[str, Any]]) -> Dict[str, np.ndarray]:
    """Gymnasium's vector info: one array per key, ``_key`` marking where it is set."""
    out: Dict[str, np.ndarray] = {}
    for key in infos[0]:
        vals = [i[key] for i in infos]
        mask = np.array([v is not None for v in vals], dtype=bool)
        if key == "spl":
            arr = np.array([np.nan if v is None else v for v in vals], dtype=np.float64)
        elif all(isinstance(v, (bool, np.bool_)) for v in vals):
            arr = np.array(vals, dtype=bool)
        elif all(isinstance(v, (int, float)) for v in vals):
            arr = np.array(vals)
        else:
            arr = np.empty(len(vals), dtype=object)
            arr[:] = vals
        out[key] = arr
        out["_" + key] = mask
    return out


class VectorEnv(gym.vector.VectorEnv):
    """``n`` :class:`ObjectNavEnv` environments of one setting, stepped together in Rust.

    Each ``step`` releases the GIL and steps every house on ``threads`` worker threads (by
    default ``min(n, cores)``); observations come back as one array per key with a leading
    ``n``, moved out of the Rust buffers without a copy. Autoreset is Gymnasium 1.x's
    next-step mode: the step after an episode ends ignores that environment's action and
    returns the next episode's first observation, reward 0, neither flag set.
    ``reset(seed=s)`` seeds environment ``i`` with ``s + i``, so environment ``i`` runs
    exactly what ``ObjectNavEnv(...).reset(seed=s + i)`` runs. The other arguments are
    :class:`ObjectNavEnv`'s.
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        n: int,
        episodes: "Optional[str | os.PathLike[str]]" = None,
        split: Optional[str] = None,
        house_size: str = "default",
        semantics: str = "ground-truth",
        camera: Tuple[int, int] = (160, 120),
        max_steps: int = 500,
        *,
        threads: Optional[int] = None,
        segmentation_weights: "Optional[str | os.PathLike[str]]" = None,
        egomap: bool = True,
        stop_checker: bool = False,
        categories: Optional[Sequence[str]] = None,
        actions: str = "sparse",
        render_mode: Optional[str] = "rgb_array",
    ) -> None:
        n = operator.index(n)
        self._core = _sscnav.CoreVecEnv(
            n,
            threads=threads,
            **_settings(
                episodes=episodes,
                split=split,
                house_size=house_size,
                semantics=semantics,
                segmentation_weights=segmentation_weights,
                camera=camera,
                max_steps=max_steps,
                egomap=egomap,
                stop_checker=stop_checker,
                categories=categories,
                actions=actions,
            ),
        )
        w, h, cells = self._core.dims
        self.num_envs = n
        self.single_observation_space = observation_space(w, h, cells)
        self._num_actions, self.stop_action = self._core.actions
        self.single_action_space = spaces.Discrete(self._num_actions)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.render_mode = render_mode
        self._seeded = False

    def reset(
        self,
        *,
        seed: Optional[Union[int, Sequence[Optional[int]]]] = None,
        options: Optional[Dict[str, Any]] = None,
    ) -> Tuple[Dict[str, np.ndarray], Dict[str, np.ndarray]]:
        """Reset every environment: ``(observations, infos)``.

        ``seed``: an int ``s`` (environment ``i`` gets ``s + i``), a list of ``n`` seeds, or
        ``None`` (continue each environment's stream; fresh entropy on the first reset).
        """
        if options:
            raise ValueError("VectorEnv.reset takes no options")
        if isinstance(seed, (int, np.integer)):
            seeds: List[Optional[int]] = [int(seed) + i for i in range(self.num_envs)]
        elif seed is None:
            if self._seeded:
                seeds = [None] * self.num_envs
            else:
                state = np.random.SeedSequence().generate_state(self.num_envs, np.uint64)
                seeds = [int(s) >> 1 for s in state]
        else:
            seeds = [None if s is None else operator.index(s) for s in seed]
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} environments")
        super().reset(seed=seeds[0] if isinstance(seeds[0], int) else None)
        obs, infos = self._core.reset(seeds)
        self._seeded = True
        return obs, _stack_infos(infos)

    def step(
        self, actions: Any
    ) -> Tuple[Dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, Dict[str, np.ndarray]]:
        """One action per environment (shape ``(n,)`` ints): observations, rewards,
        terminations, truncations, infos (``infos["autoreset"]`` marks the environments
        that started a new episode instead of acting)."""
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            raise ValueError(
                f"actions has shape {a.shape}: expected ({self.num_envs},), one int per environment"
            )
        if not np.issubdtype(a.dtype, np.integer):
            raise TypeError(f"actions are {a.dtype}: expected ints in 0..{self._num_actions}")
        obs, rew, term, trunc, infos, reset = self._core.step(np.ascontiguousarray(a, dtype=np.int64))
        info = _stack_infos(infos)
        info["autoreset"] = reset
        info["_autoreset"] = np.ones(self.num_envs, dtype=bool)
        return obs, rew, term, trunc, info

    def render(self) -> Optional[np.ndarray]:
        """Every environment's colour frame, ``n x height x width x 3`` uint8."""
        if self.render_mode is None:
            return None
        return self._core.rgb()

    def close_extras(self, **kwargs: Any) -> None:
        """Free every environment; later calls raise ``RuntimeError``."""
        self._core.close()
