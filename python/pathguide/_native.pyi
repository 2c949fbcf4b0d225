"""Type stubs of the native module ``pathguide._native`` (see the ``pathguide`` package)."""

import os
from typing import Any, Dict, List, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

PathLike = Union[str, "os.PathLike[str]"]
OptionValue = Union[bool, int, float, str]
ImageLike = Union[npt.ArrayLike, PathLike]

__version__: str
#: Keys of ``RenderResult.stats``, the same as ``pathguide render --stats`` JSON, in order.
STATS_KEYS: Tuple[str, ...]
#: Names ``render(integrator=...)`` accepts.
INTEGRATORS: Tuple[str, ...]
#: The definitions of relMSE, trimmed and noise-corrected relMSE, in words.
RELMSE_DEFINITION: str

def integrators() -> List[Dict[str, Any]]:
    """The renderer's integrator registry: per integrator ``name``, ``summary``, ``learns``,
    ``cache``, ``inspectable``, ``benched_by_default`` and ``options`` (dicts of ``name``,
    ``default``, ``doc``)."""
    ...

class PathguideError(RuntimeError):
    """An error reported by the renderer (its one-line message, with file and line)."""

class Scene:
    """A loaded Mitsuba 3 scene."""

    def __init__(
        self,
        path: PathLike,
        defines: Optional[Dict[str, OptionValue]] = None,
        resolution: Optional[Tuple[int, int]] = None,
    ) -> None: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def path(self) -> str: ...
    @property
    def spp(self) -> int: ...
    @property
    def integrator(self) -> str: ...
    @property
    def load_seconds(self) -> float: ...
    @property
    def defines(self) -> Dict[str, str]: ...
    @property
    def resolution(self) -> Optional[Tuple[int, int]]: ...

class RenderResult:
    """The result of :func:`render`."""

    @property
    def image(self) -> npt.NDArray[np.float32]: ...
    @property
    def variance(self) -> npt.NDArray[np.float32]: ...
    @property
    def stats(self) -> Dict[str, Any]: ...
    @property
    def spp(self) -> int: ...

class Guiding:
    """A learnt guiding distribution, from :func:`train`."""

    @property
    def integrator(self) -> str: ...
    def save(self, path: PathLike) -> None: ...
    def pdf(
        self, position: npt.ArrayLike, normal: npt.ArrayLike, directions: npt.ArrayLike
    ) -> npt.NDArray[np.float32]: ...
    def sample(
        self, position: npt.ArrayLike, normal: npt.ArrayLike, count: int, seed: int = 0
    ) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
    def records(self) -> Dict[str, npt.NDArray[np.float32]]: ...
    def inspect(
        self,
        pixel: Tuple[int, int],
        truth_spp: int = 256,
        disk_size: int = 64,
        latlong: Tuple[int, int] = (128, 64),
        seed: int = 0,
        threads: Optional[int] = None,
    ) -> Dict[str, Any]: ...

def render(
    scene: Union[Scene, PathLike],
    integrator: Optional[str] = "product",
    spp: Optional[int] = None,
    time: Optional[float] = None,
    seed: int = 0,
    threads: Optional[int] = None,
    load_guiding: Optional[PathLike] = None,
    save_guiding: Optional[PathLike] = None,
    chunks: Optional[int] = None,
    **options: OptionValue,
) -> RenderResult: ...

# Internals of pathguide.distributed.
def _sample_passes(
    scene: Union[Scene, PathLike],
    integrator: Optional[str],
    spp: Optional[int],
    chunks: Optional[int] = None,
    load_guiding: Optional[PathLike] = None,
    **options: OptionValue,
) -> List[Tuple[int, int]]: ...
def _render_chunk(
    scene: Union[Scene, PathLike],
    integrator: Optional[str],
    first: int,
    spp: int,
    seed: int = 0,
    threads: Optional[int] = None,
    load_guiding: Optional[PathLike] = None,
    **options: OptionValue,
) -> Tuple[bytes, Dict[str, Any]]: ...

class _FilmSum:
    def __init__(self) -> None: ...
    def add(self, film: bytes) -> None: ...
    @property
    def merged(self) -> int: ...
    def result(self, stats: Dict[str, Any], spp: int) -> RenderResult: ...
def train(
    scene: Union[Scene, PathLike],
    integrator: Optional[str] = "product",
    spp: Optional[int] = None,
    time: Optional[float] = None,
    seed: int = 0,
    threads: Optional[int] = None,
    load_guiding: Optional[PathLike] = None,
    **options: OptionValue,
) -> Guiding: ...
def relmse(
    test: ImageLike,
    reference: ImageLike,
    trimmed: bool = False,
    halves: Optional[Tuple[ImageLike, ImageLike]] = None,
) -> float: ...
def compare(
    test: ImageLike,
    reference: ImageLike,
    halves: Optional[Tuple[ImageLike, ImageLike]] = None,
) -> Dict[str, Any]: ...
def read_exr(path: PathLike) -> npt.NDArray[np.float32]: ...
def write_exr(path: PathLike, array: npt.ArrayLike) -> None: ...
