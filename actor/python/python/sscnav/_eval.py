"""The project's evaluator on a Python policy (see :func:`evaluate`)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Optional, Tuple

from . import _sscnav


@dataclass(frozen=True)
class EvalResult:
    """What :func:`evaluate` wrote, summarised.

    ``table_md`` / ``table_csv`` are the contents of ``out/table.md`` / ``out/table.csv``
    (success / SPL per category and on average, bootstrap 95 % intervals).
    """

    agent: str
    episodes: int
    resumed: int
    success: float
    spl: float
    table_md: str
    table_csv: str
    row_md: str
    out: str


def side_by_side(results: "list[EvalResult]") -> str:
    """The rows of several evaluations in one markdown table (``actor demo``'s format:
    success / SPL per category, the average with its bootstrap 95 % interval, episodes)."""
    if not results:
        raise ValueError("side_by_side needs at least one EvalResult")
    lines = results[0].row_md.splitlines()[:2]
    for r in results:
        lines.append(r.row_md.splitlines()[2])
    return "\n".join(lines) + "\n"


def evaluate(
    policy: Any,
    *,
    episodes: "str | os.PathLike[str]",
    out: "str | os.PathLike[str]",
    limit: Optional[int] = None,
    seed: int = 0,
    camera: Tuple[int, int] = (160, 120),
    max_steps: int = 500,
    jobs: int = 1,
    semantics: str = "ground-truth",
    segmentation_weights: "Optional[str | os.PathLike[str]]" = None,
    name: Optional[str] = None,
    egomap: bool = True,
    progress: bool = False,
    actions: str = "sparse",
) -> EvalResult:
    """Evaluate ``policy`` on every episode of ``episodes`` (the first ``limit``) into ``out``.

    The same evaluator as ``actor eval``: every episode checked against its house first, the
    project's stop checker run every step (it ends an episode when it sees the target within
    1 m), ``out/results.jsonl`` one line per episode (resumable: episodes already there are
    skipped), ``out/eval.json`` the setting, ``out/table.md`` and ``out/table.csv``.

    ``policy`` is an :mod:`sscnav.agents` handle (run in Rust, ``jobs`` worker threads), or a
    Python object: ``policy.act(obs)`` if it has ``act``, else ``policy(obs)``, given the same
    observation dict :class:`ObjectNavEnv` returns and returning an int action in ``0..9``;
    ``policy.reset(start)`` is called at each episode's start if it exists, with ``start`` a
    dict (``episode_id``, ``goal``, ``objectgoal``, ``seed``: the episode's seed for the
    policy's random choices). ``actions`` is the policy's action space, as
    :class:`ObjectNavEnv`'s (``"sparse"`` or ``"spatial"``). Its name in the table is ``name``, else ``policy.name``, else
    ``"python"``. A Python policy runs with ``jobs=1``.

    Raises ``FileNotFoundError`` (no episode file), ``ValueError`` (bad settings, a bad
    episode, an ``out`` holding another evaluation), ``TypeError`` (a policy that is not
    callable), ``RuntimeError`` with the policy's own exception as its ``__cause__`` when the
    policy raised or returned a bad action.
    """
    d = _sscnav.evaluate(
        policy,
        episodes=os.fspath(episodes),
        out=os.fspath(out),
        limit=limit,
        seed=seed,
        camera=tuple(camera),
        max_steps=max_steps,
        jobs=jobs,
        semantics=semantics,
        segmentation_weights=None if segmentation_weights is None else os.fspath(segmentation_weights),
        name=name,
        egomap=egomap,
        progress=progress,
        actions=actions,
    )
    return EvalResult(out=os.fspath(out), **d)
