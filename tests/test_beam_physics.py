"""The beam models against closed forms and against each other (SPEC §2)."""

import numpy as np
import pytest

from moldosc.analysis import analytic_pole, modes, resonance
from moldosc.beam import AnalyticBeam, FdBeam


def jw(f_hz):
    return 2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))


def stiff(plant, factor=1e6):
    """The plant with a (nearly) rigid beam."""
    b = plant.beam
    return plant.with_beam(youngs_modulus=b.youngs_modulus * factor, shear_modulus=b.shear_modulus * factor)


@pytest.mark.parametrize("scheme", ["analytic", "fd", "fd-collocated"])
def test_rigid_lever_limit(testbed, scheme):
    # A very stiff beam is a lever about the pivot: x_m = −x_p at low frequency.
    plant = stiff(testbed)
    model = AnalyticBeam(plant.beam) if scheme == "analytic" else FdBeam(plant.beam, 35, scheme)
    h, _ = model.response(jw([0.05, 0.5]))
    np.testing.assert_allclose(h, -1.0, atol=1e-5)


def test_rigid_lever_carries_the_mold_inertia(testbed):
    # A rigid lever (ψ = −x_p/l everywhere, y = −x x_p/l) passes the mold's
    # inertia and damping to the piston through a unit ratio, plus the beam's
    # own: transverse ∫x²/l² over both halves = 2l/3 per unit m_b or γ_y, and
    # rotary 2l/l² = 2/l per unit ρI or γ_ψ.
    plant = stiff(testbed)
    beam = plant.beam
    f = 2.0
    _, force = AnalyticBeam(plant.beam).response(jw(f))
    w, half = 2 * np.pi * f, beam.half_length
    inertia = beam.mold_mass + 2 * half / 3 * beam.density * beam.area + 2 / half * beam.density * beam.second_moment
    damping = beam.mold_damping + 2 * half / 3 * beam.damping_transverse + 2 / half * beam.damping_rotational
    np.testing.assert_allclose(force[0], inertia * w**2 - 1j * w * damping, rtol=1e-5)


def test_static_sag_matches_the_closed_form(testbed):
    exact = AnalyticBeam(testbed.beam).static_sag()
    # The piston holds the mold's weight: the two halves' own weights cancel about the pivot.
    assert exact.piston_force_n == pytest.approx(testbed.beam.mold_mass * testbed.beam.gravity)
    errors = []
    ns = [10, 20, 40, 80]
    for n in ns:
        sag = FdBeam(testbed.beam, n, "fd").static_sag()
        errors.append(abs(sag.mold_m / exact.mold_m - 1))
        assert sag.piston_force_n == pytest.approx(exact.piston_force_n, rel=2e-3)
    assert errors[-1] < 1e-4
    slope = np.polyfit(np.log(ns), np.log(errors), 1)[0]
    assert slope == pytest.approx(-2.0, abs=0.15)


def test_held_piston_offset_turns_the_beam_rigidly(testbed):
    beam = FdBeam(testbed.beam, 35, "fd")
    sag = beam.static_sag(0.0).mold_m
    moved = beam.static_sag(2e-3).mold_m
    assert moved - sag == pytest.approx(-2e-3, rel=1e-9)


def test_fd_resonance_converges_at_second_order(testbed):
    ref = resonance(AnalyticBeam(testbed.beam)).frequency_hz
    ns = np.array([10, 20, 40, 80])
    err = [abs(resonance(FdBeam(testbed.beam, int(n), "fd")).frequency_hz / ref - 1) for n in ns]
    slope = np.polyfit(np.log(ns), np.log(err), 1)[0]
    assert slope == pytest.approx(-2.0, abs=0.1), err


def test_fd_at_600_cells_agrees_with_the_analytic_response(testbed):
    analytic = AnalyticBeam(testbed.beam)
    fd = FdBeam(testbed.beam, 600, "fd")
    f_res = resonance(analytic).frequency_hz
    f = np.geomspace(0.5, 50.0, 400)
    f = f[np.abs(f / f_res - 1) > 0.03]
    ha, _ = analytic.response(jw(f))
    hf, _ = fd.response(jw(f))
    assert np.max(np.abs(np.abs(hf) / np.abs(ha) - 1)) < 5e-3
    assert resonance(fd).frequency_hz / f_res - 1 == pytest.approx(0.0, abs=5e-4)


def test_fd_mode_converges_to_the_analytic_pole(testbed):
    analytic = AnalyticBeam(testbed.beam)
    first = modes(FdBeam(testbed.beam, 60, "fd")).modes[0]
    pole = analytic_pole(analytic, first.eigenvalue)
    assert abs(first.eigenvalue - pole) / abs(pole) < 1e-3
    # 1/H vanishes at the pole: H is enormous there compared with on the axis.
    h, _ = analytic.response(np.array([pole * (1 + 1e-9)]))
    assert abs(h[0]) > 1e5


def test_analytic_response_is_well_conditioned_to_kilohertz(testbed):
    analytic = AnalyticBeam(testbed.beam)
    f = np.geomspace(0.01, 5000, 300)
    h, force = analytic.response(jw(f))
    assert np.all(np.isfinite(h)) and np.all(np.isfinite(force))
    # High above the first resonance the mold barely follows.
    assert np.abs(h[f > 100]).max() < 1.0
    fd, _ = FdBeam(testbed.beam, 600, "fd").response(jw([300.0, 1500.0]))
    ha, _ = analytic.response(jw([300.0, 1500.0]))
    np.testing.assert_allclose(np.abs(fd), np.abs(ha), rtol=2e-2)


@pytest.mark.parametrize("n", [20, 35, 56])
def test_fd_eigenvalues_are_stable_conjugate_pairs(testbed, n):
    a = FdBeam(testbed.beam, n, "fd").state_space().A.toarray()
    lam = np.linalg.eigvals(a)
    assert lam.real.max() < 0
    upper = np.sort_complex(lam[lam.imag > 0])
    lower = np.sort_complex(np.conj(lam[lam.imag < 0]))
    np.testing.assert_allclose(upper, lower, rtol=1e-8, atol=1e-8)
    assert len(upper) * 2 == len(lam)


def test_fd_stiffness_is_symmetric_positive_definite(testbed):
    k = FdBeam(testbed.beam, 35, "fd").second_order()["stiffness"].toarray()
    np.testing.assert_allclose(k, k.T, rtol=1e-12, atol=1e-6)
    assert np.linalg.eigvalsh(k).min() > 0


def test_collocated_scheme_is_unstable_at_the_sources_default(testbed):
    # The finding behind the sources' unstable n: one-sided boundary stencils
    # make the collocated stiffness non-symmetric, and at n = 35 eigenvalues
    # cross into the right half plane; n = 48 happens to stay stable.
    assert not modes(FdBeam(testbed.beam, 35, "fd-collocated")).stable
    assert modes(FdBeam(testbed.beam, 48, "fd-collocated")).stable
    k = FdBeam(testbed.beam, 35, "fd-collocated").second_order()["stiffness"].toarray()
    assert np.abs(k - k.T).max() > 1e-3 * np.abs(k).max()


def test_mass_is_conserved_by_the_lumping(testbed):
    b = testbed.beam
    fd = FdBeam(b, 35, "fd")
    so = fd.second_order()
    y = np.array(fd.dof_fields) == "y"
    total = so["mass"][y].sum() + fd.piston_end_mass
    # Both halves, less the half cell on the pivot (held), plus the mold.
    h = b.half_length / 35
    expected = 2 * b.density * b.area * b.half_length - b.density * b.area * h + b.mold_mass
    assert total == pytest.approx(expected, rel=1e-12)
    # The gravity load is exactly the weight of the lumped masses.
    np.testing.assert_allclose(so["load_gravity"][y], -so["mass"][y], rtol=1e-12)
