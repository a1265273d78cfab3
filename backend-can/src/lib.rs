//! The CAN backend of armkit: CANopen CiA 402 drives and MIT-mode
//! actuators over Linux SocketCAN, or over an in-process virtual bus. It
//! knows nothing about planners or tasks.
pub mod canopen;
pub mod cia402;
pub mod emulator;
mod frame;
pub mod mit;
pub mod transport;

pub use frame::{CanFrame, FrameError};
pub use transport::{CanPort, IdFilter, TransportError, VirtualBus, VirtualEndpoint};

use std::path::Path;

use robot_interface::{Result, RobotError, RobotInterface};

/// Builds this backend from the settings table of an armkit config file.
///
/// # Errors
/// For now, [`RobotError::Unsupported`].
pub fn robot_from_config(
    _settings: &toml::Table,
    _base_dir: &Path,
) -> Result<Box<dyn RobotInterface>> {
    Err(RobotError::not_implemented(
        "backend-can",
        "robot_from_config",
    ))
}
