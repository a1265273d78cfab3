//! [`Register`]: one entry of a servo's control table, named so that errors
//! can say which register an instruction touched.

use std::fmt;

/// A span of a servo's control table: its name, address and size in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Register {
    /// The name, as in the vendor's manual, lower case (`goal position`).
    pub name: &'static str,
    /// The first address.
    pub address: u16,
    /// The size in bytes.
    pub size: u16,
}

impl Register {
    /// A register at `address` of `size` bytes.
    pub const fn new(name: &'static str, address: u16, size: u16) -> Self {
        Self {
            name,
            address,
            size,
        }
    }

    /// The address one past the last byte.
    pub const fn end(&self) -> u16 {
        self.address + self.size
    }

    /// The offset of `inner` inside this span, if `inner` lies within it.
    pub fn offset_of(&self, inner: Register) -> Option<usize> {
        (inner.address >= self.address && inner.end() <= self.end())
            .then(|| usize::from(inner.address - self.address))
    }
}

impl fmt::Display for Register {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({}, {} byte{})",
            self.name,
            self.address,
            self.size,
            if self.size == 1 { "" } else { "s" }
        )
    }
}
