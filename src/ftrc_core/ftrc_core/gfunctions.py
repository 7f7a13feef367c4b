"""The functions g that agents apply to their state before sending it.

The paper (Sec. II-A) requires ``g : R -> R`` strictly increasing with
domain R; its simulation (Sec. IV) uses
``g(x) = x^3/10 + x^5/1000 + x^7/10000``.  Here g is an odd polynomial with
non-negative coefficients, at least one positive: every such polynomial is
strictly increasing on R (each odd power is), and that is what a user g is
checked against.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import GFunctionError

#: The paper's g, coefficients of x^0, x^1, ..., x^7.
PAPER_COEFFICIENTS: tuple[float, ...] = (0.0, 0.0, 0.0, 0.1, 0.0, 0.001, 0.0, 0.0001)


@dataclass(frozen=True, slots=True)
class GFunction:
    """A strictly increasing odd polynomial ``g(x) = sum_k c_k x^k``.

    Parameters
    ----------
    name
        ``paper``, ``identity`` or ``polynomial``.
    coefficients
        ``c_0, c_1, ...`` (ascending powers).

    Examples
    --------
    >>> g = make_g('paper')
    >>> float(g(10.0))
    1200.0
    >>> round(float(g.inverse(g(3.7))), 12)
    3.7
    """

    name: str
    coefficients: tuple[float, ...]

    def __post_init__(self) -> None:
        check_strictly_increasing(self.coefficients)

    def __call__(self, x: np.ndarray | float) -> np.ndarray:
        """Evaluate g (vectorized, Horner's rule)."""
        values = np.asarray(x, dtype=np.float64)
        result = np.zeros_like(values)
        for c in reversed(self.coefficients):
            result = result * values + c
        return result

    def scalar(self, x: float) -> float:
        """g of one float, in plain Python: the same operations as :meth:`__call__`, bit for bit.

        The live agent evaluates g twice per tick; a numpy call on a scalar costs more
        than the arithmetic.

        >>> g = make_g('paper')
        >>> all(g.scalar(x) == float(g(x)) for x in (-7.3, 0.0, 1e-3, 12.5, 1e5))
        True
        """
        result = 0.0
        for c in reversed(self.coefficients):
            result = result * x + c
        return result

    def inverse(self, y: np.ndarray | float) -> np.ndarray:
        """Solve ``g(x) = y`` for x by vectorized bisection to machine precision.

        Used by observers to turn a received g value back into a state.
        """
        target = np.asarray(y, dtype=np.float64)
        lo = -np.ones_like(target)
        hi = np.ones_like(target)
        while np.any(self(lo) > target):
            lo = np.where(self(lo) > target, lo * 2.0, lo)
        while np.any(self(hi) < target):
            hi = np.where(self(hi) < target, hi * 2.0, hi)
        for _ in range(2100):
            mid = 0.5 * (lo + hi)
            below = self(mid) < target
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
            if np.all(hi - lo <= 4.0 * np.finfo(np.float64).eps * np.maximum(1.0, np.abs(mid))):
                break
        return 0.5 * (lo + hi)

    def describe(self) -> str:
        """Human formula, for example ``0.1 x^3 + 0.001 x^5 + 0.0001 x^7``."""
        terms = [f'{c:g} x^{k}' if k > 1 else (f'{c:g} x' if k == 1 else f'{c:g}')
                 for k, c in enumerate(self.coefficients) if c]
        return ' + '.join(terms)


def check_strictly_increasing(coefficients: Sequence[float]) -> None:
    """Refuse coefficients that do not make g strictly increasing on R.

    Accepted: an odd polynomial (all even-power coefficients, the constant
    included, are zero) with non-negative coefficients and a positive one.

    >>> check_strictly_increasing([0, 1])
    >>> check_strictly_increasing([0, 0, 1])
    Traceback (most recent call last):
    ...
    ftrc_core.errors.GFunctionError: g must be an odd polynomial: coefficient of x^2 is 1, not 0
    """
    if len(coefficients) == 0:
        raise GFunctionError('g needs at least one coefficient')
    for power, c in enumerate(coefficients):
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not np.isfinite(c):
            raise GFunctionError(f'coefficient of x^{power} must be a finite number, got {c!r}')
        if power % 2 == 0 and c != 0:
            raise GFunctionError(f'g must be an odd polynomial: coefficient of x^{power} is {c:g}, not 0')
        if c < 0:
            raise GFunctionError(
                f'g must be strictly increasing: coefficient of x^{power} is {c:g} < 0',
            )
    if not any(c > 0 for c in coefficients):
        raise GFunctionError('g must be strictly increasing: all coefficients are 0')


def make_g(spec: str | Mapping[str, object]) -> GFunction:
    """Build g from a scenario value.

    ``'paper'``, ``'identity'`` or ``{'polynomial': [c0, c1, ...]}``.

    >>> make_g({'polynomial': [0, 2, 0, 1]}).describe()
    '2 x + 1 x^3'
    """
    if spec == 'paper':
        return GFunction(name='paper', coefficients=PAPER_COEFFICIENTS)
    if spec == 'identity':
        return GFunction(name='identity', coefficients=(0.0, 1.0))
    if isinstance(spec, Mapping) and set(spec) == {'polynomial'}:
        coefficients = spec['polynomial']
        if not isinstance(coefficients, (list, tuple)):
            raise GFunctionError(f'polynomial must be a list of coefficients, got {coefficients!r}')
        check_strictly_increasing(coefficients)  # type: ignore[arg-type]
        return GFunction(name='polynomial', coefficients=tuple(float(c) for c in coefficients))
    raise GFunctionError(
        f"unknown g {spec!r}: use 'paper', 'identity' or {{polynomial: [c0, c1, ...]}}",
    )
