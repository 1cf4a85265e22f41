//! Real-time stepping of a moldosc simulation: a loop on its own thread at a
//! fixed rate with deadline accounting, a watchdog for a silent external
//! controller, and the fixed-size UDP packets of the fast path.

pub mod error;
pub mod packet;
pub mod runner;
pub mod scheduling;
pub mod stats;

pub use error::RealtimeError;
pub use runner::{PacketCounts, RealtimeOptions, Runner, Status, LATE_FRACTION};
