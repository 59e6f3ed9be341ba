# Type stubs for editors and type checkers; tests/test_vicinity.py checks that every function
# here has the parameters, in order and with the defaults, that the code gives it.
from os import PathLike
from typing import Literal, Sequence, TypedDict

import numpy as np
import numpy.typing as npt

__version__: str

class Geometry(TypedDict, total=False):
    """Where a volume lies: spacing (sx, sy, sz), origin (of voxel 0), axes (the direction
    cosines of the i, j, k index axes) and space (its frame: "left-posterior-superior", …;
    None or left out: LPS)."""

    spacing: tuple[float, float, float]
    origin: tuple[float, float, float]
    axes: Sequence[Sequence[float]]
    space: str | None

Axes = Literal["zyx", "xyz"]
Backend = Literal["auto", "cpu", "gpu"]
Occlusion = Literal["partial", "binary"]

def compute(
    volume: npt.ArrayLike,
    spacing: Sequence[float] = (1.0, 1.0, 1.0),
    radius: float = 100,
    radius_mm: float | None = None,
    directions: int = 642,
    occlusion: Occlusion = "partial",
    step_heuristic: bool = True,
    backend: Backend = "auto",
    iso: float | Sequence[float] | None = None,
    progress: bool = False,
    axes: Axes | None = None,
) -> npt.NDArray[np.float32]: ...
def halo(
    spacing: Sequence[float] = (1.0, 1.0, 1.0),
    radius: float = 100,
    radius_mm: float | None = None,
    axes: Axes = "zyx",
) -> tuple[int, int, int]: ...
def compute_brick(
    block: npt.ArrayLike,
    offset: Sequence[int],
    whole: Sequence[int],
    core: tuple[slice, slice, slice],
    spacing: Sequence[float] = (1.0, 1.0, 1.0),
    radius: float = 100,
    radius_mm: float | None = None,
    directions: int = 642,
    occlusion: Occlusion = "partial",
    step_heuristic: bool = True,
    backend: Backend = "auto",
    iso: float | Sequence[float] | None = None,
    axes: Axes = "zyx",
) -> npt.NDArray[np.float32]: ...
def read(
    path: str | PathLike[str],
    axes: Axes = "zyx",
    frame: int | None = None,
    series: str | None = None,
) -> tuple[npt.NDArray[np.generic], Geometry]: ...
def write(
    path: str | PathLike[str],
    array: npt.ArrayLike,
    geometry: Geometry | None = None,
    gzip: bool = False,
    axes: Axes | None = None,
) -> None: ...
