//! Errors of the real-time loop (the messages are those of the former
//! `String` errors).

use std::net::SocketAddr;

use thiserror::Error;

/// Everything the real-time loop and its handle can refuse or fail at.
#[derive(Debug, Error)]
pub enum RealtimeError {
    #[error("rate {0} Hz: must be finite and > 0")]
    Rate(f64),
    #[error("the simulation steps {period} s, the loop runs at {rate_hz} Hz: they must agree")]
    RateMismatch { period: f64, rate_hz: f64 },
    #[error("watchdog {0} s: must be finite and > 0")]
    Watchdog(f64),
    #[error("cannot listen on UDP {address}: {source}")]
    Listen { address: SocketAddr, source: std::io::Error },
    /// The UDP socket could not be set up further (non-blocking mode).
    #[error("{0}")]
    Socket(#[source] std::io::Error),
    /// The nonces' seed could not be drawn.
    #[error("cannot read the system's random source /dev/urandom: {0}")]
    Random(#[source] std::io::Error),
    #[error("cannot start the real-time thread: {0}")]
    Thread(#[source] std::io::Error),
    /// Real-time scheduling asked for and refused by the system (the message says what it needs).
    #[error("{0}")]
    Scheduling(String),
    #[error("the real-time loop has stopped")]
    Stopped,
    #[error("the real-time loop did not answer")]
    NoAnswer,
    /// More requests (run, reset, save, restore) wait than the loop takes in a step.
    #[error("the real-time loop is busy: {0} requests wait already; try again")]
    Busy(usize),
    #[error("the filters belong to the external controller")]
    FiltersAreExternal,
    #[error("zeta {0}: must be in (0, 1]")]
    Zeta(f64),
    #[error("the reference belongs to the external controller")]
    ReferenceIsExternal,
    #[error("amplitude {amplitude} m, frequency {frequency_hz} Hz: must be finite, >= 0 and > 0")]
    Oscillation { amplitude: f64, frequency_hz: f64 },
    #[error("waveform alpha {0}: must be finite and within [-{max}, {max}]", max = moldosc_core::waveform::MAX_SKEW)]
    Alpha(f64),
    #[error("the served waveform is {0}: alpha belongs to the skewed waveform")]
    NotSkewed(&'static str),
    #[error("the command is written only with an external controller")]
    CommandIsInternal,
    #[error("command {command} m: must be finite and within ±{limit} m")]
    Command { command: f64, limit: f64 },
    /// The simulation failed (it diverged, or refused a command).
    #[error(transparent)]
    Simulation(#[from] moldosc_core::Error),
}

/// Result type of the real-time loop.
pub type Result<T> = std::result::Result<T, RealtimeError>;
