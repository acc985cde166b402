//! The e-puck2 WiFi protocol (`docs/epuck.md` §2b, from the firmware): the robot is a TCP server
//! on port 1000; the client sends 21-byte 0x80 packets and reads one reply per requested stream:
//! 0x02 + 104 sensor bytes, 0x01 + 38400 image bytes, or 0x03 (nothing requested).

/// Command packet length.
pub const COMMAND_LEN: usize = 21;
/// Sensor payload length of a 0x02 reply.
pub const SENSORS_LEN: usize = 104;
/// Image payload length of a 0x01 reply.
pub const IMAGE_LEN: usize = 38_400;

/// Request bit: sensor stream.
pub const REQUEST_SENSORS: u8 = 0x02;
/// Request bit: image stream.
pub const REQUEST_IMAGE: u8 = 0x01;

/// What one command packet says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Command {
    /// Request bits (`REQUEST_*`).
    pub request: u8,
    /// Settings bits (0x01 calibrate IR, 0x02 obstacle avoidance, 0x04 position mode).
    pub settings: u8,
    /// Left wheel (steps/s).
    pub left: i16,
    /// Right wheel (steps/s).
    pub right: i16,
    /// LED bits.
    pub leds: u8,
    /// RGB LEDs 2, 4, 6, 8 as (R, G, B), 0–100.
    pub rgb: [u8; 12],
    /// Sound bits.
    pub sound: u8,
}

impl Command {
    /// The 21 bytes on the wire.
    pub fn encode(&self) -> [u8; COMMAND_LEN] {
        let mut b = [0u8; COMMAND_LEN];
        b[0] = 0x80;
        b[1] = self.request;
        b[2] = self.settings;
        b[3..5].copy_from_slice(&self.left.to_le_bytes());
        b[5..7].copy_from_slice(&self.right.to_le_bytes());
        b[7] = self.leds;
        b[8..20].copy_from_slice(&self.rgb);
        b[20] = self.sound;
        b
    }

    /// Parses 21 bytes (the simulated robot's side); `None` unless it is a 0x80 packet.
    pub fn decode(b: &[u8; COMMAND_LEN]) -> Option<Command> {
        (b[0] == 0x80).then(|| {
            let mut rgb = [0u8; 12];
            rgb.copy_from_slice(&b[8..20]);
            Command {
                request: b[1],
                settings: b[2],
                left: i16::from_le_bytes([b[3], b[4]]),
                right: i16::from_le_bytes([b[5], b[6]]),
                leds: b[7],
                rgb,
                sound: b[20],
            }
        })
    }
}

/// The fields of the sensor reply the driver uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Sensors {
    /// Left step counter (wraps at ±32768).
    pub steps_left: i16,
    /// Right step counter.
    pub steps_right: i16,
    /// Raw battery ADC value.
    pub battery_raw: u16,
}

/// Sensor bytes → fields (offsets from the 0xF8 table: steps at 79–82, battery at 83–84).
pub fn decode_sensors(p: &[u8; SENSORS_LEN]) -> Sensors {
    Sensors {
        steps_left: i16::from_le_bytes([p[79], p[80]]),
        steps_right: i16::from_le_bytes([p[81], p[82]]),
        battery_raw: u16::from_le_bytes([p[83], p[84]]),
    }
}

/// Fields → sensor bytes (the simulated robot's side); other sensors read zero.
pub fn encode_sensors(s: &Sensors) -> [u8; SENSORS_LEN] {
    let mut p = [0u8; SENSORS_LEN];
    p[79..81].copy_from_slice(&s.steps_left.to_le_bytes());
    p[81..83].copy_from_slice(&s.steps_right.to_le_bytes());
    p[83..85].copy_from_slice(&s.battery_raw.to_le_bytes());
    p
}

/// Payload length announced by a reply header, or `None` for an unknown header
/// (desynchronised stream).
pub fn reply_len(header: u8) -> Option<usize> {
    match header {
        0x01 => Some(IMAGE_LEN),
        0x02 => Some(SENSORS_LEN),
        0x03 => Some(0),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_bytes_match_the_firmware_layout() {
        let c = Command {
            request: REQUEST_SENSORS,
            settings: 0x01,
            left: 500,
            right: -500,
            leds: 0x10,
            rgb: [0; 12],
            sound: 0,
        };
        let b = c.encode();
        assert_eq!(&b[..7], &[0x80, 0x02, 0x01, 0xF4, 0x01, 0x0C, 0xFE]);
        assert_eq!(b[7], 0x10);
        assert_eq!(b.len(), 21);
        assert_eq!(Command::decode(&b), Some(c));
        let mut bad = b;
        bad[0] = 0x81;
        assert_eq!(Command::decode(&bad), None);
    }

    #[test]
    fn sensor_reply_offsets() {
        let s = Sensors {
            steps_left: -2,
            steps_right: 300,
            battery_raw: 3000,
        };
        let p = encode_sensors(&s);
        assert_eq!(&p[79..85], &[0xFE, 0xFF, 0x2C, 0x01, 0xB8, 0x0B]);
        assert_eq!(decode_sensors(&p), s);
        assert_eq!(reply_len(0x02), Some(104));
        assert_eq!(reply_len(0x03), Some(0));
        assert_eq!(reply_len(0x7F), None);
    }
}
