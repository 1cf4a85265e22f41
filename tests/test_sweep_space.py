"""The points of a sweep: the grammar of ranges, grids and distributions, and the samplers' properties."""

import numpy as np
import pytest

from moldosc.config import load_preset
from moldosc.errors import ConfigError
from moldosc.prepare import match_resonance
from moldosc.sweeps.evaluate import plant_at
from moldosc.sweeps.space import ParameterSpace, key_info, parse_distribution, parse_grid, parse_range, space_of

PLANT = load_preset("nucor-testbed")
MASS = PLANT.beam.mold_mass


def test_ranges_absolute_relative_factor_and_units():
    assert parse_range("beam.mold_mass", "2000:2400", MASS) == (2000.0, 2400.0)
    assert parse_range("beam.mold_mass", "±10%", MASS) == pytest.approx((0.9 * MASS, 1.1 * MASS))
    assert parse_range("beam.mold_mass", "+-10%", MASS) == pytest.approx((0.9 * MASS, 1.1 * MASS))
    assert parse_range("beam.mold_mass", "-50%:+20%", MASS) == pytest.approx((0.5 * MASS, 1.2 * MASS))
    assert parse_range("servo.underlap", "x0.5:x3", 1.27e-6) == pytest.approx((0.635e-6, 3.81e-6))
    assert parse_range("servo.bulk_modulus", "0.75GPa:1.8 GPa", 1.5e9) == pytest.approx((0.75e9, 1.8e9))
    # Written high to low, it is still the range between them.
    assert parse_range("beam.mold_mass", "2400:2000", MASS) == (2000.0, 2400.0)


@pytest.mark.parametrize("text, expected", [
    ("10%:+20%", "signed"),
    ("x-1:x2", "factor"),
    ("2000", "LOW:HIGH"),
    ("5:5", "two different"),
    ("nan:2400", "finite numbers .nan and 2400 given"),
    ("1m:2m", "dimension"),
])
def test_bad_ranges_name_the_key_and_the_form(text, expected):
    with pytest.raises(ConfigError, match=expected) as err:
        parse_range("beam.mold_mass", text, MASS)
    assert "beam.mold_mass" in str(err.value)


def test_a_grid_holds_both_ends_in_its_direction():
    axis = parse_grid("beam.mold_mass=2400:2000:5", PLANT)
    assert axis.values.tolist() == [2400.0, 2300.0, 2200.0, 2100.0, 2000.0]
    assert parse_grid("beam.mold_mass=±10%:3", PLANT).values == pytest.approx((0.9 * MASS, MASS, 1.1 * MASS))


@pytest.mark.parametrize("text, expected", [
    ("beam.mold_mass=1:2", "START:STOP:COUNT"),
    ("beam.mold_mass=1:2:1", "2 …"),
    ("discretization.n=20:40:4", "whole numbers"),
    ("beam.mold_mass", "KEY="),
])
def test_bad_grids(text, expected):
    with pytest.raises(ConfigError, match=expected):
        parse_grid(text, PLANT)


@pytest.mark.parametrize("key, expected", [
    ("beam.nothing", "no key 'nothing'"),
    ("nowhere.mold_mass", "unknown section"),
    ("operation.controller", "not a number"),
    ("operation.match_resonance", "cannot be swept"),
    ("operation.imc_phases", "cannot be swept"),
    ("mold_mass", "section.name"),
])
def test_keys_are_numeric_configuration_keys(key, expected):
    with pytest.raises(ConfigError, match=expected):
        key_info(key)


def test_integer_keys_and_units_are_known():
    assert key_info("discretization.n").integer
    assert key_info("servo.bulk_modulus").unit == "Pa"
    assert key_info("beam.mold_mass").unit == "kg"


def test_distributions():
    d = parse_distribution("servo.bulk_modulus=normal(±5%)", PLANT)
    assert (d.kind, d.a, d.b) == ("normal", 1.5e9, pytest.approx(0.075e9))
    d = parse_distribution("servo.bulk_modulus=normal(1.4GPa, 10%)", PLANT)
    assert (d.a, d.b) == (pytest.approx(1.4e9), pytest.approx(0.14e9))
    d = parse_distribution("beam.mold_mass=uniform(2000, 2400)", PLANT)
    assert (d.kind, d.a, d.b) == ("uniform", 2000.0, 2400.0)
    with pytest.raises(ConfigError, match="whole numbers"):
        parse_distribution("discretization.n=±10%", PLANT)
    with pytest.raises(ConfigError, match="standard deviation"):
        parse_distribution("beam.mold_mass=normal(2000, -5)", PLANT)


def test_sobol_wants_a_power_of_two_and_draws_the_same_points_for_a_seed():
    with pytest.raises(ConfigError, match="power of 2"):
        space_of(PLANT, samples_of=["beam.mold_mass=±10%"], samples=100)
    a = space_of(PLANT, samples_of=["beam.mold_mass=±10%", "servo.bulk_modulus=±20%"], samples=64, seed=7)
    b = space_of(PLANT, samples_of=["beam.mold_mass=±10%", "servo.bulk_modulus=±20%"], samples=64, seed=7)
    c = space_of(PLANT, samples_of=["beam.mold_mass=±10%", "servo.bulk_modulus=±20%"], samples=64, seed=8)
    assert np.array_equal(a.points(), b.points())
    assert not np.array_equal(a.points(), c.points())
    # A scrambled Sobol set of 2^m points puts one point in each of 2^m equal slices of every axis.
    u = a.unit_points()
    for j in range(2):
        assert sorted(np.floor(u[:, j] * 64).astype(int)) == list(range(64))


def test_latin_hypercube_has_one_sample_per_stratum():
    space = space_of(PLANT, samples_of=["beam.mold_mass=±10%"], samples=50, method="lhs", seed=3)
    u = space.unit_points()[:, 0]
    assert sorted(np.floor(u * 50).astype(int)) == list(range(50))
    # Relative to the mold mass the nominal runs with: matched to the resonance, as the sweep matches it.
    matched = match_resonance(PLANT)[0].beam.mold_mass
    assert matched != MASS
    x = space.points()[:, 0]
    assert x.min() >= 0.9 * matched and x.max() <= 1.1 * matched
    assert x.min() < 0.91 * matched and x.max() > 1.09 * matched


def test_normal_samples_have_their_mean_and_spread():
    space = space_of(PLANT, samples_of=["servo.bulk_modulus=normal(1.5GPa, 0.1GPa)"], samples=4096, seed=1)
    x = space.points()[:, 0]
    assert abs(x.mean() - 1.5e9) < 0.01e9
    assert abs(x.std() - 0.1e9) < 0.005e9


def test_a_grid_of_a_million_values_is_three_numbers_in_its_spec():
    space = space_of(PLANT, grids=["beam.mold_mass=2000:2400:1000000"])
    assert len(str(space.to_dict())) < 200
    assert ParameterSpace.from_dict(space.to_dict()).points()[-1, 0] == 2400.0


def test_a_grid_is_the_product_of_its_axes():
    space = space_of(PLANT, grids=["beam.mold_mass=2000:2400:3", "servo.underlap=x0.5:x2:4"])
    points = space.points()
    assert points.shape == (12, 2)
    assert len({tuple(p) for p in points}) == 12


def test_grid_and_samples_together_are_refused():
    with pytest.raises(ConfigError, match="not both"):
        space_of(PLANT, grids=["beam.mold_mass=2000:2400:3"], samples_of=["servo.underlap=±10%"], samples=8)
    with pytest.raises(ConfigError, match="twice"):
        space_of(PLANT, grids=["beam.mold_mass=2000:2400:3", "beam.mold_mass=1:2:3"])
    with pytest.raises(ConfigError, match="--samples N"):
        space_of(PLANT, samples_of=["servo.underlap=±10%"])


def test_space_round_trips_through_its_dict():
    space = space_of(PLANT, samples_of=["beam.mold_mass=±10%", "servo.bulk_modulus=normal(±5%)"], samples=16,
                     method="lhs", seed=5)
    again = ParameterSpace.from_dict(space.to_dict())
    assert again == space
    assert np.array_equal(again.points(), space.points())


def test_a_reference_frequency_moves_the_filters_that_follow_it():
    plant = PLANT.with_section("operation", controller="imc", imc_phases=[10.0])
    moved = plant_at(plant, {"operation.reference_frequency": 5.0})
    assert moved.operation.imc_frequencies == pytest.approx([9.2 * 5.0 / 4.6])
    fixed = plant.with_section("operation", imc_follow_reference=False)
    assert plant_at(fixed, {"operation.reference_frequency": 5.0}).operation.imc_frequencies == [9.2]
