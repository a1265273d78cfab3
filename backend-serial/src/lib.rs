//! The serial-servo backend of armkit.
#![allow(missing_docs)]
pub mod dynamixel;
pub mod feetech;
pub mod register;
