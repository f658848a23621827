"""Remote node model: a follower with its own velocity loop touching an environment.

The follower tracks the commanded velocity ``v_cmd`` (the hub's flow, as
received) through a first-order velocity loop of bandwidth ``ω_f``,
``V_f = ω_f/(s + ω_f) · V_cmd``, and the environment impedance ``Z(s)`` acts on
the follower's actual velocity, ``F = Z(s) V_f``. ``Z`` may be improper by one
degree (a mass term ``m s``): ``Z(s)·ω_f/(s + ω_f)`` is then still proper and
physically realizable. The whole node is discretized exactly under a
zero-order hold of ``v_cmd`` (python-control ``c2d(..., 'zoh')``).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError
from .model_cache import cached
from .tf_parse import Rational, parse_tf, rational_coefficients

if TYPE_CHECKING:  # python-control is imported where it is used (start-up time)
    import control as ct

__all__ = ["RemoteNodeModel", "RemoteNode", "DEFAULT_FOLLOWER_BANDWIDTH", "discrete_matrices"]

#: Default follower velocity-loop bandwidth ω_f in rad/s (see docs/models.md).
DEFAULT_FOLLOWER_BANDWIDTH = 100.0
#: Largest follower bandwidth accepted, rad/s.
MAX_FOLLOWER_BANDWIDTH = 1e6


@dataclass(frozen=True)
class RemoteNodeModel:
    """A remote node: environment impedance text plus follower bandwidth.

    Attributes
    ----------
    name : str
        Node name (unique in a scenario).
    impedance : str
        ``Z(s)`` as text, force (N) over velocity (m/s); relative degree >= -1.
    follower_bandwidth : float
        ``ω_f`` in rad/s (> 0).
    """

    name: str
    impedance: str
    follower_bandwidth: float = DEFAULT_FOLLOWER_BANDWIDTH

    def __post_init__(self) -> None:
        wf = self.follower_bandwidth
        if not (isinstance(wf, (int, float)) and not isinstance(wf, bool)
                and 0 < wf <= MAX_FOLLOWER_BANDWIDTH):
            raise ConfigError(f"nodes[{self.name}].follower_bandwidth",
                              f"a bandwidth > 0 and <= {MAX_FOLLOWER_BANDWIDTH:g} rad/s", wf)
        # coefficients only: validating the text does not import python-control
        num, den = rational_coefficients(self.impedance, f"nodes[{self.name}].impedance")
        if (den.size - 1) - (num.size - 1) < -1:
            raise ConfigError(f"nodes[{self.name}].impedance",
                              "an impedance of relative degree >= -1 (at most one 's' too many)",
                              self.impedance)

    def continuous_system(self) -> ct.StateSpace:
        """State-space model: input ``v_cmd``; outputs ``[F, v_f, x_f]``."""
        import control as ct

        z = parse_tf(self.impedance, f"nodes[{self.name}].impedance")
        wf = float(self.follower_bandwidth)
        s = ct.tf("s")
        loop = wf / (s + wf)
        parts = [ct.tf2ss(ct.minreal(z * loop, verbose=False)), ct.tf2ss(loop),
                 ct.tf2ss(loop / s)]
        n_states = [p.nstates for p in parts]
        a = np.zeros((sum(n_states), sum(n_states)))
        b = np.zeros((sum(n_states), 1))
        c = np.zeros((3, sum(n_states)))
        dmat = np.zeros((3, 1))
        offset = 0
        for row, part in enumerate(parts):
            sl = slice(offset, offset + part.nstates)
            a[sl, sl] = part.A
            b[sl, :] = part.B
            c[row, sl] = part.C
            dmat[row, 0] = part.D[0, 0]
            offset += part.nstates
        return ct.ss(a, b, c, dmat)


class RemoteNode:
    """Discrete remote node stepped once per sampling period.

    Parameters
    ----------
    model : RemoteNodeModel
    dt : float
        Sampling period ΔT in s.
    dof : int
        Degrees of freedom (each is an independent copy of the model).
    matrices : dict, optional
        The discrete model already computed (:meth:`discrete_model` of an equal node):
        ``a`` (n×n), ``b`` (n), ``c`` (3×n), ``d`` (3). Without it the model is
        discretized with python-control (~2 s of CPU for the import and a few ms for
        ``c2d``), or taken from the model memo (:func:`discrete_matrices`).
    """

    def __init__(self, model: RemoteNodeModel, dt: float, dof: int = 1,
                 matrices: dict | None = None) -> None:
        self.model = model
        self.dt = float(dt)
        self.dof = int(dof)
        if matrices is None:
            matrices = discrete_matrices(model, self.dt)
        self.a, self.b, self.c, self.d = _checked_matrices(matrices, model.name)
        self.state = np.zeros((self.a.shape[0], self.dof))
        self.follower_velocity = np.zeros(self.dof)
        self.follower_position = np.zeros(self.dof)
        self._rows = None   # the stacked matrices of step_list, made on first use

    def discrete_model(self) -> dict:
        """The discrete matrices as plain lists (JSON/YAML; floats round-trip exactly)."""
        return {"a": self.a.tolist(), "b": self.b.tolist(), "c": self.c.tolist(),
                "d": self.d.tolist()}

    @property
    def feedthrough(self) -> float:
        """``D`` of the force output: the force's direct response to the command, N·s/m."""
        return float(self.d[0])

    def free_force(self) -> list[float]:
        """The force of the next :meth:`step` without the command's direct part, N.

        ``Σ_j c_0j·x_j`` per DOF, summed left to right (the compiled kernel's order):
        the ``tdpn`` and ``wave`` node ports solve with the feedthrough on it, and their
        drivers send ``free_force() + feedthrough·u`` (which equals :meth:`step`'s force
        to round-off).
        """
        row = self.c[0].tolist()
        out = []
        for k in range(self.dof):
            acc = 0.0
            for c, x in zip(row, self.state[:, k].tolist()):
                acc = acc + c * x
            out.append(acc)
        return out

    def step(self, velocity_command: np.ndarray) -> np.ndarray:
        """Apply ``v_cmd`` for one period; return the force on the hub side, N (shape (dof,))."""
        u = np.asarray(velocity_command, dtype=float).reshape(self.dof)
        if self.dof == 1:
            out = self.c @ self.state + np.outer(self.d, u)
            self.state = self.a @ self.state + np.outer(self.b, u)
        else:   # DOF by DOF: the products in the order of one DOF (the compiled engine's)
            out = np.empty((3, self.dof))
            state = np.empty_like(self.state)
            for k in range(self.dof):
                column = self.state[:, k:k + 1]
                out[:, k:k + 1] = self.c @ column + self.d[:, None] * u[k]
                state[:, k:k + 1] = self.a @ column + self.b[:, None] * u[k]
            self.state = state
        self.follower_velocity = out[1].copy()
        self.follower_position = out[2].copy()
        return out[0].copy()

    def step_list(self, velocity_command: list[float]) -> list[float]:
        """:meth:`step` for a plain list, with one matrix product (the ROS node's path), N.

        ``[C; A]·x + [D; B]·u`` in one product instead of four NumPy calls (~5 µs instead
        of ~12 µs per step here); the results agree with :meth:`step` to round-off.
        """
        if self._rows is None:
            self._rows = (np.vstack([self.c, self.a]), np.concatenate([self.d, self.b]))
        stacked, gain = self._rows
        if self.dof == 1:
            out = stacked @ self.state[:, 0] + gain * velocity_command[0]
            self.state[:, 0] = out[3:]
            self.follower_velocity[0] = out[1]
            self.follower_position[0] = out[2]
            return [float(out[0])]
        out = stacked @ self.state + np.outer(gain, velocity_command)
        self.state = out[3:]
        self.follower_velocity = out[1].copy()
        self.follower_position = out[2].copy()
        return out[0].tolist()


def discrete_matrices(model: RemoteNodeModel, dt: float) -> dict:
    """The node's zero-order-hold discretization (python-control ``c2d``), memoized.

    The memo (:mod:`.model_cache`, in memory and on disk) is keyed by the impedance
    text, the follower bandwidth and ΔT; the node's name does not matter.

    Returns
    -------
    dict
        ``a`` (n×n), ``b`` (n), ``c`` (3×n), ``d`` (3) as nested lists of floats.
    """
    def compute() -> dict:
        from scipy.signal import cont2discrete

        a, b, c, d, _ = cont2discrete(_continuous_matrices(model), float(dt), method="zoh")
        return {"a": np.asarray(a).tolist(), "b": np.asarray(b)[:, 0].tolist(),
                "c": np.asarray(c).tolist(), "d": np.asarray(d)[:, 0].tolist()}

    key = [model.impedance, float(model.follower_bandwidth), float(dt)]
    return cached("node-zoh", key, compute)


def _continuous_matrices(model: RemoteNodeModel) -> tuple[np.ndarray, ...]:
    """:meth:`RemoteNodeModel.continuous_system`'s matrices without python-control objects.

    The same operations python-control performs there — transfer-function arithmetic
    (:class:`~.tf_parse.Rational`), ``minreal``'s pole–zero cancellation and SciPy's
    ``tf2ss`` — so the matrices are the same to the bit (a test checks it), in ~1 ms
    instead of ~4 ms and without importing python-control.
    """
    num, den = rational_coefficients(model.impedance, f"nodes[{model.name}].impedance")
    z = Rational(num, den)
    wf = float(model.follower_bandwidth)
    s = Rational([1.0, 0.0], [1.0])
    loop = wf / (s + wf)
    parts = [_tf2ss(_minreal(z * loop)), _tf2ss(loop), _tf2ss(loop / s)]
    n_states = [p[0].shape[0] for p in parts]
    a = np.zeros((sum(n_states), sum(n_states)))
    b = np.zeros((sum(n_states), 1))
    c = np.zeros((3, sum(n_states)))
    dmat = np.zeros((3, 1))
    offset = 0
    for row, (pa, pb, pc, pd) in enumerate(parts):
        sl = slice(offset, offset + pa.shape[0])
        a[sl, sl] = pa
        b[sl, :] = pb
        c[row, sl] = pc
        dmat[row, 0] = pd[0, 0]
        offset += pa.shape[0]
    return a, b, c, dmat


def _minreal(tf: Rational) -> Rational:
    """python-control's ``TransferFunction.minreal`` (SISO): cancel pole–zero pairs."""
    sqrt_eps = math.sqrt(sys.float_info.epsilon)
    newzeros = []
    zeros = np.roots(tf.num)
    poles = np.roots(tf.den)
    gain = tf.num[0] / tf.den[0]
    for zero in zeros:
        tol = 1000 * max(sys.float_info.epsilon, abs(zero) * sqrt_eps)
        idx = np.where(abs(zero - poles) < tol)[0]
        if len(idx):
            poles = np.delete(poles, idx[0])
        else:
            newzeros.append(zero)
    return Rational(np.atleast_1d(gain * np.real(np.poly(newzeros))),
                    np.atleast_1d(np.real(np.poly(poles))))


def _tf2ss(tf: Rational) -> tuple[np.ndarray, ...]:
    """python-control's ``tf2ss`` without slycot (SISO): SciPy's, a gain for static ones."""
    if tf.num.size == 1 and tf.den.size == 1:
        return (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)),
                np.array([[tf.num[0] / tf.den[0]]]))
    from scipy.signal import tf2ss

    a, b, c, d = tf2ss(np.squeeze(tf.num), np.squeeze(tf.den))
    return (np.atleast_2d(np.asarray(a, dtype=float)), np.asarray(b, dtype=float).reshape(-1, 1),
            np.asarray(c, dtype=float).reshape(1, -1), np.asarray(d, dtype=float).reshape(1, 1))


def _checked_matrices(m: dict, name: str) -> tuple[np.ndarray, ...]:
    """The discrete matrices as float arrays, their shapes and finiteness checked."""
    field = f"nodes[{name}].model"
    try:
        a = np.asarray(m["a"], dtype=float)
        b = np.asarray(m["b"], dtype=float).reshape(-1)
        c = np.asarray(m["c"], dtype=float)
        d = np.asarray(m["d"], dtype=float).reshape(-1)
    except (KeyError, TypeError, ValueError):
        raise ConfigError(field, "matrices a (n x n), b (n), c (3 x n), d (3)",
                          "<missing or not numeric>") from None
    n = a.shape[0] if a.ndim == 2 else -1
    if a.shape != (n, n) or b.shape != (n,) or c.shape != (3, n) or d.shape != (3,):
        raise ConfigError(field, "matrices a (n x n), b (n), c (3 x n), d (3)",
                          f"shapes {a.shape}, {b.shape}, {c.shape}, {d.shape}")
    if not all(np.all(np.isfinite(x)) for x in (a, b, c, d)):
        raise ConfigError(field, "finite matrices", "<a non-finite entry>")
    return a, b, c, d
