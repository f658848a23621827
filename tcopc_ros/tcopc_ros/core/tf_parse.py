"""Safe parsing of transfer-function text such as ``"10*s + 5 + 400/s"``.

The text is parsed with :mod:`ast`; only numbers, the Laplace variable ``s``,
the operators ``+ - * /``, integer powers ``**``/``^`` and parentheses are
accepted. Nothing in the text is ever executed as Python.

One evaluator, two uses: :func:`rational_coefficients` evaluates the tree over
:class:`Rational` numerator/denominator coefficient pairs with numpy alone (the
analysis reads a recording's hub model this way, without the ~2 s import of
python-control), and :func:`parse_tf` turns the same coefficients into a
python-control transfer function for the models. :class:`Rational` does the
arithmetic exactly as python-control's ``TransferFunction`` does (same
polynomial products and sums, in the same order; zero numerators get the
denominator 1; leading zeros are dropped), so both give the same coefficients
to the bit (a test checks it against python-control itself).
"""

from __future__ import annotations

import ast
import math
import warnings
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError

if TYPE_CHECKING:  # python-control is imported where it is used (start-up time)
    import control as ct

__all__ = ["Rational", "parse_tf", "rational_coefficients", "relative_degree",
           "tf_coefficients"]

_MAX_POWER = 8
#: Largest polynomial degree of a numerator or denominator (a physical model needs few).
_MAX_DEGREE = 16
#: Range of the non-zero polynomial coefficients: the models are discretized and
#: stepped in float64; beyond this their state-space matrices under- or overflow.
_MIN_COEF = 1e-100
_MAX_COEF = 1e100


def _trimmed(p: np.ndarray) -> np.ndarray:
    nonzero = np.flatnonzero(p)
    return p[nonzero[0]:] if nonzero.size else np.zeros(1)


def _polymul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.polymul`` of trimmed coefficient arrays: its convolution, without poly1d."""
    return np.convolve(a, b)


def _polyadd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.polyadd``: the shorter array padded with leading zeros, then added."""
    diff = b.size - a.size
    if diff > 0:
        return np.concatenate((np.zeros(diff), a)) + b
    if diff < 0:
        return a + np.concatenate((np.zeros(-diff), b))
    return a + b


class Rational:
    """A ratio of two polynomials in ``s`` (coefficients, highest power first).

    The arithmetic of a SISO python-control ``TransferFunction`` (``+ - * /``, integer
    powers, with Python floats on either side), on numpy arrays.

    Raises
    ------
    ZeroDivisionError
        A result whose denominator is zero (e.g. ``1/(s - s)``).
    """

    __slots__ = ("num", "den")

    def __init__(self, num, den) -> None:
        num = np.atleast_1d(np.asarray(num, dtype=float))
        den = np.atleast_1d(np.asarray(den, dtype=float))
        if not np.any(den):
            raise ZeroDivisionError("zero denominator")
        if not np.any(num):
            den = np.ones(1)
        self.num, self.den = _trimmed(num), _trimmed(den)

    @staticmethod
    def _of(value) -> Rational:
        return value if isinstance(value, Rational) else Rational([value], [1.0])

    def __add__(self, other) -> Rational:
        o = Rational._of(other)
        return Rational(_polyadd(_polymul(self.num, o.den), _polymul(o.num, self.den)),
                        _polymul(self.den, o.den))

    __radd__ = __add__

    def __neg__(self) -> Rational:
        return Rational(-self.num, self.den)

    def __sub__(self, other) -> Rational:
        return self + (-other)

    def __rsub__(self, other) -> Rational:
        return (-self) + other

    def __mul__(self, other) -> Rational:
        o = Rational._of(other)
        return Rational(_polymul(self.num, o.num), _polymul(self.den, o.den))

    def __rmul__(self, other) -> Rational:
        o = Rational._of(other)
        return Rational(_polymul(o.num, self.num), _polymul(o.den, self.den))

    def __truediv__(self, other) -> Rational:
        o = Rational._of(other)
        return Rational(_polymul(self.num, o.den), _polymul(self.den, o.num))

    def __rtruediv__(self, other) -> Rational:
        return Rational._of(other) / self

    def __pow__(self, exponent: int) -> Rational:
        return Rational([1.0], [1.0]) if exponent == 0 else self * self ** (exponent - 1)


def _evaluate(node: ast.AST, s, field: str, text: str):
    """Evaluate the tree with ``s`` (a :class:`Rational`, or python-control's ``tf("s")``)."""
    if isinstance(node, ast.Expression):
        return _evaluate(node.body, s, field, text)
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(
        node.value, bool
    ):
        if not math.isfinite(float(node.value)):
            raise ConfigError(field, "finite coefficients", text)
        return float(node.value)
    if isinstance(node, ast.Name):
        if node.id == "s":
            return s
        raise ConfigError(field, "a transfer function in the Laplace variable 's' only", text)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.UAdd, ast.USub)):
        value = _evaluate(node.operand, s, field, text)
        return value if isinstance(node.op, ast.UAdd) else -value
    if isinstance(node, ast.BinOp):
        left = _evaluate(node.left, s, field, text)
        if isinstance(node.op, (ast.Pow, ast.BitXor)):
            exponent = node.right
            if isinstance(exponent, ast.UnaryOp) and isinstance(exponent.op, ast.USub):
                raise ConfigError(field, "non-negative integer powers of s", text)
            if not (isinstance(exponent, ast.Constant) and isinstance(exponent.value, int)):
                raise ConfigError(field, "integer powers (s**2)", text)
            if not 0 <= exponent.value <= _MAX_POWER:
                raise ConfigError(field, f"powers between 0 and {_MAX_POWER}", text)
            return left**exponent.value
        right = _evaluate(node.right, s, field, text)
        if isinstance(node.op, ast.Add):
            return left + right
        if isinstance(node.op, ast.Sub):
            return left - right
        if isinstance(node.op, ast.Mult):
            return left * right
        if isinstance(node.op, ast.Div):
            if isinstance(right, float) and right == 0.0:
                raise ConfigError(field, "no division by zero", text)
            return left / right
    raise ConfigError(field, "a rational expression in s using numbers, + - * / ** and ()", text)


def _parse_tree(text: str, field: str) -> ast.Expression:
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(field, "transfer-function text such as '10*s + 5 + 400/s'", text)
    if len(text) > 500:
        raise ConfigError(field, "transfer-function text of at most 500 characters", text)
    try:
        with warnings.catch_warnings():
            # e.g. "2s" warns "invalid decimal literal" on stderr before failing: a bad
            # expression is one ConfigError line, nothing else
            warnings.simplefilter("error", SyntaxWarning)
            return ast.parse(text.replace("^", "**").strip(), mode="eval")
    except (SyntaxError, SyntaxWarning, ValueError, MemoryError, RecursionError):
        # ValueError: a NUL character; MemoryError/RecursionError: absurd nesting
        raise ConfigError(field, "a parsable rational expression in s", text) from None


def rational_coefficients(text: str,
                          field: str = "transfer_function") -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator coefficients of transfer-function text (no python-control).

    Parameters
    ----------
    text : str
        Expression in ``s``, e.g. ``"s/(0.5*s^2+15*s+1)"`` or ``"10*s + 5 + 400/s"``.
    field : str
        Name of the configuration field, used in error messages.

    Returns
    -------
    (num, den) : tuple of ndarray
        Coefficients, highest power first, leading zeros removed — the same values
        python-control computes for the expression (common factors are not cancelled).

    Raises
    ------
    ConfigError
        If the text is not a valid rational expression in ``s``.
    """
    tree = _parse_tree(text, field)
    try:
        with np.errstate(all="ignore"):
            value = _evaluate(tree, Rational([1.0, 0.0], [1.0]), field, text)
            if isinstance(value, float):
                value = Rational([value], [1.0])
    except ConfigError:
        raise
    except (ZeroDivisionError, ValueError, OverflowError, FloatingPointError):
        # e.g. "1/(s - s)" (a zero denominator)
        raise ConfigError(field, "a rational expression with a non-zero denominator", text) \
            from None
    num, den = value.num, value.den
    if not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)) or not np.any(den != 0.0):
        raise ConfigError(field, "finite coefficients and a non-zero denominator", text)
    if not np.any(num != 0.0):
        raise ConfigError(field, "a non-zero transfer function", text)
    if max(num.size, den.size) - 1 > _MAX_DEGREE:
        raise ConfigError(field, f"numerator and denominator degrees of at most {_MAX_DEGREE}",
                          text)
    coefs = np.abs(np.concatenate([num, den]))
    coefs = coefs[coefs != 0.0]
    if np.any(coefs < _MIN_COEF) or np.any(coefs > _MAX_COEF):
        raise ConfigError(field, f"coefficients of magnitude between {_MIN_COEF:g} and "
                          f"{_MAX_COEF:g}", text)
    return num, den


def parse_tf(text: str, field: str = "transfer_function") -> ct.TransferFunction:
    """Parse transfer-function text into a SISO python-control transfer function.

    ``text`` and ``field`` as for :func:`rational_coefficients`, whose coefficients it
    wraps (improper transfer functions are allowed here); raises ConfigError as it does.
    """
    import control as ct

    return ct.tf(*rational_coefficients(text, field))


def tf_coefficients(sys: ct.TransferFunction) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator coefficients (highest power first), leading zeros removed."""
    num = np.trim_zeros(np.atleast_1d(np.asarray(sys.num[0][0], dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(sys.den[0][0], dtype=float)), "f")
    if num.size == 0:
        num = np.zeros(1)
    return num, den


def relative_degree(sys: ct.TransferFunction) -> int:
    """Degree of the denominator minus degree of the numerator (negative: improper)."""
    num, den = tf_coefficients(sys)
    return (den.size - 1) - (num.size - 1)
