"""What an operator may change in a running session, checked once for every door (OPC UA, the web view).

Each input has a physical range (:class:`Input`), and some a check of the plant beside it: a skewed
waveform's shape must be carried by the control samples at the frequency served (the spec's own rule,
``_core.check_waveform_sampling``), and a filter width must pass the design's stability checks. A value
that fails is refused with its reason (:class:`ControlRefused`), nothing is applied, and the loop keeps what
it had. The reference's amplitude and frequency are changed together (the loop takes them as one pair), so
the last value each door wrote is kept here, shared by every door.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading

from moldosc import _core
from moldosc.errors import ConfigError

__all__ = ["ACTIONS", "ControlRefused", "Controls", "Input", "finite_number", "shown"]

#: The session's actions: each a call on the loop; "restore" needs a "save" before it.
ACTIONS = ("start", "stop", "reset", "save", "restore")


def shown(value: object) -> str:
    """A value a client sent, for a message: a number as written, a text quoted, either cut to 40 characters."""
    text = repr(value) if isinstance(value, str) else str(value)
    return text if len(text) <= 40 else text[:40] + "…"


def finite_number(value: object) -> float | None:
    """``value`` as a float if it is a finite JSON/OPC UA number (not a bool, not an integer too large for a
    double), else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


class ControlRefused(ConfigError):
    """A value or action an operator asked for and did not get, with the reason (one line)."""


@dataclasses.dataclass(frozen=True)
class Input:
    """One writable input: its name in messages and on OPC UA, unit, range and what it does."""

    key: str
    name: str
    unit: str
    low: float
    high: float
    description: str


class Controls:
    """The writable inputs of ``session`` (a :class:`~moldosc.serve.server.RealtimeSession`) and their checks.

    Thread-safe: each door calls :meth:`set` from its own thread. A filter width runs the design's checks
    (a fraction of a second): call :meth:`set` for ``"zeta"`` off any event loop.
    """

    def __init__(self, session) -> None:
        self.session = session
        self._lock = threading.Lock()
        self._saved = None
        plant = session.plant
        op = plant.operation
        self._reference = (op.reference_amplitude, op.reference_frequency)
        self._alpha = op.waveform.alpha
        self._zeta = op.imc_zeta
        inputs: list[Input] = []
        if session.controller == "external":
            limit = plant.servo.spool_limit
            inputs.append(Input("u", "u", "m", -limit, limit, f"valve command, within ±{limit} m"))
        else:
            stroke = plant.servo.half_stroke
            inputs.append(Input("amplitude", "reference_amplitude", "m", 0.0, stroke / 2,
                                f"stroke amplitude, within [0, {stroke / 2} m]"))
            low, high = op.served_frequencies()
            inputs.append(Input("frequency", "reference_frequency", "Hz", low, high,
                                f"oscillation frequency, within [{low:.6g}, {high:.6g}] Hz"))
            alphas = op.served_alphas()
            if alphas is not None:
                inputs.append(Input("alpha", "waveform_alpha", "1", alphas[0], alphas[1],
                                    "modification ratio of the skewed waveform (the mold rises for T(1+α)/2), "
                                    f"within [{alphas[0]:.4g}, {alphas[1]:.4g}] (checked offline at the start); "
                                    "from the piston's next top dead centre"))
            if session.controller == "imc":
                inputs.append(Input("zeta", "imc_zeta", "1", 1e-3, 1.0,
                                    "filter width zeta, within (0, 1]; refused where the design's stability "
                                    "check fails"))
        self.inputs = {i.key: i for i in inputs}

    def values(self) -> dict[str, float | None]:
        """Each input's value as last set (the valve command: None, it is the controller's)."""
        with self._lock:
            known = {"amplitude": self._reference[0], "frequency": self._reference[1], "alpha": self._alpha,
                     "zeta": self._zeta}
        return {key: known.get(key) for key in self.inputs}

    def set(self, key: str, value: float) -> None:
        """Apply ``value`` to the input ``key`` after its checks.

        Raises
        ------
        ControlRefused
            An unknown input, a value that is not a finite number in its range, or one the plant's check
            refuses; the reason names the input, the value and what is allowed.
        """
        spec = self.inputs.get(key)
        if spec is None:
            raise ControlRefused(f"{key!r}: not an input of this session (its inputs: {', '.join(self.inputs)})",
                                 key="input")
        number = finite_number(value)
        if number is None:
            raise ControlRefused(f"{spec.name} = {shown(value)}: must be a finite number", key=spec.name)
        value = number
        if not spec.low <= value <= spec.high:
            unit = "" if spec.unit == "1" else f" {spec.unit}"
            raise ControlRefused(f"{spec.name} = {value:.10g}: allowed {spec.low:.6g} … {spec.high:.6g}{unit}",
                                 key=spec.name)
        realtime = self.session.realtime
        try:
            if key == "u":
                realtime.write_command(value)
            elif key == "zeta":
                self._set_zeta(value)
            else:
                with self._lock:
                    if key == "alpha":
                        self._check_shape(value, self._reference[1])
                        realtime.set_waveform_alpha(value)
                        self._alpha = value
                    else:
                        amplitude, frequency = self._reference
                        amplitude = value if key == "amplitude" else amplitude
                        frequency = value if key == "frequency" else frequency
                        self._check_shape(self._alpha, frequency)
                        realtime.set_oscillation(amplitude, frequency)
                        self._reference = (amplitude, frequency)
        except ControlRefused:
            raise
        except (ValueError, _core.ParameterError) as exc:
            raise ControlRefused(f"{spec.name} = {value:.10g}: {' '.join(str(exc).split())}",
                                 key=spec.name) from None

    def act(self, action: str) -> None:
        """Start, stop (pause), reset, save or restore the loop; ControlRefused for an unknown action or a
        restore with nothing saved."""
        realtime = self.session.realtime
        if action == "start":
            realtime.start()
        elif action == "stop":
            realtime.pause()
        elif action == "reset":
            realtime.reset()
        elif action == "save":
            saved = realtime.save()
            with self._lock:
                self._saved = saved
        elif action == "restore":
            with self._lock:
                saved = self._saved
            if saved is None:
                raise ControlRefused("restore: nothing saved yet (save first)", key="action")
            realtime.restore(saved)
        else:
            raise ControlRefused(f"action {action!r}: one of {', '.join(ACTIONS)}", key="action")

    def _check_shape(self, alpha: float | None, frequency: float) -> None:
        """ParameterError for a skewed shape the control samples cannot carry at ``frequency``."""
        if alpha is None:
            return
        rate = self.session.plant.operation.control_rate
        _core.check_waveform_sampling(json.dumps({"kind": "skewed", "alpha": alpha}), frequency, rate)

    def _set_zeta(self, zeta: float) -> None:
        """The design's checks (technical condition, exact poles) with the new width; applied if it passes."""
        from moldosc.design import ConditionViolated, design_filters

        plant = self.session.plant.with_section("operation", imc_zeta=zeta)
        try:
            design_filters(plant)
        except ConditionViolated as exc:
            raise ControlRefused(f"imc_zeta = {zeta:.10g}: the design's stability check fails ({exc})",
                                 key="imc_zeta") from None
        with self._lock:
            self.session.realtime.set_filter_zeta(zeta)
            self.session.plant = plant
            self._zeta = zeta
