//! NMT commands, node states, heartbeat and SYNC frames.

use super::cob;
use crate::frame::CanFrame;

/// An NMT command (byte 0 of COB-id 0x000).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtCommand {
    /// 0x01: start (enter Operational).
    Start,
    /// 0x02: stop (enter Stopped).
    Stop,
    /// 0x80: enter Pre-operational.
    PreOperational,
    /// 0x81: reset node.
    ResetNode,
    /// 0x82: reset communication.
    ResetCommunication,
}

impl NmtCommand {
    /// The command byte.
    pub const fn byte(self) -> u8 {
        match self {
            NmtCommand::Start => 0x01,
            NmtCommand::Stop => 0x02,
            NmtCommand::PreOperational => 0x80,
            NmtCommand::ResetNode => 0x81,
            NmtCommand::ResetCommunication => 0x82,
        }
    }

    /// The command for a byte, if it is one.
    pub const fn from_byte(b: u8) -> Option<Self> {
        Some(match b {
            0x01 => NmtCommand::Start,
            0x02 => NmtCommand::Stop,
            0x80 => NmtCommand::PreOperational,
            0x81 => NmtCommand::ResetNode,
            0x82 => NmtCommand::ResetCommunication,
            _ => return None,
        })
    }
}

/// A node's NMT state, as its heartbeat reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtState {
    /// 0x00: the boot-up message.
    BootUp,
    /// 0x04: stopped.
    Stopped,
    /// 0x05: operational (PDOs active).
    Operational,
    /// 0x7F: pre-operational (SDO only).
    PreOperational,
}

impl NmtState {
    /// The heartbeat byte.
    pub const fn byte(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }

    /// The state for a heartbeat byte (the toggle bit 7 is ignored).
    pub const fn from_byte(b: u8) -> Option<Self> {
        Some(match b & 0x7F {
            0x00 => NmtState::BootUp,
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            _ => return None,
        })
    }
}

/// The NMT frame commanding `node` (0 = every node).
pub fn nmt_frame(command: NmtCommand, node: u8) -> CanFrame {
    CanFrame::from_parts(cob::NMT, 2, [command.byte(), node, 0, 0, 0, 0, 0, 0])
}

/// Decodes an NMT frame into (command, target node), or `None` if malformed.
pub fn parse_nmt(frame: &CanFrame) -> Option<(NmtCommand, u8)> {
    if frame.id() != cob::NMT || frame.dlc() != 2 {
        return None;
    }
    Some((NmtCommand::from_byte(frame.data()[0])?, frame.data()[1]))
}

/// The heartbeat (or, with [`NmtState::BootUp`], boot-up) frame of `node`.
pub fn heartbeat_frame(node: u8, state: NmtState) -> CanFrame {
    CanFrame::from_parts(
        cob::HEARTBEAT + u16::from(node),
        1,
        [state.byte(), 0, 0, 0, 0, 0, 0, 0],
    )
}

/// Decodes a heartbeat frame into (node, state), or `None` if it is not one
/// or is malformed (DLC other than 1, unknown state).
pub fn parse_heartbeat(frame: &CanFrame) -> Option<(u8, NmtState)> {
    let (base, node) = cob::split(frame.id());
    if base != cob::HEARTBEAT || node == 0 || frame.dlc() != 1 {
        return None;
    }
    Some((node, NmtState::from_byte(frame.data()[0])?))
}

/// A SYNC frame: empty, or with the optional 1-byte counter.
pub fn sync_frame(counter: Option<u8>) -> CanFrame {
    match counter {
        None => CanFrame::from_parts(cob::SYNC, 0, [0; 8]),
        Some(c) => CanFrame::from_parts(cob::SYNC, 1, [c, 0, 0, 0, 0, 0, 0, 0]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nmt_frames_match_the_table() {
        assert_eq!(nmt_frame(NmtCommand::Start, 0).to_string(), "000#0100");
        assert_eq!(nmt_frame(NmtCommand::Stop, 3).to_string(), "000#0203");
        assert_eq!(
            nmt_frame(NmtCommand::PreOperational, 1).to_string(),
            "000#8001"
        );
        assert_eq!(nmt_frame(NmtCommand::ResetNode, 1).to_string(), "000#8101");
        assert_eq!(
            nmt_frame(NmtCommand::ResetCommunication, 0).to_string(),
            "000#8200"
        );
        let f = nmt_frame(NmtCommand::ResetCommunication, 9);
        assert_eq!(parse_nmt(&f), Some((NmtCommand::ResetCommunication, 9)));
    }

    #[test]
    fn heartbeats_decode_every_state_and_refuse_bad_dlc() {
        for (b, s) in [
            (0x00, NmtState::BootUp),
            (0x04, NmtState::Stopped),
            (0x05, NmtState::Operational),
            (0x7F, NmtState::PreOperational),
        ] {
            let f = CanFrame::new(0x702, &[b]).unwrap();
            assert_eq!(parse_heartbeat(&f), Some((2, s)));
            assert_eq!(heartbeat_frame(2, s), f);
        }
        assert_eq!(
            parse_heartbeat(&CanFrame::new(0x702, &[5, 0]).unwrap()),
            None
        );
        assert_eq!(
            parse_heartbeat(&CanFrame::new(0x702, &[0x33]).unwrap()),
            None
        );
        assert_eq!(sync_frame(None).to_string(), "080#");
        assert_eq!(sync_frame(Some(7)).to_string(), "080#07");
    }
}
