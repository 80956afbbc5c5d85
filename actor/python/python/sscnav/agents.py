"""Handles of the project's agents, run in Rust by :func:`sscnav.evaluate` exactly as
``actor eval --agent NAME`` runs them (the same results, byte for byte).

- :class:`Frontier`: classical frontier exploration on its own allocentric semantic map.
- :class:`Random`: a uniformly random spatial action, seeded per episode.
- :class:`Oracle`: the shortest path to the closest target, then stop (privileged).
"""

from ._sscnav import Frontier, Oracle, Random

__all__ = ["Frontier", "Random", "Oracle"]
