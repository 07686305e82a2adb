"""A body's ten standard parameters (m, m c, the inertia about the frame's origin, as
pinocchio orders them): the pseudo-inertia that is positive definite for a physical body."""

from __future__ import annotations

import numpy as np


def pseudo_inertia(phi: np.ndarray) -> np.ndarray:
    """The 4x4 pseudo-inertia of a body's ten standard parameters (positive definite for a
    physical body)."""
    m, h = phi[0], phi[1:4]
    I = np.array([[phi[4], phi[5], phi[7]], [phi[5], phi[6], phi[8]], [phi[7], phi[8], phi[9]]])
    S = 0.5 * np.trace(I) * np.eye(3) - I
    return np.block([[S, h[:, None]], [h[None, :], np.array([[m]])]])
