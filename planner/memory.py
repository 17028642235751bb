"""Fresh memory for a large array that is written in full: faulted in at once.

A large numpy array is a fresh anonymous mapping: each page costs a page fault when it is
first written. On the VMs this runs on (a gVisor sandbox, memory reclaimed a few seconds
after it is freed) that is a large part of what the planner's per-pair arrays cost
(bench_planner.md; 800 MB filled after a pause, load 4): 4.5-7.4 s wall with numpy's default
advice on them (`MADV_HUGEPAGE`), 1.4-1.8 s without it, 0.7-0.9 s without it and populated by
one `madvise(MADV_POPULATE_WRITE)` (Linux >= 5.14) first (`empty`: the selection's copy of the
pair keys, grid16 0.8 GB). Not everywhere: small pages cost TLB misses where an array is
written or read at random (a scatter of 25M values into a warm 800 MB array: 0.125 s in huge
pages, 0.275 s in small ones; grid16's clustering, whose counting sort scatters 202M pairs,
took 1-3 s more with its arrays in small pages), and the reduced segments populated in 16 MB
steps while the visibility threads ran made that stage 4-5 s slower on an idle machine. Where
the call is not available (older kernels, not Linux) the array is left as it is: the same
values, only slower. Arrays written and read in order are cheapest in small pages faulted in
as written (`empty(..., fault_in=False)`: grid16's reduced pairs, 1 GB) and grown in place
(`resized`: remapped by the allocator, neither copied nor zero-filled).
"""

from __future__ import annotations

import ctypes
import functools
import mmap
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np

MADV_POPULATE_WRITE = 23  # Linux >= 5.14: fault the range in, writable, in one call
POPULATE_MIN_BYTES = 1 << 24  # smaller arrays: no call (glibc reuses their pages anyway)


@functools.cache
def _madvise() -> Callable[[int, int, int], int] | None:
    """libc's madvise(addr, length, advice), or None where there is none (not Linux)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        f = ctypes.CDLL(None, use_errno=True).madvise
    except (OSError, AttributeError):  # pragma: no cover - no libc symbol
        return None
    f.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    f.restype = ctypes.c_int
    return f


def populate(
    a: np.ndarray, start: int = 0, stop: int | None = None, min_bytes: int = POPULATE_MIN_BYTES
) -> np.ndarray:
    """`a` (contiguous), with the pages of its elements start:stop (default all) faulted in,
    writable, by one call: the whole pages inside that range (the partial pages at its ends
    fault in when written). Values unchanged; nothing done for less than `min_bytes` or
    where the call fails (an older kernel)."""
    stop = a.size if stop is None else min(stop, a.size)
    nbytes = (stop - start) * a.itemsize
    f = _madvise()
    if f is None or nbytes <= 0 or nbytes < min_bytes or not a.flags.c_contiguous:
        return a
    page = mmap.PAGESIZE
    first = a.ctypes.data + start * a.itemsize
    lo = -(-first // page) * page
    hi = (first + nbytes) // page * page
    if hi > lo:
        f(lo, hi - lo, MADV_POPULATE_WRITE)  # -1 (EINVAL before Linux 5.14): as it was
    return a


def empty(n: int, dtype: type[np.generic] | np.dtype, fault_in: bool = True) -> np.ndarray:
    """np.empty(n, dtype) in small pages (without numpy's huge-page advice), its pages
    faulted in at once (`populate`) with `fault_in`, else as they are written: for an array
    that is written in full and read in runs."""
    with _huge_page_advice(False):
        a = np.empty(n, dtype=dtype)
    return populate(a) if fault_in else a


class Prefaulted:
    """np.empty(n, dtype) in small pages whose pages a background thread faults in
    (`populate`, in steps of `STEP_BYTES`: the address space is not held for long), for an
    array needed later while the process computes on one core (the other core pays the page
    faults: grid16's selection copy of the pair keys, 0.8 GB, faulted in during the
    clustering's counting sort). `take` waits for the thread and hands the array out once."""

    STEP_BYTES = 1 << 26

    def __init__(self, n: int, dtype: type[np.generic] | np.dtype) -> None:
        self._a: np.ndarray | None = empty(n, dtype, fault_in=False)
        self._thread = threading.Thread(target=self._fault_in, args=(self._a,), daemon=True)
        self._thread.start()

    @classmethod
    def _fault_in(cls, a: np.ndarray) -> None:
        step = max(cls.STEP_BYTES // a.itemsize, 1)
        for start in range(0, a.size, step):  # ctypes releases the GIL in each call
            populate(a, start, start + step)

    def take(self, n: int, dtype: type[np.generic] | np.dtype) -> np.ndarray:
        """The array, faulted in, if it is (n,) `dtype` and not yet taken; else a new one
        (`empty`). Its values are not defined."""
        self._thread.join()
        a, self._a = self._a, None
        if a is None or a.shape != (n,) or a.dtype != np.dtype(dtype):
            return empty(n, dtype)
        return a


def resized(a: np.ndarray, n: int) -> np.ndarray:
    """`a` (1-D, owning its data, no view of it in use) resized in place to n elements, the
    first min(n, len(a)) kept, the others not written: glibc's realloc moves a large block by
    remapping its pages (`mremap`), no copy and no page touched, and numpy zero-fills the new
    elements only of a writeable array, so `a` is made read-only for the call. The caller must
    write every new element before reading it (their values are not defined)."""
    a.flags.writeable = False
    try:
        a.resize(n, refcheck=False)  # refcheck: no other reference may exist (the caller's word)
    finally:
        a.flags.writeable = True
    return a


@contextmanager
def _huge_page_advice(on: bool) -> Iterator[None]:
    """Within: numpy's huge-page advice on its large arrays `on` (restored on exit;
    process-wide while inside: numpy has one setting)."""
    try:
        from numpy._core import multiarray  # numpy >= 2
    except ImportError:  # pragma: no cover - numpy 1.26
        from numpy.core import multiarray  # type: ignore[no-redef]
    setter = getattr(multiarray, "_set_madvise_hugepage", None)
    if setter is None:  # pragma: no cover - not in this numpy
        yield
        return
    before = setter(on)
    try:
        yield
    finally:
        setter(before)
