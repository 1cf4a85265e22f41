"""Every refusal is one line (a second line may only point at the help):
argparse's usage block and multi-line configuration errors included."""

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
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err


def test_an_option_given_twice_is_refused_not_silently_replaced(capsys, tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    with pytest.raises(SystemExit) as refused:
        main(["freqresp", "nucor-testbed", "--points", "20", "--csv", str(a), "--csv", str(b)])
    assert refused.value.code == 2
    assert "moldosc freqresp: error: --csv given twice; give it once" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
    # --set is a list: each one sets a key.
    assert main(["show", "nucor-testbed", "--set", "beam.mold_mass=2000", "--set", "beam.gravity=9.8"]) == 0
