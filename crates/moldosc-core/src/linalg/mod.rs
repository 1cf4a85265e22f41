//! Small linear-algebra pieces the beam models need beyond nalgebra.

pub mod banded;
pub mod cholesky;
pub mod numdiff;
pub mod sparse;

pub use banded::BandedMatrix;
pub use cholesky::BandedCholesky;
pub use numdiff::central_differences;
pub use sparse::{Csr, Triplets};
