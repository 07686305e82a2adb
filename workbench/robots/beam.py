r"""A flexible link as Euler-Bernoulli beam elements: stiffness, mass, static deflection, modes.

The link is a cantilever clamped at its joint (x = 0) and free at its tip (x = L), bending
in one plane: n elements of length h = L / n, each with the cubic Hermite shape functions of
the transverse deflection w and the slope w' at its two nodes, so that

.. math::
    K_e = \frac{EI}{h^3} \begin{bmatrix} 12 & 6h & -12 & 6h \\ 6h & 4h^2 & -6h & 2h^2 \\
          -12 & -6h & 12 & -6h \\ 6h & 2h^2 & -6h & 4h^2 \end{bmatrix}, \quad
    M_e = \frac{\rho A h}{420} \begin{bmatrix} 156 & 22h & 54 & -13h \\ 22h & 4h^2 & 13h & -3h^2 \\
          54 & 13h & 156 & -22h \\ -13h & -3h^2 & -22h & 4h^2 \end{bmatrix}

(consistent mass), assembled over the 2n free nodal coordinates (the clamped node's two are
removed). For a load that is uniform along the beam, or concentrated at nodes, with its
consistent nodal forces, the cubic elements give the nodal deflections of Euler-Bernoulli
theory exactly (the exact solution of a uniform load is a quartic, but at the nodes it
agrees): the tip under ``w`` [N/m] and ``P`` [N] is ``w L^4 / 8EI + P L^3 / 3EI`` with any
number of elements. The natural frequencies converge from above as h^4 to
``(beta_k L)^2 sqrt(EI / (rho A L^4))``, ``cos(beta L) cosh(beta L) = -1``
(beta L = 1.8751, 4.6941, 7.8548, ...).

:meth:`Beam.modal` truncates to the first m modes, mass-normalized (``Phi^T M Phi = I``,
``Phi^T K Phi = diag(omega^2)``), with structural (modal) damping ratio zeta: the elastic
coordinates a floating-frame link would add to the plant's state. Not yet coupled to an arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import WorkbenchError


def clamped_free_roots(k: int) -> np.ndarray:
    """(k,) the first k roots beta L of ``cos(x) cosh(x) + 1 = 0`` (a cantilever's modes),
    bracketed near (i - 1/2) pi and refined by Brent's method."""
    from scipy.optimize import brentq

    def f(x: float) -> float:
        return np.cos(x) + 1.0 / np.cosh(x)  # cos cosh + 1 divided by cosh: bounded, same roots

    return np.array([brentq(f, (i + 0.5) * np.pi - 1.2, (i + 0.5) * np.pi + 0.6, xtol=1e-15) for i in range(k)])


@dataclass(frozen=True)
class ModalBeam:
    """The first m modes of a beam: ``omega`` (m,) [rad/s], ``shapes`` (2n, m) mass-normalized
    nodal shapes, ``tip`` (m,) each mode's tip deflection, ``zeta`` the modal damping ratio.
    Its equations: ``ddeta + 2 zeta omega deta + omega^2 eta = shapes^T f``."""

    omega: np.ndarray
    shapes: np.ndarray
    tip: np.ndarray
    zeta: float

    def tip_deflection(self, eta: np.ndarray) -> np.ndarray:
        """The tip's deflection [m] of modal coordinates eta (m,) or (N, m)."""
        return np.asarray(eta) @ self.tip

    def energy(self, eta: np.ndarray, deta: np.ndarray) -> float:
        """Kinetic plus strain energy of one modal state: ``(|deta|^2 + sum omega^2 eta^2) / 2``."""
        return float(0.5 * (deta @ deta + (self.omega**2) @ (eta**2)))


@dataclass(frozen=True)
class Beam:
    """A uniform cantilever: ``length`` L [m], bending stiffness ``EI`` [N m^2], mass per
    length ``rhoA`` [kg/m], ``elements`` n (>= 1)."""

    length: float
    EI: float
    rhoA: float
    elements: int = 4

    def __post_init__(self) -> None:
        if not (isinstance(self.elements, int | np.integer) and self.elements >= 1):
            raise WorkbenchError(f"expected an integer >= 1, got {self.elements!r}", "elements")
        if not (np.isfinite(self.length) and self.length > 0):
            raise WorkbenchError(
                f"a link of length {self.length} m has no length along which to bend (expected > 0)", "length"
            )
        for key in ("EI", "rhoA"):
            v = getattr(self, key)
            if not (np.isfinite(v) and v > 0):
                raise WorkbenchError(f"expected a number > 0, got {v}", key)

    @property
    def h(self) -> float:
        return self.length / self.elements

    @property
    def dofs(self) -> int:
        """Free nodal coordinates: (w, w') at each of the n unclamped nodes."""
        return 2 * self.elements

    def element_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(K_e, M_e) (4, 4) of one element."""
        h = self.h
        K = np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h**2, -6 * h, 2 * h**2]])
        K = np.vstack([K, [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h**2, -6 * h, 4 * h**2]]) * self.EI / h**3
        M = np.array(
            [
                [156, 22 * h, 54, -13 * h],
                [22 * h, 4 * h**2, 13 * h, -3 * h**2],
                [54, 13 * h, 156, -22 * h],
                [-13 * h, -3 * h**2, -22 * h, 4 * h**2],
            ]
        )
        return K, M * self.rhoA * h / 420

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(K, M) (2n, 2n) assembled, the clamped node removed."""
        n = self.elements
        Ke, Me = self.element_matrices()
        K, M = np.zeros((2 * n + 2, 2 * n + 2)), np.zeros((2 * n + 2, 2 * n + 2))
        for e in range(n):
            s = slice(2 * e, 2 * e + 4)
            K[s, s] += Ke
            M[s, s] += Me
        return K[2:, 2:], M[2:, 2:]

    def load(self, w: float = 0.0, P: float = 0.0) -> np.ndarray:
        """(2n,) consistent nodal forces of a uniform load ``w`` [N/m] and a tip force ``P`` [N]."""
        n, h = self.elements, self.h
        f = np.zeros(2 * n + 2)
        for e in range(n):
            f[2 * e : 2 * e + 4] += w * h / 2 * np.array([1.0, h / 6, 1.0, -h / 6])
        f[-2] += P
        return f[2:]

    def static(self, w: float = 0.0, P: float = 0.0) -> np.ndarray:
        """(2n,) nodal deflections and slopes under the uniform load w and the tip force P."""
        K, _ = self.matrices()
        return np.linalg.solve(K, self.load(w, P))

    def frequencies(self) -> np.ndarray:
        """(2n,) natural frequencies [rad/s], ascending (``K phi = omega^2 M phi``)."""
        from scipy.linalg import eigh

        K, M = self.matrices()
        return np.sqrt(eigh(K, M, eigvals_only=True))

    def tip_mass_frequency(self, mass: float) -> float:
        r"""[rad/s] the first natural frequency of the cantilever carrying a point ``mass`` [kg]
        at its tip, exact for Euler-Bernoulli: the first root beta L of
        ``1 + cos cosh + mu beta L (cos sinh - sin cosh) = 0``, ``mu = mass / (rho A L)``."""
        from scipy.optimize import brentq

        mu = mass / (self.rhoA * self.length)

        def f(x: float) -> float:
            return (1 + np.cos(x) * np.cosh(x) + mu * x * (np.cos(x) * np.sinh(x) - np.sin(x) * np.cosh(x))) / np.cosh(
                x
            )

        x = brentq(f, 1e-3, clamped_free_roots(1)[0] + 1e-9, xtol=1e-15)
        return float(x**2 * np.sqrt(self.EI / (self.rhoA * self.length**4)))

    def rayleigh_tip_mass(self, mass: float) -> float:
        """[rad/s] Rayleigh's estimate of the same: the static tip stiffness 3EI / L^3 against
        the tip mass plus 33/140 = 0.2357 of the beam's (its kinetic energy in the static shape)."""
        return float(np.sqrt(3 * self.EI / (self.length**3 * (mass + 33 / 140 * self.rhoA * self.length))))

    def modal(self, modes: int, zeta: float = 0.0) -> ModalBeam:
        """The first ``modes`` modes (1 <= modes <= 2n), with modal damping ratio ``zeta`` >= 0."""
        from scipy.linalg import eigh

        if not (isinstance(modes, int | np.integer) and 1 <= modes <= self.dofs):
            raise WorkbenchError(
                f"expected between 1 and {self.dofs} modes (2 per element of {self.elements}), got {modes!r}", "modes"
            )
        if not (np.isfinite(zeta) and zeta >= 0):
            raise WorkbenchError(f"expected a damping ratio >= 0, got {zeta}", "zeta")
        K, M = self.matrices()
        lam, Phi = eigh(K, M)  # mass-normalized: Phi^T M Phi = I
        Phi = Phi[:, :modes] * np.sign(Phi[-2, :modes])  # each mode's tip deflection positive
        return ModalBeam(np.sqrt(lam[:modes]), Phi, Phi[-2], float(zeta))
