"""Presets, configuration files and overrides: validation with clear messages."""

import pytest

from moldosc.config import list_presets, load_plant, load_preset, parameter_table, parse_override, validate_plant
from moldosc.errors import ConfigError


def test_shipped_presets():
    assert set(list_presets()) >= {"nucor-testbed", "severstal", "nucor-caster"}
    for name in list_presets():
        plant = load_preset(name)
        assert plant.name == name
        assert plant.calibration, f"{name} records how it was tuned"


def test_derived_presets_scale_only_the_inertia(testbed):
    for name in ("severstal", "nucor-caster"):
        other = load_preset(name).beam.model_dump()
        base = testbed.beam.model_dump()
        changed = {k for k in base if base[k] != other[k]}
        assert changed == {"inertia_factor"}


def test_every_parameter_has_a_unit_and_a_meaning(testbed):
    rows = parameter_table(testbed)
    sections = (testbed.beam, testbed.servo, testbed.discretization, testbed.operation, testbed.end_stops)
    assert len(rows) == sum(len(type(s).model_fields) for s in sections) == 58
    assert all(unit and meaning for _, _, unit, meaning in rows)
    units = {key: unit for key, _, unit, _ in rows}
    assert units["servo.orifice_coefficient"] == "m^2/(s*Pa^0.5)" and units["operation.control_rate"] == "Hz"


@pytest.mark.parametrize(
    "override, key",
    [
        ("beam.mold_mass=-1", "beam.mold_mass = -1"),
        ("beam.nonsense=1", "beam.nonsense: unknown key"),
        ("discretization.n=3", "discretization.n = 3"),
        ("discretization.model=chebyshev", "discretization.model = 'chebyshev'"),
        ("beam.youngs_modulus='7 kg'", "beam.youngs_modulus = '7 kg'"),
        ("beam.density=true", "beam.density = true"),
        ("solver.tol=1", "solver: unknown key"),
        ("servo.supply_pressure='3000 m'", "servo.supply_pressure = '3000 m'"),
        ("operation.controller='pid'", "operation.controller = 'pid'"),
        ("operation.imc_frequencies=[]", "operation.imc_frequencies = []"),
        ("end_stops.model=soft", "end_stops.model = 'soft'"),
        ("end_stops.position='15 mm'", "end_stops.position = 0.015 m: must lie inside the stroke"),
        ("end_stops.stiffness='1e6 N/m'", "end_stops.stiffness = 1e+06 N/m: the servo's largest push 188390 N"),
        ("end_stops.damping=-1", "end_stops.damping = -1"),
    ],
)
def test_bad_values_name_the_key(override, key):
    with pytest.raises(ConfigError) as err:
        load_plant("nucor-testbed", overrides=[override])
    assert key in str(err.value)


def test_a_plant_file_without_end_stops_has_none_and_the_preset_serves_with_them(tmp_path):
    from moldosc.prepare import prepare

    data = load_preset("nucor-testbed").model_dump(exclude={"end_stops", "calibration"})
    plain = validate_plant(data, "a file without [end_stops]")
    assert plain.end_stops is None
    assert "end_stops" not in prepare(plain, controller="none", batch=False).spec.data["plant"]
    preset = load_preset("nucor-testbed")
    served = prepare(preset, controller="none", batch=False)
    # "auto": on where a controller under test drives the plant, and the kept configuration says so.
    assert served.spec.data["plant"]["end_stops"]["position_m"] == preset.end_stops.position
    assert served.plant.end_stops.model == "contact"
    assert "end_stops" not in prepare(preset, controller="none", duration=0.1).spec.data["plant"]


def test_units_are_converted():
    plant = load_plant("nucor-testbed", overrides=["beam.half_length='34.5 in'", "beam.youngs_modulus=200GPa"])
    assert plant.beam.half_length == pytest.approx(0.8763)
    assert plant.beam.youngs_modulus == pytest.approx(200e9)


def test_user_file_on_a_base(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('base = "nucor-testbed"\nname = "mine"\ndescription = "x"\n[beam]\nmold_mass = "2.4 t"\n')
    plant = load_plant(config_file=f)
    assert plant.name == "mine" and plant.beam.mold_mass == pytest.approx(2400.0)
    assert plant.beam.youngs_modulus == load_preset("nucor-testbed").beam.youngs_modulus
    assert plant.calibration == []


def test_user_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[beam\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_plant(config_file=bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_plant(config_file=tmp_path / "missing.toml")
    partial = tmp_path / "partial.toml"
    partial.write_text('name = "p"\ndescription = ""\n[beam]\nmold_mass = 1\n')
    with pytest.raises(ConfigError, match="beam.youngs_modulus: missing"):
        load_plant(config_file=partial)
    with pytest.raises(ConfigError, match="unknown preset"):
        load_plant("no-such-plant")


def test_a_byte_order_mark_before_the_toml_is_dropped(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_bytes(b"\xef\xbb\xbf" + b'base = "nucor-testbed"\n[beam]\nmold_mass = "2.4 t"\n')
    assert load_plant(config_file=f).beam.mold_mass == pytest.approx(2400.0)


@pytest.mark.parametrize("text, where", [
    ('base = "nucor-testbed"\nname = "mine\n[beam]\nmold_mass = 1\n', "line 2, column 8"),
    ("base = 'nucor-testbed'\n# it's a comment\n[beam]\nmold_mass = 'heavy\n", "line 4, column 13"),
    ('base = "nucor-testbed"\ndescription = """a\nplant "quoted" \\"""\n[beam]\n', "line 2, column 15"),
    ("name = 'x'\ndescription = '''a\nplant\n", "line 2, column 15"),
])
def test_a_string_never_closed_is_reported_where_it_opens(tmp_path, text, where):
    """tomllib says "at end of document"; the user needs the quote that opened the string."""
    f = tmp_path / "mine.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_plant(config_file=f)
    assert f"not valid TOML ({where}: a string opened here is never closed)" in str(err.value)


def test_override_syntax():
    assert parse_override("beam.mold_mass=2300") == (["beam", "mold_mass"], 2300)
    assert parse_override("beam.youngs_modulus=200 GPa") == (["beam", "youngs_modulus"], "200 GPa")
    with pytest.raises(ConfigError, match="section.key=value"):
        parse_override("beam.mold_mass")


def test_a_mold_the_servo_cannot_hold_is_refused_as_the_core_refuses_it():
    """The holding limit is the plant's (validation), not only simulate's: the same force, the same bound as
    the core's Plant::equilibrium, on either side of the limit."""
    import json

    from moldosc import _core
    from moldosc.config import _held_at_rest
    from moldosc.engine import build_spec

    plant = load_preset("nucor-testbed")
    servo, d = plant.servo, plant.discretization
    most = servo.piston_area * (servo.supply_pressure - servo.tank_pressure)

    def held(mass):
        return _held_at_rest(plant.beam.model_copy(update={"mold_mass": mass}), d.n, d.model, servo.piston_mass)

    # |held| grows linearly with the mold's weight: the mass at the limit.
    a, b = held(1000.0), held(2000.0)
    limit = 1000.0 + (-most - a) / ((b - a) / 1000.0)
    below = plant.with_section("operation", match_resonance=None).with_beam(mold_mass=limit * (1 - 1e-6))
    _core.Simulation(build_spec(below, duration_s=0.1).text)  # the core holds it too
    with pytest.raises(ConfigError) as err:
        below.with_beam(mold_mass=limit * (1 + 1e-6))
    assert f"at rest the piston carries {most:.0f} N" in str(err.value)
    assert f"more than the servo can hold, servo.piston_area × (servo.supply_pressure − servo.tank_pressure) = " \
           f"{most:.0f} N" in str(err.value)
    spec = json.loads(build_spec(below, duration_s=0.1).text)
    spec["plant"]["beam"]["mold_mass"] = limit * (1 + 1e-6)
    with pytest.raises(_core.ParameterError, match="more than the servo can hold"):
        _core.Simulation(json.dumps(spec))
