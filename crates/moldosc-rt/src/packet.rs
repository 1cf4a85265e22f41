//! The fixed-size binary UDP packets of the fast path (little-endian).
//!
//! Version 1, unauthenticated (loopback only, without a key). Controller → plant,
//! [`COMMAND_LEN`] = 24 bytes:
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
//!
//! Version 2, authenticated with a 32-byte key both sides hold (HMAC-SHA256,
//! RFC 2104 / FIPS 180-4). Command, [`COMMAND_V2_LEN`] = 56 bytes: as version 1
//! with version 2 and, at offset 12 in place of the reserved word, the `u32`
//! *session* (a random number the controller draws at each start), then at 24
//! the 32-byte HMAC of bytes 0..24. Measurement, [`MEASUREMENT_V2_LEN`] = 120
//! bytes: as version 1 with version 2, then at 80 the `u32` session of the
//! command acknowledged, `u32` reserved 0, and at 88 the HMAC of bytes 0..88.
//! Within a session the sequence must increase; a new session replaces the
//! current one at once (a restarted controller) unless it is one of the last
//! [`RETIRED_SESSIONS`] (a replayed old session); see `runner`.

use hmac::{Hmac, Mac};
use sha2::Sha256;

pub const MAGIC: [u8; 4] = *b"MOSC";
pub const VERSION: u8 = 1;
pub const VERSION_AUTHENTICATED: u8 = 2;
pub const KIND_COMMAND: u8 = 1;
pub const KIND_MEASUREMENT: u8 = 2;
pub const COMMAND_LEN: usize = 24;
pub const COMMAND_V2_LEN: usize = 56;
pub const MEASUREMENT_LEN: usize = 80;
pub const MEASUREMENT_V2_LEN: usize = 120;
pub const KEY_LEN: usize = 32;
pub const TAG_LEN: usize = 32;
pub const FLAG_WATCHDOG: u16 = 1;
/// Sessions remembered after they were replaced, whose packets are refused as replays.
pub const RETIRED_SESSIONS: usize = 64;

/// The key of the authenticated packets.
pub type Key = [u8; KEY_LEN];

/// Why a received packet was not applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Not [`COMMAND_LEN`] (or, with a key, [`COMMAND_V2_LEN`]) bytes.
    Truncated,
    /// Wrong magic, version or kind, a reserved field not 0, or a non-finite command.
    Malformed,
    /// With a key: a version 1 packet, or one whose HMAC is not the key's.
    Unauthenticated,
    /// Outside the spool's travel.
    OutOfRange,
    /// The same sequence number as the last applied one.
    Duplicate,
    /// An older sequence number, or a session that was replaced.
    Stale,
}

/// A decoded command packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The controller's session (0 in version 1).
    pub session: u32,
    pub sequence: u32,
    pub command: f64,
}

fn tag(key: &Key, bytes: &[u8]) -> [u8; TAG_LEN] {
    let mut mac = Hmac::<Sha256>::new_from_slice(key).expect("HMAC takes a key of any length");
    mac.update(bytes);
    mac.finalize().into_bytes().into()
}

fn head(version: u8, kind: u8) -> [u8; 8] {
    let mut b = [0u8; 8];
    b[0..4].copy_from_slice(&MAGIC);
    b[4] = version;
    b[5] = kind;
    b
}

pub fn encode_command(sequence: u32, command: f64) -> [u8; COMMAND_LEN] {
    let mut b = [0u8; COMMAND_LEN];
    b[0..8].copy_from_slice(&head(VERSION, KIND_COMMAND));
    b[8..12].copy_from_slice(&sequence.to_le_bytes());
    b[16..24].copy_from_slice(&command.to_le_bytes());
    b
}

pub fn encode_command_v2(key: &Key, session: u32, sequence: u32, command: f64) -> [u8; COMMAND_V2_LEN] {
    let mut b = [0u8; COMMAND_V2_LEN];
    b[0..8].copy_from_slice(&head(VERSION_AUTHENTICATED, KIND_COMMAND));
    b[8..12].copy_from_slice(&sequence.to_le_bytes());
    b[12..16].copy_from_slice(&session.to_le_bytes());
    b[16..24].copy_from_slice(&command.to_le_bytes());
    let t = tag(key, &b[..24]);
    b[24..].copy_from_slice(&t);
    b
}

/// Decodes a command packet and checks it against the spool travel `limit`
/// \[m\]; with a `key`, only an authenticated (version 2) packet is a command.
/// The sequence is judged by [`is_newer`] against the session's last.
pub fn decode_command(bytes: &[u8], limit: f64, key: Option<&Key>) -> Result<Command, Rejection> {
    let version = bytes.get(4).copied();
    let session = match key {
        None => {
            if bytes.len() != COMMAND_LEN {
                return Err(Rejection::Truncated);
            }
            // Reserved fields must be 0: a sender that puts something there speaks another version of the
            // format (a big-endian packet of this one has its reserved bytes elsewhere).
            if bytes[0..4] != MAGIC || version != Some(VERSION) || bytes[5] != KIND_COMMAND || bytes[6..8] != [0, 0]
                || bytes[12..16] != [0, 0, 0, 0]
            {
                return Err(Rejection::Malformed);
            }
            0
        }
        Some(key) => {
            if bytes.len() == COMMAND_LEN && bytes[0..4] == MAGIC && version == Some(VERSION) {
                return Err(Rejection::Unauthenticated);
            }
            if bytes.len() != COMMAND_V2_LEN {
                return Err(Rejection::Truncated);
            }
            // The tag first, in constant time: nothing of an unauthenticated packet is looked at further.
            let mut mac = Hmac::<Sha256>::new_from_slice(key).expect("HMAC takes a key of any length");
            mac.update(&bytes[..24]);
            if mac.verify_slice(&bytes[24..]).is_err() {
                return Err(Rejection::Unauthenticated);
            }
            if bytes[0..4] != MAGIC || version != Some(VERSION_AUTHENTICATED) || bytes[5] != KIND_COMMAND
                || bytes[6..8] != [0, 0]
            {
                return Err(Rejection::Malformed);
            }
            u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes"))
        }
    };
    let sequence = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    let command = f64::from_le_bytes(bytes[16..24].try_into().expect("8 bytes"));
    if !command.is_finite() {
        return Err(Rejection::Malformed);
    }
    if command.abs() > limit {
        return Err(Rejection::OutOfRange);
    }
    Ok(Command { session, sequence, command })
}

/// Whether `sequence` follows `last` (serial-number arithmetic: newer if
/// (seq − last) mod 2³² is in (0, 2³¹)).
pub fn is_newer(sequence: u32, last: u32) -> Result<(), Rejection> {
    let ahead = sequence.wrapping_sub(last);
    if ahead == 0 {
        return Err(Rejection::Duplicate);
    }
    if ahead >= 1 << 31 {
        return Err(Rejection::Stale);
    }
    Ok(())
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

fn measurement_body(m: &Measurement, version: u8) -> [u8; MEASUREMENT_LEN] {
    let mut b = [0u8; MEASUREMENT_LEN];
    b[0..8].copy_from_slice(&head(version, KIND_MEASUREMENT));
    b[6..8].copy_from_slice(&m.flags.to_le_bytes());
    b[8..12].copy_from_slice(&m.step.to_le_bytes());
    b[12..16].copy_from_slice(&m.acknowledged.to_le_bytes());
    for (i, v) in m.values.iter().enumerate() {
        b[16 + 8 * i..24 + 8 * i].copy_from_slice(&v.to_le_bytes());
    }
    b
}

pub fn encode_measurement(m: &Measurement) -> [u8; MEASUREMENT_LEN] {
    measurement_body(m, VERSION)
}

pub fn encode_measurement_v2(key: &Key, session: u32, m: &Measurement) -> [u8; MEASUREMENT_V2_LEN] {
    let mut b = [0u8; MEASUREMENT_V2_LEN];
    b[..MEASUREMENT_LEN].copy_from_slice(&measurement_body(m, VERSION_AUTHENTICATED));
    b[80..84].copy_from_slice(&session.to_le_bytes());
    let t = tag(key, &b[..88]);
    b[88..].copy_from_slice(&t);
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    const KEY: Key = [7u8; KEY_LEN];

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
        assert_eq!(decode_command(&p, 1e-3, None), Ok(Command { session: 0, sequence: 7, command: 2e-4 }));
        assert_eq!(decode_command(&p[..20], 1e-3, None), Err(Rejection::Truncated));
        assert_eq!(is_newer(7, 7), Err(Rejection::Duplicate));
        assert_eq!(is_newer(7, 9), Err(Rejection::Stale));
        // Wrap-around: 3 follows u32::MAX − 2.
        assert!(is_newer(3, u32::MAX - 2).is_ok());
        assert_eq!(decode_command(&encode_command(8, 5e-3), 1e-3, None), Err(Rejection::OutOfRange));
        assert_eq!(decode_command(&encode_command(8, f64::NAN), 1e-3, None), Err(Rejection::Malformed));
        let mut bad = p;
        bad[0] = b'X';
        assert_eq!(decode_command(&bad, 1e-3, None), Err(Rejection::Malformed));
    }

    #[test]
    fn with_a_key_only_packets_it_signed_are_commands() {
        let p = encode_command_v2(&KEY, 0xdead_beef, 11, -3e-4);
        assert_eq!(decode_command(&p, 1e-3, Some(&KEY)),
                   Ok(Command { session: 0xdead_beef, sequence: 11, command: -3e-4 }));
        // Another key, any flipped bit (of the fields or of the tag), a version 1 packet: unauthenticated.
        assert_eq!(decode_command(&p, 1e-3, Some(&[8u8; KEY_LEN])), Err(Rejection::Unauthenticated));
        for at in 0..COMMAND_V2_LEN {
            let mut q = p;
            q[at] ^= 0x10;
            assert_eq!(decode_command(&q, 1e-3, Some(&KEY)), Err(Rejection::Unauthenticated), "byte {at}");
        }
        assert_eq!(decode_command(&encode_command(11, 0.0), 1e-3, Some(&KEY)), Err(Rejection::Unauthenticated));
        assert_eq!(decode_command(&p[..40], 1e-3, Some(&KEY)), Err(Rejection::Truncated));
        // Without a key the server speaks version 1 only.
        assert_eq!(decode_command(&p, 1e-3, None), Err(Rejection::Truncated));
    }

    #[test]
    fn an_authenticated_measurement_carries_its_session_and_tag() {
        let m = Measurement { flags: 1, step: 5, acknowledged: 11, values: [0.5; 8] };
        let b = encode_measurement_v2(&KEY, 0xdead_beef, &m);
        assert_eq!(b[4], VERSION_AUTHENTICATED);
        assert_eq!(&b[16..80], &encode_measurement(&m)[16..80]);
        assert_eq!(u32::from_le_bytes(b[80..84].try_into().unwrap()), 0xdead_beef);
        assert_eq!(&b[88..], &tag(&KEY, &b[..88]));
    }
}
