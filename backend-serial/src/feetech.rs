//! Feetech SCS/STS serial servos: a sans-I/O packet codec and the STS3215
//! control table.
//!
//! A packet is `FF FF | ID | LEN | INSTR or ERROR | params… | CHECKSUM`
//! (Dynamixel 1.0 style), `LEN = params + 2`, and
//! `CHECKSUM = ~(ID + LEN + INSTR + params) & 0xFF`. Multi-byte values are
//! little-endian on STS servos (magnetic encoder, e.g. the STS3215 of the
//! SO-100/SO-101 arms) and big-endian on SCS servos: see [`Endian`].
//!
//! ```
//! use backend_serial::feetech;
//! let mut out = Vec::new();
//! feetech::read(1, 56, 2, &mut out);
//! assert_eq!(out, [0xFF, 0xFF, 0x01, 0x04, 0x02, 0x38, 0x02, 0xBE]);
//! let mut d = feetech::Decoder::new();
//! d.push(&[0xFF, 0xFF, 0x01, 0x04, 0x00, 0x18, 0x05, 0xDD]);
//! let reply = d.next_packet().unwrap().unwrap();
//! assert_eq!(feetech::Endian::Little.u16(&reply.params), 1304);
//! ```

use std::fmt;

use crate::register::Register;

/// The two bytes every packet starts with.
pub const HEADER: [u8; 2] = [0xFF, 0xFF];
/// The broadcast id.
pub const BROADCAST_ID: u8 = 0xFE;

/// Instruction codes.
pub mod instruction {
    /// Ping.
    pub const PING: u8 = 0x01;
    /// Read `[addr, len]`.
    pub const READ: u8 = 0x02;
    /// Write `[addr, data…]`.
    pub const WRITE: u8 = 0x03;
    /// Registered write, executed on `ACTION`.
    pub const REG_WRITE: u8 = 0x04;
    /// Executes registered writes.
    pub const ACTION: u8 = 0x05;
    /// Factory reset.
    pub const RESET: u8 = 0x06;
    /// Sync read `[addr, len, ids…]`.
    pub const SYNC_READ: u8 = 0x82;
    /// Sync write `[addr, len, (id, data…)…]`.
    pub const SYNC_WRITE: u8 = 0x83;

    /// The instruction's name, for messages.
    pub fn name(code: u8) -> &'static str {
        match code {
            PING => "ping",
            READ => "read",
            WRITE => "write",
            REG_WRITE => "reg write",
            ACTION => "action",
            RESET => "reset",
            SYNC_READ => "sync read",
            SYNC_WRITE => "sync write",
            _ => "unknown instruction",
        }
    }
}

/// Byte order of multi-byte registers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Endian {
    /// STS series (STS3215, STS3032, …).
    Little,
    /// SCS series (SCS0009, SCS15, …).
    Big,
}

impl Endian {
    /// Encodes a 16-bit value.
    pub fn bytes(self, v: u16) -> [u8; 2] {
        match self {
            Endian::Little => v.to_le_bytes(),
            Endian::Big => v.to_be_bytes(),
        }
    }

    /// Decodes the first two bytes of `b` (0 if shorter).
    pub fn u16(self, b: &[u8]) -> u16 {
        match (b.first(), b.get(1)) {
            (Some(&b0), Some(&b1)) => match self {
                Endian::Little => u16::from_le_bytes([b0, b1]),
                Endian::Big => u16::from_be_bytes([b0, b1]),
            },
            _ => 0,
        }
    }
}

/// Encodes `v` as sign-magnitude with the sign at bit `sign_bit` (Feetech's
/// signed registers: speed uses bit 15, homing offset bit 11). The magnitude
/// saturates at the bits below the sign.
pub fn sign_magnitude_encode(v: i32, sign_bit: u32) -> u16 {
    let max = (1u32 << sign_bit) - 1;
    let mag = v.unsigned_abs().min(max) as u16;
    if v < 0 { mag | (1 << sign_bit) } else { mag }
}

/// Decodes a sign-magnitude value with the sign at bit `sign_bit`.
pub fn sign_magnitude_decode(raw: u16, sign_bit: u32) -> i32 {
    let mag = i32::from(raw & ((1u16 << sign_bit) - 1));
    if raw & (1 << sign_bit) != 0 {
        -mag
    } else {
        mag
    }
}

/// The checksum: `~(sum of id, length, instruction and params) & 0xFF`.
pub fn checksum(bytes: &[u8]) -> u8 {
    !bytes.iter().fold(0u8, |s, &b| s.wrapping_add(b))
}

/// Appends one packet to `out`.
pub fn encode(id: u8, instruction: u8, params: &[u8], out: &mut Vec<u8>) {
    let start = out.len();
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.push((params.len() + 2) as u8);
    out.push(instruction);
    out.extend_from_slice(params);
    let c = checksum(&out[start + 2..]);
    out.push(c);
}

/// Appends a ping of `id`.
pub fn ping(id: u8, out: &mut Vec<u8>) {
    encode(id, instruction::PING, &[], out);
}

/// Appends a read of `len` bytes at `address` from `id`.
pub fn read(id: u8, address: u8, len: u8, out: &mut Vec<u8>) {
    encode(id, instruction::READ, &[address, len], out);
}

/// Appends a write of `data` at `address` to `id`.
pub fn write(id: u8, address: u8, data: &[u8], out: &mut Vec<u8>) {
    let mut p = Vec::with_capacity(1 + data.len());
    p.push(address);
    p.extend_from_slice(data);
    encode(id, instruction::WRITE, &p, out);
}

/// Appends a sync read of `len` bytes at `address` from `ids`; each servo
/// answers with its own status packet.
pub fn sync_read(address: u8, len: u8, ids: &[u8], out: &mut Vec<u8>) {
    let mut p = Vec::with_capacity(2 + ids.len());
    p.extend_from_slice(&[address, len]);
    p.extend_from_slice(ids);
    encode(BROADCAST_ID, instruction::SYNC_READ, &p, out);
}

/// Appends a sync write of `len` bytes at `address`; `data` holds, per
/// servo, its id followed by its `len` bytes. No servo answers.
pub fn sync_write(address: u8, len: u8, data: &[u8], out: &mut Vec<u8>) {
    let mut p = Vec::with_capacity(2 + data.len());
    p.extend_from_slice(&[address, len]);
    p.extend_from_slice(data);
    encode(BROADCAST_ID, instruction::SYNC_WRITE, &p, out);
}

/// Appends a status packet (a servo's reply): `error`, then `params`.
pub fn status(id: u8, error: u8, params: &[u8], out: &mut Vec<u8>) {
    encode(id, error, params, out);
}

/// One decoded packet. In a status packet (a reply), `instruction` holds the
/// error byte: see [`Packet::status_error`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    /// The servo id.
    pub id: u8,
    /// The instruction, or in a reply the error byte.
    pub instruction: u8,
    /// The parameters.
    pub params: Vec<u8>,
}

impl Packet {
    /// The error byte, reading this packet as a reply.
    pub fn status_error(&self) -> StatusError {
        StatusError(self.instruction)
    }
}

/// Why the decoder threw away bytes that looked like a packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The checksum did not match.
    #[error(
        "checksum mismatch in a packet from id {id}: received 0x{received:02X}, computed 0x{computed:02X}"
    )]
    Checksum {
        /// The id the corrupt packet claimed.
        id: u8,
        /// The checksum in the packet.
        received: u8,
        /// The checksum of the bytes received.
        computed: u8,
    },
    /// The length field is below 2.
    #[error("impossible length {len} in a packet header from id {id}")]
    Length {
        /// The id the packet claimed.
        id: u8,
        /// The length field.
        len: u8,
    },
}

/// An incremental packet decoder: push bytes, take packets; skips garbage
/// and resynchronises after a corrupt packet, like
/// [`dynamixel::Decoder`](crate::dynamixel::Decoder).
#[derive(Debug, Default, Clone)]
pub struct Decoder {
    buf: Vec<u8>,
    start: usize,
    discarded: usize,
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 && self.start >= self.buf.len() / 2 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Forgets every buffered byte.
    pub fn clear(&mut self) {
        self.buf.clear();
        self.start = 0;
    }

    /// How many bytes have been skipped as garbage so far.
    pub fn discarded(&self) -> usize {
        self.discarded
    }

    /// How many bytes are buffered and not yet decoded.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.start
    }

    fn skip(&mut self, n: usize) {
        self.start += n;
        self.discarded += n;
    }

    /// The next whole packet, an error for a corrupt one, or `None` until
    /// more bytes arrive.
    pub fn next_packet(&mut self) -> Option<Result<Packet, DecodeError>> {
        let data = &self.buf[self.start..];
        let Some(mut p) = data.windows(2).position(|w| w == HEADER) else {
            let keep = usize::from(data.last() == Some(&0xFF));
            self.skip(data.len() - keep);
            return None;
        };
        // `FF FF FF id`: the header is the last two FFs (ids are never FF).
        while data.get(p + 2) == Some(&0xFF) {
            p += 1;
        }
        self.skip(p);
        let data = &self.buf[self.start..];
        if data.len() < 4 {
            return None;
        }
        let (id, len) = (data[2], data[3]);
        if len < 2 {
            self.skip(1);
            return Some(Err(DecodeError::Length { id, len }));
        }
        let total = 4 + usize::from(len);
        if data.len() < total {
            return None;
        }
        let computed = checksum(&data[2..total - 1]);
        let received = data[total - 1];
        if computed != received {
            self.skip(1);
            return Some(Err(DecodeError::Checksum {
                id,
                received,
                computed,
            }));
        }
        let packet = Packet {
            id,
            instruction: data[4],
            params: data[5..total - 1].to_vec(),
        };
        self.start += total;
        Some(Ok(packet))
    }
}

/// The error byte of a Feetech reply: a set of status bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct StatusError(pub u8);

impl StatusError {
    /// Input voltage out of range.
    pub const VOLTAGE: u8 = 0x01;
    /// Goal outside the angle limits.
    pub const ANGLE: u8 = 0x02;
    /// Overheating.
    pub const OVERHEAT: u8 = 0x04;
    /// Over-current.
    pub const OVERCURRENT: u8 = 0x08;
    /// Overload.
    pub const OVERLOAD: u8 = 0x20;
    /// The bits that report the servo's hardware condition rather than the
    /// instruction: they latch as faults.
    pub const HARDWARE: u8 = Self::VOLTAGE | Self::OVERHEAT | Self::OVERCURRENT | Self::OVERLOAD;

    /// Whether any bit is set.
    pub fn is_error(self) -> bool {
        self.0 != 0
    }

    /// The names of the bits set.
    pub fn names(self) -> Vec<&'static str> {
        [
            (Self::VOLTAGE, "input voltage error"),
            (Self::ANGLE, "angle limit error"),
            (Self::OVERHEAT, "overheating"),
            (Self::OVERCURRENT, "over-current"),
            (0x10, "unknown error bit 4"),
            (Self::OVERLOAD, "overload"),
            (0x40, "unknown error bit 6"),
            (0x80, "unknown error bit 7"),
        ]
        .into_iter()
        .filter(|(b, _)| self.0 & b != 0)
        .map(|(_, n)| n)
        .collect()
    }
}

impl fmt::Display for StatusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0 == 0 {
            return write!(f, "no error");
        }
        write!(f, "{} (0x{:02X})", self.names().join(", "), self.0)
    }
}

/// The STS3215 control table (the SO-100/SO-101 servo) and its units.
pub mod sts3215 {
    use super::Register;

    /// Model number (read only), 777 for the STS3215. The address is from
    /// LeRobot's Feetech tables; the shared protocol notes give only the number.
    pub const MODEL_NUMBER: Register = Register::new("model number", 3, 2);
    /// Servo id (EEPROM).
    pub const ID: Register = Register::new("id", 5, 1);
    /// Baud rate (EEPROM): 0 = 1 Mbps.
    pub const BAUD_RATE: Register = Register::new("baud rate", 6, 1);
    /// Homing offset, sign-magnitude with the sign at bit 11 (EEPROM).
    pub const HOMING_OFFSET: Register = Register::new("homing offset", 31, 2);
    /// Operating mode: 0 = position.
    pub const OPERATING_MODE: Register = Register::new("operating mode", 33, 1);
    /// Torque enable.
    pub const TORQUE_ENABLE: Register = Register::new("torque enable", 40, 1);
    /// Acceleration, in [`ACCELERATION_UNIT`] steps; 0 = unlimited.
    pub const ACCELERATION: Register = Register::new("acceleration", 41, 1);
    /// Goal position, ticks.
    pub const GOAL_POSITION: Register = Register::new("goal position", 42, 2);
    /// Goal time, ms (0: use the goal speed).
    pub const GOAL_TIME: Register = Register::new("goal time", 44, 2);
    /// Goal speed, ticks/s, sign-magnitude at bit 15; 0 = maximum.
    pub const GOAL_SPEED: Register = Register::new("goal speed", 46, 2);
    /// Goal position, time and speed, written together.
    pub const GOAL: Register = Register::new("goal position, time and speed", 42, 6);
    /// Acceleration, goal position, time and speed, written together.
    pub const MOTION: Register =
        Register::new("acceleration, goal position, time and speed", 41, 7);
    /// Torque limit, 0.1 % of the maximum torque (0..=1000), in RAM. From
    /// the Feetech memory table (LeRobot uses it too); not in the shared
    /// protocol notes. armkit bounds the gripper's force with it.
    pub const TORQUE_LIMIT: Register = Register::new("torque limit", 48, 2);
    /// EEPROM lock: 0 = unlocked.
    pub const LOCK: Register = Register::new("lock", 55, 1);
    /// Present position, ticks.
    pub const PRESENT_POSITION: Register = Register::new("present position", 56, 2);
    /// Present speed, ticks/s, sign-magnitude at bit 15.
    pub const PRESENT_SPEED: Register = Register::new("present speed", 58, 2);
    /// Present load, 0.1 % of the maximum, sign-magnitude at bit 10.
    pub const PRESENT_LOAD: Register = Register::new("present load", 60, 2);
    /// Present position, speed and load, read together.
    pub const PRESENT_STATE: Register = Register::new("present position, speed and load", 56, 6);
    /// Present current, in [`CURRENT_UNIT_MA`] steps.
    pub const PRESENT_CURRENT: Register = Register::new("present current", 69, 2);

    /// The STS3215's model number.
    pub const MODEL: u16 = 777;
    /// Position resolution, ticks per revolution.
    pub const TICKS_PER_REV: u32 = 4096;
    /// Acceleration unit, ticks/s² (Feetech manual: 100 steps/s²).
    pub const ACCELERATION_UNIT: f64 = 100.0;
    /// Current unit, mA (Feetech manual: 6.5 mA).
    pub const CURRENT_UNIT_MA: f64 = 6.5;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).expect("hex"))
            .collect()
    }

    fn decode_one(bytes: &[u8]) -> Packet {
        let mut d = Decoder::new();
        d.push(bytes);
        let p = d.next_packet().expect("a packet").expect("valid");
        assert_eq!(d.buffered(), 0);
        p
    }

    #[test]
    fn published_ping_and_reply() {
        let mut out = Vec::new();
        ping(1, &mut out);
        assert_eq!(out, hex("FF FF 01 02 01 FB"));
        let reply = hex("FF FF 01 02 00 FC");
        let mut st = Vec::new();
        status(1, 0, &[], &mut st);
        assert_eq!(st, reply);
        let p = decode_one(&reply);
        assert_eq!((p.id, p.status_error()), (1, StatusError(0)));
    }

    #[test]
    fn published_read_of_present_position_is_little_endian() {
        let mut out = Vec::new();
        read(1, 56, 2, &mut out);
        assert_eq!(out, hex("FF FF 01 04 02 38 02 BE"));
        let reply = hex("FF FF 01 04 00 18 05 DD");
        let p = decode_one(&reply);
        assert_eq!(Endian::Little.u16(&p.params), 1304);
        let mut st = Vec::new();
        status(1, 0, &Endian::Little.bytes(1304), &mut st);
        assert_eq!(st, reply);
    }

    #[test]
    fn published_write_of_position_time_and_speed() {
        let e = Endian::Little;
        let mut data = Vec::new();
        data.extend_from_slice(&e.bytes(2048));
        data.extend_from_slice(&e.bytes(0));
        data.extend_from_slice(&e.bytes(1000));
        let mut out = Vec::new();
        write(1, 42, &data, &mut out);
        assert_eq!(out, hex("FF FF 01 09 03 2A 00 08 00 00 E8 03 D5"));
    }

    #[test]
    fn published_sync_read_and_one_reply() {
        let mut out = Vec::new();
        sync_read(56, 8, &[1, 2], &mut out);
        assert_eq!(out, hex("FF FF FE 06 82 38 08 01 02 36"));
        let reply = hex("FF FF 01 0A 00 00 08 00 00 00 00 79 1E 55");
        let p = decode_one(&reply);
        assert_eq!(p.status_error(), StatusError(0));
        assert_eq!(p.params.len(), 8);
        assert_eq!(Endian::Little.u16(&p.params[0..2]), 2048);
        assert_eq!(p.params[6], 0x79); // 12.1 V
        assert_eq!(p.params[7], 0x1E); // 30 °C
    }

    #[test]
    fn published_broadcast_write_of_id() {
        let mut out = Vec::new();
        write(BROADCAST_ID, 5, &[1], &mut out);
        assert_eq!(out, hex("FF FF FE 04 03 05 01 F4"));
    }

    #[test]
    fn every_published_packet_decodes_to_what_encoded_it() {
        for s in [
            "FF FF 01 02 01 FB",
            "FF FF 01 02 00 FC",
            "FF FF 01 04 02 38 02 BE",
            "FF FF 01 04 00 18 05 DD",
            "FF FF 01 09 03 2A 00 08 00 00 E8 03 D5",
            "FF FF FE 06 82 38 08 01 02 36",
            "FF FF 01 0A 00 00 08 00 00 00 00 79 1E 55",
            "FF FF FE 04 03 05 01 F4",
        ] {
            let bytes = hex(s);
            let p = decode_one(&bytes);
            let mut again = Vec::new();
            encode(p.id, p.instruction, &p.params, &mut again);
            assert_eq!(again, bytes, "{s}");
        }
    }

    #[test]
    fn scs_servos_are_big_endian() {
        assert_eq!(Endian::Big.bytes(0x0518), [0x05, 0x18]);
        assert_eq!(Endian::Big.u16(&[0x05, 0x18]), 1304);
        assert_eq!(Endian::Little.bytes(0x0518), [0x18, 0x05]);
    }

    #[test]
    fn sign_magnitude_round_trips() {
        assert_eq!(sign_magnitude_encode(-5, 15), 0x8005);
        assert_eq!(sign_magnitude_decode(0x8005, 15), -5);
        assert_eq!(sign_magnitude_encode(-100, 11), 0x0800 | 100);
        assert_eq!(sign_magnitude_decode(0x0800 | 100, 11), -100);
        assert_eq!(sign_magnitude_encode(5000, 11), 2047);
    }

    #[test]
    fn the_decoder_resynchronises_after_garbage_and_a_bad_checksum() {
        let good = hex("FF FF 01 04 00 18 05 DD");
        let mut bad = good.clone();
        bad[5] ^= 0x01;
        let mut d = Decoder::new();
        d.push(&[0x00, 0xFF, 0x13]);
        d.push(&bad);
        d.push(&[0xFF]);
        d.push(&good);
        let mut packets = Vec::new();
        let mut errors = 0;
        while let Some(r) = d.next_packet() {
            match r {
                Ok(p) => packets.push(p),
                Err(DecodeError::Checksum { id: 1, .. }) => errors += 1,
                Err(e) => panic!("{e}"),
            }
        }
        assert_eq!(errors, 1);
        assert_eq!(packets.len(), 1);
        assert_eq!(Endian::Little.u16(&packets[0].params), 1304);
    }

    #[test]
    fn error_bits_are_named() {
        let e = StatusError(0x22);
        assert_eq!(e.to_string(), "angle limit error, overload (0x22)");
        assert_eq!(e.0 & StatusError::HARDWARE, 0x20);
    }
}
