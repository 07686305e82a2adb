"""A flexible link's beam model against Euler-Bernoulli theory: the static tip deflection,
the clamped-free frequencies converging as elements are added, the modal truncation."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.errors import WorkbenchError
from workbench.robots.beam import Beam, clamped_free_roots

# an aluminium-like link of the SCARA's length: EI of a 2 cm square tube, rho A of 1 kg/m
L, EI, RHO_A = 0.5, 7e10 * 8e-9, 1.0


@pytest.mark.parametrize("n", [1, 2, 4, 8])
def test_the_tip_deflects_as_the_beam_formulas_say_with_any_number_of_elements(n):
    """w L^4 / 8EI + P L^3 / 3EI (and the slope w L^3 / 6EI + P L^2 / 2EI): cubic elements with
    consistent loads are exact at the nodes, so to rounding (1e-12), not to a discretization
    order; and every node on the uniform load's quartic w x^2 (6L^2 - 4Lx + x^2) / 24EI."""
    w, P = 9.81 * RHO_A, 20.0
    u = Beam(L, EI, RHO_A, n).static(w=w, P=P)
    assert u[-2] == pytest.approx(w * L**4 / (8 * EI) + P * L**3 / (3 * EI), rel=1e-12)
    assert u[-1] == pytest.approx(w * L**3 / (6 * EI) + P * L**2 / (2 * EI), rel=1e-12)
    x = np.arange(1, n + 1) * L / n
    quartic = w * x**2 * (6 * L**2 - 4 * L * x + x**2) / (24 * EI)
    assert np.allclose(Beam(L, EI, RHO_A, n).static(w=w)[::2], quartic, rtol=1e-12, atol=0)


def test_the_cantilever_roots_are_the_textbook_numbers():
    r = clamped_free_roots(3)
    assert np.allclose(r, [1.8751, 4.6941, 7.8548], atol=5e-5)
    assert np.abs(np.cos(r) * np.cosh(r) + 1).max() < 1e-12


def test_the_frequencies_converge_from_above_as_h_to_the_fourth():
    """omega_k -> (beta_k L)^2 sqrt(EI / (rho A L^4)): the consistent-mass elements are a
    Rayleigh-Ritz model (every error > 0), and halving h divides the error by 2^4 = 16
    (measured 15.7, 14.6, 12.7 from 4 to 8 elements, 15.9, 15.7, 15.3 from 8 to 16); 16
    elements put the first three within 1.3e-7, 5.1e-6, 4.0e-5."""
    exact = clamped_free_roots(3) ** 2 * np.sqrt(EI / (RHO_A * L**4))
    errors = np.array([(Beam(L, EI, RHO_A, n).frequencies()[:3] - exact) / exact for n in (4, 8, 16)])
    assert np.all(errors > 0)
    assert np.all(errors[:-1] / errors[1:] > 12) and np.all(errors[1] / errors[2] > 15)
    assert np.all(errors[-1] < [2e-7, 6e-6, 5e-5])


def test_the_modes_are_mass_normalized_and_all_of_them_give_back_the_static_deflection():
    b = Beam(L, EI, RHO_A, 4)
    K, M = b.matrices()
    modal = b.modal(b.dofs, zeta=0.02)
    Phi = modal.shapes
    assert np.allclose(Phi.T @ M @ Phi, np.eye(b.dofs), atol=1e-9)
    assert np.allclose(Phi.T @ K @ Phi, np.diag(modal.omega**2), rtol=1e-9, atol=1e-9 * modal.omega.max() ** 2)
    f = b.load(w=9.81, P=5.0)
    eta = Phi.T @ f / modal.omega**2  # each mode's static response
    assert modal.tip_deflection(eta) == pytest.approx(b.static(w=9.81, P=5.0)[-2], rel=1e-9)
    first = b.modal(1)  # one mode: the tip load's deflection to within 3 % (the first mode's share)
    P_tip = b.load(P=5.0)
    assert first.tip_deflection(first.shapes.T @ P_tip / first.omega**2) == pytest.approx(
        5.0 * L**3 / (3 * EI), rel=0.03
    )


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (lambda: Beam(L, EI, RHO_A, 0), "elements: expected an integer >= 1"),
        (lambda: Beam(0.0, EI, RHO_A, 2), "no length along which to bend"),
        (lambda: Beam(L, -EI, RHO_A, 2), "EI: expected a number > 0"),
        (lambda: Beam(L, EI, RHO_A, 2).modal(5), "modes: expected between 1 and 4 modes"),
    ],
)
def test_bad_beams_are_refused(make, expected):
    with pytest.raises(WorkbenchError) as exc:
        make()
    assert expected in str(exc.value)
