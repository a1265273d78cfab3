//! MIT-mode actuators (Damiao DM-J43xx / DM-J8009, CubeMars AK), sans I/O:
//! per-model limits, command packing, reply decoding, special frames.
//!
//! A command is 8 bytes, big-endian bit-packed: position 16 bits, velocity
//! 12, kp 12 (0..500), kd 12 (0..5), feed-forward torque 12, each mapped
//! linearly from its range `u = (x - min) * (2^bits - 1) / (max - min)`,
//! truncated and clamped. The motor applies
//! `τ = kp (p_des - p) + kd (v_des - v) + τ_ff`.

/// The kp range's upper end (the lower is 0).
pub const KP_MAX: f64 = 500.0;
/// The kd range's upper end (the lower is 0).
pub const KD_MAX: f64 = 5.0;

/// Enable (motor mode) frame.
pub const ENABLE: [u8; 8] = [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFC];
/// Disable (exit motor mode) frame.
pub const DISABLE: [u8; 8] = [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFD];
/// Set-zero (current position becomes 0) frame.
pub const SET_ZERO: [u8; 8] = [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFE];

/// Which vendor's reply layout a motor uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MitFamily {
    /// Damiao: B0 = error << 4 | id, B6 MOS temperature, B7 rotor temperature.
    Damiao,
    /// CubeMars AK: B0 = id, B6 temperature, B7 error.
    CubeMars,
}

/// The symmetric ranges of one motor model: position ±p_max rad, velocity
/// ±v_max rad/s, torque ±t_max N·m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MitLimits {
    /// Position range, rad.
    pub p_max: f64,
    /// Velocity range, rad/s.
    pub v_max: f64,
    /// Torque range, N·m.
    pub t_max: f64,
}

/// A supported motor model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MitModel {
    /// Damiao DM-J4310.
    Dm4310,
    /// Damiao DM-J4340.
    Dm4340,
    /// Damiao DM-J8009.
    Dm8009,
    /// CubeMars AK80-9.
    Ak80_9,
}

impl MitModel {
    /// Every model, for lookups.
    pub const ALL: [MitModel; 4] = [
        MitModel::Dm4310,
        MitModel::Dm4340,
        MitModel::Dm8009,
        MitModel::Ak80_9,
    ];

    /// The config name, e.g. `DM4310`.
    pub const fn name(self) -> &'static str {
        match self {
            MitModel::Dm4310 => "DM4310",
            MitModel::Dm4340 => "DM4340",
            MitModel::Dm8009 => "DM8009",
            MitModel::Ak80_9 => "AK80-9",
        }
    }

    /// The model called `name` (case-insensitive).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(name))
    }

    /// The default ranges (vendor manuals).
    pub const fn limits(self) -> MitLimits {
        let (p_max, v_max, t_max) = match self {
            MitModel::Dm4310 => (12.5, 30.0, 10.0),
            MitModel::Dm4340 => (12.5, 10.0, 28.0),
            MitModel::Dm8009 => (12.5, 45.0, 54.0),
            MitModel::Ak80_9 => (12.5, 50.0, 18.0),
        };
        MitLimits {
            p_max,
            v_max,
            t_max,
        }
    }

    /// The reply layout.
    pub const fn family(self) -> MitFamily {
        match self {
            MitModel::Ak80_9 => MitFamily::CubeMars,
            _ => MitFamily::Damiao,
        }
    }
}

/// One MIT-mode command.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MitCommand {
    /// Desired position, rad.
    pub position: f64,
    /// Desired velocity, rad/s.
    pub velocity: f64,
    /// Position gain, N·m/rad, 0..500.
    pub kp: f64,
    /// Velocity gain, N·m·s/rad, 0..5.
    pub kd: f64,
    /// Feed-forward torque, N·m.
    pub torque: f64,
}

/// `x` in `[min, max]` as an unsigned `bits`-bit integer: truncated, clamped.
pub fn float_to_uint(x: f64, min: f64, max: f64, bits: u32) -> u32 {
    let top = f64::from((1u32 << bits) - 1);
    let x = if x.is_nan() { min } else { x.clamp(min, max) };
    ((x - min) * top / (max - min)).clamp(0.0, top) as u32
}

/// The inverse of [`float_to_uint`].
pub fn uint_to_float(u: u32, min: f64, max: f64, bits: u32) -> f64 {
    let top = f64::from((1u32 << bits) - 1);
    f64::from(u) * (max - min) / top + min
}

/// Packs a command for a motor with `limits`.
pub fn pack_command(c: &MitCommand, limits: &MitLimits) -> [u8; 8] {
    let p = float_to_uint(c.position, -limits.p_max, limits.p_max, 16);
    let v = float_to_uint(c.velocity, -limits.v_max, limits.v_max, 12);
    let kp = float_to_uint(c.kp, 0.0, KP_MAX, 12);
    let kd = float_to_uint(c.kd, 0.0, KD_MAX, 12);
    let t = float_to_uint(c.torque, -limits.t_max, limits.t_max, 12);
    [
        (p >> 8) as u8,
        p as u8,
        (v >> 4) as u8,
        (((v & 0xF) << 4) | (kp >> 8)) as u8,
        kp as u8,
        (kd >> 4) as u8,
        (((kd & 0xF) << 4) | (t >> 8)) as u8,
        t as u8,
    ]
}

/// Unpacks a command (for emulated motors). `None` for the special frames.
pub fn unpack_command(d: &[u8; 8], limits: &MitLimits) -> Option<MitCommand> {
    if d[..7].iter().all(|&b| b == 0xFF) && d[7] >= 0xFC {
        return None;
    }
    let p = u32::from(d[0]) << 8 | u32::from(d[1]);
    let v = u32::from(d[2]) << 4 | u32::from(d[3]) >> 4;
    let kp = (u32::from(d[3]) & 0xF) << 8 | u32::from(d[4]);
    let kd = u32::from(d[5]) << 4 | u32::from(d[6]) >> 4;
    let t = (u32::from(d[6]) & 0xF) << 8 | u32::from(d[7]);
    Some(MitCommand {
        position: uint_to_float(p, -limits.p_max, limits.p_max, 16),
        velocity: uint_to_float(v, -limits.v_max, limits.v_max, 12),
        kp: uint_to_float(kp, 0.0, KP_MAX, 12),
        kd: uint_to_float(kd, 0.0, KD_MAX, 12),
        torque: uint_to_float(t, -limits.t_max, limits.t_max, 12),
    })
}

/// A decoded reply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MitReply {
    /// The motor id in the reply (Damiao: its low 4 bits only).
    pub id: u8,
    /// Position, rad.
    pub position: f64,
    /// Velocity, rad/s.
    pub velocity: f64,
    /// Torque, N·m.
    pub torque: f64,
    /// The error field (Damiao: the state nibble; CubeMars: B7).
    pub error: u8,
    /// MOS (driver) temperature, °C; CubeMars reports one temperature, here.
    pub temp_mos: u8,
    /// Rotor temperature, °C (Damiao only).
    pub temp_rotor: Option<u8>,
}

impl MitReply {
    /// Whether the error field reports a fault, and its meaning.
    pub fn fault(&self, family: MitFamily) -> Option<&'static str> {
        match family {
            MitFamily::Damiao => match self.error {
                0x0 | 0x1 => None,
                0x8 => Some("over-voltage"),
                0x9 => Some("under-voltage"),
                0xA => Some("over-current"),
                0xB => Some("MOS over-temperature"),
                0xC => Some("rotor over-temperature"),
                0xD => Some("communication lost"),
                0xE => Some("overload"),
                _ => Some("unknown error"),
            },
            MitFamily::CubeMars => match self.error {
                0 => None,
                1 => Some("over-temperature"),
                2 => Some("over-current"),
                3 => Some("over-voltage"),
                4 => Some("under-voltage"),
                5 => Some("encoder fault"),
                6 => Some("phase current imbalance"),
                _ => Some("unknown error"),
            },
        }
    }

    /// Whether a Damiao motor reports itself enabled (state nibble 1).
    /// CubeMars replies carry no enable state; `None`.
    pub fn enabled(&self, family: MitFamily) -> Option<bool> {
        match family {
            MitFamily::Damiao => Some(self.error == 1),
            MitFamily::CubeMars => None,
        }
    }
}

/// Decodes an 8-byte reply. `None` if it is not 8 bytes.
pub fn decode_reply(data: &[u8], family: MitFamily, limits: &MitLimits) -> Option<MitReply> {
    let d: &[u8; 8] = data.try_into().ok()?;
    let p = u32::from(d[1]) << 8 | u32::from(d[2]);
    let v = u32::from(d[3]) << 4 | u32::from(d[4]) >> 4;
    let t = (u32::from(d[4]) & 0xF) << 8 | u32::from(d[5]);
    let (id, error, temp_mos, temp_rotor) = match family {
        MitFamily::Damiao => (d[0] & 0x0F, d[0] >> 4, d[6], Some(d[7])),
        MitFamily::CubeMars => (d[0], d[7], d[6], None),
    };
    Some(MitReply {
        id,
        position: uint_to_float(p, -limits.p_max, limits.p_max, 16),
        velocity: uint_to_float(v, -limits.v_max, limits.v_max, 12),
        torque: uint_to_float(t, -limits.t_max, limits.t_max, 12),
        error,
        temp_mos,
        temp_rotor,
    })
}

/// Encodes a reply (for emulated motors).
pub fn encode_reply(r: &MitReply, family: MitFamily, limits: &MitLimits) -> [u8; 8] {
    let p = float_to_uint(r.position, -limits.p_max, limits.p_max, 16);
    let v = float_to_uint(r.velocity, -limits.v_max, limits.v_max, 12);
    let t = float_to_uint(r.torque, -limits.t_max, limits.t_max, 12);
    let (b0, b6, b7) = match family {
        MitFamily::Damiao => (
            (r.error << 4) | (r.id & 0x0F),
            r.temp_mos,
            r.temp_rotor.unwrap_or(0),
        ),
        MitFamily::CubeMars => (r.id, r.temp_mos, r.error),
    };
    [
        b0,
        (p >> 8) as u8,
        p as u8,
        (v >> 4) as u8,
        (((v & 0xF) << 4) | (t >> 8)) as u8,
        t as u8,
        b6,
        b7,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    const DM4310: MitLimits = MitModel::Dm4310.limits();

    // Derived vectors for DM4310 limits (protocols.md).
    #[test]
    fn derived_all_zero_command() {
        let c = MitCommand::default();
        assert_eq!(
            pack_command(&c, &DM4310),
            [0x7F, 0xFF, 0x7F, 0xF0, 0x00, 0x00, 0x07, 0xFF]
        );
    }

    #[test]
    fn derived_one_radian_with_gains() {
        let c = MitCommand {
            position: 1.0,
            kp: 20.0,
            kd: 1.0,
            ..MitCommand::default()
        };
        assert_eq!(
            pack_command(&c, &DM4310),
            [0x8A, 0x3C, 0x7F, 0xF0, 0xA3, 0x33, 0x37, 0xFF]
        );
        let back = unpack_command(&pack_command(&c, &DM4310), &DM4310).unwrap();
        assert!((back.position - 1.0).abs() < 1e-3 && (back.kp - 20.0).abs() < 0.2);
    }

    #[test]
    fn special_frames_are_as_published() {
        assert_eq!(ENABLE[7], 0xFC);
        assert_eq!(DISABLE[7], 0xFD);
        assert_eq!(SET_ZERO[7], 0xFE);
        assert!(
            ENABLE[..7]
                .iter()
                .chain(&DISABLE[..7])
                .chain(&SET_ZERO[..7])
                .all(|&b| b == 0xFF)
        );
        assert_eq!(unpack_command(&ENABLE, &DM4310), None);
    }

    #[test]
    fn values_outside_the_range_are_clamped_and_nan_is_the_minimum() {
        assert_eq!(float_to_uint(100.0, -12.5, 12.5, 16), 0xFFFF);
        assert_eq!(float_to_uint(-100.0, -12.5, 12.5, 16), 0);
        assert_eq!(float_to_uint(f64::NAN, 0.0, 5.0, 12), 0);
    }

    #[test]
    fn per_model_limits_match_the_manuals() {
        assert_eq!(
            MitModel::Dm4340.limits(),
            MitLimits {
                p_max: 12.5,
                v_max: 10.0,
                t_max: 28.0
            }
        );
        assert_eq!(
            MitModel::Dm8009.limits(),
            MitLimits {
                p_max: 12.5,
                v_max: 45.0,
                t_max: 54.0
            }
        );
        assert_eq!(
            MitModel::Ak80_9.limits(),
            MitLimits {
                p_max: 12.5,
                v_max: 50.0,
                t_max: 18.0
            }
        );
        assert_eq!(MitModel::from_name("ak80-9"), Some(MitModel::Ak80_9));
    }

    #[test]
    fn damiao_replies_carry_error_id_and_two_temperatures() {
        // id 3, state 1 (enabled), p = 0, v = 0, t = 0, MOS 40 °C, rotor 35 °C.
        let d = [0x13, 0x7F, 0xFF, 0x7F, 0xF7, 0xFF, 40, 35];
        let r = decode_reply(&d, MitFamily::Damiao, &DM4310).unwrap();
        assert_eq!(
            (r.id, r.error, r.temp_mos, r.temp_rotor),
            (3, 1, 40, Some(35))
        );
        assert!(r.position.abs() < 1e-3 && r.velocity.abs() < 0.02 && r.torque.abs() < 0.01);
        assert_eq!(r.enabled(MitFamily::Damiao), Some(true));
        assert_eq!(r.fault(MitFamily::Damiao), None);
        assert_eq!(encode_reply(&r, MitFamily::Damiao, &DM4310), d);
        let hot = decode_reply(
            &[0xB3, 0x7F, 0xFF, 0x7F, 0xF7, 0xFF, 90, 35],
            MitFamily::Damiao,
            &DM4310,
        )
        .unwrap();
        assert_eq!(hot.fault(MitFamily::Damiao), Some("MOS over-temperature"));
        assert!(decode_reply(&d[..7], MitFamily::Damiao, &DM4310).is_none());
    }

    #[test]
    fn cubemars_replies_carry_id_temperature_and_error() {
        let ak = MitModel::Ak80_9.limits();
        let d = [0x05, 0x80, 0x00, 0x80, 0x08, 0x00, 30, 1];
        let r = decode_reply(&d, MitFamily::CubeMars, &ak).unwrap();
        assert_eq!((r.id, r.temp_mos, r.error, r.temp_rotor), (5, 30, 1, None));
        assert_eq!(r.fault(MitFamily::CubeMars), Some("over-temperature"));
        assert!(r.position.abs() < 1e-3);
    }
}
