//! What an exported FMU is: the structure fixed at export (beam model, cells,
//! controller, rates) and the start values of its parameters.
//!
//! It travels as `resources/moldosc-plant.cfg`, one `key = value` per line,
//! written by `moldosc fmu export` and read by the FMU at instantiation; the
//! same text generates `modelDescription.xml`, and its hash is the GUID, so
//! the description and the binary's behaviour cannot drift apart.

use moldosc_core::{BeamParams, ServoParams};

use crate::variables::{beam_field, servo_field, unset_beam, unset_servo, BEAM_PARAMETERS, SERVO_PARAMETERS};

/// Where the spool command comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerKind {
    /// Input `u`: the importer's controller drives the valve.
    None,
    /// Input `r`: the FMU runs `u = K (r − x_p)`.
    P,
    /// Input `r`: P + internal-model filters.
    Imc,
}

impl ControllerKind {
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::None => "none",
            ControllerKind::P => "p",
            ControllerKind::Imc => "imc",
        }
    }
}

/// An FMU's structure and parameter start values (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct FmuConfig {
    pub preset: String,
    pub controller: ControllerKind,
    /// Beam model name (`fd`, `spectral`; see the core's `FdScheme`).
    pub model: String,
    pub n: usize,
    /// Controller sample rate \[Hz\] (also the internal clock with `none`).
    pub rate_hz: f64,
    pub integrator: String,
    pub modal_cutoff_hz: f64,
    pub spool_dynamics: bool,
    pub gain: f64,
    pub imc_zeta: f64,
    pub imc_frequencies_hz: Vec<f64>,
    pub imc_phases_deg: Vec<f64>,
    pub beam: BeamParams,
    pub servo: ServoParams,
}

fn number(key: &str, value: &str) -> Result<f64, String> {
    value.trim().parse::<f64>().map_err(|_| format!("`{key}` = {value:?} is not a number"))
}

fn list(key: &str, value: &str) -> Result<Vec<f64>, String> {
    value.split(',').filter(|v| !v.trim().is_empty()).map(|v| number(key, v)).collect()
}

impl FmuConfig {
    /// Parses the `key = value` text (unknown or missing keys are errors).
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut pairs = std::collections::BTreeMap::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let (key, value) = line.split_once('=').ok_or_else(|| format!("line {}: expected key = value", i + 1))?;
            pairs.insert(key.trim().to_string(), value.trim().to_string());
        }
        let mut take = |key: &str| pairs.remove(key).ok_or_else(|| format!("missing key `{key}`"));
        let controller = match take("controller")?.as_str() {
            "none" => ControllerKind::None,
            "p" => ControllerKind::P,
            "imc" => ControllerKind::Imc,
            other => return Err(format!("`controller` = {other:?}: must be none, p or imc")),
        };
        let mut beam = unset_beam();
        for (i, (name, ..)) in BEAM_PARAMETERS.iter().enumerate() {
            *beam_field(&mut beam, i) = number(name, &take(name)?)?;
        }
        let mut servo = unset_servo();
        for (i, (name, ..)) in SERVO_PARAMETERS.iter().enumerate() {
            *servo_field(&mut servo, i) = number(name, &take(name)?)?;
        }
        let config = Self {
            preset: take("preset")?,
            controller,
            model: take("model")?,
            n: take("n")?.parse().map_err(|_| "`n` must be a positive integer".to_string())?,
            rate_hz: number("rate_hz", &take("rate_hz")?)?,
            integrator: take("integrator")?,
            modal_cutoff_hz: number("modal_cutoff_hz", &take("modal_cutoff_hz")?)?,
            spool_dynamics: match take("spool_dynamics")?.as_str() {
                "true" => true,
                "false" => false,
                other => return Err(format!("`spool_dynamics` = {other:?}: must be true or false")),
            },
            gain: number("gain", &take("gain")?)?,
            imc_zeta: number("imc_zeta", &take("imc_zeta")?)?,
            imc_frequencies_hz: list("imc_frequencies_hz", &take("imc_frequencies_hz")?)?,
            imc_phases_deg: list("imc_phases_deg", &take("imc_phases_deg")?)?,
            beam,
            servo,
        };
        if let Some(key) = pairs.keys().next() {
            return Err(format!("unknown key `{key}`"));
        }
        if config.imc_phases_deg.len() != config.imc_frequencies_hz.len() {
            return Err("imc_phases_deg needs one phase per imc frequency".to_string());
        }
        if config.controller == ControllerKind::Imc && config.imc_frequencies_hz.is_empty() {
            return Err("controller imc needs at least one imc frequency".to_string());
        }
        Ok(config)
    }

    /// The text [`Self::parse`] reads back.
    pub fn to_text(&self) -> String {
        let join = |v: &[f64]| v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", ");
        let mut out = format!(
            "preset = {}\ncontroller = {}\nmodel = {}\nn = {}\nrate_hz = {:?}\nintegrator = {}\nmodal_cutoff_hz = {:?}\n\
             spool_dynamics = {}\ngain = {:?}\nimc_zeta = {:?}\nimc_frequencies_hz = {}\nimc_phases_deg = {}\n",
            self.preset,
            self.controller.name(),
            self.model,
            self.n,
            self.rate_hz,
            self.integrator,
            self.modal_cutoff_hz,
            self.spool_dynamics,
            self.gain,
            self.imc_zeta,
            join(&self.imc_frequencies_hz),
            join(&self.imc_phases_deg),
        );
        let (mut beam, mut servo) = (self.beam, self.servo);
        for (i, (name, ..)) in BEAM_PARAMETERS.iter().enumerate() {
            out += &format!("{name} = {:?}\n", *beam_field(&mut beam, i));
        }
        for (i, (name, ..)) in SERVO_PARAMETERS.iter().enumerate() {
            out += &format!("{name} = {:?}\n", *servo_field(&mut servo, i));
        }
        out
    }

    /// `{8-4-4-4-12}` hex GUID from a 128-bit FNV-1a hash of [`Self::to_text`].
    pub fn guid(&self) -> String {
        let mut h: u128 = 0x6c62272e07bb014262b821756295c58d;
        for b in self.to_text().bytes() {
            h ^= u128::from(b);
            h = h.wrapping_mul(0x0000000001000000000000000000013B);
        }
        let hex = format!("{h:032x}");
        format!("{{{}-{}-{}-{}-{}}}", &hex[0..8], &hex[8..12], &hex[12..16], &hex[16..20], &hex[20..32])
    }
}
