"""The shape of one period of the reference, as a configuration section
(``[operation.waveform]``, docs/waveforms.md); the core's ``waveform.rs``
holds the rules and checks every shape."""

from __future__ import annotations

import json
from typing import Any, Literal

from pydantic import Field, StrictFloat, StrictInt, model_validator

from moldosc import _core
from moldosc.fields import Section

__all__ = ["WAVEFORM_KINDS", "WaveformConfig"]

WAVEFORM_KINDS = ("sinusoidal", "skewed", "harmonics", "table")


class WaveformConfig(Section):
    """The shape of one period of the reference (docs/waveforms.md).

    Every shape is scaled to zero mean and the stroke ``2 × reference_amplitude``
    peak to peak; the core checks it (one rule, in ``waveform.rs``).
    """

    kind: Literal["sinusoidal", "skewed", "harmonics", "table"] = Field(
        default="sinusoidal", description="sinusoidal, skewed (alpha), harmonics (terms) or table (samples)")
    alpha: StrictFloat | None = Field(
        default=None, description="skewed: modification ratio α of the mold's waveform: the mold rises for "
                                  "T(1+α)/2 and falls for T(1−α)/2 (α > 0 shortens the negative strip)")
    terms: list[tuple[StrictInt, StrictFloat, StrictFloat]] | None = Field(
        default=None, description="harmonics: [[order, relative amplitude, phase deg], ...] of the piston's "
                                  "reference, a sin(kθ + φ) each", json_schema_extra={"unit": "[-, -, deg]"})
    samples: list[StrictFloat] | None = Field(
        default=None, description="table: the piston's reference over one period, uniformly in phase "
                                  "(periodic cubic spline)", json_schema_extra={"unit": "-"})

    @model_validator(mode="after")
    def _parameters_of_its_kind(self):
        needs = {"skewed": "alpha", "harmonics": "terms", "table": "samples"}
        for kind, key in needs.items():
            given = getattr(self, key) is not None
            if kind == self.kind and not given:
                raise ValueError(f"waveform.{key}: missing: the {kind} waveform needs it")
            if kind != self.kind and given:
                raise ValueError(f"waveform.{key}: given, but the {self.kind} waveform has no {key} (it belongs to "
                                 f"kind = \"{kind}\"; to change the kind with --set give the whole table, e.g. "
                                 f"--set 'operation.waveform={{kind=\"{self.kind}\"}}')")
        try:
            _core.waveform_extent(json.dumps(self.to_spec()))
        except _core.ParameterError as exc:
            # The core's rule, in the configuration's words: `reference.waveform.terms[1].order` → waveform.…
            text = str(exc).replace("run specification: `reference.", "").replace("`: ", ": ", 1)
            raise ValueError(text) from None
        return self

    def to_spec(self) -> dict[str, Any]:
        """The run specification's ``reference.waveform``."""
        if self.kind == "skewed":
            return {"kind": "skewed", "alpha": self.alpha}
        if self.kind == "harmonics":
            assert self.terms is not None
            return {"kind": "harmonics",
                    "terms": [{"order": k, "amplitude": a, "phase_deg": p} for k, a, p in self.terms]}
        if self.kind == "table":
            return {"kind": "table", "samples": list(self.samples or [])}
        return {"kind": "sinusoidal"}

    def extent(self) -> tuple[float, float]:
        """``(min, max)`` of the normalised shape (peak to peak 2)."""
        lo, hi, _ = _core.waveform_extent(json.dumps(self.to_spec()))
        return lo, hi
