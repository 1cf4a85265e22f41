"""Every refusal is one line (a second line may only point at the help):
argparse's usage block and multi-line configuration errors included."""

import json

import numpy as np
import pytest

from moldosc.cli import main

BAD = [
    ["simulate", "nucor-testbed", "--n", "2"],
    ["simulate", "nucor-testbed", "--duration", "-1"],
    ["simulate", "nucor-testbed", "--controller", "pid"],
    ["fmu", "export", "nucor-testbed"],
    ["nonsense"],
    [],
    ["simulate", "nucor-testbed", "--imc-zeta", "2"],
    ["simulate", "nucor-testbed", "--set", "beam.mold_mass=-1", "--set", "servo.spool_limit=-2",
     "--set", "operation.bogus=1"],
    ["show", "nucor-testbed", "--set", "beam.youngs_modulus='1 m'"],
    ["tune", "nucor-testbed", "--param", "mold_mass"],
]


@pytest.mark.parametrize("argv", BAD, ids=[" ".join(a) or "(nothing)" for a in BAD])
def test_a_refusal_is_one_line(capsys, argv):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse exits from inside parse_args
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert 1 <= len(err) <= 2 and "usage:" not in err[0] and "Traceback" not in "".join(err), err
    assert err[0].startswith("moldosc") and "error:" in err[0], err
    if len(err) == 2:
        assert "--help" in err[1], err


def test_several_configuration_errors_name_every_key_on_one_line(capsys):
    assert main(BAD[7]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "beam.mold_mass = -1" in line and "servo.spool_limit" in line and "operation.bogus" in line


def test_a_negative_answer_exits_1_so_scripts_can_branch(capsys):
    # fd-collocated at n = 20 is unstable (docs/beam.md); fd is stable for every n.
    assert main(["modes", "nucor-testbed", "--model", "fd-collocated", "--n", "20", "--json"]) == 1
    assert main(["modes", "nucor-testbed", "--n", "20", "--json"]) == 0
    assert main(["discretization", "nucor-testbed", "--model", "fd-collocated", "--n", "20,48", "--json"]) == 1
    # The plain filter at the testbed's 6th harmonic violates Re T > 0 (README); at 9.2 Hz it holds.
    assert main(["condition", "nucor-testbed", "--frequency", "27.6", "--no-simulate", "--json"]) == 1
    assert main(["condition", "nucor-testbed", "--frequency", "9.2", "--no-simulate", "--json"]) == 0
    capsys.readouterr()


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.startswith("moldosc ")


def test_an_option_that_would_be_ignored_is_refused(capsys, tmp_path):
    import numpy as np

    t = np.arange(0, 3, 5e-4)
    rec = tmp_path / "rec.csv"
    np.savetxt(rec, np.column_stack([t, 3e-3 * np.sin(2 * np.pi * 4.6 * t), -3e-3 * np.sin(2 * np.pi * 4.6 * t)]),
               delimiter=",", header="time,piston,mold", comments="")
    cases = [
        (["simulate", "nucor-testbed", "--controller", "p", "--imc-frequencies", "9.2"], "has no filters"),
        (["freqresp", "nucor-testbed", "--model", "analytic", "--n", "35"], "has no cells"),
        (["diagnose", str(rec), "--rate", "2000"], "has a time column"),
        (["diagnose", str(rec), "--mold", "mold", "--mold-acceleration", "mold"], "not both"),
        (["diagnose", str(rec), "--set", "beam.mold_mass=2300"], "give --preset"),
        (["diagnose", str(rec), "--piston", "piston", "--mold", "piston"],
         "column 'piston' is asked for as the piston position and as the mold position"),
        # A --set of what a flag sets is that flag: never ignored, never given twice.
        (["freqresp", "nucor-testbed", "--n", "20", "--set", "discretization.n=30"],
         "discretization.n is given by --n 20 and by --set"),
        (["modes", "nucor-testbed", "--model", "fd", "--set", 'discretization.model="fd-collocated"'],
         "discretization.model is given by --model fd and by --set"),
        (["freqresp", "nucor-testbed", "--set", "discretization.n=30"], "the analytic model this command evaluates"),
        (["discretization", "nucor-testbed", "--n", "8", "--set", "discretization.n=30"], "runs every n of --n"),
        # The resonance matching replaces the mold mass: a report said "modified: 2000 kg" over 2163 kg results.
        (["reproduce", "nucor-testbed", "--set", "beam.mold_mass=2000"], "matches the mold mass to the resonance"),
        (["simulate", "nucor-testbed", "--set", "beam.mold_mass=2000"], "give --no-match-resonance"),
        # A --set of what a flag of the command decides (its default too) would be dropped without a word.
        (["condition", "nucor-testbed", "--frequency", "9.2", "--set", "operation.controller=\"imc\""],
         "--loop decides operation.controller"),
        (["fmu", "export", "nucor-testbed", "--out", "x.fmu", "--set", "operation.controller=\"imc\""],
         "--controller decides operation.controller"),
        (["simulate", "nucor-testbed", "--write-spec", "s.json", "--json"],
         "it runs nothing for --out / --csv / --json"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err


@pytest.mark.parametrize("argv, told", [
    (["simulate", "nucor-testbed", "--timing", "continuous"],
     'operation.timing = "continuous" with operation.integrator = "modal-etd2"'),
    (["simulate", "nucor-testbed", "--model", "spectral", "--n", "200"],
     "preset nucor-testbed: discretization.n = 200: the spectral model's polynomial degree per half beam is at most "
     "96"),
    (["simulate", "nucor-testbed", "--no-match-resonance", "--set", "beam.youngs_modulus=1e18"],
     "--integrator: modal-etd2 could not reduce this beam to its modes"),
    (["show", "nucor-testbed", "--set", "operation=1"], "operation = 1: must be a section of keys (a TOML table)"),
    (["show", "nucor-testbed", "--set", "beam.mold_mass=1979-05-27T07:32:00"],
     "beam.mold_mass = 1979-05-27T07:32:00: expected a number"),
    (["show", "nucor-testbed", "--set", "discretization.n=true"], "discretization.n = true: must be a whole number"),
    (["show", "nucor-testbed", "--set", 'operation.imc_phases=["57 deg"]'],
     "'57 deg': must be a plain number (this key takes no unit string)"),
    (["simulate", "nucor-testbed", "--n", "2000"], "preset nucor-testbed: discretization.n = 2000: modal-etd2"),
])
def test_the_cores_refusals_are_told_in_the_configurations_keys(capsys, argv, told):
    """The core's own words named its arguments (`integrator`, `n`) or its solver ("subspace iteration did not
    converge"); pydantic's named its types and Python's repr; the source listed overrides never typed."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert told in err and err.count("\n") == 1, err
    assert "argument `" not in err and "Input should" not in err and "with overrides" not in err


def test_a_set_of_the_beam_model_is_the_model_an_analysis_evaluates(capsys):
    """`freqresp --set discretization.model=spectral` ran the analytic model (its --model default)."""
    assert main(["freqresp", "nucor-testbed", "--points", "50", "--set", 'discretization.model="spectral"',
                 "--set", "discretization.n=12"]) == 0
    assert "nucor-testbed, spectral n=12:" in capsys.readouterr().out
    counts = []
    for argv in (["--set", "discretization.n=12"], ["--n", "12"], []):
        assert main(["modes", "nucor-testbed", "--json", *argv]) == 0
        counts.append(len(json.loads(capsys.readouterr().out)["modes"]))
    assert counts[0] == counts[1] < counts[2]


def test_an_option_given_twice_is_refused_not_silently_replaced(capsys, tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    with pytest.raises(SystemExit) as refused:
        main(["freqresp", "nucor-testbed", "--points", "20", "--csv", str(a), "--csv", str(b)])
    assert refused.value.code == 2
    assert "moldosc freqresp: error: --csv given twice; give it once" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
    # A switch too: `--json --json` is a slip.
    with pytest.raises(SystemExit) as refused:
        main(["show", "nucor-testbed", "--json", "--json"])
    assert refused.value.code == 2 and "--json given twice; give it once" in capsys.readouterr().err
    # --set is a list: each one sets a key.
    assert main(["show", "nucor-testbed", "--set", "beam.mold_mass=2000", "--set", "beam.gravity=9.8"]) == 0


def test_numbers_are_ascii_and_echoed_text_cannot_drive_the_terminal(tmp_path, capsys):
    """Python's float reads 1_0 as 10 and ١٥ or １５ as 15; a recording's cell or a flag never means that. An
    escape sequence or a newline echoed from a file is shown escaped, never sent to the terminal."""
    for text in ("1_0", "１５", "١٥"):
        with pytest.raises(SystemExit):
            main(["freqresp", "nucor-testbed", "--fmin", text])
        assert "is not a number" in capsys.readouterr().err
    t = np.arange(3000) / 1000.0
    rows = "\n".join(f"{ti},{1.5 * np.sin(2 * np.pi * 4.6 * ti)},{np.sin(2 * np.pi * 4.6 * ti)}" for ti in t)
    for cell, header in (("1_0", "piston [mm]"), ("0.1", "pis\x1b[31mton [mm]")):
        path = tmp_path / "r.csv"
        path.write_text(f"time [s],{header},mold [mm]\n{rows}\n3.0,{cell},0\n")
        assert main(["diagnose", str(path)]) == 2
        err = capsys.readouterr().err
        assert "\x1b" not in err and err.count("\n") == 1, err
        assert ("'1_0' is not a number" in err) if cell == "1_0" else ("pis\\x1b" in err), err


def test_a_configuration_key_is_named_by_the_flag_that_set_it_where_the_command_has_it(capsys):
    assert main(["simulate", "nucor-testbed", "--gain", "1e9", "--duration", "3"]) == 2
    assert capsys.readouterr().err.startswith("moldosc simulate: error: --gain: ")
    assert main(["show", "nucor-testbed", "--set", "operation.gain=1e9"]) == 2
    err = capsys.readouterr().err
    assert "--gain" not in err and "operation.gain = 1000000000.0: outside" in err


@pytest.mark.parametrize("argv", [["show"], ["freqresp"], ["modes"],
                                  ["condition", "--frequency", "9.2", "--no-simulate"],
                                  ["tune", "--param", "mold_damping", "--target-peak-gain", "30"]],
                         ids=lambda a: a[0])
def test_a_mold_the_servo_cannot_hold_is_refused_by_every_command(capsys, argv):
    """Not only simulate: a plant whose servo cannot hold the mold at rest is no plant (config validation)."""
    assert main([argv[0], "nucor-testbed", "--set", "beam.mold_mass=20000", *argv[1:]]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "preset nucor-testbed: at rest the piston carries 196180 N" in err, err
    assert "more than the servo can hold" in err and "= 94195 N: a lighter mold (beam.mold_mass)" in err, err


def test_a_tuned_mold_the_servo_cannot_hold_is_not_an_answer(capsys):
    assert main(["tune", "nucor-testbed", "--param", "mold_mass", "--target-resonance", "4.2"]) == 2
    err = capsys.readouterr().err
    assert "mold_mass = 10401.9 kg meets the target resonance_hz = 4.2, but not as a plant" in err, err
    assert "more than the servo can hold" in err


def test_an_unknown_option_sends_the_user_to_its_commands_help(capsys):
    """`simulate --bogus` pointed at `moldosc --help`, which does not list simulate's options."""
    for argv, prog in ((["simulate", "nucor-testbed", "--bogus"], "moldosc simulate"),
                       (["fmu", "export", "nucor-testbed", "--out", "x.fmu", "--bogus"], "moldosc fmu export")):
        with pytest.raises(SystemExit) as refused:
            main(argv)
        err = capsys.readouterr().err
        assert refused.value.code == 2 and err.startswith(f"{prog}: error: unrecognized arguments: --bogus"), err
        assert f"(`{prog} --help` lists the options)" in err
    # A flag's range is the computation's: a response needs 3 points for a peak.
    with pytest.raises(SystemExit):
        main(["freqresp", "nucor-testbed", "--points", "0"])
    assert "--points: 0: must be a whole number from 3 to 1000000" in capsys.readouterr().err
