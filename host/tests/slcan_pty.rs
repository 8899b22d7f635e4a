//! `SlcanBus` against a fake Lawicel adapter on a real pseudo-terminal pair: the bus opens the
//! slave side as its serial port, the test plays the adapter on the master side.

use shovel::bus::slcan::SlcanBus;
use shovel::bus::{now_ns, CanBus, Received};
use shovel::frame::{self, CanFrame};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::thread;
use std::time::{Duration, Instant};
use tokio::time::timeout;

const WAIT: Duration = Duration::from_secs(5);
const MS: i64 = 1_000_000;

struct Pty {
    master: OwnedFd,
    // Held open so the master never sees a hang-up while the bus reopens or closes the slave.
    _slave: OwnedFd,
    path: String,
}

fn open_pty() -> Pty {
    let (mut m, mut s) = (-1, -1);
    // SAFETY: out-pointers to two ints; no name buffer, default termios and window size.
    let rc = unsafe {
        libc::openpty(
            &mut m,
            &mut s,
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: openpty returned two fresh descriptors that we now own.
    let (master, slave) = unsafe { (OwnedFd::from_raw_fd(m), OwnedFd::from_raw_fd(s)) };
    // Raw mode: no echo, no CR→LF mapping, no line buffering, as a USB serial adapter behaves.
    // SAFETY: termios is plain data, filled by tcgetattr before use.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        assert_eq!(libc::tcgetattr(slave.as_raw_fd(), &mut t), 0);
        libc::cfmakeraw(&mut t);
        assert_eq!(libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &t), 0);
    }
    let mut name = [0 as libc::c_char; 128];
    // SAFETY: buffer and its length.
    let rc = unsafe { libc::ptsname_r(master.as_raw_fd(), name.as_mut_ptr(), name.len()) };
    assert_eq!(rc, 0, "ptsname_r");
    // SAFETY: ptsname_r wrote a NUL-terminated string into `name`.
    let path = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    Pty {
        master,
        _slave: slave,
        path,
    }
}

/// The adapter's end: blocking reads with a deadline, so a silent bus fails the test instead of
/// hanging it.
struct Adapter {
    fd: OwnedFd,
    buf: Vec<u8>,
}

impl Adapter {
    fn read_line(&mut self, within: Duration) -> Option<Vec<u8>> {
        let deadline = Instant::now() + within;
        loop {
            if let Some(i) = self.buf.iter().position(|&b| b == b'\r') {
                return Some(self.buf.drain(..=i).collect());
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            let mut pfd = libc::pollfd {
                fd: self.fd.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one pollfd.
            if unsafe { libc::poll(&mut pfd, 1, left.as_millis().max(1) as i32) } <= 0 {
                continue;
            }
            let mut tmp = [0u8; 256];
            // SAFETY: reading into a local buffer of the given length.
            let n = unsafe { libc::read(self.fd.as_raw_fd(), tmp.as_mut_ptr().cast(), tmp.len()) };
            if n <= 0 {
                return None;
            }
            self.buf.extend_from_slice(&tmp[..n as usize]);
        }
    }

    /// Reads the next command and checks it byte for byte.
    fn expect(&mut self, cmd: &str) {
        let got = self
            .read_line(WAIT)
            .unwrap_or_else(|| panic!("adapter: no command, expected {cmd:?}"));
        assert_eq!(String::from_utf8_lossy(&got), cmd, "adapter received the wrong command");
    }

    fn write(&mut self, bytes: &[u8]) {
        let mut rest = bytes;
        while !rest.is_empty() {
            // SAFETY: writing from a live slice of the given length.
            let n = unsafe { libc::write(self.fd.as_raw_fd(), rest.as_ptr().cast(), rest.len()) };
            assert!(n > 0, "adapter write: {}", std::io::Error::last_os_error());
            rest = &rest[n as usize..];
        }
    }
}

/// Runs `script` as the adapter on the master side while `body` drives the bus; the adapter's
/// own assertion failures are reported first, since they explain the bus-side timeouts.
async fn with_adapter<F, Fut>(script: impl FnOnce(&mut Adapter) + Send + 'static, body: F)
where
    F: FnOnce(String) -> Fut,
    Fut: std::future::Future<Output = anyhow::Result<()>>,
{
    let pty = open_pty();
    let mut adapter = Adapter {
        fd: pty.master,
        buf: Vec::new(),
    };
    let handle = thread::spawn(move || script(&mut adapter));
    let outcome = body(pty.path.clone()).await;
    if let Err(p) = handle.join() {
        if let Err(e) = &outcome {
            eprintln!("bus side: {e:#}");
        }
        std::panic::resume_unwind(p);
    }
    outcome.unwrap();
    drop(pty._slave);
}

fn remote(id: u32, ext: bool, len: u8) -> CanFrame {
    CanFrame {
        id,
        flags: frame::RTR | if ext { frame::EXT } else { 0 },
        len,
        data: [0; 64],
    }
}

#[tokio::test]
async fn configures_adapter_and_carries_frames_both_ways() {
    // Sent by the bus, with the SLCAN text the Lawicel protocol prescribes for each.
    let to_send: Vec<(CanFrame, &str)> = vec![
        (
            CanFrame::data_frame(0x123, false, &[0xDE, 0xAD, 0xBE, 0xEF]),
            "t1234DEADBEEF\r",
        ),
        (
            CanFrame::data_frame(0x18FF_50E5, true, &[1, 2, 3, 4, 5, 6, 7, 8]),
            "T18FF50E580102030405060708\r",
        ),
        (remote(0x7FF, false, 2), "r7FF2\r"),
        (remote(0x1234_5678, true, 0), "R123456780\r"),
        (CanFrame::data_frame(0x000, false, &[]), "t0000\r"),
    ];
    let expected_tx: Vec<String> = to_send.iter().map(|(_, s)| s.to_string()).collect();

    // Received from the bus, stamped by the adapter's 60 s counter: two wraps past 0xEA5F.
    let incoming: Vec<(CanFrame, i64)> = vec![
        (CanFrame::data_frame(0x100, false, &[0x11, 0x33]), 0), // t10021133 EA50 = 59 984 ms
        (CanFrame::data_frame(0x18FF_50E5, true, &[1, 2, 3, 4, 5, 6, 7, 8]), 21), // 0005: wrapped
        (remote(0x7FF, false, 2), 32),                          // 0010
        (remote(0x1234_5678, true, 0), 30_016),                 // 7530 = 30 000
        (CanFrame::data_frame(0x000, false, &[]), 60_015),      // EA5F = 59 999
        (CanFrame::data_frame(0x001, false, &[0xAA]), 60_016),  // 0000: wrapped again
        (CanFrame::data_frame(0x1FFF_FFFF, true, &[]), 60_272), // 0100 = 256
    ];
    let want = incoming.clone();

    with_adapter(
        move |a| {
            a.expect("C\r");
            a.write(b"\r");
            a.expect("S5\r");
            a.write(b"\r");
            a.expect("Z1\r");
            a.write(b"\r");
            a.expect("O\r");
            a.write(b"\r");
            for (i, line) in expected_tx.iter().enumerate() {
                a.expect(line);
                // Acknowledge the way different firmwares do: z / Z / bare CR.
                a.write(match (i % 3, line.as_bytes()[0]) {
                    (2, _) => b"\r",
                    (_, b't' | b'r') => b"z\r",
                    _ => b"Z\r",
                });
            }
            a.write(b"t10021133EA50\r");
            // One line split across two writes, with a status reply and an ack in between lines.
            a.write(b"T18FF50E5801020");
            thread::sleep(Duration::from_millis(50));
            a.write(b"30405060708");
            a.write(b"0005\rz\rF00\r");
            a.write(b"r7FF20010\rR1234567807530\rt0000EA5F\rt0011AA0000\rT1FFFFFFF00100\r");
            a.expect("C\r");
        },
        |path| async move {
            let mut bus = timeout(WAIT, SlcanBus::open(&path, 250_000, 115_200)).await??;
            assert!(bus.adapter_timestamps());
            for (f, _) in &to_send {
                timeout(WAIT, bus.send(f)).await??;
            }
            let mut got: Vec<Received> = Vec::new();
            for _ in 0..want.len() {
                got.push(timeout(WAIT, bus.recv()).await??);
            }
            let t0 = got[0].t_ns;
            // Anchored to host time at the first frame.
            assert!(
                (now_ns() - t0).abs() < 10_000 * MS,
                "first frame at {t0}, host now {}",
                now_ns()
            );
            for (r, (f, dt_ms)) in got.iter().zip(&want) {
                assert_eq!(&r.frame, f);
                assert_eq!(r.t_ns - t0, dt_ms * MS, "time of {f:?}");
            }
            assert!(got.windows(2).all(|w| w[1].t_ns >= w[0].t_ns));
            assert_eq!(bus.stats().bad_lines, 0);
            assert_eq!(bus.stats().tx_errors, 0);
            drop(bus); // must send `C`
            Ok(())
        },
    )
    .await;
}

#[tokio::test]
async fn bel_reply_to_open_gives_clear_error() {
    with_adapter(
        |a| {
            for cmd in ["C\r", "S6\r", "Z1\r"] {
                a.expect(cmd);
                a.write(b"\r");
            }
            a.expect("O\r");
            a.write(&[0x07]);
            a.expect("C\r");
        },
        |path| async move {
            let e = timeout(WAIT, SlcanBus::open(&path, 500_000, 115_200))
                .await?
                .unwrap_err();
            let msg = format!("{e:#}");
            assert!(
                msg.contains("refused to open the CAN channel") && msg.contains("`O`"),
                "{msg}"
            );
            assert!(msg.contains(&path), "{msg}");
            Ok(())
        },
    )
    .await;
}

#[tokio::test]
async fn silent_close_and_refused_timestamps_are_tolerated() {
    with_adapter(
        |a| {
            // A freshly powered adapter that ignores `C` and has no timestamp support.
            a.expect("C\r");
            a.expect("S8\r");
            a.write(b"\r");
            a.expect("Z1\r");
            a.write(&[0x07]);
            a.expect("O\r");
            a.write(b"\r");
            a.write(b"t1230\r");
            a.expect("C\r");
        },
        |path| async move {
            let before = now_ns();
            let mut bus = timeout(WAIT, SlcanBus::open(&path, 1_000_000, 115_200)).await??;
            assert!(!bus.adapter_timestamps());
            let r = timeout(WAIT, bus.recv()).await??;
            assert_eq!(r.frame, CanFrame::data_frame(0x123, false, &[]));
            assert!(
                r.t_ns >= before && r.t_ns <= now_ns() + MS,
                "host time expected: {}",
                r.t_ns
            );
            Ok(())
        },
    )
    .await;
}

#[tokio::test]
async fn bel_after_a_transmit_fails_the_next_send() {
    with_adapter(
        |a| {
            for cmd in ["C\r", "S5\r", "Z1\r", "O\r"] {
                a.expect(cmd);
                a.write(b"\r");
            }
            a.expect("t0011FF\r");
            a.write(&[0x07]);
            a.expect("t0021FF\r");
            a.write(b"z\r");
            a.expect("C\r");
        },
        |path| async move {
            let mut bus = timeout(WAIT, SlcanBus::open(&path, 250_000, 115_200)).await??;
            // The BEL may already be in when the first send drains its input, or only by the
            // second: exactly one of them fails, and the frames still go out.
            let first = bus.send(&CanFrame::data_frame(1, false, &[0xFF])).await;
            tokio::time::sleep(Duration::from_millis(200)).await;
            let second = bus.send(&CanFrame::data_frame(2, false, &[0xFF])).await;
            let errors: Vec<String> = [first, second]
                .into_iter()
                .filter_map(|r| r.err())
                .map(|e| format!("{e:#}"))
                .collect();
            assert_eq!(errors.len(), 1, "{errors:?}");
            assert!(errors[0].contains("BEL"), "{}", errors[0]);
            assert_eq!(bus.stats().tx_errors, 1);
            Ok(())
        },
    )
    .await;
}

#[tokio::test]
async fn unknown_bit_rate_and_missing_port_are_errors() {
    let e = SlcanBus::open("/dev/null", 750_000, 115_200).await.unwrap_err();
    assert!(format!("{e:#}").contains("800k"), "{e:#}");
    let e = SlcanBus::open("/dev/shovel-no-such-tty", 250_000, 115_200)
        .await
        .unwrap_err();
    assert!(format!("{e:#}").contains("/dev/shovel-no-such-tty"), "{e:#}");
}
