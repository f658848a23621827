"""A remote node's discrete model split for stepping: the force part and the follower part.

:class:`~tcopc_ros.core.remote.RemoteNode` discretizes a node (python-control,
zero-order hold) into one state-space model with outputs ``[F, v_f, x_f]``.
Only the states that reach the force ``F`` feed back into the hub. This module
picks them out (:class:`NodeModel`) so that two engines can step them with
exactly the same floating-point operations in the same order:

- the single-run fast engine (:mod:`.engine`) on Python floats
  (:meth:`NodeModel.force_stepper`), and
- the batch engine (:mod:`.batch`) on NumPy arrays over many runs.

The recursion is ``F = Σ_j c_j x_j + d u`` and ``x_r⁺ = Σ_j a_rj x_j + b_r u`` over
the force states ``j`` in increasing order, each sum left to right (the batch
engine repeats this order term by term, so both give the same bits). The other
states (the follower's velocity loop and position) do not feed back and are
computed without that constraint.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.remote import RemoteNode

__all__ = ["NodeModel", "force_states"]


def force_states(a: np.ndarray, c_force: np.ndarray) -> list[int]:
    """Indices of the states that reach the force output (sorted).

    The smallest set containing the states the force reads (``c_force ≠ 0``) and
    every state that drives one of them (``a[r, j] ≠ 0`` for a member ``r``).
    """
    members = set(np.nonzero(c_force)[0].tolist())
    frontier = list(members)
    while frontier:
        r = frontier.pop()
        for j in np.nonzero(a[r])[0].tolist():
            if j not in members:
                members.add(j)
                frontier.append(j)
    return sorted(members)


class NodeModel:
    """The discrete matrices of one remote node, with its force states singled out.

    Parameters
    ----------
    node : RemoteNode
        A freshly built node (its ``a``, ``b``, ``c``, ``d`` are used; state zero).

    Attributes
    ----------
    force_idx : list of int
        The force states (see :func:`force_states`); ``nf = len(force_idx)``.
    a_f, b_f, c_f, d_f : list
        Force part: ``a_f[r][j] = a[force_idx[r], force_idx[j]]`` and so on, floats.
    a, b, c, d : ndarray
        The whole discrete model (outputs ``[F, v_f, x_f]``).
    """

    def __init__(self, node: RemoteNode) -> None:
        self.a, self.b, self.c, self.d = node.a, node.b, node.c, node.d
        idx = force_states(self.a, self.c[0])
        self.force_idx = idx
        self.a_f = [[float(self.a[r, j]) for j in idx] for r in idx]
        self.b_f = [float(self.b[r]) for r in idx]
        self.c_f = [float(self.c[0, j]) for j in idx]
        self.d_f = float(self.d[0])

    @property
    def nf(self) -> int:
        """Number of force states."""
        return len(self.force_idx)

    def force_stepper(self) -> Callable[[float], float]:
        """A function ``step(u) -> F`` advancing one DOF's force states from zero.

        ``u`` is the velocity command (m/s) applied in this period, ``F`` the force
        (N) the node sends in it. Specialized for one and two force states (the
        common node models), generic otherwise; all three compute
        ``F = (((c_0 x_0) + c_1 x_1) + …) + d u`` and the state update in that order.
        """
        nf = self.nf
        a, b, c, d = self.a_f, self.b_f, self.c_f, self.d_f
        if nf == 0:
            return lambda u: d * u
        if nf == 1:
            a00, b0, c0 = a[0][0], b[0], c[0]
            x0 = 0.0

            def step1(u: float) -> float:
                nonlocal x0
                f = c0 * x0 + d * u
                x0 = a00 * x0 + b0 * u
                return f
            return step1
        if nf == 2:
            (a00, a01), (a10, a11) = a
            b0, b1 = b
            c0, c1 = c
            x0 = x1 = 0.0

            def step2(u: float) -> float:
                nonlocal x0, x1
                f = c0 * x0 + c1 * x1 + d * u
                x0, x1 = a00 * x0 + a01 * x1 + b0 * u, a10 * x0 + a11 * x1 + b1 * u
                return f
            return step2
        x = [0.0] * nf

        def step_n(u: float) -> float:
            f = c[0] * x[0]
            for j in range(1, nf):
                f = f + c[j] * x[j]
            f = f + d * u
            new = []
            for r in range(nf):
                row = a[r]
                acc = row[0] * x[0]
                for j in range(1, nf):
                    acc = acc + row[j] * x[j]
                new.append(acc + b[r] * u)
            x[:] = new
            return f
        return step_n
