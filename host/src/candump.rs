//! can-utils' compact log format (`candump -l`, canplayer input): one frame a line,
//! `(SEC.FRAC) IFACE FRAME[ DIR]`.
//!
//! The writer is strict (10-digit seconds, 6-digit fraction, upper-case hex: what candump writes and
//! what cantools and canplayer require); the reader accepts what candump, python-can and canplayer
//! produce (1–9 fraction digits, lower-case hex, dotted data, `R`/`T` suffix, `DROPCOUNT:` lines) and
//! rejects everything else with the reason.

use crate::frame::{self, CanFrame};
use std::fmt::Write as _;

/// Direction suffix (`candump -x`, python-can): received or transmitted by the logging host.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dir {
    /// ` R`
    Rx,
    /// ` T`
    Tx,
}

/// One parsed line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Line<'a> {
    /// A frame.
    Frame {
        /// Time, nanoseconds since the epoch (or since start for `candump -t z` logs).
        t_ns: i64,
        /// Interface name.
        iface: &'a str,
        /// The frame.
        frame: CanFrame,
        /// Direction, if written.
        dir: Option<Dir>,
    },
    /// `DROPCOUNT: dropped N CAN frame(s) on 'IFACE' socket (total drops M)`.
    DropCount {
        /// Frames dropped by the kernel since the previous report.
        dropped: u64,
    },
    /// An empty line.
    Blank,
}

/// Why a line could not be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    /// Not `(SEC.FRAC)`.
    #[error("timestamp is not `(SECONDS.FRACTION)` with 1–9 fraction digits")]
    Timestamp,
    /// No interface field.
    #[error("missing interface name")]
    Iface,
    /// The id is not 3 or 8 hex digits, or out of range.
    #[error("CAN id must be 3 hex digits (11-bit, ≤ 7FF) or 8 hex digits (29-bit)")]
    Id,
    /// No `#` after the id.
    #[error("missing `#` between id and data")]
    Separator,
    /// Data is not hex pairs, too long, or an invalid FD length.
    #[error("data must be hex byte pairs (at most 8 classic, 64 FD, valid FD length)")]
    Data,
    /// Remote-frame length not 0–8.
    #[error("remote frame length must be 0–8")]
    RemoteLen,
    /// Something after the frame other than ` R` or ` T`.
    #[error("unexpected text after the frame (only ` R` or ` T` may follow)")]
    Trailing,
    /// A line that is neither a frame nor a DROPCOUNT report.
    #[error("not a candump log line (it should start with `(`)")]
    NotALogLine,
}

#[inline]
fn hex_val(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'A'..=b'F' => Some(b - b'A' + 10),
        b'a'..=b'f' => Some(b - b'a' + 10),
        _ => None,
    }
}

#[inline]
fn parse_hex_u32(s: &[u8]) -> Option<u32> {
    let mut v: u32 = 0;
    for &b in s {
        v = (v << 4) | u32::from(hex_val(b)?);
    }
    Some(v)
}

#[inline]
fn parse_dec(s: &[u8]) -> Option<i64> {
    if s.is_empty() || s.len() > 18 {
        return None;
    }
    let mut v: i64 = 0;
    for &b in s {
        if !b.is_ascii_digit() {
            return None;
        }
        v = v * 10 + i64::from(b - b'0');
    }
    Some(v)
}

const POW10: [i64; 10] = [
    1_000_000_000,
    100_000_000,
    10_000_000,
    1_000_000,
    100_000,
    10_000,
    1000,
    100,
    10,
    1,
];

/// Parses one line (without its newline; a trailing `\r` is tolerated).
pub fn parse_line(line: &str) -> Result<Line<'_>, LineError> {
    let b = line.as_bytes();
    let b = b.strip_suffix(b"\r").unwrap_or(b);
    if b.iter().all(|c| c.is_ascii_whitespace()) {
        return Ok(Line::Blank);
    }
    if b[0] != b'(' {
        return parse_dropcount(line).ok_or(LineError::NotALogLine);
    }
    let close = b.iter().position(|&c| c == b')').ok_or(LineError::Timestamp)?;
    let ts = &b[1..close];
    let dot = ts.iter().position(|&c| c == b'.').ok_or(LineError::Timestamp)?;
    let sec = parse_dec(&ts[..dot]).ok_or(LineError::Timestamp)?;
    let frac_s = &ts[dot + 1..];
    if frac_s.is_empty() || frac_s.len() > 9 {
        return Err(LineError::Timestamp);
    }
    let frac = parse_dec(frac_s).ok_or(LineError::Timestamp)? * POW10[frac_s.len()];
    let t_ns = sec
        .checked_mul(1_000_000_000)
        .and_then(|ns| ns.checked_add(frac))
        .ok_or(LineError::Timestamp)?;

    let rest = &b[close + 1..];
    if rest.first() != Some(&b' ') {
        return Err(LineError::Iface);
    }
    let rest = &rest[1..];
    let sp = rest.iter().position(|&c| c == b' ').ok_or(LineError::Iface)?;
    if sp == 0 {
        return Err(LineError::Iface);
    }
    // Safe: `line` is str and we split at ASCII bytes.
    let iface = &line[close + 2..close + 2 + sp];
    let rest = &rest[sp + 1..];
    let (fr, dir) = match rest.iter().position(|&c| c == b' ') {
        None => (rest, None),
        Some(i) => {
            let d = match &rest[i + 1..] {
                b"R" => Dir::Rx,
                b"T" => Dir::Tx,
                _ => return Err(LineError::Trailing),
            };
            (&rest[..i], Some(d))
        }
    };
    let frame = parse_frame(fr)?;
    Ok(Line::Frame {
        t_ns,
        iface,
        frame,
        dir,
    })
}

fn parse_dropcount(line: &str) -> Option<Line<'_>> {
    let rest = line.strip_prefix("DROPCOUNT: dropped ")?;
    let n = rest.split_ascii_whitespace().next()?;
    Some(Line::DropCount {
        dropped: n.parse().ok()?,
    })
}

/// Parses the `ID#DATA` part.
pub fn parse_frame(fr: &[u8]) -> Result<CanFrame, LineError> {
    let hash = fr.iter().position(|&c| c == b'#').ok_or(LineError::Separator)?;
    let id_s = &fr[..hash];
    let mut f = CanFrame {
        id: 0,
        flags: 0,
        len: 0,
        data: [0; 64],
    };
    let raw = parse_hex_u32(id_s).ok_or(LineError::Id)?;
    match id_s.len() {
        3 if raw <= 0x7FF => f.id = raw,
        8 => {
            if raw & 0x2000_0000 != 0 {
                f.flags |= frame::ERR | frame::EXT;
                f.id = raw & 0x1FFF_FFFF;
            } else if raw > 0x1FFF_FFFF {
                return Err(LineError::Id);
            } else {
                f.flags |= frame::EXT;
                f.id = raw;
            }
        }
        _ => return Err(LineError::Id),
    }
    let mut d = &fr[hash + 1..];
    let max = if d.first() == Some(&b'#') {
        // FD: one flags nibble after `##`.
        let fl = d.get(1).copied().and_then(hex_val).ok_or(LineError::Data)?;
        f.flags |= frame::FD;
        if fl & 1 != 0 {
            f.flags |= frame::BRS;
        }
        if fl & 2 != 0 {
            f.flags |= frame::ESI;
        }
        d = &d[2..];
        64
    } else if matches!(d.first(), Some(b'R' | b'r')) {
        if f.flags & frame::ERR != 0 {
            return Err(LineError::Data);
        }
        f.flags |= frame::RTR;
        f.len = match &d[1..] {
            [] => 0,
            [c @ b'0'..=b'8'] => c - b'0',
            _ => return Err(LineError::RemoteLen),
        };
        return Ok(f);
    } else {
        8
    };
    let mut n = 0usize;
    let mut i = 0usize;
    while i < d.len() {
        if d[i] == b'.' {
            i += 1;
            continue;
        }
        if d[i] == b'_' && f.flags & frame::FD == 0 && n == 8 {
            // `_X`: raw DLC 9..F of an 8-byte classic frame; the payload is what matters here.
            let ok = d.len() == i + 2 && hex_val(d[i + 1]).is_some_and(|v| v > 8);
            return if ok { Ok(f) } else { Err(LineError::Data) };
        }
        if i + 1 >= d.len() || n >= max {
            return Err(LineError::Data);
        }
        let hi = hex_val(d[i]).ok_or(LineError::Data)?;
        let lo = hex_val(d[i + 1]).ok_or(LineError::Data)?;
        f.data[n] = (hi << 4) | lo;
        n += 1;
        f.len = n as u8;
        i += 2;
    }
    if f.flags & frame::FD != 0 && !frame::is_valid_fd_len(n) {
        return Err(LineError::Data);
    }
    Ok(f)
}

/// Appends a line (with `\n`) in the strict candump format.
pub fn write_line(out: &mut String, t_ns: i64, iface: &str, f: &CanFrame, dir: Option<Dir>) {
    let us = t_ns.div_euclid(1000);
    let _ = write!(
        out,
        "({:010}.{:06}) {} ",
        us.div_euclid(1_000_000),
        us.rem_euclid(1_000_000),
        iface
    );
    write_frame(out, f);
    match dir {
        Some(Dir::Rx) => out.push_str(" R"),
        Some(Dir::Tx) => out.push_str(" T"),
        None => {}
    }
    out.push('\n');
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// Appends `ID#DATA` in candump's upper-case form.
pub fn write_frame(out: &mut String, f: &CanFrame) {
    if f.flags & frame::ERR != 0 {
        let _ = write!(out, "{:08X}", f.id | 0x2000_0000);
    } else if f.flags & frame::EXT != 0 {
        let _ = write!(out, "{:08X}", f.id);
    } else {
        let _ = write!(out, "{:03X}", f.id);
    }
    out.push('#');
    if f.flags & frame::RTR != 0 {
        out.push('R');
        if f.len > 0 {
            let _ = write!(out, "{}", f.len);
        }
        return;
    }
    if f.flags & frame::FD != 0 {
        out.push('#');
        let fl = (f.flags & frame::BRS != 0) as usize | (((f.flags & frame::ESI != 0) as usize) << 1);
        out.push(HEX[fl] as char);
    }
    for &b in f.payload() {
        out.push(HEX[usize::from(b >> 4)] as char);
        out.push(HEX[usize::from(b & 15)] as char);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn reads_the_conventions_examples() {
        let Line::Frame {
            t_ns,
            iface,
            frame,
            dir,
        } = parse_line("(1735270496.916858) can0 18FF2A81#0700C7CFFF000000").unwrap()
        else {
            panic!()
        };
        assert_eq!((t_ns, iface, dir), (1_735_270_496_916_858_000, "can0", None));
        assert_eq!(
            frame,
            CanFrame::data_frame(0x18FF2A81, true, &[7, 0, 0xC7, 0xCF, 0xFF, 0, 0, 0])
        );
        let Line::Frame { frame, .. } = parse_line("(1735270496.926858) can0 123#R4").unwrap() else {
            panic!()
        };
        assert_eq!((frame.flags, frame.len), (frame::RTR, 4));
        let Line::Frame { frame, .. } = parse_line("(1735270496.936858) can0 120##3112233445566778899AABBCC").unwrap()
        else {
            panic!()
        };
        assert_eq!((frame.len, frame.flags), (12, frame::FD | frame::BRS | frame::ESI));
        let Line::Frame { frame, .. } = parse_line("(1735270496.946858) can0 20000080#0000000000000000").unwrap()
        else {
            panic!()
        };
        assert_eq!((frame.id, frame.flags & frame::ERR), (0x80, frame::ERR));
        let Line::Frame { dir, .. } = parse_line("(1.500000) vcan0 18FF2A81#0102 R").unwrap() else {
            panic!()
        };
        assert_eq!(dir, Some(Dir::Rx));
        assert_eq!(
            parse_line("DROPCOUNT: dropped 3 CAN frame(s) on 'can0' socket (total drops 7)").unwrap(),
            Line::DropCount { dropped: 3 }
        );
        let Line::Frame { t_ns, .. } = parse_line("(0000000001.000000001) can0 123#").unwrap() else {
            panic!()
        };
        assert_eq!(t_ns, 1_000_000_001);
    }

    #[test]
    fn rejects_malformed_lines_with_the_reason() {
        assert_eq!(parse_line("(1.5 can0 123#00"), Err(LineError::Timestamp));
        // Seconds that fit in ns but not with their fraction added.
        assert_eq!(
            parse_line("(9223372036.999999999) can0 123#"),
            Err(LineError::Timestamp)
        );
        assert_eq!(parse_line("(1.5) can0 1234#00"), Err(LineError::Id));
        assert_eq!(parse_line("(1.5) can0 800#00"), Err(LineError::Id));
        assert_eq!(parse_line("(1.5) can0 123#0"), Err(LineError::Data));
        assert_eq!(parse_line("(1.5) can0 123#001122334455667788"), Err(LineError::Data));
        assert_eq!(parse_line("(1.5) can0 123"), Err(LineError::Separator));
        assert_eq!(parse_line("(1.5) can0 123#00 X"), Err(LineError::Trailing));
        assert_eq!(parse_line("# a comment"), Err(LineError::NotALogLine));
        assert_eq!(parse_line("(1.5) can0 123##1001122334455667788"), Err(LineError::Data));
    }

    #[test]
    fn writes_what_candump_writes() {
        let mut s = String::new();
        write_line(
            &mut s,
            1_735_270_496_916_858_123,
            "can0",
            &CanFrame::data_frame(0x18FF2A81, true, &[7, 0xAB]),
            None,
        );
        write_line(
            &mut s,
            5_000,
            "can0",
            &CanFrame::data_frame(0x7, false, &[]),
            Some(Dir::Tx),
        );
        assert_eq!(
            s,
            "(1735270496.916858) can0 18FF2A81#07AB\n(0000000000.000005) can0 007# T\n"
        );
    }

    fn arb_frame() -> impl Strategy<Value = CanFrame> {
        (
            any::<u32>(),
            0u8..4,
            proptest::collection::vec(any::<u8>(), 0..=8),
            0u8..=8,
        )
            .prop_map(|(id, kind, data, rl)| match kind {
                0 => CanFrame::data_frame(id & 0x7FF, false, &data),
                1 => CanFrame::data_frame(id & 0x1FFF_FFFF, true, &data),
                2 => CanFrame {
                    id: id & 0x7FF,
                    flags: frame::RTR,
                    len: rl,
                    data: [0; 64],
                },
                _ => {
                    let mut f = CanFrame::data_frame(id & 0x1FFF_FFFF, true, &data);
                    f.flags |= frame::ERR;
                    f
                }
            })
    }

    proptest! {
        #[test]
        fn never_panics_on_any_text(s in "\\PC{0,80}") {
            let _ = parse_line(&s);
        }

        #[test]
        fn never_panics_on_log_like_text(s in "\\([0-9.]{0,22}\\) [a-z0-9]{0,5} [0-9A-Fa-f#Rr._]{0,40}( [RTX])?") {
            let _ = parse_line(&s);
        }

        #[test]
        fn round_trips(t in 0i64..4_000_000_000_000_000, f in arb_frame()) {
            let mut s = String::new();
            let t = t / 1000 * 1000;
            write_line(&mut s, t, "can0", &f, None);
            let got = parse_line(s.trim_end_matches('\n')).unwrap();
            prop_assert_eq!(got, Line::Frame { t_ns: t, iface: "can0", frame: f, dir: None });
        }
    }
}
