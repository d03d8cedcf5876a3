"""Build and call ``msw_ref.c``, the base MSW loop in plain C, on playmap's prepared inputs.

``msw_ref`` takes exactly the arguments of :func:`playmap.kernels.msw.run_msw` (the
:class:`~playmap.physics.model.KernelInputs` of ``prepare`` plus zeroed buffers and outputs),
so :meth:`RefKernel.run` mirrors :func:`playmap.simulate.run_kernel` and the two can be compared
sample for sample and timed on the same workload. Base model only (hyperbolic law, no effects,
recording on); other inputs return :data:`STATUS_UNSUPPORTED`.

    from msw_ref import build, RefKernel        # benchmarks/reference_c on sys.path
    kernel = RefKernel(build())                 # None from build() if there is no compiler
    status, out = kernel.run(prepare(config))
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from playmap.simulate import kernel_arguments  # the same arguments run_kernel passes

__all__ = ["RefKernel", "build", "compiler", "kernel_arguments"]

SOURCE = Path(__file__).with_name("msw_ref.c")
#: -O3 -march=native as the issue asks. -ffp-contract=off keeps gcc from fusing a*b+c into an
#: FMA (numba does not fuse without fastmath), so the C loop does the kernel's arithmetic and
#: its results match bit for bit; -fno-math-errno only drops errno bookkeeping around sqrt
#: (numba's sqrt has none). Neither changes a value.
FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-math-errno")
STATUS_NONFINITE = -1
STATUS_UNSUPPORTED = -2
N_ARRAYS = 25  # run_msw's array arguments (z0 is the one scalar)
_DTYPES = {3: np.int64, 23: np.int8}  # by position in run_msw's arguments; others float64


def compiler() -> str | None:
    """The C compiler to use: ``$CC``, else ``gcc``, else ``cc``; ``None`` if there is none."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def build(outdir: str | Path | None = None, flags: tuple[str, ...] = FLAGS) -> Path | None:
    """Compile ``msw_ref.c`` into a shared library in ``outdir`` (default: a new temp dir).

    Returns the library's path, or ``None`` if no C compiler exists. Raises
    ``subprocess.CalledProcessError`` if compilation fails.
    """
    cc = compiler()
    if cc is None:
        return None
    outdir = Path(outdir) if outdir is not None else Path(tempfile.mkdtemp(prefix="msw_ref-"))
    outdir.mkdir(parents=True, exist_ok=True)
    tag = hashlib.sha256((SOURCE.read_text() + " ".join(flags)).encode()).hexdigest()[:12]
    lib = outdir / f"libmsw_ref-{tag}.so"
    if not lib.exists():
        cmd = [cc, *flags, "-shared", "-fPIC", "-o", str(lib), str(SOURCE), "-lm"]
        subprocess.run(cmd, check=True, capture_output=True, text=True)
    return lib


class RefKernel:
    """The compiled C loop, called like :func:`playmap.simulate.run_kernel`."""

    def __init__(self, library: str | Path) -> None:
        self.library = Path(library)
        self._lib = ctypes.CDLL(str(self.library))
        fn = self._lib.msw_ref
        fn.restype = ctypes.c_int64
        fn.argtypes = [ctypes.c_int64, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double] + [
            ctypes.c_void_p
        ] * (N_ARRAYS - 2)
        self._fn = fn
        self.seconds = 0.0  # time spent inside the C call (summed over calls)

    def pointers(self, args: list[Any]) -> list[Any]:
        """The C call's arguments for ``run_msw``'s ``args``: the sample count, then pointers."""
        ptrs: list[Any] = [int(args[0].shape[0])]
        for i, arr in enumerate(args):
            if i == 2:
                ptrs.append(float(arr))  # z0
                continue
            want = _DTYPES.get(i, np.float64)
            if arr.dtype != want or not arr.flags.c_contiguous:
                raise TypeError(f"argument {i}: need a contiguous {np.dtype(want)} array")
            ptrs.append(arr.ctypes.data)
        return ptrs

    def call(self, args: list[Any]) -> int:
        """Run the C loop on ``run_msw``'s arguments (filled in place); returns the status.

        ``args`` must stay alive during the call (the C side only sees their pointers). The
        time spent inside the call is added to :attr:`seconds`.
        """
        ptrs = self.pointers(args)
        start = time.perf_counter()
        status = self._fn(*ptrs)
        self.seconds += time.perf_counter() - start
        return int(status)

    def run(self, inputs: Any) -> tuple[int, dict[str, np.ndarray]]:
        """Allocate and run the C loop; returns ``(status, outputs)`` as ``run_kernel`` does."""
        args, out = kernel_arguments(inputs)
        return self.call(args), out
