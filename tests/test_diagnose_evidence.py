"""`moldosc diagnose` claims nothing the data do not show: no oscillation in
noise (exit 1), no resonance or ringing mode in clean harmonics, both where
they are real; the start-up transient is found, left out and said; the part
analysed can be chosen; harmonics above Nyquist are not results."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from moldosc.analysis.diagnosis import SNR_THRESHOLD, diagnose_signals
from moldosc.cli import main

RATE = 2000.0
T = np.arange(0, 20, 1 / RATE)
W = 2 * np.pi * 4.6
#: A piston with a 2nd and a 3rd harmonic (what the servo puts in), and the lever's ratio.
PISTON = 3e-3 * np.sin(W * T) + 6e-5 * np.sin(2 * W * T + 0.3) + 2e-5 * np.sin(3 * W * T + 1.0)
LEVER = -1.33


def strict_json(text: str) -> dict:
    """JSON as a strict reader takes it: NaN or Infinity in the output fail here."""
    def refuse(name):
        raise AssertionError(f"{name} in the JSON")
    return json.loads(text, parse_constant=refuse)


def diagnose_csv(tmp_path, capsys, piston, mold, *args, t=T):
    path = tmp_path / "rec.csv"
    np.savetxt(path, np.column_stack([t, 1e3 * piston, 1e3 * mold]), delimiter=",",
               header="time [s],piston [mm],mold [mm]", comments="")
    code = main(["diagnose", str(path), "--json", *args])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return code, strict_json(captured.out)


def noise(seed: int, sigma: float, n: int = T.size) -> np.ndarray:
    return sigma * np.random.default_rng(seed).standard_normal(n)


def test_white_noise_is_no_periodic_oscillation(tmp_path, capsys):
    code, result = diagnose_csv(tmp_path, capsys, noise(1, 1e-3), noise(2, 1e-3))
    assert code == 1
    assert result["periodic"] is False and "stands" in result["no_oscillation"]
    assert result["piston"][0]["snr"] < SNR_THRESHOLD and not result["piston"][0]["significant"]
    assert result["resonant_orders"] == [] and result["recommended_filter_hz"] == []
    assert result["free_line"] is None and result["T_data_fundamental"] is None
    # The words say it, with the evidence and the threshold.
    path = tmp_path / "rec.csv"
    assert main(["diagnose", str(path)]) == 1
    out = capsys.readouterr().out
    assert "no periodic oscillation found" in out and f"counts from {SNR_THRESHOLD:g}×" in out
    assert "recommended filter" not in out and "resonance" not in out


def test_a_mold_that_does_not_move_is_no_periodic_oscillation(tmp_path, capsys):
    code, result = diagnose_csv(tmp_path, capsys, PISTON + noise(3, 1e-6), noise(4, 1e-6))
    assert code == 1 and "the mold's line at the piston’s frequency" in result["no_oscillation"]
    assert result["recommended_filter_hz"] == [] and result["resonant_orders"] == []


def test_clean_harmonics_through_a_lever_show_no_resonance_and_no_ringing(tmp_path, capsys):
    for piston, mold in ((PISTON, LEVER * PISTON), (PISTON + noise(5, 1e-6), LEVER * PISTON + noise(6, 1e-6))):
        code, result = diagnose_csv(tmp_path, capsys, piston, mold)
        assert code == 0 and result["periodic"]
        assert result["resonance_excited"] is False and result["resonant_orders"] == []
        assert result["free_line"] is None
        significant = [h["order"] for h in result["mold"] if h["significant"]]
        assert significant == [1, 2, 3], result["mold"]
        assert all(a["ratio"] == pytest.approx(1.33, rel=1e-3) for a in result["amplification"] if a["significant"])
        # The harmonics the data hold are the ones worth a filter (≥ 1 % of the velocity), nothing else.
        assert [round(f, 3) for f in result["recommended_filter_hz"]] == [9.2, 13.8]
    out_code = main(["diagnose", str(tmp_path / "rec.csv")])
    out = capsys.readouterr().out
    assert out_code == 0 and "no resonance excited" in out and "no free (non-harmonic) line" in out
    assert "below the noise threshold" in out and "lightly damped" not in out


def test_a_resonant_harmonic_and_a_free_decaying_mode_are_both_found(tmp_path, capsys):
    # The 2nd harmonic reaches the mold 40× (30× the lever's ratio); a mode at 11.3 Hz with ζ = 0.002
    # rings down over the record (excited at the start, as a start-up excites it).
    wf, zeta = 2 * np.pi * 11.3, 0.002
    ringing = 1.5e-4 * np.exp(-zeta * wf * T) * np.sin(wf * math.sqrt(1 - zeta**2) * T)
    mold = LEVER * (3e-3 * np.sin(W * T) + 2e-5 * np.sin(3 * W * T + 1.0)) - 40 * 6e-5 * np.sin(2 * W * T + 1.1)
    code, result = diagnose_csv(tmp_path, capsys, PISTON + noise(7, 1e-6), mold + ringing + noise(8, 1e-6))
    assert code == 0 and result["resonant_orders"] == [2]
    assert result["amplification"][1]["ratio"] == pytest.approx(40, rel=1e-3)
    line = result["free_line"]
    assert line is not None and line["frequency_hz"] == pytest.approx(11.3, abs=0.02)
    assert line["snr"] > SNR_THRESHOLD and line["velocity_share"] > 0.01
    assert round(result["recommended_filter_hz"][0], 2) == 9.2


def test_the_start_up_transient_is_found_left_out_and_said(tmp_path, capsys):
    grow = 1 - np.exp(-T / 0.6)  # the amplitude builds up, and the beam rings down at 9 Hz
    ring = 3e-4 * np.exp(-T / 0.5) * np.sin(2 * np.pi * 9.0 * T)
    piston = grow * PISTON + noise(9, 1e-6)
    mold = LEVER * grow * PISTON + ring + noise(10, 1e-6)
    code, result = diagnose_csv(tmp_path, capsys, piston, mold, "--out", str(tmp_path / "report"))
    assert code == 0 and result["span_from"] == "settled"
    # The amplitude is within 3 % of its final value after 0.6 s × ln(1/0.03) = 2.1 s.
    assert 1.0 < result["transient_s"] < 2.6 and result["analysed_s"][0] == pytest.approx(result["transient_s"])
    assert result["settling"]["tolerance"] == 0.03 and result["settling"]["unsettled_windows"] > 0
    steady = {h["order"]: h["amplitude_m"] for h in result["piston"]}
    assert steady[1] == pytest.approx(3e-3, rel=0.005) and steady[2] == pytest.approx(6e-5, rel=0.02)
    report = strict_json((tmp_path / "report" / "diagnosis.json").read_text())
    assert report["analysed_s"] == result["analysed_s"] and report["transient_s"] == result["transient_s"]
    # The whole record, asked for, mixes the transient in: the fundamental comes out low.
    code, whole = diagnose_csv(tmp_path, capsys, piston, mold, "--start", "0")
    assert whole["span_from"] == "given" and whole["settling"] is None
    assert whole["piston"][0]["amplitude_m"] < 0.99 * 3e-3
    main(["diagnose", str(tmp_path / "rec.csv")])
    out = capsys.readouterr().out
    assert f"the first {result['transient_s']:.3f} s are the start-up transient" in out


def test_a_steady_record_has_no_transient(tmp_path, capsys):
    code, result = diagnose_csv(tmp_path, capsys, PISTON + noise(11, 1e-6), LEVER * PISTON + noise(12, 1e-6))
    assert result["span_from"] == "whole" and result["transient_s"] == 0 and result["settling"]["checked"]
    assert result["analysed_s"] == pytest.approx([0.0, 20.0])


def test_start_and_end_choose_the_part_analysed(tmp_path, capsys):
    code, result = diagnose_csv(tmp_path, capsys, PISTON, LEVER * PISTON, "--start", "5", "--end", "12.5")
    assert code == 0 and result["span_from"] == "given" and result["analysed_s"] == [5.0, 12.5]
    t0, t1 = result["window_s"]
    assert 5.0 <= t0 and t1 == pytest.approx(12.5, abs=1e-3) and result["periods"] == math.floor(7.5 * 4.6)
    d = diagnose_signals(T, PISTON, LEVER * PISTON, end=12.5)  # an end alone: the start is still found
    assert d.span_s[1] == 12.5 and d.span_from == "whole" and d.window_s[1] == pytest.approx(12.5, abs=1e-3)


def test_harmonics_above_nyquist_are_dropped_with_a_word(tmp_path, capsys):
    t = np.arange(0, 20, 1 / 40.0)  # 40 Hz: 80 % of Nyquist is 16 Hz, so orders 1–3 of 4.6 Hz only
    piston = 3e-3 * np.sin(W * t) + 6e-5 * np.sin(2 * W * t)
    code, result = diagnose_csv(tmp_path, capsys, piston, LEVER * piston, "--orders", "10", t=t)
    assert code == 0 and [h["order"] for h in result["piston"]] == [1, 2, 3]
    assert result["dropped_orders"] == [4, 5, 6, 7, 8, 9, 10]
    assert all(f < 16 for f in result["recommended_filter_hz"])
    main(["diagnose", str(tmp_path / "rec.csv"), "--orders", "10"])
    assert "harmonics 4–10 not analysed: above 80 % of the Nyquist frequency (20 Hz)" in capsys.readouterr().out


def test_gaps_in_the_time_count_as_missing_samples(tmp_path, capsys):
    keep = np.ones(T.size, bool)
    keep[10000:12000] = False  # one second lost in the middle
    code, result = diagnose_csv(tmp_path, capsys, PISTON[keep], (LEVER * PISTON)[keep], t=T[keep])
    assert code == 0 and result["gap_samples"] == 2000
    assert result["missing_fraction"] == pytest.approx(2000 / T.size, rel=0.02)
    assert result["piston"][1]["amplitude_m"] == pytest.approx(6e-5, rel=1e-6)


def test_a_line_the_piston_carries_too_is_no_ringing_but_the_beams_own_is(tmp_path, capsys):
    """A square wave through the lever: its harmonics beyond the fitted orders fold about the Nyquist frequency
    onto non-harmonic frequencies, in the piston and the mold alike. Such a line passes through the lever (ratio
    1.33, as the fundamental) and is not a mode ringing; the same record with an 11.3 Hz line in the mold alone
    (the beam's, 30× what the piston has there) still shows it."""
    square = 3e-3 * np.sign(np.sin(W * T + 0.1))
    piston = square + noise(11, 1e-6)
    code, result = diagnose_csv(tmp_path, capsys, piston, LEVER * square + noise(12, 1e-6))
    assert code == 0 and result["periodic"] and result["free_line"] is None
    assert result["resonance_excited"] is False
    ringing = 1e-4 * np.sin(2 * np.pi * 11.3 * T)
    code, result = diagnose_csv(tmp_path, capsys, piston, LEVER * square + ringing + noise(12, 1e-6))
    line = result["free_line"]
    assert code == 0 and line is not None and line["frequency_hz"] == pytest.approx(11.3, abs=0.02)


def test_a_preset_with_no_filter_to_check_says_so(tmp_path, capsys):
    """`--preset` asks for the condition check; with no filter recommended there is none, and that is said
    (before, the line was left out without a word)."""
    sine = 3e-3 * np.sin(W * T)
    diagnose_csv(tmp_path, capsys, sine, LEVER * sine)
    assert main(["diagnose", str(tmp_path / "rec.csv"), "--preset", "nucor-testbed"]) == 0
    out = capsys.readouterr().out
    assert "recommended filter frequencies: none" in out
    assert "condition check (model nucor-testbed): none to make, no filter is recommended" in out


@pytest.mark.parametrize("seed", range(4))
def test_noise_as_large_as_the_oscillation_is_no_transient(seed):
    """A stationary sine under white noise of its own amplitude: the orders only the noise makes scatter
    with a Rayleigh tail, which the scatter of window differences underrates; a tester got a 14 s
    "start-up transient" (3 seeds in 32 still did, before the amplitudes' own standard errors counted)."""
    sine = 3e-3 * np.sin(W * T)
    d = diagnose_signals(T, sine + noise(100 + seed, 3e-3), LEVER * sine + noise(200 + seed, 3e-3))
    assert d.periodic and d.span_from == "whole" and d.settling.start_s == 0.0
    # No harmonic stands above the noise: no distortion figure is made from the noise's lines (it was ~9 %).
    shown = [k for k in range(2, 7) if d.significant("mold", k)]
    assert shown or math.isnan(d.velocity_thd["mold"]), shown
    if not shown:
        assert d.to_dict()["velocity_thd"]["mold"] is None


def test_a_second_tone_is_named_not_folded_into_one_fundamental(tmp_path, capsys):
    """Two equal tones, 4.6 and 5.3 Hz: the analysis fits the harmonics of one; the other is a second
    oscillation of the piston, named with its frequency and amplitude (before: one f₀, 0.55 % THD, silence)."""
    both = 3e-3 * (np.sin(W * T) + np.sin(2 * np.pi * 5.3 * T))
    code, result = diagnose_csv(tmp_path, capsys, both, LEVER * both)
    assert code == 0 and result["piston_line"] is not None
    assert result["piston_line"]["frequency_hz"] == pytest.approx(5.3, abs=0.01)
    assert result["piston_line"]["amplitude_m"] == pytest.approx(3e-3, rel=0.01)
    assert result["free_line"] is None  # through the lever: not the beam's own
    # It leaks into the fitted harmonics of f₀: nothing is claimed of them (a 4.6 + 6.1 Hz record got a filter).
    assert result["recommended_filter_hz"] == [] and result["resonant_orders"] == []
    main(["diagnose", str(tmp_path / "rec.csv")])
    assert "a second oscillation in the piston at 5.3 Hz" in capsys.readouterr().out
    # One tone with its harmonics has none.
    code, result = diagnose_csv(tmp_path, capsys, PISTON, LEVER * PISTON)
    assert result["piston_line"] is None


def test_a_signal_far_below_any_sensor_is_refused_with_the_likely_cause(tmp_path, capsys):
    """A 1e-303 m sine got "stands 8.85e-05× above the local noise floor": the floor was the analysis's own
    precision limit. Values that small are no measurement; zero (a still mold) stays a finding."""
    sine = 1e-303 * np.sin(W * T)
    path = tmp_path / "rec.csv"
    np.savetxt(path, np.column_stack([T, sine, 1.3 * sine]), delimiter=",", header="time [s],piston [m],mold [m]",
               comments="")
    assert main(["diagnose", str(path)]) == 2
    err = capsys.readouterr().err
    assert "column 'piston': its largest value is 1e-303 m, below 1e-12 m" in err and err.count("\n") == 1
