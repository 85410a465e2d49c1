"""The result of a batch of impacts."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._status import Status


class Impact(NamedTuple):
    """Result of :func:`carom.impact` (and :func:`carom.reference.impact`).

    An immutable named tuple (so ``v, dv, mu, lam, status, energy_error, cond = result``
    works). All arrays share the batch shape ``B`` of the broadcast inputs. For a single
    impact (``B = ()``) the per-impact scalars are NumPy scalars of the result's dtype
    (``mu``, ``energy_error``, ``cond``: ``numpy.float64`` or ``numpy.float32``) and
    ``status`` is a :class:`Status`. Optional outputs not asked for (``outputs=`` of
    :func:`carom.impact`) are ``None``.

    Attributes
    ----------
    v : ndarray, shape B + (m,)
        Post-impact velocity ``v⁺ = v + Δv``.
    dv : ndarray, shape B + (m,)
        The velocity jump ``Δv = −μ W n``, computed directly (not as ``v⁺ − v``), so it stays
        accurate for grazing impacts where ``v⁺`` cannot show the change.
    mu : ndarray, shape B
        Impulse multiplier of the struck constraint (paper eq. 2.2); negative on an impact.
    lam : ndarray, shape B + (k,)
        Impulse multipliers of the bilateral constraints (paper eq. 2.3); ``k = 0`` without
        bilateral rows. ``M Δv + Gᵀλ + n μ = 0``.
    status : ndarray of uint8, shape B
        :class:`carom.Status` codes. A flagged impact returns ``v`` unchanged, ``dv = 0``,
        ``mu = 0``, ``lam = 0``, ``energy_error = 0``.
    energy_error : ndarray, shape B
        ``(T⁺ − T − ΔT_e) / T``: the relative change of kinetic energy beyond the loss
        ``ΔT_e = −½(1−e)μ(n·v)`` that restitution ``e`` predicts; rounding-level for a good
        result.
    cond : ndarray, shape B
        Condition estimate of the impact, a property of the problem (whatever the method, and
        whether ``M`` is given as ``mass`` or as ``mass_matrix``): the relative errors of
        ``dv`` (in the kinetic norm), ``mu`` and ``lam`` from ``method="reflect"`` are
        expected within a small multiple of ``cond · eps``. It is the product of ``‖ñ‖/|r|``
        (how nearly the normal lies in the span of the bilateral rows, in the kinetic
        metric), the conditioning of the bilateral rows, and for a dense ``M`` the condition
        of ``M`` scaled to unit diagonal: a ratio of masses alone changes no accuracy.
        ``method="auto"`` solves again in twice the precision the impacts with
        ``cond > 1/sqrt(eps)``. 1 for a perfectly conditioned impact; 0 where flagged.
    """

    v: np.ndarray
    dv: np.ndarray | None
    mu: np.ndarray | np.floating
    lam: np.ndarray | None
    status: np.ndarray | Status
    energy_error: np.ndarray | np.floating | None
    cond: np.ndarray | np.floating | None

    @property
    def ok(self) -> np.ndarray:
        """Boolean mask (shape ``B``) of the impacts that happened (status ``OK``)."""
        return np.asarray(self.status) == Status.OK

    @property
    def shape(self) -> tuple[int, ...]:
        """The batch shape ``B``."""
        return np.shape(self.mu)

    def __repr__(self) -> str:
        codes, counts = np.unique(np.asarray(self.status), return_counts=True)
        tally = ", ".join(
            f"{Status(int(c)).name}={int(n)}" for c, n in zip(codes, counts, strict=True)
        )
        return (
            f"Impact(shape={self.shape}, m={self.v.shape[-1]}, "
            f"dtype={self.v.dtype}, status: {tally or 'empty'})"
        )
