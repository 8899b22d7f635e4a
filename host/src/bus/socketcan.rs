//! Linux SocketCAN interfaces (`can0`, `vcan0`, an `slcand`-attached adapter…) through the
//! `socketcan` crate's tokio [`CanSocket`](socketcan::tokio::CanSocket), classic frames only.
//!
//! Frames of other nodes are received (the kernel's default loopback delivers those of other
//! sockets on this host too, but not our own), and so are the controller's error frames, which
//! become [`CanFrame`]s with `ERR | EXT` as candump logs them. Receive times are host times taken
//! when the frame is read ([`now_ns`]).

use crate::bus::{now_ns, CanBus, Received};
use crate::frame::{self, CanFrame};
use anyhow::{bail, Context, Result};
use libc::{CAN_EFF_FLAG, CAN_EFF_MASK, CAN_ERR_FLAG, CAN_ERR_MASK, CAN_RTR_FLAG, CAN_SFF_MASK};
use socketcan::frame::can_frame_default;
use socketcan::SocketOptions;

/// A raw kernel classic frame (`struct can_frame`).
pub type RawFrame = libc::can_frame;

/// Converts a frame to the kernel's classic `can_frame`.
///
/// Fails for FD frames (this backend opens a classic socket), error frames (only the controller
/// produces them), more than 8 bytes, and identifiers over 11 bits (standard) or 29 bits
/// (extended).
pub fn to_raw(f: &CanFrame) -> Result<RawFrame> {
    if let Some(why) = f.classic_problem() {
        bail!("the SocketCAN backend sends classic frames only, not {why}: {f:?}");
    }
    let ext = f.flags & frame::EXT != 0;
    let mut raw = can_frame_default();
    raw.can_id = if ext { f.id | CAN_EFF_FLAG } else { f.id };
    raw.can_dlc = f.len;
    if f.flags & frame::RTR != 0 {
        raw.can_id |= CAN_RTR_FLAG;
    } else {
        raw.data.copy_from_slice(&f.data[..8]);
    }
    Ok(raw)
}

/// Converts a kernel classic `can_frame` to a frame.
///
/// `CAN_EFF_FLAG` → `EXT`, `CAN_RTR_FLAG` → `RTR` (no data, `len` the requested length),
/// `CAN_ERR_FLAG` → `ERR | EXT` with the error class bits as id (as candump writes error frames).
/// A length code above 8 (allowed on the wire for classic frames, meaning 8) is taken as 8.
pub fn from_raw(raw: &RawFrame) -> CanFrame {
    let len = raw.can_dlc.min(8);
    let mut f = CanFrame {
        id: 0,
        flags: 0,
        len,
        data: [0; 64],
    };
    if raw.can_id & CAN_ERR_FLAG != 0 {
        f.flags = frame::ERR | frame::EXT;
        f.id = raw.can_id & CAN_ERR_MASK;
    } else if raw.can_id & CAN_EFF_FLAG != 0 {
        f.flags = frame::EXT;
        f.id = raw.can_id & CAN_EFF_MASK;
    } else {
        f.id = raw.can_id & CAN_SFF_MASK;
    }
    if raw.can_id & CAN_RTR_FLAG != 0 && f.flags & frame::ERR == 0 {
        f.flags |= frame::RTR;
    } else {
        f.data[..usize::from(len)].copy_from_slice(&raw.data[..usize::from(len)]);
    }
    f
}

/// Converts a frame to the `socketcan` crate's classic frame (see [`to_raw`]).
pub fn to_socketcan(f: &CanFrame) -> Result<socketcan::CanFrame> {
    Ok(socketcan::CanFrame::from(to_raw(f)?))
}

/// Converts the `socketcan` crate's classic frame to a frame (see [`from_raw`]).
pub fn from_socketcan(f: &socketcan::CanFrame) -> CanFrame {
    from_raw(f.as_ref())
}

/// Checks that the kernel has SocketCAN (`socket(AF_CAN, SOCK_RAW, CAN_RAW)` works).
///
/// The error says so plainly, with the alternatives, when the address family is missing
/// (`EAFNOSUPPORT`, errno 97, e.g. a container or CI kernel without the `can` module).
pub fn check_kernel_support() -> Result<()> {
    // SAFETY: plain socket(2) call; the descriptor is closed right away.
    let fd = unsafe { libc::socket(libc::AF_CAN, libc::SOCK_RAW | libc::SOCK_CLOEXEC, libc::CAN_RAW) };
    if fd >= 0 {
        // SAFETY: fd is a descriptor we own and use nowhere else.
        unsafe { libc::close(fd) };
        return Ok(());
    }
    let err = std::io::Error::last_os_error();
    if err.raw_os_error() == Some(libc::EAFNOSUPPORT) {
        bail!(
            "SocketCAN is not available in this kernel (socket(AF_CAN) failed: {err}); \
             use the virtual bus (`vbus:can0`) or an SLCAN serial adapter (`slcan:/dev/ttyACM0`) \
             instead"
        );
    }
    Err(err).context("creating a SocketCAN socket")
}

/// True if the kernel has SocketCAN (see [`check_kernel_support`]).
pub fn kernel_supports_socketcan() -> bool {
    check_kernel_support().is_ok()
}

/// A SocketCAN interface, open for classic frames.
#[derive(Debug)]
pub struct SocketCanBus {
    sock: socketcan::tokio::CanSocket,
    iface: String,
}

impl SocketCanBus {
    /// Opens interface `iface` (e.g. `can0`, `vcan0`) and subscribes to error frames too.
    ///
    /// Fails with a message naming the alternatives (`vbus:`, `slcan:`) if the kernel has no
    /// SocketCAN, and with the interface named if it does not exist or is not a CAN device.
    pub fn open(iface: &str) -> Result<Self> {
        // Probe first: without AF_CAN the crate's own error would be the misleading
        // "No such device" from looking up the interface name.
        check_kernel_support()?;
        let sock = socketcan::tokio::CanSocket::open(iface)
            .with_context(|| format!("opening SocketCAN interface `{iface}`"))?;
        sock.set_error_filter_accept_all()
            .with_context(|| format!("enabling error frames on SocketCAN interface `{iface}`"))?;
        Ok(SocketCanBus {
            sock,
            iface: iface.to_string(),
        })
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }
}

impl CanBus for SocketCanBus {
    fn check(&self, frame: &CanFrame) -> Result<()> {
        to_raw(frame)
            .map(drop)
            .with_context(|| format!("SocketCAN interface `{}`", self.iface))
    }

    async fn send(&mut self, frame: &CanFrame) -> Result<()> {
        let f = to_socketcan(frame).with_context(|| format!("sending on SocketCAN interface `{}`", self.iface))?;
        self.sock
            .write_frame(f)
            .await
            .with_context(|| format!("sending {frame:?} on SocketCAN interface `{}`", self.iface))
    }

    async fn recv(&mut self) -> Result<Received> {
        let f = self
            .sock
            .read_frame()
            .await
            .with_context(|| format!("reading from SocketCAN interface `{}`", self.iface))?;
        Ok(Received {
            t_ns: now_ns(),
            frame: from_socketcan(&f),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::{EmbeddedFrame, Frame};

    fn raw(can_id: u32, dlc: u8, data: &[u8]) -> RawFrame {
        let mut r = can_frame_default();
        r.can_id = can_id;
        r.can_dlc = dlc;
        r.data[..data.len()].copy_from_slice(data);
        r
    }

    #[test]
    fn kernel_flags_map_both_ways() {
        // linux/can.h: EFF 0x80000000, RTR 0x40000000, ERR 0x20000000.
        let std = CanFrame::data_frame(0x123, false, &[0xDE, 0xAD]);
        let r = to_raw(&std).unwrap();
        assert_eq!((r.can_id, r.can_dlc, &r.data[..2]), (0x123, 2, &[0xDE, 0xAD][..]));
        assert_eq!(from_raw(&r), std);

        let ext = CanFrame::data_frame(0x18FF_50E5, true, &[1, 2, 3, 4, 5, 6, 7, 8]);
        let r = to_raw(&ext).unwrap();
        assert_eq!(r.can_id, 0x98FF_50E5);
        assert_eq!(from_raw(&r), ext);

        let rtr = CanFrame {
            id: 0x1234_5678,
            flags: frame::EXT | frame::RTR,
            len: 3,
            data: [0; 64],
        };
        let r = to_raw(&rtr).unwrap();
        assert_eq!((r.can_id, r.can_dlc), (0xD234_5678, 3));
        assert_eq!(from_raw(&r), rtr);
        let r = raw(0x4000_07FF, 8, &[]);
        assert_eq!(
            from_raw(&r),
            CanFrame {
                id: 0x7FF,
                flags: frame::RTR,
                len: 8,
                data: [0; 64]
            }
        );
    }

    #[test]
    fn error_frames_are_received_as_candump_logs_them() {
        // linux/can/error.h: CAN_ERR_CRTL 0x4 with data[1] CAN_ERR_CRTL_RX_WARNING 0x04.
        let f = from_raw(&raw(CAN_ERR_FLAG | 0x4, 8, &[0, 0x04, 0, 0, 0, 0, 0, 0]));
        assert_eq!((f.id, f.flags, f.len), (0x4, frame::ERR | frame::EXT, 8));
        assert_eq!(f.payload(), &[0, 0x04, 0, 0, 0, 0, 0, 0]);
        assert!(to_raw(&f).is_err(), "error frames must not be sendable");
    }

    #[test]
    fn refuses_what_a_classic_socket_cannot_send() {
        assert!(to_raw(&CanFrame::data_frame(0x800, false, &[])).is_err());
        assert!(to_raw(&CanFrame::data_frame(0x2000_0000, true, &[])).is_err());
        let mut fd = CanFrame::data_frame(1, true, &[]);
        fd.flags |= frame::FD;
        assert!(to_raw(&fd).is_err());
        let mut long = CanFrame::data_frame(1, true, &[]);
        long.len = 12;
        assert!(to_raw(&long).is_err());
        // A classic DLC of 9–15 means 8 bytes on the wire.
        assert_eq!(from_raw(&raw(0x10, 15, &[9; 8])).len, 8);
    }

    #[test]
    fn socketcan_crate_frames_agree() {
        let f = to_socketcan(&CanFrame::data_frame(0x1ABC_DEF0, true, &[7, 8])).unwrap();
        assert!(f.is_extended() && !f.is_remote_frame() && !f.is_error_frame());
        assert_eq!((f.raw_id(), f.data()), (0x1ABC_DEF0, &[7u8, 8][..]));
        let r = to_socketcan(&CanFrame {
            id: 0x55,
            flags: frame::RTR,
            len: 4,
            data: [0; 64],
        })
        .unwrap();
        assert!(r.is_remote_frame() && !r.is_extended());
        assert_eq!(r.dlc(), 4);
        assert_eq!(
            from_socketcan(&r),
            CanFrame {
                id: 0x55,
                flags: frame::RTR,
                len: 4,
                data: [0; 64]
            }
        );
    }

    #[test]
    fn open_fails_clearly_without_kernel_can() {
        // Independent probe, so this test cannot pass because the code under test misjudged.
        // SAFETY: plain socket(2); closed at once if it succeeds.
        let fd = unsafe { libc::socket(libc::AF_CAN, libc::SOCK_RAW, libc::CAN_RAW) };
        let errno = std::io::Error::last_os_error().raw_os_error();
        if fd >= 0 {
            // SAFETY: our own descriptor.
            unsafe { libc::close(fd) };
            eprintln!("kernel has SocketCAN: nothing to check here (vcan tests cover it)");
            return;
        }
        assert_eq!(errno, Some(libc::EAFNOSUPPORT));
        assert!(!kernel_supports_socketcan());
        let e = format!("{:#}", SocketCanBus::open("can0").unwrap_err());
        assert!(e.contains("SocketCAN is not available in this kernel"), "{e}");
        assert!(e.contains("vbus:") && e.contains("slcan:"), "{e}");
    }
}
