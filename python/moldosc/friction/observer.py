"""An unknown-input observer of the mold's friction: a Kalman filter (and
its smoother) on the model of the mechanics, with the friction as part of
the state (docs/friction.md).

The measured chamber pressures give the piston's hydraulic force, so the
model is the mechanics alone (piston and beam, :func:`_core.mechanical_model`,
its modes below a cut-off with the static correction of the others): the
servo's nonlinear valve is not in it. The friction at the mold is a random
walk plus a periodic part at the oscillation's harmonics, each harmonic a
rotating phasor with a random walk of its own. Noise levels come from the
sensors' (``[sensors]``); the friction's own process noise is scaled to the
measured piston force, so a change of the friction is followed within about
a cycle.

Observable with the piston position and the pressures alone (the mold force
reaches the piston through the beam); a mold position or acceleration adds a
direct view of the mold. Without the piston position nothing fixes the rigid
rotation about the pivot, and without the pressures the piston force is
unknown: both are required.
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Literal

import numpy as np
import scipy.linalg

from moldosc import _core
from moldosc.errors import ConfigError
from moldosc.friction_model import SensorConfig
from moldosc.limits import check_memory
from moldosc.recordings import check_oscillation, uniform_sampling

__all__ = ["MOLD_SENSORS", "FrictionEstimate", "Measurements", "ObserverModel", "estimate_friction"]

MoldSensor = Literal["none", "position", "acceleration"]
MOLD_SENSORS: tuple[MoldSensor, ...] = ("none", "position", "acceleration")

#: The mechanics' modes kept by the observer: below this [Hz] (the friction's harmonics it resolves lie below).
OBSERVER_CUTOFF_HZ = 300.0
#: Harmonics of the oscillation in the friction model by default, per mold sensor: more harmonics resolve the
#: Coulomb part's reversals better and let more noise through; measured on nucor-testbed-friction (noise of its
#: [sensors]), the smoothed RMS error was 2.8 / 2.6 / 3.6 % of the peak to peak at 10 / 20 / 30 harmonics with
#: the mold position, 5.2 / 7.9 / 12.2 % from the pressures alone.
DEFAULT_HARMONICS = {"none": 10, "position": 20, "acceleration": 20}
#: The friction's random walk grows by this fraction of the measured piston force's spread per √period.
WALK_PER_CYCLE = 0.3
#: Each harmonic phasor's random walk, the same fraction over √(harmonics).
HARMONIC_PER_CYCLE = 0.3
#: A filter whose innovations are this many times larger (in mean square) than its model predicts does not
#: describe the recording: another plant, a sensor in the wrong unit or on the wrong column, a servo at its
#: pressure limits. Measured on nucor-testbed-friction with noise: 0.92 (pressures alone) and 1.2 (with the mold
#: position); 138 at 8 Hz and 3 mm (the valve saturates); 2e5 with the pressure columns swapped.
INCONSISTENT = 10.0
#: A line of the piston's spectrum this many times its median stands for the oscillation; fewer periods in the
#: recording than MIN_PERIODS are no oscillation to analyse.
LINE_SHARE = 100.0
MIN_PERIODS = 10
#: A frequency given must lie this close to the piston's strongest line.
FREQUENCY_AGREEMENT = 0.02
#: Most consecutive missing samples the filter predicts across: its gain is the steady one, and over a longer
#: gap the held piston force drives the model away (measured: 50 samples of 2 kHz wrecked the estimate).
MAX_GAP_SAMPLES = 2
#: A loaded chamber's median pressure is at least this share of the supply; within SATURATION_BAND of the span
#: of the tank or the supply pressure the valve saturates, and more than SATURATED_SHARE of the samples there
#: is worth a warning.
PRESSURE_FLOOR = 0.02
SATURATION_BAND = 0.02
SATURATED_SHARE = 0.01
#: Most samples of a signal that may be missing (the filter predicts across them).
MAX_MISSING = 0.1
#: Most samples an estimate runs over (the filter and smoother keep a state vector per sample).
MAX_SAMPLES = 20_000_000


@dataclasses.dataclass(frozen=True)
class Measurements:
    """Sampled signals on a uniform time grid (SI units, up positive).

    ``mold`` is the mold position, ``mold_acceleration`` an accelerometer's
    reading; either may be absent. A missing sample is NaN (at most
    :data:`MAX_MISSING` of them): the filter predicts across it, holding the
    piston force where a pressure is missing. Times may sit off the grid by
    the recordings' jitter allowance; a gap in the time axis is placed on the
    grid first (:meth:`moldosc.recordings.Sampling.place`).
    """

    time: np.ndarray
    piston: np.ndarray
    pressure_a: np.ndarray
    pressure_b: np.ndarray
    mold: np.ndarray | None = None
    mold_acceleration: np.ndarray | None = None
    _step: float = dataclasses.field(init=False, repr=False, default=0.0)

    def __post_init__(self):
        n = len(self.time)
        for name in ("piston", "pressure_a", "pressure_b", "mold", "mold_acceleration"):
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise ConfigError(f"{name}: {len(value)} samples, but time has {n}: the signals must be sampled "
                                  "together")
        if n < 3:
            raise ConfigError(f"time: {n} samples: an estimate needs at least a few periods of the oscillation")
        if n > MAX_SAMPLES:
            raise ConfigError(f"time: {n} samples: at most {MAX_SAMPLES} (the smoother keeps a state per sample); "
                              "analyse a shorter window")
        sampling = uniform_sampling(self.time, "time")
        if sampling.gap_samples:
            raise ConfigError(f"time: {sampling.gap_samples} samples are missing from the time axis: place the "
                              "signals on its uniform grid first (NaN where a sample is missing)")
        object.__setattr__(self, "_step", sampling.dt)
        for name in ("piston", "pressure_a", "pressure_b", "mold", "mold_acceleration"):
            value = getattr(self, name)
            if value is None:
                continue
            missing = float(np.mean(np.isnan(value)))
            if missing > MAX_MISSING:
                raise ConfigError(f"{name}: {100 * missing:.1f} % of the samples are missing; the observer predicts "
                                  f"across at most {100 * MAX_MISSING:g} %")
            run = _longest_run(np.isnan(value))
            if run > MAX_GAP_SAMPLES:
                raise ConfigError(f"{name}: {run} consecutive samples are missing; the observer predicts across "
                                  f"at most {MAX_GAP_SAMPLES} (its gain is the steady one): analyse the parts of the "
                                  "recording before and after the gap apart")
            if np.isinf(value).any():
                raise ConfigError(f"{name}: sample {int(np.argmax(np.isinf(value)))} is infinite: not a measurement")

    @property
    def step(self) -> float:
        """The sample period [s]."""
        return self._step


@dataclasses.dataclass(frozen=True)
class ObserverModel:
    """The discrete model a friction estimate runs on.

    Attributes
    ----------
    transition, piston_input : ndarray
        ``x[k+1] = transition x[k] + piston_input δF_p[k]``.
    output, piston_feedthrough : ndarray
        ``y[k] = output x[k] + piston_feedthrough δF_p[k]``, rows as ``outputs``.
    friction_row, velocity_row : ndarray
        ``F = friction_row · x`` [N], ``ẋ_m = velocity_row · x`` [m/s].
    process, measurement : ndarray
        Noise covariances per step and per sample.
    outputs : tuple of str
        ``piston`` and then the mold sensor's signal, if any.
    rest : ndarray
        Piston and mold position [m] and the piston force [N] of the model at rest (no friction).
    step : float
        The sample period [s].
    frequency_hz, harmonics
        The oscillation's frequency and the harmonics in the friction model.
    """

    transition: np.ndarray
    piston_input: np.ndarray
    output: np.ndarray
    piston_feedthrough: np.ndarray
    friction_row: np.ndarray
    velocity_row: np.ndarray
    process: np.ndarray
    measurement: np.ndarray
    outputs: tuple[str, ...]
    rest: np.ndarray
    step: float
    frequency_hz: float
    harmonics: int
    piston_area: float


@dataclasses.dataclass(frozen=True)
class FrictionEstimate:
    """The friction force on the mold over time, as the observer sees it.

    Attributes
    ----------
    time : ndarray
        [s].
    filtered : ndarray
        The causal estimate (what a running caster would see) [N].
    smoothed : ndarray
        The two-sided estimate (offline analysis) [N].
    standard_deviation : float
        The smoother's steady-state standard deviation of the estimate [N].
    mold_sensor : str
        ``none``, ``position`` or ``acceleration``.
    frequency_hz : float
        The oscillation frequency the periodic part rotates at.
    harmonics : int
    mold_velocity : ndarray
        The smoothed mold velocity [m/s] (the friction–velocity loop's abscissa).
    settling_s : float
        Five time constants of the filter's slowest pole [s]: how long it takes to forget its start.
    consistency : float
        The mean squared normalised innovation per sensor: about 1 (or below, with sensors better than
        configured) where model and noise levels describe the recording; see :data:`INCONSISTENT`.
    warnings : tuple of str
        What makes the estimate doubtful (the servo at its pressure limits, an inconsistent filter).
    """

    time: np.ndarray
    filtered: np.ndarray
    smoothed: np.ndarray
    standard_deviation: float
    mold_sensor: str
    frequency_hz: float
    harmonics: int
    mold_velocity: np.ndarray
    settling_s: float
    consistency: float
    warnings: tuple[str, ...] = ()

    @property
    def consistent(self) -> bool:
        """Whether the model describes the recording (see :data:`INCONSISTENT`)."""
        return self.consistency <= INCONSISTENT


def observer_model(spec_json: str, sensors: SensorConfig, *, step: float, frequency_hz: float,
                   mold_sensor: MoldSensor, harmonics: int, force_scale: float) -> ObserverModel:
    """The discrete observer model of the plant in ``spec_json`` (its friction and end stops left out)."""
    if mold_sensor not in MOLD_SENSORS:
        raise ConfigError(f"mold sensor {mold_sensor!r}: one of {', '.join(MOLD_SENSORS)}")
    if not (isinstance(harmonics, int) and 0 <= harmonics):
        raise ConfigError(f"harmonics = {harmonics!r}: a whole number >= 0")
    if harmonics > most_harmonics(step, frequency_hz):
        raise ConfigError(f"harmonics = {harmonics}: the {harmonics}th harmonic of {frequency_hz:g} Hz is not below "
                          f"the recording's Nyquist frequency {0.5 / step:g} Hz; at most "
                          f"{most_harmonics(step, frequency_hz)}")
    noise = {"piston": sensors.position_noise, "position": sensors.mold_position_noise,
             "acceleration": sensors.mold_acceleration_noise}
    if not sensors.pressure_noise > 0:
        raise ConfigError("sensors.pressure_noise = 0: the observer weighs the measured piston force by its noise; "
                          "give the pressure transducers' standard deviation (a perfect sensor is a very small one)")
    for name in ("piston", mold_sensor):
        if name != "none" and not noise[name] > 0:
            key = {"piston": "position_noise", "position": "mold_position_noise",
                   "acceleration": "mold_acceleration_noise"}[name]
            raise ConfigError(f"sensors.{key} = 0: the observer weighs each sensor by its noise; give its "
                              "standard deviation (a perfect sensor is a very small one)")
    mech = _core.mechanical_model(spec_json, min(OBSERVER_CUTOFF_HZ, 0.45 / step))
    omega2, xi = np.asarray(mech["omega2"]), np.asarray(mech["damping"])
    inputs, outputs, feed = np.asarray(mech["input"]), np.asarray(mech["output"]), np.asarray(mech["feedthrough"])
    m = len(omega2)
    nf = 1 + 2 * harmonics
    n = 2 * m + nf
    # Friction in kN inside the filter: states of one order of magnitude keep the Riccati equation conditioned.
    kn = 1e3
    a = np.zeros((n, n))
    a[:m, m:2 * m] = np.eye(m)
    a[m:2 * m, :m] = -np.diag(omega2)
    a[m:2 * m, m:2 * m] = -xi
    pick = np.zeros(nf)
    pick[0] = 1.0
    pick[1::2] = 1.0
    a[m:2 * m, 2 * m:] = np.outer(inputs[:, 1], pick) * kn
    b = np.zeros(n)
    b[m:2 * m] = inputs[:, 0]
    # The harmonic phasors: transition by rotation exactly (their continuous part is skew, left out of `a`).
    cont = np.zeros((n + 1, n + 1))
    cont[:n, :n] = a
    cont[:n, n] = b
    block = scipy.linalg.expm(cont * step)
    transition, piston_input = block[:n, :n], block[:n, n]
    # The rotation of the harmonics was left out of `a`: the friction states are constant over a step there, so
    # the mechanics see each harmonic held over the step; the rotation is applied on their block.
    w = 2 * math.pi * frequency_hz * step
    for k in range(1, harmonics + 1):
        c, s = math.cos(k * w), math.sin(k * w)
        i = 2 * m + 2 * k - 1
        transition[i:i + 2, i:i + 2] = [[c, -s], [s, c]]
    friction_row = np.zeros(n)
    friction_row[2 * m:] = pick * kn
    velocity_row = np.zeros(n)
    velocity_row[m:2 * m] = outputs[1]
    def position(k: int) -> tuple[np.ndarray, float]:
        """Output ``k``'s row (the kept modes, and the dropped ones' static response to the friction) and its
        feedthrough of the piston force."""
        row = np.zeros(n)
        row[:m] = outputs[k]
        return row + feed[k, 1] * friction_row, float(feed[k, 0])

    sensed = [("piston", *position(0), sensors.position_noise)]
    if mold_sensor == "position":
        sensed.append(("mold", *position(1), sensors.mold_position_noise))
    elif mold_sensor == "acceleration":
        # ẍ_m = φ_m · η̈: the modal acceleration rows, the piston force's through the input.
        sensed.append(("mold_acceleration", outputs[1] @ a[m:2 * m, :], float(outputs[1] @ inputs[:, 0]),
                       sensors.mold_acceleration_noise))
    names = tuple(name for name, _, _, _ in sensed)
    rows = [row for _, row, _, _ in sensed]
    feeds = [f for _, _, f, _ in sensed]
    sigmas = [sigma for _, _, _, sigma in sensed]
    # Process noise: the measured piston force's noise drives the mechanics; the friction walks.
    area = _piston_area(spec_json)
    force_sigma = math.sqrt(2.0) * sensors.pressure_noise_pa * area
    q = np.outer(piston_input, piston_input) * force_sigma ** 2
    cycles = 1.0 / (frequency_hz * step)
    walk = WALK_PER_CYCLE * force_scale / kn
    q[2 * m, 2 * m] += walk ** 2 / cycles
    for k in range(1, harmonics + 1):
        i = 2 * m + 2 * k - 1
        sigma = HARMONIC_PER_CYCLE * force_scale / kn / math.sqrt(max(harmonics, 1))
        q[i, i] += sigma ** 2 / cycles
        q[i + 1, i + 1] += sigma ** 2 / cycles
    return ObserverModel(transition=transition, piston_input=piston_input, output=np.array(rows),
                         piston_feedthrough=np.array(feeds), friction_row=friction_row, velocity_row=velocity_row,
                         process=q,
                         measurement=np.diag(np.square(sigmas)), outputs=names,
                         rest=np.asarray(mech["rest"]), step=step, frequency_hz=frequency_hz, harmonics=harmonics,
                         piston_area=area)


def check_pressures(spec_json: str, data: Measurements, force: np.ndarray, rest_force: float) -> list[str]:
    """Refuse chamber pressures the model's servo cannot have (a unit or a column mixed up; ``force`` [N] is
    their piston force, against the ``rest_force`` that holds the model's weight); return warnings for what
    makes the estimate doubtful: the valve at its pressure limits, where the piston force changes faster than
    the samples show it."""
    servo = json.loads(spec_json)["plant"]["servo"]
    supply, tank = float(servo["supply_pressure"]), float(servo["tank_pressure"])
    warnings = []
    for name in ("pressure_a", "pressure_b"):
        p = getattr(data, name)
        median = float(np.nanmedian(p))
        lowest, highest = float(np.nanmin(p)), float(np.nanmax(p))
        if lowest < 0 or highest > 2 * supply or median < PRESSURE_FLOOR * supply:
            raise ConfigError(f"{name}: values {lowest:.4g} … {highest:.4g} Pa (median {median:.4g} Pa) are not a "
                              f"loaded chamber of the model's servo (tank {tank:.4g} Pa, supply {supply:.4g} Pa): is "
                              "the unit right? name it, e.g. `pressure_a [MPa]`, `[bar]` or `[psi]`")
        span = supply - tank
        near = float(np.mean((p < tank + SATURATION_BAND * span) | (p > supply - SATURATION_BAND * span)))
        if near > SATURATED_SHARE:
            warnings.append(f"{name} is within {100 * SATURATION_BAND:g} % of the tank or the supply pressure in "
                            f"{100 * near:.1f} % of the samples: the valve saturates, the piston force changes "
                            "faster than the samples show, and the estimate is not to be trusted there")
    mean, rest = float(np.nanmean(force)), rest_force
    if rest != 0 and mean / rest < -0.5:
        raise ConfigError(f"the mean piston force a (P_A − P_B) = {mean:.4g} N pushes against the {rest:.4g} N "
                          "with which the model holds its weight: are pressure_a and pressure_b swapped?")
    return warnings


def most_harmonics(step: float, frequency_hz: float) -> int:
    """The most harmonics of ``frequency_hz`` below the Nyquist frequency of samples ``step`` apart."""
    return math.ceil(0.5 / (step * frequency_hz)) - 1


def _piston_area(spec_json: str) -> float:
    return float(json.loads(spec_json)["plant"]["servo"]["piston_area"])


def oscillation_frequency(time: np.ndarray, piston: np.ndarray, step: float) -> float:
    """The piston's strongest frequency [Hz], refined between FFT bins (a parabola through the log peak);
    refused where no line stands out of the spectrum or fewer than :data:`MIN_PERIODS` periods are recorded."""
    held = _held(piston)
    x = held - held.mean()
    window = np.hanning(len(x))
    spectrum = np.abs(np.fft.rfft(x * window))
    spectrum[0] = 0.0
    k = int(np.argmax(spectrum))
    if k == 0 or k >= len(spectrum) - 1 or not spectrum[k] > LINE_SHARE * np.median(spectrum[1:]):
        raise ConfigError("piston: no oscillation found in the recording (no line stands out of its spectrum): "
                          "the observer's periodic part needs the oscillation's frequency")
    if k < MIN_PERIODS:
        raise ConfigError(f"piston: its strongest line, {k / (len(x) * step):.4g} Hz, makes {k} "
                          f"periods of the recording: at least {MIN_PERIODS} are needed to analyse an oscillation")
    lo, mid, hi = np.log(spectrum[k - 1:k + 2] + 1e-300)
    shift = 0.5 * (lo - hi) / (lo - 2 * mid + hi) if (lo - 2 * mid + hi) != 0 else 0.0
    return float((k + shift) / (len(x) * step))


def checked_frequency(data: Measurements, frequency_hz: float | None) -> float:
    """The oscillation frequency: the piston's strongest line, or ``frequency_hz`` checked against what the
    recording can hold (below its Nyquist frequency, at least :data:`MIN_PERIODS` periods) and against that line
    (within :data:`FREQUENCY_AGREEMENT` of it)."""
    line = oscillation_frequency(data.time, data.piston, data.step)
    check_oscillation(line, data.step, "piston")
    if frequency_hz is None:
        return line
    nyquist, span = 0.5 / data.step, data.step * len(data.time)
    if not (math.isfinite(frequency_hz) and MIN_PERIODS / span <= frequency_hz < nyquist):
        raise ConfigError(f"frequency = {frequency_hz!r} Hz: the recording holds an oscillation from "
                          f"{MIN_PERIODS / span:.4g} Hz ({MIN_PERIODS} periods) to its Nyquist frequency "
                          f"{nyquist:g} Hz")
    if abs(frequency_hz / line - 1) > FREQUENCY_AGREEMENT:
        raise ConfigError(f"frequency = {frequency_hz:g} Hz: the piston's strongest line is at {line:.5g} Hz; the "
                          f"periodic part must rotate within {100 * FREQUENCY_AGREEMENT:g} % of the oscillation (leave "
                          "the frequency out to take the line's)")
    return frequency_hz


def estimate_friction(spec_json: str, data: Measurements, sensors: SensorConfig, *, mold_sensor: MoldSensor,
                      harmonics: int | None = None, frequency_hz: float | None = None) -> FrictionEstimate:
    """The friction force on the mold from ``data``, with the model of ``spec_json``.

    Parameters
    ----------
    spec_json : str
        The run specification of the plant as modelled (its mold mass is the model's).
    data : Measurements
        Piston position and chamber pressures, and the mold sensor's signal if ``mold_sensor`` names one.
    sensors : SensorConfig
        Noise levels: they weigh the sensors against each other and against the model.
    mold_sensor : {"none", "position", "acceleration"}
    harmonics : int, optional
        Harmonics of the oscillation in the friction's periodic part (default: :data:`DEFAULT_HARMONICS`).
    frequency_hz : float, optional
        The oscillation frequency (default: the piston's strongest, from the data).
    """
    if mold_sensor not in MOLD_SENSORS:
        raise ConfigError(f"mold sensor {mold_sensor!r}: one of {', '.join(MOLD_SENSORS)}")
    signal = {"none": None, "position": data.mold, "acceleration": data.mold_acceleration}[mold_sensor]
    if mold_sensor != "none" and signal is None:
        raise ConfigError(f"mold sensor {mold_sensor}: the recording has no such signal")
    frequency = checked_frequency(data, frequency_hz)
    cut: list[str] = []
    if harmonics is None:
        # The default, within what the sampling resolves (a harmonic given is checked, not cut), and said where
        # the sampling cuts it.
        default, held = DEFAULT_HARMONICS[mold_sensor], most_harmonics(data.step, frequency)
        harmonics = min(default, held)
        if held < default:
            cut.append(f"{harmonics} harmonics of {frequency:.4g} Hz in the friction model, not the {default} it "
                       f"takes by default: the {1 / data.step:.4g} Hz sampling's Nyquist frequency "
                       f"{0.5 / data.step:.4g} Hz holds no more; friction content above it is not estimated")
    force = _piston_area(spec_json) * (data.pressure_a - data.pressure_b)
    spread = float(np.nanstd(force))
    scale = max(spread, 1.0)
    model = observer_model(spec_json, sensors, step=data.step, frequency_hz=frequency, mold_sensor=mold_sensor,
                           harmonics=harmonics, force_scale=scale)
    rest = model.rest
    warnings = check_pressures(spec_json, data, force, float(rest[2]))
    measured = [data.piston - rest[0]]
    if mold_sensor == "position":
        measured.append(data.mold - rest[1])
    elif mold_sensor == "acceleration":
        measured.append(data.mold_acceleration)
    y = np.column_stack(measured)
    u = _held(force - rest[2])
    states = model.transition.shape[0]
    # The filter keeps the predicted, filtered and smoothed states of every sample, and works on a few more.
    check_memory(8.0 * len(u) * (5 * states + 4 * y.shape[1]), f"the friction estimate of {len(u)} samples with "
                 f"{states} states", "analyse a shorter window, or fewer harmonics")
    filtered, smoothed, variance, consistency, settling = _kalman(model, y, u)
    return FrictionEstimate(
        time=data.time, filtered=filtered @ model.friction_row, smoothed=smoothed @ model.friction_row,
        standard_deviation=math.sqrt(max(float(model.friction_row @ variance @ model.friction_row), 0.0)),
        mold_sensor=mold_sensor, frequency_hz=frequency, harmonics=harmonics,
        mold_velocity=smoothed @ model.velocity_row, settling_s=settling, consistency=consistency,
        warnings=tuple(cut) + tuple(warnings) + _consistency_warning(consistency, model.outputs))


def _consistency_warning(consistency: float, outputs: tuple[str, ...]) -> tuple[str, ...]:
    if consistency <= INCONSISTENT:
        return ()
    return (f"the filter's innovations are {consistency:.3g}× the mean square its model and the sensors' noise "
            f"levels predict ({', '.join(outputs)}; about 1 when they describe the recording): another plant, a "
            "sensor in another unit or on another column, or a servo at its limits",)


def _longest_run(flags: np.ndarray) -> int:
    """The longest run of True in ``flags``."""
    if not flags.any():
        return 0
    edges = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return int(np.max(np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)))


def _held(values: np.ndarray) -> np.ndarray:
    """``values`` with each NaN replaced by the last value before it (0 before the first)."""
    valid = np.isfinite(values)
    if valid.all():
        return values
    last = np.where(valid, np.arange(values.size), 0)
    np.maximum.accumulate(last, out=last)
    return np.where(valid[last], values[last], 0.0)


def _kalman(model: ObserverModel, y: np.ndarray, u: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Steady-state Kalman filter and Rauch–Tung–Striebel smoother: the filtered and smoothed states (one row
    per sample), the smoother's steady-state covariance, the filter's consistency (the mean of the
    normalised innovations' squares per output over the last 80 % of the samples: about 1 where the model and
    the sensors' noise levels describe the recording, much more where they do not) and its settling time
    (five time constants of its slowest pole) [s]."""
    phi, gamma, c, d = model.transition, model.piston_input, model.output, model.piston_feedthrough
    q, r = model.process, model.measurement
    try:
        prior = scipy.linalg.solve_discrete_are(phi.T, c.T, q, r)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ConfigError(f"the observer has no steady state with these sensors ({exc}): the friction is not "
                          "observable from them") from None
    innovation = c @ prior @ c.T + r
    gain = scipy.linalg.solve(innovation, c @ prior, assume_a="pos").T
    posterior = prior - gain @ c @ prior
    # G = P Φᵀ (P⁻)⁻¹ by least squares: with nearly perfect sensors P⁻ is close to singular.
    smoother = scipy.linalg.lstsq(prior, phi @ posterior)[0].T
    n, samples = phi.shape[0], len(u)
    x = np.zeros(n)
    predicted = np.empty((samples, n))
    filtered = np.empty((samples, n))
    innovations = y - u[:, None] * d[None, :]
    # A sample with a sensor missing is predicted, not corrected (its row is left out of the consistency).
    measured = np.isfinite(innovations).all(axis=1)
    correct = np.eye(n) - gain @ c
    residuals = np.full_like(innovations, np.nan)
    for k in range(samples):
        predicted[k] = x
        if measured[k]:
            residuals[k] = innovations[k] - c @ x
            x = correct @ x + gain @ innovations[k]
        filtered[k] = x
        x = phi @ x + gamma * u[k]
    smoothed = np.empty_like(filtered)
    smoothed[-1] = filtered[-1]
    for k in range(samples - 2, -1, -1):
        smoothed[k] = filtered[k] + smoother @ (smoothed[k + 1] - predicted[k + 1])
    # The smoother's steady covariance: P_s = P + G (P_s − P⁻) Gᵀ.
    variance = scipy.linalg.solve_discrete_lyapunov(smoother, posterior - smoother @ prior @ smoother.T)
    tail = residuals[samples // 5:]
    tail = tail[np.isfinite(tail).all(axis=1)]
    consistency = float(np.mean(np.sum(tail * scipy.linalg.solve(innovation, tail.T, assume_a="pos").T, axis=1)))
    slowest = float(np.max(np.abs(np.linalg.eigvals(correct @ phi))))
    settling = 5.0 * model.step / -math.log(slowest) if 0.0 < slowest < 1.0 else math.inf
    return filtered, smoothed, variance, consistency / c.shape[0], settling
