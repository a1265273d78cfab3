//! EMCY (emergency) frames: error code, error register, vendor bytes.

use super::cob;
use crate::frame::CanFrame;

/// A decoded EMCY frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emcy {
    /// The emergency error code (CiA 301 / CiA 402), e.g. 0x8611.
    pub code: u16,
    /// The error register (object 0x1001).
    pub register: u8,
    /// Five manufacturer-specific bytes.
    pub vendor: [u8; 5],
}

impl Emcy {
    /// Decodes an EMCY payload (exactly 8 bytes).
    pub fn decode(data: &[u8]) -> Option<Self> {
        if data.len() != 8 {
            return None;
        }
        let mut vendor = [0; 5];
        vendor.copy_from_slice(&data[3..8]);
        Some(Self {
            code: u16::from_le_bytes([data[0], data[1]]),
            register: data[2],
            vendor,
        })
    }

    /// The EMCY frame of `node`.
    pub fn frame(&self, node: u8) -> CanFrame {
        let c = self.code.to_le_bytes();
        let v = self.vendor;
        CanFrame::eight(
            cob::EMCY + u16::from(node),
            [c[0], c[1], self.register, v[0], v[1], v[2], v[3], v[4]],
        )
    }

    /// Whether this is the "error reset / no error" EMCY (code 0x0000).
    pub const fn is_reset(&self) -> bool {
        self.code == 0
    }

    /// What the code means.
    pub fn meaning(&self) -> &'static str {
        emcy_meaning(self.code)
    }
}

/// What an EMCY error code means: the specific CiA 402 codes a drive sends
/// most, else the CiA 301 class of the code.
pub fn emcy_meaning(code: u16) -> &'static str {
    match code {
        0x0000 => "error reset or no error",
        0x2310 => "continuous over-current",
        0x2320 => "short circuit at output stage",
        0x3210 => "DC link over-voltage",
        0x3220 => "DC link under-voltage",
        0x4210 => "over-temperature of the device",
        0x4310 => "drive over-temperature",
        0x5530 => "EEPROM / data storage failure",
        0x7121 => "motor blocked",
        0x7305 => "incremental encoder fault",
        0x8130 => "heartbeat or life guard error",
        0x8611 => "following error",
        0x8612 => "reference limit",
        0xFF00..=0xFFFF => "device-specific error",
        _ => match code >> 12 {
            0x1 => "generic error",
            0x2 => "current error",
            0x3 => "voltage error",
            0x4 => "temperature error",
            0x5 => "device hardware error",
            0x6 => "device software error",
            0x7 => "additional modules error",
            0x8 => "monitoring error",
            0x9 => "external error",
            0xF => "additional functions error",
            _ => "unknown error code",
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn emcy_round_trips_and_names_its_meaning() {
        let e = Emcy {
            code: 0x8611,
            register: 0x21,
            vendor: [1, 2, 3, 4, 5],
        };
        let f = e.frame(3);
        assert_eq!(f.to_string(), "083#1186210102030405");
        assert_eq!(Emcy::decode(f.data()), Some(e));
        assert_eq!(e.meaning(), "following error");
        assert_eq!(emcy_meaning(0x4310), "drive over-temperature");
        assert_eq!(emcy_meaning(0x3300), "voltage error");
        assert!(Emcy::decode(&[0x11, 0x86, 0x21]).is_none());
    }
}
