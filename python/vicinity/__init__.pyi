# Type stubs for editors and type checkers; tests/test_vicinity.py checks that every function
# here has the parameters, in order and with the defaults, that the code gives it.
from os import PathLike
from typing import Any, Callable, Literal, Sequence, TypedDict, overload

import numpy as np
import numpy.typing as npt

__version__: str

Axes = Literal["zyx", "xyz"]
Backend = Literal["auto", "cpu", "gpu"]
Occlusion = Literal["partial", "binary"]

class Codes(TypedDict):
    """A NIfTI input's qform and sform codes (1 scanner, 2 aligned, 3 Talairach, 4 MNI152, …)."""

    qform: int
    sform: int

class Geometry(TypedDict, total=False):
    """Where a volume lies (see the module's docs): axes (the array's index order), spacing
    (sx, sy, sz), origin (of voxel 0), direction (the world directions of the x, y, z index
    axes), space (the world frame; None or left out: LPS) and codes (a NIfTI input's)."""

    axes: Axes
    spacing: tuple[float, float, float]
    origin: tuple[float, float, float]
    direction: Sequence[Sequence[float]]
    space: str | None
    codes: Codes | None


@overload
def compute(
    volume: npt.ArrayLike,
    spacing: Sequence[float] | None = None,
    radius: float = 100,
    radius_mm: float | None = None,
    directions: int = 642,
    occlusion: Occlusion = "partial",
    step_heuristic: bool = True,
    backend: Backend = "auto",
    iso: float | Sequence[float] | None = None,
    progress: bool | Callable[[int, int], object] = False,
    axes: Axes | None = None,
    geometry: Geometry | None = None,
) -> npt.NDArray[np.float32]: ...
@overload
def compute(
    volume: Any,  # SimpleITK.Image or a nibabel spatial image: the same kind comes back
    spacing: None = None,
    radius: float = 100,
    radius_mm: float | None = None,
    directions: int = 642,
    occlusion: Occlusion = "partial",
    step_heuristic: bool = True,
    backend: Backend = "auto",
    iso: float | Sequence[float] | None = None,
    progress: bool | Callable[[int, int], object] = False,
    axes: None = None,
    geometry: None = None,
) -> Any: ...
def light_at(
    volume: Any,
    light: Any,
    iso: float,
    points: npt.ArrayLike,
    spacing: Sequence[float] | None = None,
    axes: Axes | None = None,
    geometry: Geometry | None = None,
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
    axes: Axes | None = None,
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
