//! Bus discovery: which CANopen nodes and MIT motors are on a bus, found by
//! listening and by probes that command no motion.
//!
//! [`scan`] runs a [`Scanner`] (the sans-I/O core: frames and time in,
//! frames out) on a [`CanPort`] and returns a [`ScanReport`], whose
//! `Display` is a table:
//!
//! - **CANopen nodes** are heard by their heartbeats (COB-id 0x700 + id)
//!   during [`ScanOptions::listen`], and found by an SDO upload of 0x1000
//!   (device type, mandatory on every CANopen device) sent to every node id
//!   at once, so nodes with heartbeat off are found too. Each node that
//!   answers is then read: identity 0x1018:01..04 (vendor, product,
//!   revision, serial) and device name 0x1008. These are reads only: the
//!   scan sends no NMT command, no SYNC and no download (only SDO aborts of
//!   its own unanswered reads, to nodes it heard), so it changes no node's
//!   state.
//! - **MIT motors** (Damiao, CubeMars) are probed one command id at a time
//!   with the disable frame `FF FF FF FF FF FF FF FD`, which every MIT
//!   motor answers with its state (position, error, temperatures) on its
//!   reply id. The disable frame never commands motion, but it does what it
//!   says: **a motor that was enabled is disabled afterwards**, and a joint
//!   it was holding against gravity drops. Scan an arm at rest and
//!   supported, or probe no MIT ids.
//!
//! # Why the two probes do not disturb each other's devices
//!
//! MIT probes go to CAN ids 1..=0x7F only ([`MIT_MAX_PROBE_ID`]): CANopen's
//! predefined connection set uses 0x000 (NMT) and 0x080 (SYNC) up, nothing
//! in 0x001..=0x07F (protocols.md, CiA 301), so no CANopen node receives
//! them. The SDO requests go to 0x601..=0x67F: an enabled MIT motor whose
//! command id were in that range would take each request for a command
//! (with kp = kd = 0 and full negative feed-forward torque: an upload
//! request's bytes 6-7 are zero). If a motor's command id is in that range,
//! leave its node id out of [`ScanOptions::nodes`].
//!
//! # Example
//!
//! ```
//! # #[tokio::main(flavor = "current_thread", start_paused = true)] async fn main() {
//! use std::sync::Arc;
//! use std::time::Duration;
//! use backend_can::emulator::{spawn_drive, Cia402Drive, DriveConfig};
//! use backend_can::scan::{scan, ScanOptions};
//! use backend_can::VirtualBus;
//!
//! let bus = VirtualBus::new("demo");
//! let _drive = spawn_drive(Arc::new(bus.endpoint()), Cia402Drive::new(DriveConfig::new(3)), Duration::from_millis(1));
//! let report = scan(&bus.endpoint(), ScanOptions::default()).await.unwrap();
//! assert_eq!(report.nodes.len(), 1);
//! assert_eq!(report.nodes[0].identity.serial, Some(3));
//! println!("{report}");
//! # }
//! ```

mod options;
mod report;
mod scanner;

use std::time::Duration;

pub use options::{MIT_MAX_PROBE_ID, ScanOptions};
pub use report::{CanOpenNode, FrameCounts, Identity, MitMotorFound, ScanReport, nmt_name};
pub use scanner::{Next, Scanner};

use crate::transport::{CanPort, TransportError};

/// Why a scan could not run to its end. That nothing answered is not an
/// error: it is an empty [`ScanReport`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ScanError {
    /// The options are not usable.
    #[error("scan options: {0}")]
    Options(String),
    /// The port failed (it cannot send, or it closed).
    #[error("CAN scan stopped: {0}")]
    Transport(#[from] TransportError),
}

/// How often a send is retried when the port refuses it, and how long to
/// wait in between. SocketCAN refuses a frame (ENOBUFS) while the
/// interface's transmit queue is full, which a burst of 127 probes reaches
/// on a real bus (txqueuelen is 10 by default on CAN interfaces): back off
/// and let the bus drain. A bus where nothing acknowledges never drains, and
/// the scan ends with the port's error.
const SEND_RETRIES: u32 = 5;
const SEND_BACKOFF: Duration = Duration::from_millis(5);

async fn send(port: &dyn CanPort, frame: crate::CanFrame) -> Result<(), TransportError> {
    let mut tries = 0;
    loop {
        match port.send(frame).await {
            Ok(()) => return Ok(()),
            Err(TransportError::Io { .. }) if tries < SEND_RETRIES => {
                tries += 1;
                tokio::time::sleep(SEND_BACKOFF).await;
            }
            Err(e) => return Err(e),
        }
    }
}

/// Scans the bus behind `port` (see the [module docs](self)) and reports
/// what answered. Sets the port's filters to accept every frame. Every
/// wait is bounded by `options`: with nothing on the bus the scan takes
/// about the longest of [`ScanOptions::listen`], the SDO timeout and the
/// MIT timeout × the number of MIT ids. Uses the tokio clock, so it runs
/// on a paused clock in tests.
///
/// # Errors
/// [`ScanError::Options`] for unusable options; [`ScanError::Transport`]
/// when the port fails (e.g. a transmit queue that never drains because no
/// other node acknowledges frames). Malformed frames are counted in the
/// report, never an error.
pub async fn scan(port: &dyn CanPort, options: ScanOptions) -> Result<ScanReport, ScanError> {
    let mut scanner = Scanner::new(options)?;
    port.set_filters(&[])?;
    let start = tokio::time::Instant::now();
    let mut out = Vec::new();
    loop {
        let next = scanner.poll(start.elapsed(), &mut out);
        if !out.is_empty() {
            for f in out.drain(..) {
                send(port, f).await?;
            }
            scanner.sent(start.elapsed());
        }
        let until = match next {
            Next::Done => break,
            Next::WaitUntil(t) => t,
        };
        let now = start.elapsed();
        if until <= now {
            continue;
        }
        match port.recv(until - now).await {
            Ok(f) => scanner.on_frame(start.elapsed(), &f),
            Err(TransportError::Timeout { .. }) => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(scanner.report(port.name(), start.elapsed()))
}
