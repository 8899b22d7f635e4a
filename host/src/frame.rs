//! The host's CAN frame: classic or FD, data, remote or error, as candump logs and buses carry it.

use shovel_firmware::protocol;

/// Frame flag: 29-bit identifier.
pub const EXT: u8 = 1;
/// Frame flag: remote transmission request.
pub const RTR: u8 = 2;
/// Frame flag: error frame (`CAN_ERR_FLAG` set in the id as candump writes it).
pub const ERR: u8 = 4;
/// Frame flag: CAN FD frame.
pub const FD: u8 = 8;
/// Frame flag: FD bit-rate switch.
pub const BRS: u8 = 16;
/// Frame flag: FD error-state indicator.
pub const ESI: u8 = 32;

/// A CAN frame of any kind the log format can hold.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    /// Identifier without flag bits (11 or 29 bits; for error frames the error class bits).
    pub id: u32,
    /// `EXT`, `RTR`, `ERR`, `FD`, `BRS`, `ESI` bits.
    pub flags: u8,
    /// Data length in bytes (0–8 classic, up to 64 FD); for remote frames the requested length.
    pub len: u8,
    /// Data; bytes past `len` are zero.
    pub data: [u8; 64],
}

impl core::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "CanFrame({:X} flags={:02X} len={} data={:02X?})",
            self.id,
            self.flags,
            self.len,
            self.payload()
        )
    }
}

impl CanFrame {
    /// A classic data frame; extended when `ext`. Data longer than 8 bytes is cut to 8.
    pub fn data_frame(id: u32, ext: bool, data: &[u8]) -> Self {
        let n = data.len().min(8);
        let mut d = [0u8; 64];
        d[..n].copy_from_slice(&data[..n]);
        CanFrame {
            id,
            flags: if ext { EXT } else { 0 },
            len: n as u8,
            data: d,
        }
    }

    /// The payload carried (empty for remote frames).
    pub fn payload(&self) -> &[u8] {
        if self.flags & RTR != 0 {
            &[]
        } else {
            &self.data[..usize::from(self.len).min(64)]
        }
    }

    /// Why a classic bus cannot send this frame (a CAN FD or error frame, more than 8 bytes, an
    /// identifier beyond its 11 or 29 bits), or `None` if it can; remote frames are classic. The
    /// one check of the SLCAN, SocketCAN and virtual-bus backends.
    pub fn classic_problem(&self) -> Option<&'static str> {
        Some(if self.flags & FD != 0 {
            "a CAN FD frame"
        } else if self.flags & ERR != 0 {
            "an error frame (only a controller produces them)"
        } else if self.len > 8 {
            "more than 8 data bytes"
        } else if self.is_extended() && self.id > 0x1FFF_FFFF {
            "a 29-bit identifier above 0x1FFFFFFF"
        } else if !self.is_extended() && self.id > 0x7FF {
            "an 11-bit identifier above 0x7FF (set the extended flag?)"
        } else {
            return None;
        })
    }

    /// True for a 29-bit identifier.
    pub fn is_extended(&self) -> bool {
        self.flags & EXT != 0
    }

    /// The frame as the firmware protocol sees it, if it is a classic extended data frame.
    pub fn to_protocol(&self) -> Option<protocol::Frame> {
        if self.flags & (RTR | ERR | FD) != 0 || self.flags & EXT == 0 || self.len > 8 {
            return None;
        }
        let mut data = [0u8; 8];
        data[..usize::from(self.len)].copy_from_slice(&self.data[..usize::from(self.len)]);
        Some(protocol::Frame {
            id: self.id,
            len: self.len,
            data,
        })
    }
}

impl From<protocol::Frame> for CanFrame {
    fn from(f: protocol::Frame) -> Self {
        CanFrame::data_frame(f.id, true, f.payload())
    }
}

/// Valid CAN FD payload lengths.
pub fn is_valid_fd_len(n: usize) -> bool {
    n <= 8 || matches!(n, 12 | 16 | 20 | 24 | 32 | 48 | 64)
}
