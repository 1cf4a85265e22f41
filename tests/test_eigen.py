"""The structured eigen-analysis (second-order form, slices along the imaginary axis) against dense LAPACK."""

import json

import numpy as np
import pytest
import scipy.sparse as sp

from moldosc import load_preset
from moldosc.analysis.eigen import (
    EigenSearchIncomplete,
    SecondOrderPencil,
    sliced_eigenvalues,
    slices,
)
from moldosc.analysis.modes import lowest_modes, modes
from moldosc.beam import FdBeam


def _dense(beam: FdBeam) -> np.ndarray:
    return np.linalg.eigvals(beam.state_space().A.toarray())


def _same_spectrum(found: np.ndarray, dense: np.ndarray, rel: float) -> None:
    """As many eigenvalues, and each dense one has a found one within ``rel·|λ|`` (and back)."""
    assert len(found) == len(dense)
    for a, b in ((dense, found), (found, dense)):
        gap = np.abs(a[:, None] - b[None, :]).min(axis=1)
        assert np.all(gap <= rel * np.maximum(np.abs(a), 1.0)), gap.max()


@pytest.mark.parametrize(("preset", "scheme", "n"), [
    ("nucor-testbed", "fd", 20), ("nucor-testbed", "fd", 56), ("nucor-testbed", "fd-collocated", 35),
    ("nucor-testbed", "fd-collocated", 48), ("severstal", "fd-collocated", 20), ("nucor-caster", "fd", 100),
    ("nucor-testbed", "spectral", 12),
])
def test_the_sliced_spectrum_is_the_dense_one(preset, scheme, n):
    """Every eigenvalue, and the largest real part within 1e-6 relative (or 1e-9 absolute) of LAPACK's, for
    stable and unstable models (fd-collocated n = 35 is unstable, 48 stable on the testbed)."""
    beam = FdBeam(load_preset(preset).beam, n, scheme)
    dense = _dense(beam)
    found = sliced_eigenvalues(SecondOrderPencil.of(beam))
    _same_spectrum(found, dense, 1e-8)
    assert abs(found.real.max() - dense.real.max()) <= max(1e-6 * abs(dense.real.max()), 1e-9)


def test_a_small_slice_size_still_accounts_for_every_eigenvalue():
    """Four eigenvalues a slice: many slices, each edge in a gap, none counted twice or missed."""
    beam = FdBeam(load_preset("nucor-testbed").beam, 20, "fd-collocated")
    _same_spectrum(sliced_eigenvalues(SecondOrderPencil.of(beam), per_slice=4), _dense(beam), 1e-8)


def test_the_verdicts_of_the_sliced_and_dense_analyses_agree():
    """The testbed's fd-collocated is unstable at n = 35 and 56, stable at 48 (SPEC §2.2's table)."""
    plant = load_preset("nucor-testbed")
    for n, verdict in [(35, "unstable"), (48, "stable"), (56, "unstable")]:
        beam = FdBeam(plant.beam, n, "fd-collocated")
        sliced, dense = modes(beam, "sliced"), modes(beam, "dense")
        assert sliced.verdict == dense.verdict == verdict
        assert len(sliced.modes) == len(dense.modes)
        assert sliced.resolution == dense.resolution


def test_the_lowest_modes_are_the_dense_analysis_lowest():
    """Frequencies to 1e-7, real parts within what dense LAPACK resolves (ε‖A‖₁ = 1e-4 1/s here: 1e-5 of a
    damping ratio of 1e-4 at 4 kHz; the shift-and-invert about zero resolves small eigenvalues far finer)."""
    beam = FdBeam(load_preset("nucor-testbed").beam, 100, "fd")
    analysis = modes(beam, "dense")
    dense = analysis.modes
    low = lowest_modes(beam, 5000.0)
    assert 4 <= len(low) < len(dense)
    assert [m.frequency_hz < 5000.0 for m in dense[:len(low) + 1]] == [True] * len(low) + [False]
    for a, b in zip(low, dense):
        assert a.frequency_hz == pytest.approx(b.frequency_hz, rel=1e-7)
        assert abs(a.eigenvalue.real - b.eigenvalue.real) <= analysis.resolution
    assert len(lowest_modes(beam, 0.0, at_least=7)) == 7


def test_the_first_slice_of_a_chain_holds_its_closed_form():
    """Uncoupled masses on springs with dashpots: λ = −c/2m ± j√(k/m − (c/2m)²), the slowest first."""
    count = 60
    mass, damping = np.full(count, 2.0), np.full(count, 0.4)
    stiffness = sp.diags(np.linspace(100.0, 1e4, count)).tocsr()
    first = next(slices(SecondOrderPencil(mass, damping, stiffness)))
    lam = first.upper[np.argmin(np.abs(first.upper))]
    decay = 0.4 / 4.0
    assert lam.real == pytest.approx(-decay, rel=1e-12)
    assert lam.imag == pytest.approx(np.sqrt(100.0 / 2.0 - decay**2), rel=1e-12)
    assert first.lo == 0.0 and first.real.size == 0


def test_an_eigenvalue_far_from_the_imaginary_axis_is_not_silently_missed():
    """One very heavily damped unknown has a real eigenvalue at −c/m = −1e7 1/s, outside every slice's strip:
    the count says so instead of a spectrum one eigenvalue short; the automatic analysis then goes dense."""
    count = 60
    mass = np.ones(count)
    damping = np.full(count, 0.1)
    damping[5] = 1e7
    stiffness = sp.diags(np.linspace(100.0, 1e6, count)).tocsr()
    with pytest.raises(EigenSearchIncomplete, match="accounted for 119 of 120 eigenvalues"):
        sliced_eigenvalues(SecondOrderPencil(mass, damping, stiffness))


def test_modal_analyses_of_one_model_are_computed_once():
    beam = FdBeam(load_preset("nucor-testbed").beam, 30, "fd")
    assert modes(beam) is modes(FdBeam(load_preset("nucor-testbed").beam, 30, "fd"))
    heard: list[float] = []
    fresh = FdBeam(load_preset("nucor-testbed").beam, 31, "fd")
    assert modes(fresh, "sliced", lambda fraction, what: heard.append(fraction)) is modes(fresh, "sliced")
    assert heard == sorted(heard) and heard[-1] == 1.0 and len(heard) > 3
    assert modes(beam, "dense") is not modes(beam, "sliced")



def _newton(pencil: SecondOrderPencil, lam: complex, iterations: int = 12) -> complex:
    """``λ`` refined on ``Q(λ) x = 0`` by Newton on the two-sided Rayleigh quotient (banded solves only)."""
    import scipy.sparse.linalg as sla

    stiffness = pencil.stiffness.astype(complex)
    x = y = np.ones(pencil.size, dtype=complex)
    for _ in range(iterations):
        q = (stiffness + sp.diags(lam**2 * pencil.mass + lam * pencil.damping)).tocsc()
        slope = sp.diags(2 * lam * pencil.mass + pencil.damping)
        lu = sla.splu(q)
        x = lu.solve(slope @ x)
        y = lu.solve(slope.conj().T @ y, trans="H")
        x, y = x / np.linalg.norm(x), y / np.linalg.norm(y)
        lam = lam - (y.conj() @ (q @ x)) / (y.conj() @ (slope @ x))
    return complex(lam)


def test_the_lowest_modes_solve_the_quadratic_problem_where_dense_lapack_cannot_tell():
    """Against Newton on ``Q(λ) x = 0``: the first mode to 1e-11 (dense LAPACK is 3e-9 off it at fd-collocated
    n = 300), the next ones to 1e-8 (the shift-and-invert about zero sees them through ``K``'s condition); and
    a beam so stiff (E = 1e18 Pa, ``K``'s condition beyond 1e16: to 1e-6) that dense LAPACK's resolution
    hides its first mode altogether."""
    from moldosc.config import load_plant

    stiff = load_plant("nucor-testbed", overrides=["beam.youngs_modulus=1e18"])
    for plant, n, scheme, first, next_ in [(load_preset("nucor-testbed"), 300, "fd-collocated", 1e-11, 1e-8),
                                           (stiff, 50, "fd", 1e-6, 1e-6)]:
        beam = FdBeam(plant.beam, n, scheme)
        pencil = SecondOrderPencil.of(beam)
        for i, mode in enumerate(lowest_modes(beam, 0.0, at_least=3)):
            exact = _newton(pencil, mode.eigenvalue)
            assert abs(mode.eigenvalue - exact) < (first if i == 0 else next_) * abs(exact), (scheme, n, i)
    assert modes(beam, "dense").modes[0].frequency_hz > 1000 > lowest_modes(beam, 0.0, at_least=1)[0].frequency_hz


def test_the_lowest_modes_up_to_every_unknown_and_no_further(capsys):
    """n = 4 has 16 unknowns: 14 or 16 lowest modes are the whole spectrum's (the state too small for Arnoldi
    is solved whole), 17 is refused in one line."""
    from moldosc.cli import main

    assert main(["modes", "nucor-testbed", "--n", "4", "--lowest", "16", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    dense = modes(FdBeam(load_preset("nucor-testbed").beam, 4, "fd"), "dense").modes
    assert [m["frequency_hz"] for m in out["modes"]] == pytest.approx([m.frequency_hz for m in dense], rel=1e-9)
    assert main(["modes", "nucor-testbed", "--n", "4", "--lowest", "17"]) == 2
    assert "--lowest 17: fd n=4 has 16 unknowns, so at most 16 modes" in capsys.readouterr().err
