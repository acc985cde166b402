//! The serial ("advanced sercom") protocols of `docs/epuck.md` §1 and §2a, from the firmware:
//!
//! - e-puck1 over Bluetooth serial: binary commands are the negated ASCII letter, chained back
//!   to back and ended by one 0x00; the robot answers after the 0x00 with the concatenated
//!   replies, no header or length. We send `-'D' l r -'Q' -'b' 0` (set speeds, read steps and
//!   battery): 8 bytes out, exactly 4 + 2 back.
//! - e-puck2 over Bluetooth: the same, plus 0xF7 + 19 actuator bytes (the WiFi packet's bytes
//!   2–20) and 0xF8 → 103 sensor bytes. We send `F7 <19> F8 00`: 22 bytes out, 103 back.
//! - The handshake is ASCII: "\r", drain the welcome banner, "V\r", read the `v,…` line.

use crate::wifi::{Command, Sensors};

/// −'D': set wheel speeds (4 parameter bytes).
pub const SET_SPEED: u8 = 0xBC;
/// −'Q': read step counters (4 reply bytes).
pub const GET_STEPS: u8 = 0xAF;
/// −'b': read battery (2 reply bytes).
pub const GET_BATTERY: u8 = 0x9E;
/// e-puck2: set all actuators (19 parameter bytes).
pub const SET_ACTUATORS: u8 = 0xF7;
/// e-puck2: read all sensors (103 reply bytes).
pub const GET_SENSORS: u8 = 0xF8;

/// Reply length of the e-puck1 frame.
pub const EPUCK1_REPLY: usize = 6;
/// Reply length of the e-puck2 frame.
pub const EPUCK2_REPLY: usize = 103;

/// e-puck1: set speeds, read steps and battery.
pub fn epuck1_frame(left: i16, right: i16) -> [u8; 8] {
    let (l, r) = (left.to_le_bytes(), right.to_le_bytes());
    [
        SET_SPEED,
        l[0],
        l[1],
        r[0],
        r[1],
        GET_STEPS,
        GET_BATTERY,
        0x00,
    ]
}

/// e-puck1 reply: steps l, r (int16 LE), battery raw (uint16 LE).
pub fn decode_epuck1_reply(b: &[u8; EPUCK1_REPLY]) -> Sensors {
    Sensors {
        steps_left: i16::from_le_bytes([b[0], b[1]]),
        steps_right: i16::from_le_bytes([b[2], b[3]]),
        battery_raw: u16::from_le_bytes([b[4], b[5]]),
    }
}

/// e-puck2: set all actuators from `cmd`, read all sensors.
pub fn epuck2_frame(cmd: &Command) -> [u8; 22] {
    let wifi = cmd.encode();
    let mut f = [0u8; 22];
    f[0] = SET_ACTUATORS;
    f[1..20].copy_from_slice(&wifi[2..21]);
    f[20] = GET_SENSORS;
    f[21] = 0x00;
    f
}

/// e-puck2 sensor block (the same offsets as the WiFi reply: steps at 79–82, battery at 83–84).
pub fn decode_epuck2_reply(b: &[u8; EPUCK2_REPLY]) -> Sensors {
    Sensors {
        steps_left: i16::from_le_bytes([b[79], b[80]]),
        steps_right: i16::from_le_bytes([b[81], b[82]]),
        battery_raw: u16::from_le_bytes([b[83], b[84]]),
    }
}

/// One command of a binary chain, as the robot parses it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op {
    /// Set wheel speeds.
    SetSpeed(i16, i16),
    /// Reply with the step counters.
    GetSteps,
    /// Reply with the battery.
    GetBattery,
    /// Set all actuators (e-puck2): speeds at payload bytes 1–4.
    SetActuators(i16, i16),
    /// Reply with all sensors (e-puck2).
    GetSensors,
    /// A command this parser does not know (the robot ignores it).
    Unknown(u8),
}

/// Parses one binary chain from the start of `bytes` (first byte ≥ 0x80, ended by 0x00).
/// Returns the commands and the bytes consumed, or `None` if the chain is not complete yet.
/// Never panics, whatever the input.
pub fn parse_chain(bytes: &[u8]) -> Option<(Vec<Op>, usize)> {
    let mut ops = Vec::new();
    let mut i = 0;
    loop {
        let c = *bytes.get(i)?;
        i += 1;
        let i16_at = |k: usize| {
            bytes
                .get(k..k + 2)
                .map(|b| i16::from_le_bytes([b[0], b[1]]))
        };
        match c {
            0x00 => return Some((ops, i)),
            SET_SPEED => {
                let (l, r) = (i16_at(i)?, i16_at(i + 2)?);
                ops.push(Op::SetSpeed(l, r));
                i += 4;
            }
            SET_ACTUATORS => {
                bytes.get(i + 18)?;
                ops.push(Op::SetActuators(i16_at(i + 1)?, i16_at(i + 3)?));
                i += 19;
            }
            GET_STEPS => ops.push(Op::GetSteps),
            GET_BATTERY => ops.push(Op::GetBattery),
            GET_SENSORS => ops.push(Op::GetSensors),
            other => ops.push(Op::Unknown(other)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn frames_are_byte_exact() {
        // docs/epuck.md §1.3: set L = +500, R = −500 is BC F4 01 0C FE, then our requests and 0.
        assert_eq!(
            epuck1_frame(500, -500),
            [0xBC, 0xF4, 0x01, 0x0C, 0xFE, 0xAF, 0x9E, 0x00]
        );
        let f = epuck2_frame(&Command {
            left: 500,
            right: -500,
            leds: 0x10,
            ..Default::default()
        });
        assert_eq!(f.len(), 22);
        assert_eq!(&f[..6], &[0xF7, 0x00, 0xF4, 0x01, 0x0C, 0xFE]);
        assert_eq!(f[6], 0x10, "LEDs at payload byte 5 (the firmware layout)");
        assert_eq!(&f[20..], &[0xF8, 0x00]);
        let s = decode_epuck1_reply(&[0x10, 0x00, 0xF0, 0xFF, 0x00, 0x0F]);
        assert_eq!(
            (s.steps_left, s.steps_right, s.battery_raw),
            (16, -16, 3840)
        );
    }

    #[test]
    fn chains_parse_as_the_firmware_reads_them() {
        let (ops, n) = parse_chain(&epuck1_frame(-3, 7)).unwrap();
        assert_eq!(ops, vec![Op::SetSpeed(-3, 7), Op::GetSteps, Op::GetBattery]);
        assert_eq!(n, 8);
        let (ops, n) = parse_chain(&epuck2_frame(&Command {
            left: 9,
            right: -9,
            ..Default::default()
        }))
        .unwrap();
        assert_eq!(
            (ops, n),
            (vec![Op::SetActuators(9, -9), Op::GetSensors], 22)
        );
        // Parameter bytes may be 0x00 without ending the chain.
        assert_eq!(
            parse_chain(&[0xBC, 0, 0, 0, 0, 0]).unwrap().0,
            vec![Op::SetSpeed(0, 0)]
        );
        assert_eq!(parse_chain(&[0xBC, 0, 0]), None, "incomplete");
    }

    #[test]
    fn random_bytes_never_panic() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..20_000 {
            let len = rng.random_range(0..64usize);
            let bytes: Vec<u8> = (0..len).map(|_| rng.random_range(0..=255u8)).collect();
            if let Some((_, n)) = parse_chain(&bytes) {
                assert!(n <= bytes.len());
            }
            let _ = crate::wifi::reply_len(bytes.first().copied().unwrap_or(0));
        }
    }
}
