//! Small linear-algebra pieces the beam models need beyond nalgebra.

pub mod banded;
pub mod sparse;

pub use banded::BandedMatrix;
pub use sparse::{Csr, Triplets};
