"""The compiled path of the input kernel: ``_sums.c``, built at install time, loaded with ctypes.

The library computes, per agent, what :func:`ftrc_core.kernels.reference_sums`
computes (gather, differences, rules (a) and (c), a sorting network, the
trim, the ascending sequential sum), so it gives the reference's sums, up
to the sign of a zero that rule (e) removes (``_sums.c`` and
:mod:`ftrc_core.kernels` say why); ``tests/test_compiled_kernel.py`` checks
it against the reference on random, non-finite, huge, equal and signed-zero
inputs.  It is used by banks of at least :data:`COMPILED_MIN_AGENTS` agents
(the simulator, the batch simulator, large agent hosts); smaller banks (an
agent node is a bank of 1) use the numpy paths, which need nothing built.

``$FTRC_KERNEL`` chooses: ``numpy`` never uses the library, ``compiled``
requires it (an error if it is missing or stale), unset or ``auto`` uses it
where it is built and current.  The library is current when the SHA-256
compiled into it is that of the ``_sums.c`` beside it: an edited source
with an old library is noticed (a warning, and the numpy paths) instead of
running old code.
"""

from __future__ import annotations

import importlib.machinery
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .gfunctions import GFunction, PolynomialG
from .networks import Network

#: Fewest agents in a bank for the compiled path (smaller banks keep the numpy reference paths).
COMPILED_MIN_AGENTS = 512
#: The environment variable that chooses the kernel: ``auto`` (default), ``numpy`` or ``compiled``.
KERNEL_ENV = 'FTRC_KERNEL'
#: The calling convention of ``ftrc_gathered_sums`` this module speaks (``ftrc_sums_abi`` in ``_sums.c``).
ABI = 1
#: ``mode`` of :meth:`CompiledSums.sums`: the sums, FTRC's inputs, the sums as inputs (ARC-P, linear).
SUMS, FTRC_INPUTS, SUM_INPUTS = 0, 1, 2
_CHOICES = ('auto', 'numpy', 'compiled')

if TYPE_CHECKING:
    import ctypes


class KernelUnavailable(RuntimeError):
    """``$FTRC_KERNEL=compiled`` but the library is not built, not loadable or older than its source."""


@dataclass(frozen=True, slots=True, eq=False)
class CompiledSums:
    """The loaded library: :meth:`sums` is ``ftrc_gathered_sums`` of ``_sums.c``.

    Attributes
    ----------
    path
        The shared library.
    max_rows
        Widest column (in-degree) it accepts.
    """

    path: Path
    max_rows: int
    function: ctypes._NamedFuncPointer
    integrator: ctypes._NamedFuncPointer

    def sums(self, values: np.ndarray, indices: np.ndarray, own: np.ndarray, cut: int, network: Network,
             out: np.ndarray, dropped: np.ndarray | None, *, mode: int = SUMS, alpha: float = 1.0,
             deadband: float = 0.0) -> None:
        """``out[i]`` = agent i's input (``mode``); ``dropped[i]`` += its received values dropped.

        ``values`` (float64, contiguous), ``indices`` (d, m) int32 rows of unit
        stride, every entry a valid index of ``values`` (checked by the caller:
        :attr:`ftrc_core.kernels.GatherTable.compact`), ``own`` and ``out`` (m,)
        contiguous float64, ``dropped`` (m,) contiguous int64 or None;
        ``network`` sorts d rows.  ``mode``: :data:`SUMS` (the ascending sums
        of :func:`ftrc_core.kernels.reference_sums`), :data:`FTRC_INPUTS` or
        :data:`SUM_INPUTS` (the inputs of :func:`ftrc_core.protocol.control_inputs`
        with gain ``alpha`` and dead zone ``deadband``).  The GIL is released during the call.
        """
        width, m = indices.shape
        for name, array, dtype in (('values', values, np.float64), ('own', own, np.float64),
                                   ('out', out, np.float64), ('dropped', dropped, np.int64)):
            if array is not None and (array.dtype != dtype or not array.flags.c_contiguous):
                raise ValueError(f'{name} must be a contiguous {np.dtype(dtype)} array, got {array.dtype}')
        rows_ok = indices.size == 0 or ((m == 1 or indices.strides[1] == 4) and indices.strides[0] % 4 == 0)
        if indices.dtype != np.int32 or not rows_ok:
            raise ValueError(f'indices must be int32 with contiguous rows, got {indices.dtype} '
                             f'strides {indices.strides}')
        if own.shape != (m,) or out.shape != (m,) or (dropped is not None and dropped.shape != (m,)):
            raise ValueError(f'own, out and dropped must have shape ({m},)')
        pairs = np.asarray(network, dtype=np.int32).reshape(-1, 2)
        stride = indices.strides[0] // 4 if indices.size else 0
        status = self.function(values.ctypes.data, indices.ctypes.data, stride, own.ctypes.data, width, m,
                               cut, mode, alpha, deadband, pairs.ctypes.data, len(pairs), out.ctypes.data,
                               None if dropped is None else dropped.ctypes.data)
        if status != 0:
            raise ValueError(f'the compiled kernel refused width {width}, cut {cut}, mode {mode} or its '
                             f'network (widths 0..{self.max_rows}, 0 <= cut <= width, comparators inside '
                             'the width)')


    def integrate(self, x: np.ndarray, u: np.ndarray, factor: float, lead_first: np.ndarray,
                  wire: np.ndarray) -> None:
        """``x += u factor`` in place, then ``wire`` = the polynomial ``lead_first`` (leading coefficient
        first; empty: the identity, ``wire = x``) of the new ``x``, by Horner's rule.

        The operations of :func:`ftrc_core.bank.euler_step` and of
        :class:`ftrc_core.gfunctions.PolynomialG` (one product and one sum
        per term, no fused multiply-add), so the same bits.  All arrays
        contiguous float64, ``x``, ``u`` and ``wire`` of one shape ``(m,)``.
        """
        for name, array in (('x', x), ('u', u), ('lead_first', lead_first), ('wire', wire)):
            if array.dtype != np.float64 or not array.flags.c_contiguous or array.ndim != 1:
                raise ValueError(f'{name} must be a contiguous float64 vector, got {array.dtype} '
                                 f'{array.shape}')
        if u.shape != x.shape or wire.shape != x.shape:
            raise ValueError(f'x, u and wire must have one shape, got {x.shape}, {u.shape}, {wire.shape}')
        self.integrator(x.ctypes.data, u.ctypes.data, x.size, factor, lead_first.ctypes.data, lead_first.size,
                        wire.ctypes.data)


def library_path() -> Path | None:
    """The built library beside this module (``_sums`` + an extension suffix), None if not built."""
    here = Path(__file__).parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = here / f'_sums{suffix}'
        if candidate.is_file():
            return candidate
    return None


def load() -> CompiledSums:
    """Load the library and check it is current; :class:`KernelUnavailable` naming the reason if not."""
    import ctypes  # here, not at import: a node (a bank of 1) never loads the library
    import hashlib

    p, i, f = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
    path = library_path()
    if path is None:
        raise KernelUnavailable('the compiled kernel is not built (build it: pip install -e src/ftrc_core, '
                                'or make setup)')
    try:
        library = ctypes.CDLL(str(path))
        library.ftrc_sums_abi.restype = i
        library.ftrc_sums_max_rows.restype = i
        library.ftrc_sums_digest.restype = ctypes.c_char_p
        abi, max_rows, digest = (library.ftrc_sums_abi(), library.ftrc_sums_max_rows(),
                                 library.ftrc_sums_digest() or b'')
        function, integrator = library.ftrc_gathered_sums, library.ftrc_integrate
    except (OSError, AttributeError) as error:
        raise KernelUnavailable(f'the compiled kernel {path} does not load: {error}') from error
    if abi != ABI:
        raise KernelUnavailable(f'the compiled kernel {path} speaks ABI {abi}, this module {ABI}: rebuild it')
    source = path.with_name('_sums.c')
    if source.is_file() and hashlib.sha256(source.read_bytes()).hexdigest() != digest.decode():
        raise KernelUnavailable(f'the compiled kernel {path} is older than {source.name}: rebuild it '
                                '(pip install -e src/ftrc_core, or make setup)')
    function.restype = ctypes.c_int
    function.argtypes = [p, p, i, p, i, i, i, i, f, f, p, i, p, p]
    integrator.restype = None
    integrator.argtypes = [p, p, i, f, p, i, p]
    return CompiledSums(path, int(max_rows), function, integrator)


def choose(agents: int, width: int) -> CompiledSums | None:
    """The compiled kernel for a bank of ``agents`` with in-degree ``width``, or None (the numpy paths).

    ``$FTRC_KERNEL`` (module docstring) decides first; in ``auto`` a missing
    library gives None silently and a stale one with a warning.
    """
    choice = os.environ.get(KERNEL_ENV, '') or 'auto'
    if choice not in _CHOICES:
        raise ValueError(f'${KERNEL_ENV} must be one of {", ".join(_CHOICES)}, got {choice!r}')
    if choice == 'numpy' or (choice == 'auto' and agents < COMPILED_MIN_AGENTS):
        return None
    try:
        kernel = load()
    except KernelUnavailable as error:
        if choice == 'compiled':
            raise
        if library_path() is not None:
            warnings.warn(f'{error}; using the numpy kernel', RuntimeWarning, stacklevel=2)
        return None
    if width > kernel.max_rows:
        if choice == 'compiled':
            raise KernelUnavailable(f'the compiled kernel takes in-degrees up to {kernel.max_rows}, '
                                    f'not {width}')
        return None
    return kernel


def wire_polynomial(ftrc: bool, g: GFunction) -> np.ndarray | None:
    """The wire values' polynomial for :meth:`CompiledSums.integrate`, leading coefficient first.

    Empty when the wire is the state itself (``ftrc`` False: ARC-P and linear
    consensus send x); g's coefficients when it is a
    :class:`~ftrc_core.gfunctions.PolynomialG` (whose ``__call__`` is the same
    Horner's rule); None for any other g, which numpy evaluates.
    """
    if not ftrc:
        return np.zeros(0)
    return np.array(g.terms[::-1], dtype=np.float64) if isinstance(g, PolynomialG) else None


def kernel_name(kernel: CompiledSums | None) -> str:
    """``'compiled'`` or ``'numpy'``: which kernel a bank uses (for benchmarks and logs)."""
    return 'numpy' if kernel is None else 'compiled'


__all__ = [
    'ABI',
    'COMPILED_MIN_AGENTS',
    'FTRC_INPUTS',
    'KERNEL_ENV',
    'SUMS',
    'SUM_INPUTS',
    'CompiledSums',
    'KernelUnavailable',
    'choose',
    'kernel_name',
    'library_path',
    'load',
]
