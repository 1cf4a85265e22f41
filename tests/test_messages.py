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
