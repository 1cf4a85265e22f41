//! The fixed-size binary UDP packets of the fast path (little-endian).
//!
//! Version 1, unauthenticated: only behind `--udp-insecure-no-auth`, on loopback. Controller → plant,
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
//! Version 3, authenticated with a 32-byte key both sides hold (HMAC-SHA256,
//! RFC 2104 / FIPS 180-4) and bound to a *nonce* the plant draws for each run
//! and anew at each reset, so that packets recorded in another run (or before a
//! reset) fail: every controller → plant packet is [`PACKET_V3_LEN`] = 64
//! bytes, the 32 bytes below and at 32 the HMAC of them:
//!
//! | offset | type | command (kind 1) | hello (kind 3) |
//! |---|---|---|---|
//! | 0 | `[u8; 4]` | magic `MOSC` | magic |
//! | 4 | `u8` | version 3 | version 3 |
//! | 5 | `u8` | kind 1 | kind 3 |
//! | 6 | `u16` | reserved, 0 | reserved, 0 |
//! | 8 | `u32` | sequence | reserved, 0 |
//! | 12 | `u32` | reserved, 0 | reserved, 0 |
//! | 16 | `f64` / `u64` | spool command `u` \[m\] | the controller's challenge (random) |
//! | 24 | `u64` | the plant's nonce | reserved, 0 |
//!
//! A controller starts with a hello; the plant answers it (and only it, to its
//! sender) with a *welcome*, kind 4, [`PACKET_V3_LEN`] bytes: magic, 3, 4,
//! `u16` flags (bit 1: a command was applied under this nonce), `u32` the
//! sequence of the last one applied (0 if none), `u32` reserved 0, the `u64`
//! challenge echoed (so an old welcome replayed to the controller is not
//! taken), the `u64` nonce, then the HMAC of those 32 bytes. The controller
//! then sends commands under that nonce with sequences after the one
//! acknowledged. Measurement, [`MEASUREMENT_V3_LEN`] = 120 bytes: as version 1
//! with version 3, then at 80 the `u64` nonce, and at 88 the HMAC of bytes
//! 0..88; a controller that sees a new nonce there (the plant was reset)
//! starts that nonce's sequence afresh. Within a nonce the sequence must
//! increase; a command under any other nonce is stale.

use hmac::{Hmac, Mac};
use sha2::Sha256;

pub const MAGIC: [u8; 4] = *b"MOSC";
pub const VERSION: u8 = 1;
pub const VERSION_AUTHENTICATED: u8 = 3;
pub const KIND_COMMAND: u8 = 1;
pub const KIND_MEASUREMENT: u8 = 2;
pub const KIND_HELLO: u8 = 3;
pub const KIND_WELCOME: u8 = 4;
pub const COMMAND_LEN: usize = 24;
/// Every version 3 packet but the measurement: command, hello, welcome.
pub const PACKET_V3_LEN: usize = 64;
pub const MEASUREMENT_LEN: usize = 80;
pub const MEASUREMENT_V3_LEN: usize = 120;
pub const KEY_LEN: usize = 32;
pub const TAG_LEN: usize = 32;
pub const FLAG_WATCHDOG: u16 = 1;
/// Most hellos answered per step: a flood of replayed ones costs the loop a few sends a step at most.
pub const WELCOMES_PER_STEP: usize = 4;
/// Welcome flag: a command was applied under the nonce (the sequence field is its sequence).
pub const FLAG_SEQUENCE: u16 = 2;

/// The key of the authenticated packets.
pub type Key = [u8; KEY_LEN];

/// Why a received packet was not applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Not [`COMMAND_LEN`] (or, with a key, [`PACKET_V3_LEN`]) bytes.
    Truncated,
    /// Wrong magic, version or kind, a reserved field not 0, or a non-finite command.
    Malformed,
    /// With a key: a version 1 (or 2) packet, or one whose HMAC is not the key's.
    Unauthenticated,
    /// Outside the spool's travel.
    OutOfRange,
    /// The same sequence number as the last applied one.
    Duplicate,
    /// An older sequence number, or a command under another nonce (another run, or before a reset).
    Stale,
}

/// A decoded command packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The plant's nonce the command was sent under (0 in version 1).
    pub nonce: u64,
    pub sequence: u32,
    pub command: f64,
}

/// A decoded controller → plant packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Packet {
    Command(Command),
    /// A controller asks for the nonce (version 3), with its challenge.
    Hello(u64),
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

fn signed(key: &Key, body: [u8; 32]) -> [u8; PACKET_V3_LEN] {
    let mut b = [0u8; PACKET_V3_LEN];
    b[..32].copy_from_slice(&body);
    let t = tag(key, &body);
    b[32..].copy_from_slice(&t);
    b
}

pub fn encode_command(sequence: u32, command: f64) -> [u8; COMMAND_LEN] {
    let mut b = [0u8; COMMAND_LEN];
    b[0..8].copy_from_slice(&head(VERSION, KIND_COMMAND));
    b[8..12].copy_from_slice(&sequence.to_le_bytes());
    b[16..24].copy_from_slice(&command.to_le_bytes());
    b
}

pub fn encode_command_v3(key: &Key, nonce: u64, sequence: u32, command: f64) -> [u8; PACKET_V3_LEN] {
    let mut b = [0u8; 32];
    b[0..8].copy_from_slice(&head(VERSION_AUTHENTICATED, KIND_COMMAND));
    b[8..12].copy_from_slice(&sequence.to_le_bytes());
    b[16..24].copy_from_slice(&command.to_le_bytes());
    b[24..32].copy_from_slice(&nonce.to_le_bytes());
    signed(key, b)
}

pub fn encode_hello(key: &Key, challenge: u64) -> [u8; PACKET_V3_LEN] {
    let mut b = [0u8; 32];
    b[0..8].copy_from_slice(&head(VERSION_AUTHENTICATED, KIND_HELLO));
    b[16..24].copy_from_slice(&challenge.to_le_bytes());
    signed(key, b)
}

/// The plant's answer to a hello: its nonce, the challenge echoed, and the last sequence applied under the
/// nonce (if any), from which the controller goes on.
pub fn encode_welcome(key: &Key, nonce: u64, challenge: u64, acknowledged: Option<u32>) -> [u8; PACKET_V3_LEN] {
    let mut b = [0u8; 32];
    b[0..8].copy_from_slice(&head(VERSION_AUTHENTICATED, KIND_WELCOME));
    if let Some(sequence) = acknowledged {
        b[6..8].copy_from_slice(&FLAG_SEQUENCE.to_le_bytes());
        b[8..12].copy_from_slice(&sequence.to_le_bytes());
    }
    b[16..24].copy_from_slice(&challenge.to_le_bytes());
    b[24..32].copy_from_slice(&nonce.to_le_bytes());
    signed(key, b)
}

fn word(bytes: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"))
}

fn long(bytes: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"))
}

/// Decodes a controller → plant packet; a command is checked against the spool travel `limit` \[m\].
/// With a `key`, only authenticated (version 3) packets are read: commands and hellos. The nonce and the
/// sequence are judged by the loop (the sequence by [`is_newer`] against the nonce's last).
pub fn decode_packet(bytes: &[u8], limit: f64, key: Option<&Key>) -> Result<Packet, Rejection> {
    let version = bytes.get(4).copied();
    let (sequence, nonce) = match key {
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
            (word(bytes, 8), 0)
        }
        Some(key) => {
            if bytes.len() >= 8 && bytes[0..4] == MAGIC && matches!(version, Some(1 | 2)) {
                // An unsigned packet, or a version 2 one (bound to no run: replayable), to a keyed plant.
                return Err(Rejection::Unauthenticated);
            }
            if bytes.len() != PACKET_V3_LEN {
                return Err(Rejection::Truncated);
            }
            // The tag first, in constant time: nothing of an unauthenticated packet is looked at further.
            let mut mac = Hmac::<Sha256>::new_from_slice(key).expect("HMAC takes a key of any length");
            mac.update(&bytes[..32]);
            if mac.verify_slice(&bytes[32..]).is_err() {
                return Err(Rejection::Unauthenticated);
            }
            if bytes[0..4] != MAGIC || version != Some(VERSION_AUTHENTICATED) || bytes[6..8] != [0, 0]
                || bytes[12..16] != [0, 0, 0, 0]
            {
                return Err(Rejection::Malformed);
            }
            match bytes[5] {
                KIND_COMMAND => (word(bytes, 8), long(bytes, 24)),
                KIND_HELLO if bytes[8..12] == [0, 0, 0, 0] && bytes[24..32] == [0; 8] => {
                    return Ok(Packet::Hello(long(bytes, 16)));
                }
                _ => return Err(Rejection::Malformed),
            }
        }
    };
    let command = f64::from_le_bytes(bytes[16..24].try_into().expect("8 bytes"));
    if !command.is_finite() {
        return Err(Rejection::Malformed);
    }
    if command.abs() > limit {
        return Err(Rejection::OutOfRange);
    }
    Ok(Packet::Command(Command { nonce, sequence, command }))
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

pub fn encode_measurement_v3(key: &Key, nonce: u64, m: &Measurement) -> [u8; MEASUREMENT_V3_LEN] {
    let mut b = [0u8; MEASUREMENT_V3_LEN];
    b[..MEASUREMENT_LEN].copy_from_slice(&measurement_body(m, VERSION_AUTHENTICATED));
    b[80..88].copy_from_slice(&nonce.to_le_bytes());
    let t = tag(key, &b[..88]);
    b[88..].copy_from_slice(&t);
    b
}

/// The `k`-th nonce of a run whose random `seed` was drawn at its start: unique within the run (an HMAC of
/// the counter) and across runs (the seed), computed in the loop without a system call.
pub fn nonce(key: &Key, seed: &[u8; 16], k: u64) -> u64 {
    let mut mac = Hmac::<Sha256>::new_from_slice(key).expect("HMAC takes a key of any length");
    mac.update(b"moldosc nonce");
    mac.update(seed);
    mac.update(&k.to_le_bytes());
    let t: [u8; TAG_LEN] = mac.finalize().into_bytes().into();
    u64::from_le_bytes(t[..8].try_into().expect("8 bytes"))
}

/// Counters of the UDP fast path.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PacketCounts {
    pub received: u64,
    pub applied: u64,
    pub truncated: u64,
    pub malformed: u64,
    pub out_of_range: u64,
    pub duplicate: u64,
    pub stale: u64,
    /// With a key: version 1 packets and packets whose HMAC is not the key's.
    pub unauthenticated: u64,
    /// From a source address not in the allow-list.
    pub not_allowed: u64,
    /// Authenticated hellos answered with the nonce, and those left unanswered (more than a step takes).
    pub hellos: u64,
    pub hellos_dropped: u64,
    pub sent: u64,
    pub send_errors: u64,
}

/// 16 bytes from the system's random source, the seed of a run's nonces.
pub fn random_seed() -> crate::error::Result<[u8; 16]> {
    use std::io::Read;
    let mut seed = [0u8; 16];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut seed))
        .map_err(crate::error::RealtimeError::Random)?;
    Ok(seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    const KEY: Key = [7u8; KEY_LEN];

    fn command(p: Result<Packet, Rejection>) -> Result<Command, Rejection> {
        p.map(|p| match p {
            Packet::Command(c) => c,
            Packet::Hello(_) => panic!("a hello"),
        })
    }

    #[test]
    fn a_reserved_field_that_is_not_zero_is_malformed() {
        for at in [6, 7, 12, 13, 14, 15] {
            let mut p = encode_command(7, 1e-5);
            p[at] = 1;
            assert_eq!(decode_packet(&p, 1e-3, None), Err(Rejection::Malformed), "byte {at}");
        }
        assert!(decode_packet(&encode_command(7, 1e-5), 1e-3, None).is_ok());
    }

    #[test]
    fn commands_round_trip_and_bad_ones_are_classified() {
        let p = encode_command(7, 2e-4);
        assert_eq!(command(decode_packet(&p, 1e-3, None)), Ok(Command { nonce: 0, sequence: 7, command: 2e-4 }));
        assert_eq!(decode_packet(&p[..20], 1e-3, None), Err(Rejection::Truncated));
        assert_eq!(is_newer(7, 7), Err(Rejection::Duplicate));
        assert_eq!(is_newer(7, 9), Err(Rejection::Stale));
        // Wrap-around: 3 follows u32::MAX − 2.
        assert!(is_newer(3, u32::MAX - 2).is_ok());
        assert_eq!(decode_packet(&encode_command(8, 5e-3), 1e-3, None), Err(Rejection::OutOfRange));
        assert_eq!(decode_packet(&encode_command(8, f64::NAN), 1e-3, None), Err(Rejection::Malformed));
        let mut bad = p;
        bad[0] = b'X';
        assert_eq!(decode_packet(&bad, 1e-3, None), Err(Rejection::Malformed));
    }

    #[test]
    fn with_a_key_only_packets_it_signed_are_read() {
        let p = encode_command_v3(&KEY, 0x1234_5678_9abc_def0, 11, -3e-4);
        assert_eq!(command(decode_packet(&p, 1e-3, Some(&KEY))),
                   Ok(Command { nonce: 0x1234_5678_9abc_def0, sequence: 11, command: -3e-4 }));
        // Another key, any flipped bit (of the fields, the nonce or the tag), a version 1 packet: unauthenticated.
        assert_eq!(decode_packet(&p, 1e-3, Some(&[8u8; KEY_LEN])), Err(Rejection::Unauthenticated));
        for at in 0..PACKET_V3_LEN {
            let mut q = p;
            q[at] ^= 0x10;
            assert_eq!(decode_packet(&q, 1e-3, Some(&KEY)), Err(Rejection::Unauthenticated), "byte {at}");
        }
        assert_eq!(decode_packet(&encode_command(11, 0.0), 1e-3, Some(&KEY)), Err(Rejection::Unauthenticated));
        assert_eq!(decode_packet(&p[..40], 1e-3, Some(&KEY)), Err(Rejection::Truncated));
        // A version 2 packet (56 bytes, bound to no run) is not read either.
        let mut v2 = [0u8; 56];
        v2[..8].copy_from_slice(&head(2, KIND_COMMAND));
        assert_eq!(decode_packet(&v2, 1e-3, Some(&KEY)), Err(Rejection::Unauthenticated));
        // Without a key the server speaks version 1 only.
        assert_eq!(decode_packet(&p, 1e-3, None), Err(Rejection::Truncated));
        assert_eq!(decode_packet(&encode_hello(&KEY, 99), 1e-3, Some(&KEY)), Ok(Packet::Hello(99)));
        assert_eq!(decode_packet(&encode_hello(&KEY, 99), 1e-3, None), Err(Rejection::Truncated));
        // The plant's own welcome sent back to it is no command.
        assert_eq!(decode_packet(&encode_welcome(&KEY, 1, 2, None), 1e-3, Some(&KEY)), Err(Rejection::Malformed));
    }

    #[test]
    fn a_welcome_and_a_measurement_carry_the_nonce_and_a_tag() {
        let w = encode_welcome(&KEY, 0xfeed, 0xc0ffee, Some(41));
        assert_eq!((w[4], w[5], word(&w, 8), long(&w, 16), long(&w, 24)), (3, KIND_WELCOME, 41, 0xc0ffee, 0xfeed));
        assert_eq!(u16::from_le_bytes([w[6], w[7]]), FLAG_SEQUENCE);
        assert_eq!(&w[32..], &tag(&KEY, &w[..32]));
        let m = Measurement { flags: 1, step: 5, acknowledged: 11, values: [0.5; 8] };
        let b = encode_measurement_v3(&KEY, 0xdead_beef_0bad_f00d, &m);
        assert_eq!(b[4], VERSION_AUTHENTICATED);
        assert_eq!(&b[16..80], &encode_measurement(&m)[16..80]);
        assert_eq!(long(&b, 80), 0xdead_beef_0bad_f00d);
        assert_eq!(&b[88..], &tag(&KEY, &b[..88]));
    }

    #[test]
    fn nonces_differ_by_counter_and_by_seed() {
        let a = nonce(&KEY, &[1; 16], 0);
        assert_ne!(a, nonce(&KEY, &[1; 16], 1));
        assert_ne!(a, nonce(&KEY, &[2; 16], 0));
        assert_eq!(a, nonce(&KEY, &[1; 16], 0));
    }
}
