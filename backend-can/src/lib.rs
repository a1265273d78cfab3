//! The CAN backend of armkit: CANopen CiA 402 drives and MIT-mode
//! actuators over Linux SocketCAN, or over an in-process virtual bus. It
//! knows nothing about planners or tasks.
pub mod arm;
pub mod canopen;
pub mod cia402;
pub mod config;
pub mod emulator;
mod frame;
pub mod master;
pub mod mit;
pub mod transport;

pub use frame::{CanFrame, FrameError};
pub use transport::{CanPort, IdFilter, TransportError, VirtualBus, VirtualEndpoint};

pub use arm::{BusSpec, CanArm, MitArm};
pub use config::{CanSettings, Protocol};

use std::path::Path;

use robot_interface::{Result, RobotInterface};

/// Builds this backend from the `[can]` table of an armkit config file,
/// resolving relative paths against `base_dir`. Does not touch the bus
/// until `connect()`.
///
/// # Errors
/// [`RobotError::Configuration`](robot_interface::RobotError::Configuration)
/// for a bad or incomplete section (see [`config`]).
pub fn robot_from_config(
    settings: &toml::Table,
    base_dir: &Path,
) -> Result<Box<dyn RobotInterface>> {
    let settings = CanSettings::from_toml(settings, base_dir)?;
    let bus = BusSpec::from_interface(&settings.interface);
    Ok(match settings.protocol {
        Protocol::Cia402 => Box::new(CanArm::new(settings, bus)?),
        Protocol::Mit => Box::new(MitArm::new(settings, bus)?),
    })
}
