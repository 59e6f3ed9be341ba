# Type stubs for vicinity.dask (checked against the code by tests/test_vicinity.py).
from typing import Any, Sequence

from . import Axes, Backend, Occlusion

def compute(
    array: Any,
    spacing: Sequence[float] = (1.0, 1.0, 1.0),
    radius: float = 100,
    radius_mm: float | None = None,
    directions: int = 642,
    occlusion: Occlusion = "partial",
    step_heuristic: bool = True,
    backend: Backend = "cpu",
    iso: float | Sequence[float] | None = None,
    shards: int = 1,
    axes: Axes | None = None,
) -> Any: ...
