//! ROBOTIS Dynamixel Protocol 2.0: a sans-I/O packet codec and the X-series
//! control table.
//!
//! A packet is `FF FF FD 00 | ID | LEN_L LEN_H | INSTR | params… | CRC_L CRC_H`,
//! where `LEN` counts the instruction, the (stuffed) parameters and the CRC.
//! Inside the instruction and parameters every `FF FF FD` is sent as
//! `FF FF FD FD` ("byte stuffing"); the CRC-16 (CRC-16/BUYPASS) covers every
//! byte from the first `FF` to the last parameter, after stuffing.
//!
//! Encoding appends to a caller's buffer ([`encode`] and the instruction
//! builders such as [`read`] and [`sync_write`]); decoding is a [`Decoder`]
//! fed with whatever bytes arrived, which yields whole packets and skips
//! garbage, resynchronising on the next header. Nothing here does I/O.
//!
//! ```
//! use backend_serial::dynamixel;
//! let mut out = Vec::new();
//! dynamixel::ping(1, &mut out);
//! assert_eq!(out, [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E]);
//!
//! let mut decoder = dynamixel::Decoder::new();
//! decoder.push(&[0x00, 0x42]); // garbage
//! decoder.push(&[0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00, 0x06, 0x04, 0x26, 0x65, 0x5D]);
//! let status = decoder.next_packet().unwrap().unwrap();
//! assert_eq!((status.id, status.instruction), (1, dynamixel::instruction::STATUS));
//! assert_eq!(status.params, [0x00, 0x06, 0x04, 0x26]); // no error, model 1030, firmware 0x26
//! ```

use std::fmt;

use crate::register::Register;

/// The four bytes every packet starts with.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// The broadcast id: every servo executes the instruction.
pub const BROADCAST_ID: u8 = 0xFE;
/// The largest `LEN` the decoder accepts; longer is taken as garbage.
pub const MAX_LEN: usize = 1024;

/// Instruction codes.
pub mod instruction {
    /// Ping: a servo answers with its model number and firmware version.
    pub const PING: u8 = 0x01;
    /// Read `[addr u16, len u16]`.
    pub const READ: u8 = 0x02;
    /// Write `[addr u16, data…]`.
    pub const WRITE: u8 = 0x03;
    /// Registered write, executed on `ACTION`.
    pub const REG_WRITE: u8 = 0x04;
    /// Executes registered writes.
    pub const ACTION: u8 = 0x05;
    /// Factory reset.
    pub const FACTORY_RESET: u8 = 0x06;
    /// Reboot: the only way to clear a hardware error on X-series servos.
    pub const REBOOT: u8 = 0x08;
    /// Clear (multi-turn position).
    pub const CLEAR: u8 = 0x10;
    /// Status packet (a servo's reply).
    pub const STATUS: u8 = 0x55;
    /// Sync read `[addr u16, len u16, ids…]`.
    pub const SYNC_READ: u8 = 0x82;
    /// Sync write `[addr u16, len u16, (id, data…)…]`.
    pub const SYNC_WRITE: u8 = 0x83;
    /// Bulk read `[(id, addr u16, len u16)…]`.
    pub const BULK_READ: u8 = 0x92;
    /// Bulk write `[(id, addr u16, len u16, data…)…]`.
    pub const BULK_WRITE: u8 = 0x93;

    /// The instruction's name, for messages.
    pub fn name(code: u8) -> &'static str {
        match code {
            PING => "ping",
            READ => "read",
            WRITE => "write",
            REG_WRITE => "reg write",
            ACTION => "action",
            FACTORY_RESET => "factory reset",
            REBOOT => "reboot",
            CLEAR => "clear",
            STATUS => "status",
            SYNC_READ => "sync read",
            SYNC_WRITE => "sync write",
            BULK_READ => "bulk read",
            BULK_WRITE => "bulk write",
            _ => "unknown instruction",
        }
    }
}

const fn crc_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

static CRC_TABLE: [u16; 256] = crc_table();

/// CRC-16/BUYPASS (polynomial 0x8005, initial 0, not reflected, no final
/// xor), continued from `crc` over `data`. Start with `crc = 0`.
pub fn crc16(crc: u16, data: &[u8]) -> u16 {
    data.iter().fold(crc, |crc, &b| {
        (crc << 8) ^ CRC_TABLE[usize::from(((crc >> 8) as u8) ^ b)]
    })
}

/// Appends one packet to `out`: header, id, length, the instruction and the
/// stuffed parameters, and the CRC.
pub fn encode(id: u8, instruction: u8, params: &[u8], out: &mut Vec<u8>) {
    let start = out.len();
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&[0, 0]); // length, filled in below
    let body = out.len();
    out.push(instruction);
    for &b in params {
        out.push(b);
        // `FF FF FD` inside the body gets an extra `FD`.
        let n = out.len();
        if b == 0xFD && n - body >= 3 && out[n - 2] == 0xFF && out[n - 3] == 0xFF {
            out.push(0xFD);
        }
    }
    let len = (out.len() - body + 2) as u16;
    out[start + 5..start + 7].copy_from_slice(&len.to_le_bytes());
    let crc = crc16(0, &out[start..]);
    out.extend_from_slice(&crc.to_le_bytes());
}

/// Appends a ping of `id` (or [`BROADCAST_ID`]).
pub fn ping(id: u8, out: &mut Vec<u8>) {
    encode(id, instruction::PING, &[], out);
}

/// Appends a read of `len` bytes at `address` from `id`.
pub fn read(id: u8, address: u16, len: u16, out: &mut Vec<u8>) {
    let [a0, a1] = address.to_le_bytes();
    let [l0, l1] = len.to_le_bytes();
    encode(id, instruction::READ, &[a0, a1, l0, l1], out);
}

/// Appends a write of `data` at `address` to `id`.
pub fn write(id: u8, address: u16, data: &[u8], out: &mut Vec<u8>) {
    let mut params = Vec::with_capacity(2 + data.len());
    params.extend_from_slice(&address.to_le_bytes());
    params.extend_from_slice(data);
    encode(id, instruction::WRITE, &params, out);
}

/// Appends a sync read of `len` bytes at `address` from every id in `ids`;
/// each servo answers with its own status packet, in the order of `ids`.
pub fn sync_read(address: u16, len: u16, ids: &[u8], out: &mut Vec<u8>) {
    let mut params = Vec::with_capacity(4 + ids.len());
    params.extend_from_slice(&address.to_le_bytes());
    params.extend_from_slice(&len.to_le_bytes());
    params.extend_from_slice(ids);
    encode(BROADCAST_ID, instruction::SYNC_READ, &params, out);
}

/// Appends a sync write of `len` bytes at `address`: `data` holds, per
/// servo, its id followed by its `len` bytes. No servo answers.
///
/// # Panics
/// Never; a `data` whose length is not a multiple of `len + 1` is encoded
/// as given (a servo would reject it), so check lengths before calling.
pub fn sync_write(address: u16, len: u16, data: &[u8], out: &mut Vec<u8>) {
    let mut params = Vec::with_capacity(4 + data.len());
    params.extend_from_slice(&address.to_le_bytes());
    params.extend_from_slice(&len.to_le_bytes());
    params.extend_from_slice(data);
    encode(BROADCAST_ID, instruction::SYNC_WRITE, &params, out);
}

/// Appends a bulk read: per entry, `(id, address, len)`. Each servo answers
/// with its own status packet, in order.
pub fn bulk_read(entries: &[(u8, u16, u16)], out: &mut Vec<u8>) {
    let mut params = Vec::with_capacity(5 * entries.len());
    for &(id, address, len) in entries {
        params.push(id);
        params.extend_from_slice(&address.to_le_bytes());
        params.extend_from_slice(&len.to_le_bytes());
    }
    encode(BROADCAST_ID, instruction::BULK_READ, &params, out);
}

/// Appends a reboot of `id`.
pub fn reboot(id: u8, out: &mut Vec<u8>) {
    encode(id, instruction::REBOOT, &[], out);
}

/// Appends a status packet (what a servo sends back): `error`, then `params`.
pub fn status(id: u8, error: u8, params: &[u8], out: &mut Vec<u8>) {
    let mut p = Vec::with_capacity(1 + params.len());
    p.push(error);
    p.extend_from_slice(params);
    encode(id, instruction::STATUS, &p, out);
}

/// One decoded packet, unstuffed. For a status packet, `params[0]` is the
/// error byte (see [`Packet::status_error`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    /// The servo id.
    pub id: u8,
    /// The instruction ([`instruction::STATUS`] for a reply).
    pub instruction: u8,
    /// The parameters, with byte stuffing removed.
    pub params: Vec<u8>,
}

impl Packet {
    /// The error byte of a status packet (`None` for other packets or a
    /// status packet without one).
    pub fn status_error(&self) -> Option<StatusError> {
        (self.instruction == instruction::STATUS)
            .then(|| self.params.first().copied().map(StatusError))
            .flatten()
    }

    /// The data of a status packet: its parameters after the error byte.
    pub fn status_data(&self) -> &[u8] {
        self.params.get(1..).unwrap_or(&[])
    }
}

/// Why the decoder threw away bytes that looked like a packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The CRC did not match: the bytes were corrupted on the wire.
    #[error(
        "CRC mismatch in a packet from id {id}: received 0x{received:04X}, computed 0x{computed:04X}"
    )]
    Crc {
        /// The id the corrupt packet claimed.
        id: u8,
        /// The CRC in the packet.
        received: u16,
        /// The CRC of the bytes received.
        computed: u16,
    },
    /// The length field is impossible (below 3 or above [`MAX_LEN`]).
    #[error("impossible length {len} in a packet header from id {id}")]
    Length {
        /// The id the packet claimed.
        id: u8,
        /// The length field.
        len: usize,
    },
}

/// An incremental packet decoder: push bytes as they arrive, take packets.
///
/// Bytes before a header are skipped (counted in
/// [`discarded`](Decoder::discarded)). A packet with a bad CRC or length is
/// reported once as a [`DecodeError`], and decoding resumes at the byte
/// after its header, so a valid packet hidden inside garbage is still found.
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
        {
            let data = &self.buf[self.start..];
            let Some(p) = find_header(data) else {
                // Keep a possible partial header at the end.
                let keep = partial_header_len(data);
                let skip = data.len() - keep;
                self.skip(skip);
                return None;
            };
            self.skip(p);
            let data = &self.buf[self.start..];
            if data.len() < 7 {
                return None;
            }
            let id = data[4];
            let len = usize::from(u16::from_le_bytes([data[5], data[6]]));
            if !(3..=MAX_LEN).contains(&len) {
                self.skip(1);
                return Some(Err(DecodeError::Length { id, len }));
            }
            let total = 7 + len;
            if data.len() < total {
                return None;
            }
            let computed = crc16(0, &data[..total - 2]);
            let received = u16::from_le_bytes([data[total - 2], data[total - 1]]);
            if computed != received {
                self.skip(1);
                return Some(Err(DecodeError::Crc {
                    id,
                    received,
                    computed,
                }));
            }
            let instruction = data[7];
            let params = unstuff(&data[8..total - 2]);
            self.start += total;
            Some(Ok(Packet {
                id,
                instruction,
                params,
            }))
        }
    }
}

fn find_header(data: &[u8]) -> Option<usize> {
    data.windows(4).position(|w| w == HEADER)
}

fn partial_header_len(data: &[u8]) -> usize {
    (1..=3.min(data.len()))
        .rev()
        .find(|&k| data[data.len() - k..] == HEADER[..k])
        .unwrap_or(0)
}

/// Removes byte stuffing: `FF FF FD FD` becomes `FF FF FD`. The instruction
/// byte precedes `params` in the stuffed region, but it is never `FF`, so the
/// pattern can only start inside the parameters.
fn unstuff(params: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(params.len());
    let mut i = 0;
    while i < params.len() {
        out.push(params[i]);
        let n = out.len();
        if params[i] == 0xFD
            && n >= 3
            && out[n - 2] == 0xFF
            && out[n - 3] == 0xFF
            && params.get(i + 1) == Some(&0xFD)
        {
            i += 1; // drop the stuffed FD
        }
        i += 1;
    }
    out
}

/// The error byte of a status packet: bit 7 is the hardware alert, the low
/// bits an instruction-processing error code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct StatusError(pub u8);

impl StatusError {
    /// Whether the hardware alert bit is set: the servo has a hardware error,
    /// readable at [`xseries::HARDWARE_ERROR_STATUS`].
    pub fn alert(self) -> bool {
        self.0 & 0x80 != 0
    }

    /// The instruction error code (0 for none).
    pub fn code(self) -> u8 {
        self.0 & 0x7F
    }

    /// The instruction error's name, or `None` for no error.
    pub fn description(self) -> Option<&'static str> {
        Some(match self.code() {
            0 => return None,
            0x01 => "result fail",
            0x02 => "instruction error",
            0x03 => "CRC error",
            0x04 => "data range error",
            0x05 => "data length error",
            0x06 => "data limit error",
            0x07 => "access error",
            _ => "unknown error",
        })
    }
}

impl fmt::Display for StatusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.description(), self.alert()) {
            (None, false) => write!(f, "no error"),
            (None, true) => write!(f, "hardware alert"),
            (Some(d), alert) => write!(
                f,
                "{d} (0x{:02X}){}",
                self.code(),
                if alert { " with hardware alert" } else { "" }
            ),
        }
    }
}

/// The bits of [`xseries::HARDWARE_ERROR_STATUS`], by name.
pub fn hardware_errors(bits: u8) -> Vec<&'static str> {
    [
        (0x01, "input voltage error"),
        (0x04, "overheating"),
        (0x08, "motor encoder error"),
        (0x10, "electrical shock"),
        (0x20, "overload"),
    ]
    .into_iter()
    .filter(|(b, _)| bits & b != 0)
    .map(|(_, n)| n)
    .collect()
}

/// The X-series control table (XM430, XL430, XH430, XC430, XM540, …), and
/// its units.
pub mod xseries {
    use super::Register;

    /// Model number (read only).
    pub const MODEL_NUMBER: Register = Register::new("model number", 0, 2);
    /// Operating mode (EEPROM): see the `MODE_*` constants.
    pub const OPERATING_MODE: Register = Register::new("operating mode", 11, 1);
    /// Torque enable; the EEPROM area (below 64) is locked while it is on.
    pub const TORQUE_ENABLE: Register = Register::new("torque enable", 64, 1);
    /// Hardware error status: see [`hardware_errors`](super::hardware_errors).
    pub const HARDWARE_ERROR_STATUS: Register = Register::new("hardware error status", 70, 1);
    /// Goal current, in [`CURRENT_UNIT_MA`] steps (current-based modes).
    pub const GOAL_CURRENT: Register = Register::new("goal current", 102, 2);
    /// Goal velocity (velocity mode).
    pub const GOAL_VELOCITY: Register = Register::new("goal velocity", 104, 4);
    /// Profile acceleration, in [`PROFILE_ACCELERATION_UNIT`] steps; 0 = unlimited.
    pub const PROFILE_ACCELERATION: Register = Register::new("profile acceleration", 108, 4);
    /// Profile velocity, in [`VELOCITY_UNIT`] steps; 0 = unlimited.
    pub const PROFILE_VELOCITY: Register = Register::new("profile velocity", 112, 4);
    /// Profile acceleration and velocity, written together.
    pub const PROFILE: Register = Register::new("profile acceleration and velocity", 108, 8);
    /// Goal position, ticks.
    pub const GOAL_POSITION: Register = Register::new("goal position", 116, 4);
    /// Present current (signed), in [`CURRENT_UNIT_MA`] steps. From the
    /// X-series e-manual; not in the shared protocol notes.
    pub const PRESENT_CURRENT: Register = Register::new("present current", 126, 2);
    /// Present velocity (signed), in [`VELOCITY_UNIT`] steps.
    pub const PRESENT_VELOCITY: Register = Register::new("present velocity", 128, 4);
    /// Present position (signed), ticks.
    pub const PRESENT_POSITION: Register = Register::new("present position", 132, 4);
    /// Present current, velocity and position, read together.
    pub const PRESENT_STATE: Register =
        Register::new("present current, velocity and position", 126, 10);
    /// Present input voltage, 0.1 V.
    pub const PRESENT_INPUT_VOLTAGE: Register = Register::new("present input voltage", 144, 2);
    /// Present temperature, °C.
    pub const PRESENT_TEMPERATURE: Register = Register::new("present temperature", 146, 1);

    /// Operating mode: current control.
    pub const MODE_CURRENT: u8 = 0;
    /// Operating mode: velocity control.
    pub const MODE_VELOCITY: u8 = 1;
    /// Operating mode: position control (one turn).
    pub const MODE_POSITION: u8 = 3;
    /// Operating mode: extended (multi-turn) position control.
    pub const MODE_EXTENDED_POSITION: u8 = 4;
    /// Operating mode: current-based position control (bounded force).
    pub const MODE_CURRENT_BASED_POSITION: u8 = 5;
    /// Operating mode: PWM control.
    pub const MODE_PWM: u8 = 16;

    /// Position resolution, ticks per revolution.
    pub const TICKS_PER_REV: u32 = 4096;
    /// Profile and present velocity unit, rev/min (0.229 rpm).
    pub const VELOCITY_UNIT_RPM: f64 = 0.229;
    /// Velocity unit in ticks per second.
    pub const VELOCITY_UNIT: f64 = VELOCITY_UNIT_RPM / 60.0 * TICKS_PER_REV as f64;
    /// Profile acceleration unit, rev/min² (214.577).
    pub const PROFILE_ACCELERATION_UNIT_RPM2: f64 = 214.577;
    /// Profile acceleration unit in ticks per second squared.
    pub const PROFILE_ACCELERATION_UNIT: f64 =
        PROFILE_ACCELERATION_UNIT_RPM2 / 3600.0 * TICKS_PER_REV as f64;
    /// Current unit of XM430 servos, mA (2.69).
    pub const CURRENT_UNIT_MA: f64 = 2.69;

    /// Model numbers of common X-series servos, by lower-case name. From the
    /// ROBOTIS e-manual; `model_number` in the config overrides them.
    pub const MODELS: [(&str, u16); 9] = [
        ("xl430-w250", 1060),
        ("xc430-w150", 1070),
        ("xc430-w240", 1080),
        ("xm430-w210", 1030),
        ("xm430-w350", 1020),
        ("xh430-w210", 1010),
        ("xh430-w350", 1000),
        ("xl330-m077", 1190),
        ("xl330-m288", 1200),
    ];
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
    fn crc16_matches_the_buypass_check_value() {
        assert_eq!(crc16(0, b"123456789"), 0xFEE8);
    }

    #[test]
    fn published_ping_and_its_status() {
        let mut out = Vec::new();
        ping(1, &mut out);
        assert_eq!(out, hex("FF FF FD 00 01 03 00 01 19 4E"));
        let mut st = Vec::new();
        status(1, 0, &[0x06, 0x04, 0x26], &mut st);
        let published = hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D");
        assert_eq!(st, published);
        let p = decode_one(&published);
        assert_eq!(p.status_error(), Some(StatusError(0)));
        let data = p.status_data();
        assert_eq!(u16::from_le_bytes([data[0], data[1]]), 1030);
        assert_eq!(data[2], 0x26);
    }

    #[test]
    fn published_broadcast_ping() {
        let mut out = Vec::new();
        ping(BROADCAST_ID, &mut out);
        assert_eq!(out, hex("FF FF FD 00 FE 03 00 01 31 42"));
    }

    #[test]
    fn published_read_of_present_position_and_its_status() {
        let mut out = Vec::new();
        read(1, 132, 4, &mut out);
        assert_eq!(out, hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"));
        let published = hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0");
        let mut st = Vec::new();
        status(1, 0, &166i32.to_le_bytes(), &mut st);
        assert_eq!(st, published);
        let p = decode_one(&published);
        let d = p.status_data();
        assert_eq!(i32::from_le_bytes([d[0], d[1], d[2], d[3]]), 166);
    }

    #[test]
    fn published_write_of_goal_position_and_its_status() {
        let mut out = Vec::new();
        write(1, 116, &512u32.to_le_bytes(), &mut out);
        assert_eq!(out, hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89"));
        let published = hex("FF FF FD 00 01 04 00 55 00 A1 0C");
        let mut st = Vec::new();
        status(1, 0, &[], &mut st);
        assert_eq!(st, published);
        assert_eq!(decode_one(&published).status_data(), &[] as &[u8]);
    }

    #[test]
    fn published_sync_read() {
        let mut out = Vec::new();
        sync_read(132, 4, &[1, 2], &mut out);
        assert_eq!(out, hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"));
    }

    #[test]
    fn published_sync_write() {
        let mut data = vec![1];
        data.extend_from_slice(&150u32.to_le_bytes());
        data.push(2);
        data.extend_from_slice(&170u32.to_le_bytes());
        let mut out = Vec::new();
        sync_write(116, 4, &data, &mut out);
        assert_eq!(
            out,
            hex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87")
        );
    }

    #[test]
    fn published_bulk_read() {
        let mut out = Vec::new();
        bulk_read(&[(1, 144, 2), (2, 146, 1)], &mut out);
        assert_eq!(
            out,
            hex("FF FF FD 00 FE 0D 00 92 01 90 00 02 00 02 92 00 01 00 1A 05")
        );
    }

    #[test]
    fn published_reboot() {
        let mut out = Vec::new();
        reboot(1, &mut out);
        assert_eq!(out, hex("FF FF FD 00 01 03 00 08 2F 4E"));
    }

    #[test]
    fn every_published_packet_decodes_to_what_encoded_it() {
        for s in [
            "FF FF FD 00 01 03 00 01 19 4E",
            "FF FF FD 00 FE 03 00 01 31 42",
            "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15",
            "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89",
            "FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA",
            "FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87",
            "FF FF FD 00 FE 0D 00 92 01 90 00 02 00 02 92 00 01 00 1A 05",
            "FF FF FD 00 01 03 00 08 2F 4E",
        ] {
            let bytes = hex(s);
            let p = decode_one(&bytes);
            let mut again = Vec::new();
            encode(p.id, p.instruction, &p.params, &mut again);
            assert_eq!(again, bytes, "{s}");
        }
    }

    #[test]
    fn byte_stuffing_round_trips_and_the_length_counts_stuffed_bytes() {
        let data = [0xFF, 0xFF, 0xFD, 0x01, 0xFF, 0xFF, 0xFD];
        let mut out = Vec::new();
        write(3, 200, &data, &mut out);
        // Two extra FD bytes on the wire.
        let body_len = 1 + 2 + data.len() + 2;
        assert_eq!(
            usize::from(u16::from_le_bytes([out[5], out[6]])),
            body_len + 2
        );
        assert_eq!(out.len(), 7 + body_len + 2);
        let p = decode_one(&out);
        assert_eq!(&p.params[2..], &data);
    }

    #[test]
    fn the_decoder_resynchronises_after_garbage_and_a_corrupt_packet() {
        let mut good = Vec::new();
        status(2, 0, &[1, 2, 3, 4], &mut good);
        let mut bad = good.clone();
        let n = bad.len();
        bad[n - 1] ^= 0x55;
        let mut d = Decoder::new();
        d.push(&[0x12, 0xFF, 0xFF, 0x00, 0xFF]);
        d.push(&bad);
        d.push(&[0xFD, 0x00]);
        d.push(&good[..5]);
        assert!(matches!(
            d.next_packet(),
            Some(Err(DecodeError::Crc { id: 2, .. }))
        ));
        assert_eq!(d.next_packet(), None, "waits for the rest");
        d.push(&good[5..]);
        let p = d.next_packet().expect("packet").expect("valid");
        assert_eq!(p.status_data(), &[1, 2, 3, 4]);
        assert!(d.discarded() > 5);
    }

    #[test]
    fn a_packet_split_into_single_bytes_decodes() {
        let mut good = Vec::new();
        status(7, 0x84, &[9], &mut good);
        let mut d = Decoder::new();
        let mut got = None;
        for b in &good {
            d.push(std::slice::from_ref(b));
            if let Some(r) = d.next_packet() {
                got = Some(r.expect("valid"));
            }
        }
        let p = got.expect("decoded");
        let e = p.status_error().expect("status");
        assert!(e.alert());
        assert_eq!(e.description(), Some("data range error"));
        assert_eq!(e.to_string(), "data range error (0x04) with hardware alert");
    }

    #[test]
    fn hardware_error_bits_are_named() {
        assert_eq!(hardware_errors(0x24), vec!["overheating", "overload"]);
        assert!(hardware_errors(0).is_empty());
    }
}
