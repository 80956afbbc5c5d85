"""sscnav: the sscnav-rs world from Python.

Gymnasium environments over the procedurally generated houses (ObjectNav as the SSCNav paper
defines it), stepped in Rust, and the project's own evaluator (``actor eval``) on any Python
policy, so a Python agent gets a row in the same table as frontier exploration and SSCNav.

- :class:`ObjectNavEnv`: one house at a time, a ``gymnasium.Env``.
- :class:`VectorEnv`: ``n`` houses stepped on Rust threads with the GIL released, a
  ``gymnasium.vector.VectorEnv`` with Gymnasium 1.x next-step autoreset.
- :func:`evaluate`: ``results.jsonl`` / ``table.md`` / ``table.csv`` exactly as ``actor eval``
  writes them.
- :mod:`sscnav.agents`: handles of the project's Rust agents (``Frontier``, ``Random``,
  ``Oracle``) for :func:`evaluate`.

Actions (``Discrete(9)``): ``k`` in ``0..8`` turns right ``k * 45`` degrees and moves forward
0.25 m (the /SA action set of the paper); ``8`` stops and asks for success.
"""

from ._envs import ObjectNavEnv, VectorEnv, observation_space
from ._eval import EvalResult, evaluate, side_by_side
from ._sscnav import NUM_ACTIONS, STOP, TARGET_CHANNELS, TARGETS
from . import agents

__all__ = [
    "ObjectNavEnv",
    "VectorEnv",
    "observation_space",
    "evaluate",
    "EvalResult",
    "side_by_side",
    "agents",
    "NUM_ACTIONS",
    "STOP",
    "TARGETS",
    "TARGET_CHANNELS",
]

try:  # gym.make("sscnav/ObjectNav-v0", episodes=...)
    import gymnasium as _gym

    _gym.register(id="sscnav/ObjectNav-v0", entry_point="sscnav._envs:ObjectNavEnv")
except Exception:  # already registered (module reloaded)
    pass
