"""Type stubs for the compiled core (``carom._core``). Private: use :func:`carom.impact`."""

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "_after_fork",
    "default_threads",
    "draw",
    "fused",
    "impact_direct",
    "impact_map_direct",
    "impact_reduce_direct",
    "impact_f32",
    "impact_f64",
    "impact_into_f32",
    "impact_into_f64",
    "impact_map_f32",
    "impact_map_f64",
    "impact_reduce",
    "merge_moments",
    "overlapping",
    "reduce",
    "release_buffers",
    "simd_config",
    "simulate",
    "tally",
]

_F64 = NDArray[np.float64]
_F32 = NDArray[np.float32]
_U8 = NDArray[np.uint8]
_U64 = NDArray[np.uint64]

def impact_f64(
    v: _F64,
    normal: _F64,
    mass: _F64,
    dense: bool,
    bilateral: _F64 | None,
    restitution: _F64,
    method: str,
    precision: str,
    admissible_tol: float,
    threads: int,
    outputs: tuple[bool, bool, bool, bool],
) -> tuple[_F64, _F64, _F64, _F64, _U8, _F64, _F64]: ...
def impact_f32(
    v: _F32,
    normal: _F32,
    mass: _F32,
    dense: bool,
    bilateral: _F32 | None,
    restitution: _F32,
    method: str,
    precision: str,
    admissible_tol: float,
    threads: int,
    outputs: tuple[bool, bool, bool, bool],
) -> tuple[_F32, _F32, _F32, _F32, _U8, _F32, _F32]: ...
def impact_map_f64(
    normal: _F64,
    mass: _F64,
    dense: bool,
    bilateral: _F64 | None,
    restitution: _F64,
    threads: int,
) -> tuple[_F64, _U8]: ...
def impact_map_f32(
    normal: _F32,
    mass: _F32,
    dense: bool,
    bilateral: _F32 | None,
    restitution: _F32,
    threads: int,
) -> tuple[_F32, _U8]: ...
def _after_fork() -> None: ...
def default_threads() -> int: ...
def release_buffers() -> int: ...
def overlapping(arrays: list[np.ndarray]) -> list[tuple[int, int]]: ...
def impact_direct(
    v: ArrayLike,
    normal: ArrayLike,
    mass: ArrayLike | None,
    mass_matrix: ArrayLike | None,
    bilateral: ArrayLike | None,
    restitution: ArrayLike,
    method_name: object,
    precision_name: object,
    threads: object,
    admissible_tol: object,
    outputs: tuple[bool, bool, bool, bool],
    out: tuple[object, ...] | None,
) -> tuple[object, ...] | None: ...
def impact_map_direct(
    normal: ArrayLike,
    mass: ArrayLike | None,
    mass_matrix: ArrayLike | None,
    bilateral: ArrayLike | None,
    restitution: ArrayLike,
    threads: object,
) -> tuple[np.ndarray, _U8] | None: ...
def impact_into_f64(
    v: _F64,
    normal: _F64,
    mass: _F64,
    dense: bool,
    bilateral: _F64 | None,
    restitution: _F64,
    method: str,
    precision: str,
    admissible_tol: float,
    threads: int,
    out: tuple[_F64, _F64 | None, _F64, _F64 | None, _U8, _F64 | None, _F64 | None],
) -> None: ...
def impact_into_f32(
    v: _F32,
    normal: _F32,
    mass: _F32,
    dense: bool,
    bilateral: _F32 | None,
    restitution: _F32,
    method: str,
    precision: str,
    admissible_tol: float,
    threads: int,
    out: tuple[_F32, _F32 | None, _F32, _F32 | None, _U8, _F32 | None, _F32 | None],
) -> None: ...
def simd_config() -> dict[str, object]: ...
def simulate(
    q: _F64,
    v: _F64,
    mass: _F64,
    dense: bool,
    bilateral: _F64 | None,
    acceleration: _F64 | None,
    constraints: list[tuple[str, list[int], list[int], _F64, _F64]],
    t_final: _F64 | None,
    max_events: int | None,
    log: bool,
    states: bool,
    threads: int,
) -> dict[str, np.ndarray]: ...
def reduce(
    x: _F64, status: _U8 | None, edges: _F64 | None, threads: int
) -> dict[str, np.ndarray]: ...
def tally(codes: _U8) -> np.ndarray: ...
def merge_moments(
    run: tuple[_U64, _U64, _F64, _F64, _F64, _F64], part: dict[str, np.ndarray]
) -> None: ...

_Law = tuple[str, list[list[float]], list[list[int]]]
_Sampler = tuple[
    int, int, _Law, _Law, bool, _Law, _Law, list[float] | None, str, list[float] | None
]

def draw(spec: _Sampler, key: tuple[int, int], start: int, n: int) -> dict[str, np.ndarray]: ...
def impact_reduce(
    v: _F64,
    normal: _F64,
    mass: _F64,
    dense: bool,
    bilateral: _F64 | None,
    restitution: _F64,
    method: str,
    precision: str,
    admissible_tol: float,
    threads: int,
    edges: list[list[float] | None],
) -> tuple[list[dict[str, np.ndarray]], np.ndarray]: ...
def impact_reduce_direct(
    v: ArrayLike,
    normal: ArrayLike,
    mass: ArrayLike | None,
    mass_matrix: ArrayLike | None,
    bilateral: ArrayLike | None,
    restitution: ArrayLike,
    admissible_tol: float | None,
    size: int,
    threads: int,
    edges: list[list[float] | None],
) -> tuple[list[dict[str, np.ndarray]], np.ndarray] | None: ...
def fused(
    spec: _Sampler,
    key: tuple[int, int],
    start: int,
    n: int,
    edges: list[list[float] | None],
    threads: int,
) -> tuple[list[dict[str, np.ndarray]], np.ndarray]: ...
