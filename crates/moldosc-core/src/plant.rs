//! The coupled plant of SPEC §4: the servo's piston is the beam's left end.
//!
//! The piston position is the beam's prescribed boundary value and the beam's
//! shear force acts back on the piston. The state is laid out as
//!
//! ```text
//! [ q (beam unknowns) | q̇ | x_p, ẋ_p, P_A, P_B, x_s, ẋ_s ]
//! ```
//!
//! This module evaluates the right-hand side, the outputs and the static
//! equilibrium; integrators and controllers drive it from outside.

use crate::beam::DiscreteBeam;
use crate::error::{Error, Result};
use crate::linalg::Csr;
use crate::servo::{Servo, ValveFlows};

/// Named outputs of the plant at one instant (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantOutputs {
    pub piston: f64,
    pub piston_velocity: f64,
    pub mold: f64,
    pub mold_velocity: f64,
    pub pressure_a: f64,
    pub pressure_b: f64,
    pub spool: f64,
    pub beam_force: f64,
    /// Valve flow into chamber A \[m³/s\].
    pub flow_a: f64,
    /// Valve flow out of chamber B \[m³/s\].
    pub flow_b: f64,
}

/// Beam + servo, evaluated pointwise.
#[derive(Debug, Clone)]
pub struct Plant {
    beam: DiscreteBeam,
    servo: Servo,
    spool_dynamics: bool,
    /// Piston plus the beam's half cell at the piston end \[kg\].
    moving_mass: f64,
    /// The beam's equations divided by their masses, laid out for the hot loop.
    scaled: ScaledBeam,
}

/// `q̈ = −M⁻¹K q − M⁻¹C q̇ + M⁻¹ f_p x_p + M⁻¹ f_g g`, precomputed.
#[derive(Debug, Clone)]
struct ScaledBeam {
    stiffness: Csr,
    damping: Vec<f64>,
    piston: Vec<f64>,
    gravity: Vec<f64>,
}

impl ScaledBeam {
    fn new(beam: &DiscreteBeam) -> Self {
        let inverse: Vec<f64> = beam.mass.iter().map(|m| 1.0 / m).collect();
        let scale = |v: &[f64]| v.iter().zip(&inverse).map(|(a, b)| a * b).collect::<Vec<_>>();
        Self {
            stiffness: Csr::from_triplets_scaled(&beam.stiffness, &inverse),
            damping: scale(&beam.damping),
            piston: scale(&beam.load_piston),
            gravity: scale(&beam.load_gravity),
        }
    }
}

impl Plant {
    /// Couples `beam` and `servo`; without spool dynamics the spool follows
    /// its command instantly (within its travel limit).
    pub fn new(beam: DiscreteBeam, servo: Servo, spool_dynamics: bool) -> Self {
        let moving_mass = servo.params().piston_mass + beam.piston_end_mass();
        let scaled = ScaledBeam::new(&beam);
        Self {
            scaled,
            beam,
            servo,
            spool_dynamics,
            moving_mass,
        }
    }

    pub fn beam(&self) -> &DiscreteBeam {
        &self.beam
    }
    pub fn servo(&self) -> &Servo {
        &self.servo
    }

    /// Number of beam unknowns `q`.
    pub fn beam_dofs(&self) -> usize {
        self.beam.dofs().len()
    }

    /// Length of the state vector.
    pub fn state_len(&self) -> usize {
        2 * self.beam_dofs() + 6
    }

    fn hydraulic_offset(&self) -> usize {
        2 * self.beam_dofs()
    }

    /// Piston position `x_p` in `state` \[m\].
    pub fn piston(&self, state: &[f64]) -> f64 {
        state[self.hydraulic_offset()]
    }

    /// Writes chamber pressures and the spool position (at rest) into `state`.
    pub fn set_hydraulics(&self, state: &mut [f64], pressure_a: f64, pressure_b: f64, spool: f64) {
        let h = self.hydraulic_offset();
        state[h + 2] = pressure_a;
        state[h + 3] = pressure_b;
        state[h + 4] = spool;
        state[h + 5] = 0.0;
    }

    fn gravity(&self) -> f64 {
        self.beam.params().gravity
    }

    fn spool_of(&self, state: &[f64], command: f64) -> f64 {
        self.spool_position(state[self.hydraulic_offset() + 4], command)
    }

    /// The spool position: its state with spool dynamics, otherwise the
    /// command within the travel limit \[m\].
    pub fn spool_position(&self, spool_state: f64, command: f64) -> f64 {
        if self.spool_dynamics {
            spool_state
        } else {
            let limit = self.servo.params().spool_limit;
            command.clamp(-limit, limit)
        }
    }

    /// Fails unless `piston` \[m\] is inside the stroke, where the chamber model holds.
    pub fn check_stroke(&self, piston: f64) -> Result<()> {
        // Written so that a NaN position fails too.
        if piston.abs() < self.servo.params().half_stroke {
            Ok(())
        } else {
            Err(Error::PistonOutsideStroke {
                position: piston,
                half_stroke: self.servo.params().half_stroke,
            })
        }
    }

    fn beam_force(&self, q: &[f64], piston: f64) -> f64 {
        self.beam.force_output.iter().map(|&(k, c)| c * q[k]).sum::<f64>() + self.beam.force_feedthrough * piston
    }

    /// Outputs at `state` with spool command `command` \[m\].
    pub fn outputs(&self, state: &[f64], command: f64) -> PlantOutputs {
        let nq = self.beam_dofs();
        let h = self.hydraulic_offset();
        let mold = self.beam.mold_dof();
        let spool = self.spool_of(state, command);
        let flows = self.servo.flows(spool, state[h + 2], state[h + 3]);
        PlantOutputs {
            piston: state[h],
            piston_velocity: state[h + 1],
            mold: state[mold],
            mold_velocity: state[nq + mold],
            pressure_a: state[h + 2],
            pressure_b: state[h + 3],
            spool,
            beam_force: self.beam_force(&state[..nq], state[h]),
            flow_a: flows.into_a,
            flow_b: flows.out_of_b,
        }
    }

    /// Puts a state back inside the physical bounds after a step: pressures
    /// into `[P_t, P_s]`, the spool onto its stop (at rest) if it overshot.
    pub fn project(&self, state: &mut [f64]) {
        let h = self.hydraulic_offset();
        self.project_hydraulics(&mut state[h + 2..h + 6]);
    }

    /// [`Self::project`] on the hydraulic state `[P_A, P_B, x_s, ẋ_s]` alone.
    pub fn project_hydraulics(&self, hydraulic: &mut [f64]) {
        hydraulic[0] = self.servo.clamp_pressure(hydraulic[0]);
        hydraulic[1] = self.servo.clamp_pressure(hydraulic[1]);
        let limit = self.servo.params().spool_limit;
        if hydraulic[2].abs() > limit {
            hydraulic[2] = limit.copysign(hydraulic[2]);
            if hydraulic[3] * hydraulic[2] > 0.0 {
                hydraulic[3] = 0.0;
            }
        }
    }

    /// An upper bound on the magnitude of the eigenvalues of the right-hand
    /// side's Jacobian anywhere in the operating range \[1/s\], which bounds
    /// the step of an explicit integrator.
    ///
    /// Mechanics: Gershgorin's bound on `ω² ≤ max_i Σ_j |K_ij| / M_i` over the
    /// beam rows and the piston row (beam coupling plus the oil stiffness
    /// `β a² (1/V_A + 1/V_B)` at the smallest chamber volumes). Hydraulics: the
    /// fastest pressure relaxation, through a fully open orifice inside the
    /// laminar band, where the orifice law is steepest.
    pub fn rate_bound(&self) -> f64 {
        let nq = self.beam_dofs();
        let mut row = vec![0.0; nq];
        for &(i, _, k) in &self.beam.stiffness.entries {
            row[i] += k.abs();
        }
        let beam = (0..nq)
            .map(|i| (row[i] + self.beam.load_piston[i].abs()) / self.beam.mass[i] + self.beam.damping[i] / self.beam.mass[i])
            .fold(0.0, f64::max);
        let p = self.servo.params();
        let oil = p.bulk_modulus * p.piston_area * p.piston_area * (1.0 / p.dead_volume_a + 1.0 / p.dead_volume_b);
        let coupling =
            self.beam.force_output.iter().map(|(_, c)| c.abs()).sum::<f64>() + self.beam.force_feedthrough.abs();
        let piston = (oil + coupling) / self.moving_mass;
        let mechanical = beam.max(piston).sqrt() + p.piston_friction / self.moving_mass;
        let slope = 1.25 / p.laminar_band.sqrt();
        let hydraulic = p.bulk_modulus / p.dead_volume_a.min(p.dead_volume_b)
            * p.orifice_coefficient
            * (2.0 * p.underlap + p.spool_limit)
            * slope;
        mechanical.max(hydraulic).max(2.0 * p.spool_frequency)
    }

    /// Writes `dX/dt` for spool command `command` \[m\] into `out`.
    ///
    /// Fails when the piston leaves its stroke (the chamber model ends there).
    pub fn rhs(&self, state: &[f64], command: f64, out: &mut [f64]) -> Result<()> {
        let nq = self.beam_dofs();
        let h = self.hydraulic_offset();
        let (q, qd) = (&state[..nq], &state[nq..2 * nq]);
        let [piston, piston_velocity, pa, pb, spool_state, spool_velocity] =
            [0, 1, 2, 3, 4, 5].map(|k| state[h + k]);
        self.check_stroke(piston)?;
        let g = self.gravity();
        // No allocation here: this runs at every stage of every step.
        let b = &self.scaled;
        out[..nq].copy_from_slice(qd);
        for i in 0..nq {
            out[nq + i] = b.piston[i] * piston + b.gravity[i] * g - b.damping[i] * qd[i] - b.stiffness.row_dot(i, q);
        }
        let p = self.servo.params();
        out[h] = piston_velocity;
        out[h + 1] = (self.servo.hydraulic_force(pa, pb) - p.piston_friction * piston_velocity
            + self.beam_force(q, piston))
            / self.moving_mass
            - g;
        let rates = self.hydraulic_rates(piston, piston_velocity, [pa, pb, spool_state, spool_velocity], command);
        out[h + 2..h + 6].copy_from_slice(&rates);
        Ok(())
    }

    /// `[Ṗ_A, Ṗ_B, ẋ_s, ẍ_s]` for the piston motion, the hydraulic state
    /// `[P_A, P_B, x_s, ẋ_s]` and the spool command `u` \[m\].
    pub fn hydraulic_rates(&self, piston: f64, piston_velocity: f64, hydraulic: [f64; 4], command: f64) -> [f64; 4] {
        let flows = self.valve_flows(hydraulic, command);
        self.hydraulic_rates_with(piston, piston_velocity, hydraulic, flows, command)
    }

    /// Valve flows for the hydraulic state `[P_A, P_B, x_s, ẋ_s]` and command `u`.
    pub fn valve_flows(&self, hydraulic: [f64; 4], command: f64) -> ValveFlows {
        let [pa, pb, spool_state, _] = hydraulic;
        self.servo.flows(self.spool_position(spool_state, command), pa, pb)
    }

    /// [`Self::hydraulic_rates`] with the valve flows already evaluated.
    pub fn hydraulic_rates_with(
        &self,
        piston: f64,
        piston_velocity: f64,
        hydraulic: [f64; 4],
        flows: ValveFlows,
        command: f64,
    ) -> [f64; 4] {
        let [pa, pb, spool_state, spool_velocity] = hydraulic;
        let (rate_a, rate_b) = self.servo.pressure_rates(piston, piston_velocity, (pa, pb), flows);
        if self.spool_dynamics {
            [rate_a, rate_b, spool_velocity, self.servo.spool_acceleration(spool_state, spool_velocity, command)]
        } else {
            [rate_a, rate_b, 0.0, 0.0]
        }
    }

    /// Piston plus the beam's half cell at the piston end \[kg\].
    pub fn moving_mass(&self) -> f64 {
        self.moving_mass
    }

    /// Whether the spool has its own dynamics (otherwise it follows `u`).
    pub fn spool_dynamics(&self) -> bool {
        self.spool_dynamics
    }

    /// Force of the beam on the piston for beam unknowns `q` \[N\].
    pub fn beam_force_of(&self, q: &[f64], piston: f64) -> f64 {
        self.beam_force(q, piston)
    }

    /// The static equilibrium with the piston held at `piston` \[m\]: beam
    /// deflected under gravity, the chambers' pressure difference carrying the
    /// weight the piston holds, the spool at the position that keeps both
    /// chambers at rest. Returns the state and the spool command that holds it.
    pub fn equilibrium(&self, piston: f64) -> Result<(Vec<f64>, f64)> {
        let g = self.gravity();
        let beam = self.beam.static_response(piston, g)?;
        let held = self.moving_mass * g - beam.piston_force;
        let servo = self.servo.equilibrium(held)?;
        let nq = self.beam_dofs();
        let mut state = vec![0.0; self.state_len()];
        state[..nq].copy_from_slice(&beam.q);
        let h = self.hydraulic_offset();
        state[h] = piston;
        state[h + 2] = servo.pressure_a;
        state[h + 3] = servo.pressure_b;
        state[h + 4] = servo.spool;
        Ok((state, servo.spool))
    }
}
