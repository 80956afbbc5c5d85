"""Type stubs of the extension module ``sscnav._sscnav`` (the Rust half of the package)."""

from typing import Any, Dict, List, Optional, Tuple

import numpy as np

NUM_ACTIONS: int
STOP: int
TARGETS: List[str]
TARGET_CHANNELS: List[int]

class CoreEnv:
    def __init__(
        self,
        *,
        episodes: Optional[str] = ...,
        split: Optional[str] = ...,
        house_size: str = ...,
        semantics: str = ...,
        segmentation_weights: Optional[str] = ...,
        camera: Tuple[int, int] = ...,
        max_steps: int = ...,
        egomap: bool = ...,
        stop_checker: bool = ...,
        categories: Optional[List[str]] = ...,
        actions: str = ...,
    ) -> None: ...
    @property
    def dims(self) -> Tuple[int, int, int]: ...
    @property
    def actions(self) -> Tuple[int, int]: ...
    @property
    def num_episodes(self) -> int: ...
    def reset(
        self, seed: Optional[int] = ..., index: Optional[int] = ...
    ) -> Tuple[Dict[str, np.ndarray], Dict[str, Any]]: ...
    def step(
        self, action: int
    ) -> Tuple[Dict[str, np.ndarray], float, bool, bool, Dict[str, Any]]: ...
    def rgb(self) -> np.ndarray: ...
    def close(self) -> None: ...

class CoreVecEnv:
    def __init__(
        self,
        n: int,
        *,
        threads: Optional[int] = ...,
        episodes: Optional[str] = ...,
        split: Optional[str] = ...,
        house_size: str = ...,
        semantics: str = ...,
        segmentation_weights: Optional[str] = ...,
        camera: Tuple[int, int] = ...,
        max_steps: int = ...,
        egomap: bool = ...,
        stop_checker: bool = ...,
        categories: Optional[List[str]] = ...,
        actions: str = ...,
    ) -> None: ...
    @property
    def dims(self) -> Tuple[int, int, int]: ...
    @property
    def actions(self) -> Tuple[int, int]: ...
    def reset(
        self, seeds: List[Optional[int]]
    ) -> Tuple[Dict[str, np.ndarray], List[Dict[str, Any]]]: ...
    def step(
        self, actions: np.ndarray
    ) -> Tuple[
        Dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, List[Dict[str, Any]], np.ndarray
    ]: ...
    def rgb(self) -> np.ndarray: ...
    def close(self) -> None: ...

class Frontier:
    def __init__(self) -> None: ...
    @property
    def name(self) -> str: ...

class Random:
    def __init__(self) -> None: ...
    @property
    def name(self) -> str: ...

class Oracle:
    def __init__(self) -> None: ...
    @property
    def name(self) -> str: ...

def evaluate(
    policy: Any,
    *,
    episodes: str,
    out: str,
    limit: Optional[int] = ...,
    seed: int = ...,
    camera: Tuple[int, int] = ...,
    max_steps: int = ...,
    jobs: int = ...,
    semantics: str = ...,
    segmentation_weights: Optional[str] = ...,
    name: Optional[str] = ...,
    egomap: bool = ...,
    progress: bool = ...,
    actions: str = ...,
) -> Dict[str, Any]: ...
