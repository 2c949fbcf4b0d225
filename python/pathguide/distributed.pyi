"""Type stubs of ``pathguide.distributed`` (rendering on a Ray cluster; docs/DISTRIBUTED.md)."""

from typing import Optional, Sequence, Union

from ._native import OptionValue, PathguideError, PathLike, RenderResult, Scene

LEARNING: Sequence[str]

class DistributedError(PathguideError):
    worker: Optional[str]
    detail: Optional[str]
    def __init__(self, message: str, worker: Optional[str] = None, detail: Optional[str] = None) -> None: ...

def render(
    scene: Union[Scene, PathLike],
    integrator: str = "product",
    spp: Optional[int] = None,
    seed: int = 0,
    chunks: Optional[int] = None,
    address: Optional[str] = None,
    load_guiding: Optional[PathLike] = None,
    save_guiding: Optional[PathLike] = None,
    cpus_per_task: int = 1,
    train_spp: Optional[int] = None,
    num_cpus: Optional[int] = None,
    max_retries: int = 3,
    timeout: Optional[float] = None,
    progress: Optional[bool] = None,
    **options: OptionValue,
) -> RenderResult: ...
def main(argv: Optional[Sequence[str]] = None) -> int: ...
