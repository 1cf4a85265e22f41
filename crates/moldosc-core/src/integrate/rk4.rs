//! The classical four-stage Runge–Kutta method (order 4).

use super::{Integrator, OdeSystem};
use crate::error::Result;

/// Classical RK4 with its stage buffers allocated once.
#[derive(Debug, Clone)]
pub struct Rk4 {
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    stage: Vec<f64>,
}

impl Rk4 {
    pub fn new(len: usize) -> Self {
        Self {
            k1: vec![0.0; len],
            k2: vec![0.0; len],
            k3: vec![0.0; len],
            k4: vec![0.0; len],
            stage: vec![0.0; len],
        }
    }

    fn resize(&mut self, len: usize) {
        for v in [&mut self.k1, &mut self.k2, &mut self.k3, &mut self.k4, &mut self.stage] {
            v.resize(len, 0.0);
        }
    }
}

impl Integrator for Rk4 {
    fn name(&self) -> &'static str {
        "rk4"
    }

    fn clone_boxed(&self) -> Box<dyn Integrator + Send + Sync> {
        Box::new(self.clone())
    }

    fn order(&self) -> u32 {
        4
    }

    fn imaginary_stability_limit(&self) -> f64 {
        // The RK4 stability region meets the imaginary axis at ±2√2.
        2.0 * std::f64::consts::SQRT_2
    }

    fn step(&mut self, system: &dyn OdeSystem, t: f64, h: f64, x: &mut [f64]) -> Result<()> {
        self.resize(x.len());
        let Self { k1, k2, k3, k4, stage } = self;
        system.rhs(t, x, k1)?;
        for i in 0..x.len() {
            stage[i] = x[i] + 0.5 * h * k1[i];
        }
        system.rhs(t + 0.5 * h, stage, k2)?;
        for i in 0..x.len() {
            stage[i] = x[i] + 0.5 * h * k2[i];
        }
        system.rhs(t + 0.5 * h, stage, k3)?;
        for i in 0..x.len() {
            stage[i] = x[i] + h * k3[i];
        }
        system.rhs(t + h, stage, k4)?;
        for i in 0..x.len() {
            x[i] += h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
        Ok(())
    }
}
