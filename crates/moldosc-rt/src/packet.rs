//! The fixed-size binary UDP packets of the fast path (little-endian).
//!
//! Controller → plant, [`COMMAND_LEN`] = 24 bytes:
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | `[u8; 4]` | magic `MOSC` |
//! | 4 | `u8` | version 1 |
//! | 5 | `u8` | kind 1 (command) |
//! | 6 | `u16` | reserved, 0 |
//! | 8 | `u32` | sequence number (increasing; wraps) |
//! | 12 | `u32` | reserved, 0 |
//! | 16 | `f64` | spool command `u` \[m\] |
//!
//! Plant → controller, [`MEASUREMENT_LEN`] = 80 bytes: magic, version 1, kind 2,
//! `u16` flags (bit 0 watchdog tripped), `u32` plant step, `u32` sequence of
//! the last command applied, then `f64` sim time \[s\], `x_p, x_m` \[m\], `v_m`
//! \[m/s\], `P_A, P_B` \[Pa\], `x_s` \[m\], applied command `u` \[m\].

pub const MAGIC: [u8; 4] = *b"MOSC";
pub const VERSION: u8 = 1;
pub const KIND_COMMAND: u8 = 1;
pub const KIND_MEASUREMENT: u8 = 2;
pub const COMMAND_LEN: usize = 24;
pub const MEASUREMENT_LEN: usize = 80;
pub const FLAG_WATCHDOG: u16 = 1;

/// Why a received packet was not applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Not [`COMMAND_LEN`] bytes.
    Truncated,
    /// Wrong magic, version or kind, a reserved field not 0, or a non-finite command.
    Malformed,
    /// Outside the spool's travel.
    OutOfRange,
    /// The same sequence number as the last applied one.
    Duplicate,
    /// An older sequence number.
    Stale,
}

/// A decoded command packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub sequence: u32,
    pub command: f64,
}

pub fn encode_command(sequence: u32, command: f64) -> [u8; COMMAND_LEN] {
    let mut b = [0u8; COMMAND_LEN];
    b[0..4].copy_from_slice(&MAGIC);
    b[4] = VERSION;
    b[5] = KIND_COMMAND;
    b[8..12].copy_from_slice(&sequence.to_le_bytes());
    b[16..24].copy_from_slice(&command.to_le_bytes());
    b
}

/// Decodes a command packet and checks it against the spool travel `limit`
/// \[m\] and the last applied sequence number.
pub fn decode_command(bytes: &[u8], limit: f64, last: Option<u32>) -> Result<Command, Rejection> {
    if bytes.len() != COMMAND_LEN {
        return Err(Rejection::Truncated);
    }
    // Reserved fields must be 0: a sender that puts something there speaks another version of the format
    // (a big-endian packet of this one has its reserved bytes elsewhere) and its other fields mean
    // something else.
    if bytes[0..4] != MAGIC || bytes[4] != VERSION || bytes[5] != KIND_COMMAND || bytes[6..8] != [0, 0]
        || bytes[12..16] != [0, 0, 0, 0]
    {
        return Err(Rejection::Malformed);
    }
    let sequence = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    let command = f64::from_le_bytes(bytes[16..24].try_into().expect("8 bytes"));
    if !command.is_finite() {
        return Err(Rejection::Malformed);
    }
    if command.abs() > limit {
        return Err(Rejection::OutOfRange);
    }
    if let Some(last) = last {
        // Serial-number arithmetic: newer if (seq − last) mod 2³² is in (0, 2³¹).
        let ahead = sequence.wrapping_sub(last);
        if ahead == 0 {
            return Err(Rejection::Duplicate);
        }
        if ahead >= 1 << 31 {
            return Err(Rejection::Stale);
        }
    }
    Ok(Command { sequence, command })
}

/// What the plant sends after each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    pub flags: u16,
    pub step: u32,
    pub acknowledged: u32,
    /// `[t, x_p, x_m, v_m, P_A, P_B, x_s, u]`.
    pub values: [f64; 8],
}

pub fn encode_measurement(m: &Measurement) -> [u8; MEASUREMENT_LEN] {
    let mut b = [0u8; MEASUREMENT_LEN];
    b[0..4].copy_from_slice(&MAGIC);
    b[4] = VERSION;
    b[5] = KIND_MEASUREMENT;
    b[6..8].copy_from_slice(&m.flags.to_le_bytes());
    b[8..12].copy_from_slice(&m.step.to_le_bytes());
    b[12..16].copy_from_slice(&m.acknowledged.to_le_bytes());
    for (i, v) in m.values.iter().enumerate() {
        b[16 + 8 * i..24 + 8 * i].copy_from_slice(&v.to_le_bytes());
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reserved_field_that_is_not_zero_is_malformed() {
        for at in [6, 7, 12, 13, 14, 15] {
            let mut p = encode_command(7, 1e-5);
            p[at] = 1;
            assert_eq!(decode_command(&p, 1e-3, None), Err(Rejection::Malformed), "byte {at}");
        }
        assert!(decode_command(&encode_command(7, 1e-5), 1e-3, None).is_ok());
    }

    #[test]
    fn commands_round_trip_and_bad_ones_are_classified() {
        let p = encode_command(7, 2e-4);
        assert_eq!(
            decode_command(&p, 1e-3, Some(6)),
            Ok(Command {
                sequence: 7,
                command: 2e-4
            })
        );
        assert_eq!(
            decode_command(&p[..20], 1e-3, None),
            Err(Rejection::Truncated)
        );
        assert_eq!(decode_command(&p, 1e-3, Some(7)), Err(Rejection::Duplicate));
        assert_eq!(decode_command(&p, 1e-3, Some(9)), Err(Rejection::Stale));
        // Wrap-around: 3 follows u32::MAX − 2.
        assert!(decode_command(&encode_command(3, 0.0), 1e-3, Some(u32::MAX - 2)).is_ok());
        assert_eq!(
            decode_command(&encode_command(8, 5e-3), 1e-3, Some(7)),
            Err(Rejection::OutOfRange)
        );
        assert_eq!(
            decode_command(&encode_command(8, f64::NAN), 1e-3, Some(7)),
            Err(Rejection::Malformed)
        );
        let mut bad = p;
        bad[0] = b'X';
        assert_eq!(decode_command(&bad, 1e-3, None), Err(Rejection::Malformed));
    }
}
