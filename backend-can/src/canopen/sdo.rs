//! SDO: expedited and segmented upload and download, client and server.
//!
//! Byte 0 is the command specifier, bytes 1-2 the index (LE), byte 3 the
//! subindex, bytes 4-7 data or size (LE). The client and server here are
//! state machines over frames; the caller owns time (timeouts) and I/O.

use std::fmt;

use super::cob;
use crate::frame::CanFrame;

/// The largest object an upload accepts, bytes. Longer announced sizes are
/// treated as a malformed reply rather than allocated.
pub const MAX_SDO_SIZE: usize = 64 * 1024;

/// An object dictionary address, `index:subindex`; displays as `0x6041:00`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SdoAddr {
    /// The object index.
    pub index: u16,
    /// The subindex.
    pub sub: u8,
}

impl SdoAddr {
    /// `index:sub`.
    pub const fn new(index: u16, sub: u8) -> Self {
        Self { index, sub }
    }

    fn mux(&self) -> [u8; 3] {
        let i = self.index.to_le_bytes();
        [i[0], i[1], self.sub]
    }

    fn from_frame(frame: &CanFrame) -> Self {
        let d = frame.raw();
        Self::new(u16::from_le_bytes([d[1], d[2]]), d[3])
    }
}

impl fmt::Display for SdoAddr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:04X}:{:02X}", self.index, self.sub)
    }
}

/// Which way a transfer goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoOp {
    /// Read from the server.
    Upload,
    /// Write to the server.
    Download,
}

impl fmt::Display for SdoOp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            SdoOp::Upload => "upload",
            SdoOp::Download => "download",
        })
    }
}

/// How an SDO transfer failed. Each variant names the node and the object.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SdoError {
    /// The server aborted the transfer.
    #[error("node {node} aborted SDO {op} {addr}: abort code 0x{code:08X} ({})", abort_meaning(*code))]
    Abort {
        /// The server's node id.
        node: u8,
        /// The object.
        addr: SdoAddr,
        /// Upload or download.
        op: SdoOp,
        /// The abort code.
        code: u32,
    },
    /// The reply did not follow the protocol.
    #[error("node {node} sent a malformed reply to SDO {op} {addr}: {detail}")]
    Malformed {
        /// The server's node id.
        node: u8,
        /// The object.
        addr: SdoAddr,
        /// Upload or download.
        op: SdoOp,
        /// What was wrong and what was expected.
        detail: String,
    },
    /// No reply within the transfer's timeout.
    #[error("node {node} did not answer SDO {op} {addr} within {waited:?}")]
    Timeout {
        /// The server's node id.
        node: u8,
        /// The object.
        addr: SdoAddr,
        /// Upload or download.
        op: SdoOp,
        /// How long the client waited.
        waited: std::time::Duration,
    },
    /// The transport failed.
    #[error("SDO {op} {addr} on node {node}: {detail}")]
    Transport {
        /// The server's node id.
        node: u8,
        /// The object.
        addr: SdoAddr,
        /// Upload or download.
        op: SdoOp,
        /// The transport's error.
        detail: String,
    },
}

/// What an SDO abort code means.
pub fn abort_meaning(code: u32) -> &'static str {
    match code {
        0x0503_0000 => "toggle bit not alternated",
        0x0504_0000 => "SDO protocol timed out",
        0x0504_0001 => "client/server command specifier not valid or unknown",
        0x0504_0005 => "out of memory",
        0x0601_0000 => "unsupported access to an object",
        0x0601_0001 => "attempt to read a write-only object",
        0x0601_0002 => "attempt to write a read-only object",
        0x0602_0000 => "object does not exist in the object dictionary",
        0x0604_0041 => "object cannot be mapped to the PDO",
        0x0604_0042 => "the number and length of the mapped objects would exceed the PDO length",
        0x0604_0043 => "general parameter incompatibility",
        0x0606_0000 => "access failed due to a hardware error",
        0x0607_0010 => "data type does not match, length of service parameter does not match",
        0x0607_0012 => "data type does not match, length of service parameter too high",
        0x0607_0013 => "data type does not match, length of service parameter too low",
        0x0609_0011 => "sub-index does not exist",
        0x0609_0030 => "value range of parameter exceeded",
        0x0609_0031 => "value of parameter written too high",
        0x0609_0032 => "value of parameter written too low",
        0x0800_0000 => "general error",
        0x0800_0020 => "data cannot be transferred or stored to the application",
        0x0800_0022 => "data cannot be transferred because of the present device state",
        _ => "unknown abort code",
    }
}

/// An expedited download request (1 to 4 bytes of `data`) to `node`.
///
/// # Panics
/// Never; more than 4 bytes are truncated to 4 (use [`SdoClient::download`]
/// for longer values).
pub fn download_request(node: u8, addr: SdoAddr, data: &[u8]) -> CanFrame {
    let n = data.len().clamp(1, 4);
    let cs = 0x23 | (((4 - n) as u8) << 2);
    let m = addr.mux();
    let mut d = [cs, m[0], m[1], m[2], 0, 0, 0, 0];
    let take = data.len().min(4);
    d[4..4 + take].copy_from_slice(&data[..take]);
    CanFrame::eight(cob::SDO_RX + u16::from(node), d)
}

/// An upload (read) request to `node`.
pub fn upload_request(node: u8, addr: SdoAddr) -> CanFrame {
    let m = addr.mux();
    CanFrame::eight(
        cob::SDO_RX + u16::from(node),
        [0x40, m[0], m[1], m[2], 0, 0, 0, 0],
    )
}

/// An abort frame on COB-id `cob_id` (0x580 + node from a server, 0x600 +
/// node from a client).
pub fn abort_frame(cob_id: u16, addr: SdoAddr, code: u32) -> CanFrame {
    let m = addr.mux();
    let c = code.to_le_bytes();
    CanFrame::eight(cob_id, [0x80, m[0], m[1], m[2], c[0], c[1], c[2], c[3]])
}

/// What the client does next.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SdoProgress {
    /// Send this frame and wait for the next reply.
    Send(CanFrame),
    /// The transfer is complete; for an upload, the value's bytes.
    Done(Vec<u8>),
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum ClientState {
    InitUpload,
    UploadSegments,
    InitDownload { segmented: bool },
    DownloadSegments,
    Finished,
}

/// The client side of one SDO transfer.
///
/// ```
/// use backend_can::canopen::{SdoAddr, SdoClient, SdoProgress};
/// use backend_can::CanFrame;
/// let (mut client, request) = SdoClient::upload(2, SdoAddr::new(0x1018, 1));
/// assert_eq!(request.to_string(), "602#4018100100000000");
/// let reply = CanFrame::new(0x582, &[0x43, 0x18, 0x10, 0x01, 0x04, 0, 0, 0]).unwrap();
/// assert_eq!(client.on_frame(&reply).unwrap(), Some(SdoProgress::Done(vec![4, 0, 0, 0])));
/// ```
#[derive(Debug, Clone)]
pub struct SdoClient {
    node: u8,
    addr: SdoAddr,
    op: SdoOp,
    state: ClientState,
    buf: Vec<u8>,
    offset: usize,
    toggle: bool,
    size: Option<usize>,
}

impl SdoClient {
    /// Starts an upload of `addr` from `node`: the client and the request to send.
    pub fn upload(node: u8, addr: SdoAddr) -> (Self, CanFrame) {
        let c = Self {
            node,
            addr,
            op: SdoOp::Upload,
            state: ClientState::InitUpload,
            buf: Vec::new(),
            offset: 0,
            toggle: false,
            size: None,
        };
        (c, upload_request(node, addr))
    }

    /// Starts a download of `data` to `addr` on `node`: expedited for 1 to 4
    /// bytes, segmented above.
    pub fn download(node: u8, addr: SdoAddr, data: &[u8]) -> (Self, CanFrame) {
        let segmented = data.len() > 4 || data.is_empty();
        let frame = if segmented {
            let m = addr.mux();
            let s = (data.len() as u32).to_le_bytes();
            CanFrame::eight(
                cob::SDO_RX + u16::from(node),
                [0x21, m[0], m[1], m[2], s[0], s[1], s[2], s[3]],
            )
        } else {
            download_request(node, addr, data)
        };
        let c = Self {
            node,
            addr,
            op: SdoOp::Download,
            state: ClientState::InitDownload { segmented },
            buf: data.to_vec(),
            offset: 0,
            toggle: false,
            size: None,
        };
        (c, frame)
    }

    /// The server's node id.
    pub fn node(&self) -> u8 {
        self.node
    }

    /// The object being transferred.
    pub fn addr(&self) -> SdoAddr {
        self.addr
    }

    /// Upload or download.
    pub fn op(&self) -> SdoOp {
        self.op
    }

    /// The error for a reply that did not arrive within `waited`.
    pub fn timeout_error(&self, waited: std::time::Duration) -> SdoError {
        SdoError::Timeout {
            node: self.node,
            addr: self.addr,
            op: self.op,
            waited,
        }
    }

    /// The frame that aborts this transfer (to send after a timeout).
    pub fn abort(&self, code: u32) -> CanFrame {
        abort_frame(cob::SDO_RX + u16::from(self.node), self.addr, code)
    }

    fn malformed(&mut self, detail: impl Into<String>) -> SdoError {
        self.state = ClientState::Finished;
        SdoError::Malformed {
            node: self.node,
            addr: self.addr,
            op: self.op,
            detail: detail.into(),
        }
    }

    /// Feeds a received frame. Frames that are not this server's SDO
    /// responses are ignored (`Ok(None)`).
    ///
    /// # Errors
    /// [`SdoError::Abort`] for an abort, [`SdoError::Malformed`] for a reply
    /// that breaks the protocol (too short, wrong object, wrong toggle,
    /// unexpected command specifier, oversize). The transfer is over after
    /// an error.
    pub fn on_frame(&mut self, frame: &CanFrame) -> Result<Option<SdoProgress>, SdoError> {
        if frame.id() != cob::SDO_TX + u16::from(self.node) {
            return Ok(None);
        }
        if self.state == ClientState::Finished {
            return Ok(None);
        }
        let d = frame.data();
        if d.is_empty() {
            return Err(self.malformed("empty reply (DLC 0)"));
        }
        let cs = d[0];
        let in_segment_phase = matches!(
            self.state,
            ClientState::UploadSegments | ClientState::DownloadSegments
        );
        if cs == 0x80 || !in_segment_phase {
            // Initiate replies and aborts carry the multiplexer.
            if d.len() < 4 {
                return Err(self.malformed(format!(
                    "reply of {} bytes ({frame}); expected at least 4",
                    d.len()
                )));
            }
            let addr = SdoAddr::from_frame(frame);
            if addr != self.addr {
                return Err(self.malformed(format!("reply is for object {addr} ({frame})")));
            }
        }
        if cs == 0x80 {
            if d.len() < 8 {
                return Err(
                    self.malformed(format!("abort of {} bytes ({frame}); expected 8", d.len()))
                );
            }
            self.state = ClientState::Finished;
            return Err(SdoError::Abort {
                node: self.node,
                addr: self.addr,
                op: self.op,
                code: u32::from_le_bytes([d[4], d[5], d[6], d[7]]),
            });
        }
        match self.state.clone() {
            ClientState::InitUpload => self.on_upload_initiate(frame),
            ClientState::UploadSegments => self.on_upload_segment(frame),
            ClientState::InitDownload { segmented } => {
                if cs != 0x60 {
                    return Err(self.malformed(format!(
                        "command specifier 0x{cs:02X} ({frame}); expected 0x60 (download confirmed)"
                    )));
                }
                if segmented {
                    self.state = ClientState::DownloadSegments;
                    Ok(Some(SdoProgress::Send(self.next_download_segment())))
                } else {
                    self.state = ClientState::Finished;
                    Ok(Some(SdoProgress::Done(Vec::new())))
                }
            }
            ClientState::DownloadSegments => {
                let want = 0x20 | (u8::from(self.toggle) << 4);
                if cs & 0xF0 != want & 0xF0 {
                    return Err(self.malformed(format!(
                        "command specifier 0x{cs:02X} ({frame}); expected 0x{want:02X} (segment confirmed, toggle {})",
                        u8::from(self.toggle)
                    )));
                }
                self.toggle = !self.toggle;
                if self.offset >= self.buf.len() {
                    self.state = ClientState::Finished;
                    Ok(Some(SdoProgress::Done(Vec::new())))
                } else {
                    Ok(Some(SdoProgress::Send(self.next_download_segment())))
                }
            }
            ClientState::Finished => Ok(None),
        }
    }

    fn on_upload_initiate(&mut self, frame: &CanFrame) -> Result<Option<SdoProgress>, SdoError> {
        let d = frame.data();
        let cs = d[0];
        if cs & 0xE0 != 0x40 {
            return Err(self.malformed(format!(
                "command specifier 0x{cs:02X} ({frame}); expected an upload reply (0x4x)"
            )));
        }
        let expedited = cs & 0x02 != 0;
        let size_indicated = cs & 0x01 != 0;
        if expedited {
            let n = if size_indicated {
                4 - usize::from((cs >> 2) & 0x03)
            } else {
                d.len().saturating_sub(4).min(4)
            };
            if d.len() < 4 + n {
                return Err(self.malformed(format!(
                    "expedited reply of {} bytes ({frame}) should carry {n} data bytes",
                    d.len()
                )));
            }
            self.state = ClientState::Finished;
            return Ok(Some(SdoProgress::Done(d[4..4 + n].to_vec())));
        }
        if size_indicated {
            if d.len() < 8 {
                return Err(self.malformed(format!(
                    "segmented upload reply of {} bytes ({frame}); expected 8",
                    d.len()
                )));
            }
            let size = u32::from_le_bytes([d[4], d[5], d[6], d[7]]) as usize;
            if size > MAX_SDO_SIZE {
                return Err(self.malformed(format!(
                    "announced size {size} bytes exceeds {MAX_SDO_SIZE}"
                )));
            }
            self.size = Some(size);
        }
        self.state = ClientState::UploadSegments;
        Ok(Some(SdoProgress::Send(self.upload_segment_request())))
    }

    fn upload_segment_request(&self) -> CanFrame {
        CanFrame::eight(
            cob::SDO_RX + u16::from(self.node),
            [0x60 | (u8::from(self.toggle) << 4), 0, 0, 0, 0, 0, 0, 0],
        )
    }

    fn on_upload_segment(&mut self, frame: &CanFrame) -> Result<Option<SdoProgress>, SdoError> {
        let d = frame.data();
        let cs = d[0];
        if cs & 0xE0 != 0x00 {
            return Err(self.malformed(format!(
                "command specifier 0x{cs:02X} ({frame}); expected an upload segment (0x0x/0x1x)"
            )));
        }
        if (cs & 0x10 != 0) != self.toggle {
            return Err(self.malformed(format!("toggle bit not alternated ({frame})")));
        }
        let n = 7 - usize::from((cs >> 1) & 0x07);
        if d.len() < 1 + n {
            return Err(self.malformed(format!(
                "segment of {} bytes ({frame}) should carry {n} data bytes",
                d.len()
            )));
        }
        self.buf.extend_from_slice(&d[1..1 + n]);
        if self.buf.len() > self.size.unwrap_or(MAX_SDO_SIZE) {
            return Err(self.malformed(format!(
                "{} bytes received, more than the {} announced",
                self.buf.len(),
                self.size.unwrap_or(MAX_SDO_SIZE)
            )));
        }
        self.toggle = !self.toggle;
        if cs & 0x01 != 0 {
            if let Some(size) = self.size
                && size != self.buf.len()
            {
                return Err(self.malformed(format!(
                    "{} bytes received, {size} announced",
                    self.buf.len()
                )));
            }
            self.state = ClientState::Finished;
            return Ok(Some(SdoProgress::Done(std::mem::take(&mut self.buf))));
        }
        Ok(Some(SdoProgress::Send(self.upload_segment_request())))
    }

    fn next_download_segment(&mut self) -> CanFrame {
        let rest = &self.buf[self.offset..];
        let n = rest.len().min(7);
        let last = self.offset + n >= self.buf.len();
        let mut d = [0u8; 8];
        d[0] = (u8::from(self.toggle) << 4) | (((7 - n) as u8) << 1) | u8::from(last);
        d[1..1 + n].copy_from_slice(&rest[..n]);
        self.offset += n;
        CanFrame::eight(cob::SDO_RX + u16::from(self.node), d)
    }
}

/// The object dictionary an [`SdoServer`] serves.
pub trait ObjectDictionary {
    /// The value of `addr`, little-endian.
    ///
    /// # Errors
    /// An SDO abort code, e.g. 0x06020000 when the object does not exist.
    fn read(&mut self, addr: SdoAddr) -> Result<Vec<u8>, u32>;

    /// Writes `data` (little-endian) to `addr`.
    ///
    /// # Errors
    /// An SDO abort code, e.g. 0x06010002 for a read-only object.
    fn write(&mut self, addr: SdoAddr, data: &[u8]) -> Result<(), u32>;
}

#[derive(Debug, Clone, Default)]
enum ServerState {
    #[default]
    Idle,
    Uploading {
        data: Vec<u8>,
        offset: usize,
        toggle: bool,
    },
    Downloading {
        addr: SdoAddr,
        buf: Vec<u8>,
        size: usize,
        toggle: bool,
    },
}

/// The server side of SDO, for emulated devices.
#[derive(Debug, Clone, Default)]
pub struct SdoServer {
    node: u8,
    state: ServerState,
}

impl SdoServer {
    /// A server for `node`.
    pub fn new(node: u8) -> Self {
        Self {
            node,
            state: ServerState::Idle,
        }
    }

    fn reply(&self, d: [u8; 8]) -> CanFrame {
        CanFrame::eight(cob::SDO_TX + u16::from(self.node), d)
    }

    fn abort(&mut self, addr: SdoAddr, code: u32) -> CanFrame {
        self.state = ServerState::Idle;
        abort_frame(cob::SDO_TX + u16::from(self.node), addr, code)
    }

    /// Handles one request frame (COB-id 0x600 + node) against `od`, and
    /// returns the reply to send, if any. Other frames are ignored.
    pub fn on_request(
        &mut self,
        frame: &CanFrame,
        od: &mut dyn ObjectDictionary,
    ) -> Option<CanFrame> {
        if frame.id() != cob::SDO_RX + u16::from(self.node) {
            return None;
        }
        let addr = SdoAddr::from_frame(frame);
        if frame.dlc() != 8 {
            return Some(self.abort(addr, 0x0504_0001));
        }
        let d = *frame.raw();
        let cs = d[0];
        match cs >> 5 {
            // Abort from the client: forget the transfer, no reply.
            4 => {
                self.state = ServerState::Idle;
                None
            }
            // Initiate upload.
            2 => match od.read(addr) {
                Err(code) => Some(self.abort(addr, code)),
                Ok(v) if v.len() <= 4 && !v.is_empty() => {
                    self.state = ServerState::Idle;
                    let n = v.len();
                    let m = addr.mux();
                    let mut out = [0x43 | (((4 - n) as u8) << 2), m[0], m[1], m[2], 0, 0, 0, 0];
                    out[4..4 + n].copy_from_slice(&v);
                    Some(self.reply(out))
                }
                Ok(v) => {
                    let m = addr.mux();
                    let s = (v.len() as u32).to_le_bytes();
                    self.state = ServerState::Uploading {
                        data: v,
                        offset: 0,
                        toggle: false,
                    };
                    Some(self.reply([0x41, m[0], m[1], m[2], s[0], s[1], s[2], s[3]]))
                }
            },
            // Upload segment request.
            3 => {
                let ServerState::Uploading {
                    data,
                    offset,
                    toggle,
                } = &mut self.state
                else {
                    return Some(self.abort(addr, 0x0504_0001));
                };
                if (cs & 0x10 != 0) != *toggle {
                    return Some(self.abort(addr, 0x0503_0000));
                }
                let rest = &data[*offset..];
                let n = rest.len().min(7);
                let last = *offset + n >= data.len();
                let mut out = [0u8; 8];
                out[0] = (u8::from(*toggle) << 4) | (((7 - n) as u8) << 1) | u8::from(last);
                out[1..1 + n].copy_from_slice(&rest[..n]);
                *offset += n;
                *toggle = !*toggle;
                if last {
                    self.state = ServerState::Idle;
                }
                Some(self.reply(out))
            }
            // Initiate download.
            1 => {
                let m = addr.mux();
                let expedited = cs & 0x02 != 0;
                let size_indicated = cs & 0x01 != 0;
                if expedited {
                    let n = if size_indicated {
                        4 - usize::from((cs >> 2) & 0x03)
                    } else {
                        4
                    };
                    self.state = ServerState::Idle;
                    match od.write(addr, &d[4..4 + n]) {
                        Ok(()) => Some(self.reply([0x60, m[0], m[1], m[2], 0, 0, 0, 0])),
                        Err(code) => Some(self.abort(addr, code)),
                    }
                } else {
                    let size = u32::from_le_bytes([d[4], d[5], d[6], d[7]]) as usize;
                    if size > MAX_SDO_SIZE {
                        return Some(self.abort(addr, 0x0504_0005));
                    }
                    self.state = ServerState::Downloading {
                        addr,
                        buf: Vec::with_capacity(size),
                        size,
                        toggle: false,
                    };
                    Some(self.reply([0x60, m[0], m[1], m[2], 0, 0, 0, 0]))
                }
            }
            // Download segment.
            0 => {
                let ServerState::Downloading {
                    addr: target,
                    buf,
                    size,
                    toggle,
                } = &mut self.state
                else {
                    return Some(self.abort(addr, 0x0504_0001));
                };
                let target = *target;
                if (cs & 0x10 != 0) != *toggle {
                    return Some(self.abort(target, 0x0503_0000));
                }
                let n = 7 - usize::from((cs >> 1) & 0x07);
                buf.extend_from_slice(&d[1..1 + n]);
                let t = *toggle;
                *toggle = !*toggle;
                if buf.len() > *size {
                    return Some(self.abort(target, 0x0607_0012));
                }
                if cs & 0x01 != 0 {
                    let data = std::mem::take(buf);
                    let want = *size;
                    self.state = ServerState::Idle;
                    if data.len() != want {
                        return Some(self.abort(target, 0x0607_0010));
                    }
                    if let Err(code) = od.write(target, &data) {
                        return Some(self.abort(target, code));
                    }
                }
                Some(self.reply([0x20 | (u8::from(t) << 4), 0, 0, 0, 0, 0, 0, 0]))
            }
            _ => Some(self.abort(addr, 0x0504_0001)),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    fn frame(id: u16, d: &[u8]) -> CanFrame {
        CanFrame::new(id, d).unwrap()
    }

    // Published vectors (protocols.md, node 2).
    #[test]
    fn published_upload_of_1018_01() {
        let (mut c, req) = SdoClient::upload(2, SdoAddr::new(0x1018, 1));
        assert_eq!(req, frame(0x602, &[0x40, 0x18, 0x10, 0x01, 0, 0, 0, 0]));
        let reply = frame(0x582, &[0x43, 0x18, 0x10, 0x01, 0x04, 0, 0, 0]);
        let got = c.on_frame(&reply).unwrap();
        assert_eq!(got, Some(SdoProgress::Done(vec![4, 0, 0, 0])));
    }

    #[test]
    fn published_download_of_1017_4000() {
        let (mut c, req) = SdoClient::download(2, SdoAddr::new(0x1017, 0), &4000u16.to_le_bytes());
        assert_eq!(
            req,
            frame(0x602, &[0x2B, 0x17, 0x10, 0x00, 0xA0, 0x0F, 0, 0])
        );
        let reply = frame(0x582, &[0x60, 0x17, 0x10, 0x00, 0, 0, 0, 0]);
        assert_eq!(c.on_frame(&reply).unwrap(), Some(SdoProgress::Done(vec![])));
    }

    #[test]
    fn published_short_reply_with_dlc_5_is_valid() {
        let (mut c, _) = SdoClient::upload(2, SdoAddr::new(0x1400, 2));
        let reply = frame(0x582, &[0x4F, 0x00, 0x14, 0x02, 0xFE]);
        assert_eq!(
            c.on_frame(&reply).unwrap(),
            Some(SdoProgress::Done(vec![0xFE]))
        );
    }

    #[test]
    fn published_abort_names_node_object_and_meaning() {
        let (mut c, _) = SdoClient::upload(2, SdoAddr::new(0x1018, 1));
        let reply = frame(0x582, &[0x80, 0x18, 0x10, 0x01, 0x11, 0x00, 0x09, 0x06]);
        let e = c.on_frame(&reply).unwrap_err();
        assert!(matches!(
            e,
            SdoError::Abort {
                code: 0x0609_0011,
                node: 2,
                ..
            }
        ));
        let msg = e.to_string();
        assert!(msg.contains("node 2") && msg.contains("0x1018:01"), "{msg}");
        assert!(msg.contains("sub-index does not exist"), "{msg}");
    }

    #[test]
    fn every_documented_abort_code_has_its_meaning() {
        for (code, words) in [
            (0x0504_0000, "timed out"),
            (0x0504_0001, "command specifier"),
            (0x0601_0000, "unsupported access"),
            (0x0601_0001, "write-only"),
            (0x0601_0002, "read-only"),
            (0x0602_0000, "does not exist"),
            (0x0604_0041, "cannot be mapped"),
            (0x0604_0042, "exceed the PDO length"),
            (0x0604_0043, "incompatibility"),
            (0x0606_0000, "hardware error"),
            (0x0607_0010, "does not match"),
            (0x0607_0012, "too high"),
            (0x0607_0013, "too low"),
            (0x0609_0011, "sub-index does not exist"),
            (0x0609_0030, "value range"),
            (0x0800_0000, "general error"),
        ] {
            assert!(abort_meaning(code).contains(words), "0x{code:08X}");
        }
    }

    // Derived vectors for node 1 (protocols.md): re-derived by our encoder.
    #[test]
    fn derived_cia402_writes_for_node_1() {
        let shutdown = download_request(1, SdoAddr::new(0x6040, 0), &0x0006u16.to_le_bytes());
        assert_eq!(shutdown.to_string(), "601#2B40600006000000");
        let csp = download_request(1, SdoAddr::new(0x6060, 0), &[8]);
        assert_eq!(csp.to_string(), "601#2F60600008000000");
        let target = download_request(1, SdoAddr::new(0x607A, 0), &100_000i32.to_le_bytes());
        assert_eq!(target.to_string(), "601#237A6000A0860100");
        let (mut c, _) = SdoClient::download(1, SdoAddr::new(0x6040, 0), &[6, 0]);
        let ok = frame(0x581, &[0x60, 0x40, 0x60, 0x00, 0, 0, 0, 0]);
        assert_eq!(c.on_frame(&ok).unwrap(), Some(SdoProgress::Done(vec![])));
    }

    #[test]
    fn malformed_replies_are_errors_not_panics() {
        let addr = SdoAddr::new(0x6041, 0);
        for bad in [
            frame(0x581, &[]),
            frame(0x581, &[0x4B]),
            frame(0x581, &[0x4B, 0x41, 0x60, 0x00, 0x01]),
            frame(0x581, &[0x43, 0x41, 0x61, 0x00, 1, 2, 3, 4]),
            frame(0x581, &[0x60, 0x41, 0x60, 0x00, 0, 0, 0, 0]),
            frame(0x581, &[0x80, 0x41, 0x60, 0x00, 0x11]),
            frame(0x581, &[0x41, 0x41, 0x60, 0x00, 0xFF, 0xFF, 0xFF, 0x7F]),
            frame(0x581, &[0xE0, 0x41, 0x60, 0x00, 0, 0, 0, 0]),
        ] {
            let (mut c, _) = SdoClient::upload(1, addr);
            let r = c.on_frame(&bad);
            assert!(
                matches!(r, Err(SdoError::Malformed { node: 1, .. })),
                "{bad}: {r:?}"
            );
        }
        // Frames from another node are not this transfer's business.
        let (mut c, _) = SdoClient::upload(1, addr);
        assert_eq!(
            c.on_frame(&frame(0x582, &[0x4B, 0, 0, 0, 0])).unwrap(),
            None
        );
    }

    struct Od(BTreeMap<SdoAddr, Vec<u8>>);
    impl ObjectDictionary for Od {
        fn read(&mut self, addr: SdoAddr) -> Result<Vec<u8>, u32> {
            self.0.get(&addr).cloned().ok_or(0x0602_0000)
        }
        fn write(&mut self, addr: SdoAddr, data: &[u8]) -> Result<(), u32> {
            self.0.insert(addr, data.to_vec());
            Ok(())
        }
    }

    fn run(
        client: &mut SdoClient,
        first: CanFrame,
        server: &mut SdoServer,
        od: &mut Od,
    ) -> Result<Vec<u8>, SdoError> {
        let mut req = first;
        for _ in 0..100 {
            let reply = server.on_request(&req, od).expect("the server replies");
            match client.on_frame(&reply)? {
                Some(SdoProgress::Send(f)) => req = f,
                Some(SdoProgress::Done(v)) => return Ok(v),
                None => panic!("reply ignored"),
            }
        }
        panic!("transfer did not finish")
    }

    #[test]
    fn segmented_transfers_round_trip_through_the_server() {
        let name = b"armkit emulated CiA 402 drive".to_vec();
        let addr = SdoAddr::new(0x1008, 0);
        let mut od = Od(BTreeMap::new());
        let mut server = SdoServer::new(5);
        let (mut c, f) = SdoClient::download(5, addr, &name);
        assert_eq!(f.raw()[0], 0x21);
        assert_eq!(
            run(&mut c, f, &mut server, &mut od).unwrap(),
            Vec::<u8>::new()
        );
        assert_eq!(od.0[&addr], name);
        let (mut c, f) = SdoClient::upload(5, addr);
        assert_eq!(run(&mut c, f, &mut server, &mut od).unwrap(), name);
        // Seven bytes exactly: one full segment.
        od.0.insert(addr, vec![1, 2, 3, 4, 5, 6, 7]);
        let (mut c, f) = SdoClient::upload(5, addr);
        assert_eq!(
            run(&mut c, f, &mut server, &mut od).unwrap(),
            vec![1, 2, 3, 4, 5, 6, 7]
        );
        // A missing object aborts with "object does not exist".
        let (mut c, f) = SdoClient::upload(5, SdoAddr::new(0x2000, 0));
        let e = run(&mut c, f, &mut server, &mut od).unwrap_err();
        assert!(matches!(
            e,
            SdoError::Abort {
                code: 0x0602_0000,
                ..
            }
        ));
    }

    #[test]
    fn a_wrong_toggle_bit_is_malformed() {
        let (mut c, _) = SdoClient::upload(1, SdoAddr::new(0x1008, 0));
        let init = frame(0x581, &[0x41, 0x08, 0x10, 0x00, 10, 0, 0, 0]);
        assert!(matches!(c.on_frame(&init), Ok(Some(SdoProgress::Send(_)))));
        let seg = frame(0x581, &[0x10, 1, 2, 3, 4, 5, 6, 7]);
        assert!(matches!(c.on_frame(&seg), Err(SdoError::Malformed { .. })));
    }
}
