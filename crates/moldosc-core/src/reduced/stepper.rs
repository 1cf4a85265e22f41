//! The modal step: ETD2 on the reduced plant, one propagator per step
//! length, and steps refined where a stiff force element is engaged.
//!
//! A regular step that continues the last one is the exponential
//! Adams–Bashforth step ([`Etd2::step_adams`]): one evaluation of the plant
//! (the valve) a step, at its start, which the simulation makes anyway for
//! its outputs. The first step, a step of another length, one after a state
//! the stepper did not produce itself and one where the remainder is not
//! affine in the command (the spool at its travel limit, a spool without
//! dynamics) are the two-stage ETD2RK step.
//!
//! ETD2 is exact on the linear part for any step, but takes the nonlinear
//! force elements explicitly: a stiff one (an end stop in contact) bounds
//! the step by what it adds to the kept modes
//! ([`ReducedPlant::force_rate`]). Such an element acts only over part of a
//! run, so a step is first taken whole; where the element is engaged at its
//! start, its predicted end point or its end (or the whole step left the stroke on the way in), it is
//! taken again from its start in the refined substeps. Away from the stops
//! every step is the one the plant without them takes, bit for bit.

use crate::error::{Error, Result};
use crate::integrate::{Etd2, Semilinear, StepController, StepLimits};

use super::ReducedPlant;

/// `|λh|` up to which the explicit part of the modal step (the nonlinear
/// force elements on the kept modes) is stable. Measured on the testbed's
/// end stops against `rk4` (tests/doors.rs): at 1 the resting depth agrees
/// to 0.1 %; at 2 it is off by 0.6 %; at 4 the contact goes unstable.
pub const EXPLICIT_LIMIT: f64 = 1.0;

/// `h` times [`Semilinear::explicit_rate`] up to which a regular step is the
/// exponential Adams–Bashforth one: its explicit part is stable to 1 on the
/// negative real axis (ETD2RK's to 2). Measured on the testbed driven into
/// its end stops at full valve opening (tests/doors.rs): the multistep beyond
/// it, at rates to 2 per step, left the full model by 1.1 mm.
pub const ADAMS_LIMIT: f64 = 0.0;

/// Propagators kept for step lengths other than the regular one (the
/// remainders of communication steps and their refinements).
const OTHER_LENGTHS: usize = 8;

/// ETD2 on one reduced plant.
#[derive(Debug, Clone)]
pub struct ModalStepper {
    plant: ReducedPlant,
    regular: Etd2,
    /// Substeps per step while a stiff element is engaged (1: none is stiff).
    refine: usize,
    others: Vec<(f64, Etd2)>,
    saved: Vec<f64>,
    last: LastStep,
    /// `N` and its command slope at the start of the step being taken, and `N*` of the one before.
    current: Vec<f64>,
    slope: Vec<f64>,
    previous: Vec<f64>,
}

/// What the multistep needs of the regular step just taken: where it ended
/// (the next step continues it only from there), `N` and its command slope
/// at its start, and the command it held.
#[derive(Debug, Clone)]
struct LastStep {
    valid: bool,
    time: f64,
    state: Vec<f64>,
    remainder: Vec<f64>,
    slope: Vec<f64>,
    command: f64,
}

impl LastStep {
    fn continued_by(&self, t: f64, y: &[f64]) -> bool {
        self.valid && self.time == t && self.state == y
    }
}

impl ModalStepper {
    /// The stepper of `plant` for regular steps of `step` \[s\], refined as
    /// `controller` divides a step under the force elements' rate.
    pub fn new(plant: ReducedPlant, step: f64, controller: &dyn StepController) -> Self {
        let refine = match plant.force_rate() {
            Some(rate) => controller.substeps(step, &StepLimits { stability: Some((EXPLICIT_LIMIT, rate)), accuracy: None }),
            None => 1,
        };
        let (len, width) = (plant.state_len(), plant.varying().len());
        Self {
            regular: Etd2::new(&plant, step),
            saved: vec![0.0; len],
            plant,
            refine,
            others: Vec::new(),
            last: LastStep {
                valid: false,
                time: 0.0,
                state: vec![0.0; len],
                remainder: vec![0.0; width],
                slope: vec![0.0; width],
                command: 0.0,
            },
            current: vec![0.0; width],
            slope: vec![0.0; width],
            previous: vec![0.0; width],
        }
    }

    pub fn plant(&self) -> &ReducedPlant {
        &self.plant
    }

    /// Substeps a step is divided into where a stiff force element is engaged.
    pub fn refinement(&self) -> usize {
        self.refine
    }

    /// Advances `y` from `t` by `h` \[s\] with `command` held; `start`, if
    /// given, is `N` at `(t, y)` already evaluated.
    pub fn step(&mut self, t: f64, h: f64, y: &mut [f64], command: f64, start: Option<&[f64]>) -> Result<()> {
        let regular = (h - self.regular.step_size()).abs() <= 1e-12 * self.regular.step_size();
        let continues = regular && self.last.continued_by(t, y);
        self.last.valid = false;
        let refined = self.refine > 1;
        if refined && self.plant.stiff_force_engaged(t, y) {
            return self.refined(t, h, y, command);
        }
        let plant = &self.plant;
        match start {
            Some(n) => self.current.copy_from_slice(n),
            None => plant.remainder_at(t, y, command, &mut self.current)?,
        }
        // The slope serves the next step (its N* from this one's N); the rate this step's stability.
        let affine = plant.command_slope(y, &mut self.slope);
        let stable = plant.explicit_rate(y, command).is_some_and(|rate| rate * h <= ADAMS_LIMIT);
        if continues && stable {
            if refined {
                self.saved.copy_from_slice(y);
            }
            for ((p, r), s) in self.previous.iter_mut().zip(&self.last.remainder).zip(&self.last.slope) {
                *p = r + s * (command - self.last.command);
            }
            self.regular.step_adams(y, &self.current, &self.previous);
            // The step evaluated nothing at its end: whether it left the stroke or met a stiff element there is
            // asked (the next step's evaluation would find the first only after the fact).
            if refined {
                let left = self.plant.remainder_at(t + h, y, command, &mut self.previous).is_err();
                if left || self.plant.stiff_force_engaged(t + h, y) {
                    y.copy_from_slice(&self.saved);
                    return self.refined(t, h, y, command);
                }
            }
            self.plant.project(y);
            self.remember(t + h, y, command, affine);
            return Ok(());
        }
        self.two_stage(t, h, y, command, regular && affine)
    }

    /// Keeps what the next regular step needs to continue from `(t, y)`.
    fn remember(&mut self, t: f64, y: &[f64], command: f64, affine: bool) {
        self.last.valid = affine;
        self.last.time = t;
        self.last.state.copy_from_slice(y);
        self.last.remainder.copy_from_slice(&self.current);
        self.last.slope.copy_from_slice(&self.slope);
        self.last.command = command;
    }

    /// The ETD2RK step from `N = self.current` at its start, refined where a stiff element acts.
    fn two_stage(&mut self, t: f64, h: f64, y: &mut [f64], command: f64, continuable: bool) -> Result<()> {
        let refined = self.refine > 1;
        {
            if refined {
                self.saved.copy_from_slice(y);
            }
            let plant = &self.plant;
            let etd = propagator(&mut self.regular, &mut self.others, plant, h);
            let taken = etd.step_from_at(plant, t, y, command, &self.current);
            let taken = match taken {
                Ok(()) if !refined => Ok(true),
                // Engaged at neither point the step evaluated the forces at, nor where it ended.
                Ok(()) => Ok(!(plant.stiff_force_engaged(t + h, etd.predicted()) || plant.stiff_force_engaged(t + h, y))),
                Err(e) if !(refined && matches!(e, Error::PistonOutsideStroke { .. })) => Err(e),
                Err(_) => Ok(false),
            };
            if taken? {
                plant.project(y);
                self.remember(t + h, y, command, continuable);
                return Ok(());
            }
            y.copy_from_slice(&self.saved);
        }
        self.refined(t, h, y, command)
    }

    /// The step in [`Self::refinement`] substeps (a stiff element acts).
    fn refined(&mut self, t: f64, h: f64, y: &mut [f64], command: f64) -> Result<()> {
        let fine = h / self.refine as f64;
        for k in 0..self.refine {
            let plant = &self.plant;
            propagator(&mut self.regular, &mut self.others, plant, fine).step_at(plant, t + k as f64 * fine, y, command)?;
            plant.project(y);
        }
        Ok(())
    }
}

/// The propagator for steps of `h`: the regular one, or one of another
/// length made once (the last [`OTHER_LENGTHS`] are kept).
fn propagator<'a>(regular: &'a mut Etd2, others: &'a mut Vec<(f64, Etd2)>, plant: &ReducedPlant, h: f64) -> &'a mut Etd2 {
    if (h - regular.step_size()).abs() <= 1e-12 * regular.step_size() {
        return regular;
    }
    let i = match others.iter().position(|(len, _)| *len == h) {
        Some(i) => i,
        None => {
            if others.len() >= OTHER_LENGTHS {
                others.remove(0);
            }
            others.push((h, Etd2::new(plant, h)));
            others.len() - 1
        }
    };
    &mut others[i].1
}
