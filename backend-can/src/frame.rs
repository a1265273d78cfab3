//! [`CanFrame`]: a classic CAN data frame with an 11-bit id and 0 to 8 bytes.

use std::fmt;

/// The largest standard (11-bit) identifier.
pub const MAX_STANDARD_ID: u16 = 0x7FF;

/// A classic CAN data frame: standard 11-bit id, DLC 0 to 8.
///
/// It is `Copy` and fixed-size so that codecs and the in-process bus never
/// allocate per frame. `Display` prints the `cansend` notation, e.g.
/// `601#2B40600006000000`.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u16,
    len: u8,
    data: [u8; 8],
}

/// Why a [`CanFrame`] could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The id does not fit in 11 bits.
    #[error("CAN id 0x{0:X} does not fit in 11 bits (max 0x7FF)")]
    IdTooLarge(u32),
    /// More than 8 data bytes.
    #[error("{0} data bytes given; a classic CAN frame carries at most 8")]
    TooLong(usize),
}

impl CanFrame {
    /// A frame with `id` and `data`.
    ///
    /// # Errors
    /// [`FrameError`] for an id above 0x7FF or more than 8 bytes.
    pub fn new(id: u16, data: &[u8]) -> Result<Self, FrameError> {
        if id > MAX_STANDARD_ID {
            return Err(FrameError::IdTooLarge(id.into()));
        }
        if data.len() > 8 {
            return Err(FrameError::TooLong(data.len()));
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            len: data.len() as u8,
            data: d,
        })
    }

    /// A frame from a full 8-byte buffer of which the first `len` bytes count.
    /// The id is masked to 11 bits and `len` capped at 8, so this never fails;
    /// codecs use it for ids they built themselves.
    pub const fn from_parts(id: u16, len: u8, data: [u8; 8]) -> Self {
        let len = if len > 8 { 8 } else { len };
        Self {
            id: id & MAX_STANDARD_ID,
            len,
            data,
        }
    }

    /// An 8-byte frame.
    pub const fn eight(id: u16, data: [u8; 8]) -> Self {
        Self::from_parts(id, 8, data)
    }

    /// The 11-bit identifier.
    pub const fn id(&self) -> u16 {
        self.id
    }

    /// The data length code, 0 to 8.
    pub const fn dlc(&self) -> u8 {
        self.len
    }

    /// The data bytes (`dlc()` of them).
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }

    /// The full 8-byte buffer, zero beyond the DLC.
    pub const fn raw(&self) -> &[u8; 8] {
        &self.data
    }
}

impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:03X}#", self.id)?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CanFrame({self})")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_refuse_long_ids_and_payloads() {
        assert!(CanFrame::new(0x800, &[]).is_err());
        assert!(CanFrame::new(0x100, &[0; 9]).is_err());
        let f = CanFrame::new(0x601, &[0x2B, 0x40]).unwrap();
        assert_eq!(f.dlc(), 2);
        assert_eq!(f.to_string(), "601#2B40");
    }
}
