//! [`ScanOptions`]: what a scan probes and how long it waits.

use std::time::Duration;

use super::ScanError;
use crate::mit::MitModel;

/// The highest command id the MIT probe sends to.
///
/// MIT command frames go to CAN id = motor id. In CANopen's predefined
/// connection set (protocols.md, CiA 301) 0x000 is NMT, 0x080 SYNC and
/// 0x081..=0x0FF EMCY, and no object uses 0x001..=0x07F, so a frame there
/// reaches no CANopen node's receive filters. Above 0x07F a probe would
/// land on SYNC (0x080) or on a node's EMCY id, which other masters on the
/// bus would misread: the probe refuses those ids.
pub const MIT_MAX_PROBE_ID: u16 = 0x07F;

/// What a [`scan`](super::scan) probes and how long it waits for each
/// answer. Every wait is bounded by one of these durations.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanOptions {
    /// How long to listen for heartbeats, from the start of the scan.
    /// Default 1.2 s: longer than the common 1 s producer time (0x1017), so
    /// every node with heartbeat on is heard at least once.
    pub listen: Duration,
    /// The CANopen node ids probed with an SDO upload of 0x1000 (device
    /// type), 1..=127. Default: all of them. Heartbeats of other ids are
    /// still reported, without SDO reads.
    pub nodes: Vec<u8>,
    /// How long to wait for each SDO reply, from when its request was
    /// handed to the bus. Default 100 ms.
    pub sdo_timeout: Duration,
    /// The MIT command ids probed, one at a time, with the disable frame
    /// (`FF FF FF FF FF FF FF FD`), 1..=[`MIT_MAX_PROBE_ID`]. Default
    /// 1..=16. Empty: no MIT probe.
    ///
    /// The disable frame is the probe because it never commands motion and
    /// every MIT motor answers it with its state, but it **disables** the
    /// motor: one that was holding a joint releases it (a joint loaded by
    /// gravity drops). Scan with the arm at rest and supported, or leave
    /// this empty.
    pub mit_ids: Vec<u16>,
    /// How long to wait for each MIT motor's reply. Default 50 ms (real
    /// motors answer within about 1 ms at 1 Mbit/s).
    pub mit_timeout: Duration,
    /// The MIT motors' model, if known: fixes the reply layout (Damiao or
    /// CubeMars) and decodes velocity and torque with its ranges. `None`:
    /// the layout is inferred from each reply, and only position (±12.5
    /// rad on every model this crate knows) is decoded.
    pub mit_model: Option<MitModel>,
}

impl Default for ScanOptions {
    /// 1.2 s of listening, node ids 1..=127 at 100 ms per SDO reply, MIT
    /// ids 1..=16 at 50 ms each, model unknown.
    fn default() -> Self {
        Self {
            listen: Duration::from_millis(1200),
            nodes: (1..=127).collect(),
            sdo_timeout: Duration::from_millis(100),
            mit_ids: (1..=16).collect(),
            mit_timeout: Duration::from_millis(50),
            mit_model: None,
        }
    }
}

/// The longest any one wait may be set to.
const MAX_WAIT: Duration = Duration::from_secs(60);

impl ScanOptions {
    /// Checks the options; sorts and de-duplicates the id lists.
    ///
    /// # Errors
    /// [`ScanError::Options`] naming the value: a node id outside 1..=127,
    /// an MIT id outside 1..=0x7F, a zero or longer-than-60 s wait.
    pub fn checked(mut self) -> Result<Self, ScanError> {
        for (what, d) in [
            ("listen", self.listen),
            ("sdo_timeout", self.sdo_timeout),
            ("mit_timeout", self.mit_timeout),
        ] {
            if d.is_zero() || d > MAX_WAIT {
                return Err(ScanError::Options(format!(
                    "{what} is {d:?}; expected more than 0 and at most 60 s"
                )));
            }
        }
        if let Some(n) = self.nodes.iter().find(|n| !(1..=127).contains(*n)) {
            return Err(ScanError::Options(format!(
                "CANopen node id {n} is outside 1..=127"
            )));
        }
        if let Some(id) = self
            .mit_ids
            .iter()
            .find(|id| !(1..=MIT_MAX_PROBE_ID).contains(*id))
        {
            return Err(ScanError::Options(format!(
                "MIT id {id} (0x{id:03X}) is outside 1..=0x07F: ids from 0x080 up are CANopen's \
                 SYNC and EMCY ids, and 0 is NMT, so the probe does not send there"
            )));
        }
        self.nodes.sort_unstable();
        self.nodes.dedup();
        self.mit_ids.sort_unstable();
        self.mit_ids.dedup();
        Ok(self)
    }
}

/// `ids` as ranges for messages: `1-16, 20`; `none` when empty.
pub(crate) fn ranges<T: Copy + Into<u32>>(ids: &[T]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < ids.len() {
        let start: u32 = ids[i].into();
        let mut end = start;
        while i + 1 < ids.len() && ids[i + 1].into() == end + 1 {
            i += 1;
            end += 1;
        }
        out.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    if out.is_empty() {
        "none".into()
    } else {
        out.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_refuse_ids_that_would_reach_canopen_objects_and_zero_waits() {
        let e = ScanOptions {
            mit_ids: vec![1, 0x80],
            ..ScanOptions::default()
        }
        .checked()
        .unwrap_err();
        assert!(e.to_string().contains("MIT id 128 (0x080)"), "{e}");
        assert!(e.to_string().contains("SYNC"), "{e}");
        let e = ScanOptions {
            mit_ids: vec![0],
            ..ScanOptions::default()
        }
        .checked()
        .unwrap_err();
        assert!(e.to_string().contains("NMT"), "{e}");
        let e = ScanOptions {
            nodes: vec![0],
            ..ScanOptions::default()
        }
        .checked()
        .unwrap_err();
        assert!(e.to_string().contains("node id 0"), "{e}");
        let e = ScanOptions {
            sdo_timeout: Duration::ZERO,
            ..ScanOptions::default()
        }
        .checked()
        .unwrap_err();
        assert!(e.to_string().contains("sdo_timeout"), "{e}");
        let ok = ScanOptions {
            mit_ids: vec![5, 1, 5],
            ..ScanOptions::default()
        }
        .checked()
        .unwrap();
        assert_eq!(ok.mit_ids, vec![1, 5]);
    }

    #[test]
    fn id_lists_print_as_ranges() {
        assert_eq!(ranges(&[1u8, 2, 3, 5, 7, 8]), "1-3, 5, 7-8");
        assert_eq!(ranges::<u16>(&[]), "none");
        assert_eq!(ranges(&(1..=127).collect::<Vec<u8>>()), "1-127");
    }
}
