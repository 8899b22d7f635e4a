//! The socketcand ASCII protocol (raw mode), as socketcand and python-can's `socketcand` interface
//! speak it: every message is `< … >`; the server greets with `< hi >`, the client opens a bus with
//! `< open NAME >` and switches to raw mode with `< rawmode >`; frames travel as
//! `< frame ID SEC.USEC DATAHEX >` (server → client) and `< send ID LEN B B … >` (client → server,
//! bytes in unpadded hex).

use crate::frame::{CanFrame, EXT};
use std::fmt::Write as _;

/// One protocol message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Msg {
    /// Server greeting.
    Hi,
    /// Positive reply.
    Ok,
    /// Client opens a bus.
    Open(String),
    /// Client asks for raw mode.
    RawMode,
    /// Client sends a frame.
    Send(CanFrame),
    /// Server delivers a frame with its bus time.
    Frame {
        /// Bus time, nanoseconds since the epoch (microsecond resolution on the wire).
        t_ns: i64,
        /// The frame.
        frame: CanFrame,
    },
    /// Server reports an error frame or an error reply (raw text).
    Error(String),
    /// Anything else, kept as text (`echo`, `bcmmode`, …), answered with an error by our hub.
    Other(String),
}

/// Why a message could not be parsed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    /// Not enclosed in `< … >`.
    #[error("message `{0}` is not enclosed in `< >`")]
    Framing(String),
    /// A field could not be read.
    #[error("message `{msg}`: {what}")]
    Field {
        /// The message text.
        msg: String,
        /// What was wrong.
        what: &'static str,
    },
}

/// A hex number of ASCII hex digits only (`from_str_radix` alone takes a leading `+`).
fn hex(tok: &str) -> Option<u32> {
    if tok.is_empty() || tok.len() > 8 || !tok.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    u32::from_str_radix(tok, 16).ok()
}

fn parse_id(tok: &str) -> Option<(u32, bool)> {
    let ext = match tok.len() {
        1..=3 => false,
        8 => true,
        _ => return None,
    };
    let id = hex(tok)?;
    if (ext && id > 0x1FFF_FFFF) || (!ext && id > 0x7FF) {
        return None;
    }
    Some((id, ext))
}

/// Parses one message, `<` to `>` inclusive.
pub fn parse(msg: &str) -> Result<Msg, ParseError> {
    let inner = msg
        .strip_prefix('<')
        .and_then(|m| m.strip_suffix('>'))
        .ok_or_else(|| ParseError::Framing(msg.to_string()))?;
    let field = |what| ParseError::Field {
        msg: msg.to_string(),
        what,
    };
    let mut toks = inner.split_ascii_whitespace();
    let Some(cmd) = toks.next() else {
        return Err(field("empty message"));
    };
    Ok(match cmd {
        "hi" => Msg::Hi,
        "ok" => Msg::Ok,
        "rawmode" => Msg::RawMode,
        "open" => Msg::Open(toks.next().ok_or_else(|| field("open without a bus name"))?.to_string()),
        "send" => {
            let (id, ext) = toks.next().and_then(parse_id).ok_or_else(|| field("bad id"))?;
            let len = toks
                .next()
                .and_then(hex)
                .filter(|&l| l <= 8)
                .map(|l| l as u8)
                .ok_or_else(|| field("bad length"))?;
            let mut data = [0u8; 8];
            for slot in data.iter_mut().take(usize::from(len)) {
                *slot = toks
                    .next()
                    .filter(|t| t.len() <= 2)
                    .and_then(hex)
                    .map(|b| b as u8)
                    .ok_or_else(|| field("bad or missing data byte"))?;
            }
            if toks.next().is_some() {
                return Err(field("more data bytes than the length"));
            }
            Msg::Send(CanFrame::data_frame(id, ext, &data[..usize::from(len)]))
        }
        "frame" => {
            let (id, ext) = toks.next().and_then(parse_id).ok_or_else(|| field("bad id"))?;
            let t_ns = toks.next().and_then(parse_time).ok_or_else(|| field("bad time"))?;
            let digits = toks.next().unwrap_or("");
            // ASCII only, so the byte slicing below stays on character boundaries.
            if digits.len() % 2 != 0
                || digits.len() > 16
                || !digits.bytes().all(|b| b.is_ascii_hexdigit())
                || toks.next().is_some()
            {
                return Err(field("bad data"));
            }
            let mut data = [0u8; 8];
            for (i, slot) in data.iter_mut().enumerate().take(digits.len() / 2) {
                *slot = hex(&digits[2 * i..2 * i + 2]).ok_or_else(|| field("bad data"))? as u8;
            }
            Msg::Frame {
                t_ns,
                frame: CanFrame::data_frame(id, ext, &data[..digits.len() / 2]),
            }
        }
        "error" => Msg::Error(inner.trim().to_string()),
        _ => Msg::Other(inner.trim().to_string()),
    })
}

fn parse_time(tok: &str) -> Option<i64> {
    let (s, f) = tok.split_once('.').unwrap_or((tok, ""));
    if s.is_empty() || f.len() > 9 || !s.bytes().all(|b| b.is_ascii_digit()) || !f.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let sec: i64 = s.parse().ok()?;
    let mut frac: i64 = if f.is_empty() { 0 } else { f.parse().ok()? };
    for _ in f.len()..9 {
        frac *= 10;
    }
    sec.checked_mul(1_000_000_000)?.checked_add(frac)
}

fn push_id(out: &mut String, f: &CanFrame) {
    if f.flags & EXT != 0 {
        let _ = write!(out, "{:08X}", f.id & 0x1FFF_FFFF);
    } else {
        let _ = write!(out, "{:03X}", f.id & 0x7FF);
    }
}

/// Appends `< frame … >` for a frame at bus time `t_ns` (microseconds on the wire, as socketcand).
pub fn write_frame(out: &mut String, t_ns: i64, f: &CanFrame) {
    out.push_str("< frame ");
    push_id(out, f);
    let us = t_ns.div_euclid(1000);
    let _ = write!(out, " {}.{:06} ", us.div_euclid(1_000_000), us.rem_euclid(1_000_000));
    for b in f.payload() {
        let _ = write!(out, "{b:02X}");
    }
    // An empty payload still leaves the separator so python-can's split finds an empty data field.
    out.push_str(" >");
}

/// Appends `< send … >` for a frame.
pub fn write_send(out: &mut String, f: &CanFrame) {
    out.push_str("< send ");
    push_id(out, f);
    let _ = write!(out, " {:X}", f.len.min(8));
    for b in f.payload().iter().take(8) {
        let _ = write!(out, " {b:x}");
    }
    out.push_str(" >");
}

/// Splits a byte stream into `< … >` messages; keeps a partial message for the next read.
#[derive(Default, Debug)]
pub struct Splitter {
    buf: Vec<u8>,
}

/// Longest message accepted before the stream is declared garbage.
pub const MAX_MSG: usize = 256;

impl Splitter {
    /// Feeds bytes; calls `f` with each complete message (or an error for garbage).
    pub fn feed(&mut self, bytes: &[u8], mut f: impl FnMut(Result<&str, ParseError>)) {
        self.buf.extend_from_slice(bytes);
        let mut start = 0;
        loop {
            let rest = &self.buf[start..];
            let Some(open) = rest.iter().position(|&b| b == b'<') else {
                if rest.iter().any(|b| !b.is_ascii_whitespace()) {
                    f(Err(ParseError::Framing(String::from_utf8_lossy(rest).into_owned())));
                }
                start = self.buf.len();
                break;
            };
            if rest[..open].iter().any(|b| !b.is_ascii_whitespace()) {
                f(Err(ParseError::Framing(
                    String::from_utf8_lossy(&rest[..open]).into_owned(),
                )));
            }
            let Some(close) = rest[open..].iter().position(|&b| b == b'>') else {
                if rest.len() - open > MAX_MSG {
                    f(Err(ParseError::Framing("message longer than 256 bytes".into())));
                    start = self.buf.len();
                } else {
                    start += open;
                }
                break;
            };
            let msg = &rest[open..open + close + 1];
            match std::str::from_utf8(msg) {
                Ok(s) => f(Ok(s)),
                Err(_) => f(Err(ParseError::Framing("non-ASCII bytes".into()))),
            }
            start += open + close + 1;
        }
        self.buf.drain(..start);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn parses_python_can_send_and_our_frame() {
        // The exact text python-can's socketcand interface sends.
        let m = parse("< send 18FF1081 3 a 1f 0 >").unwrap();
        assert_eq!(m, Msg::Send(CanFrame::data_frame(0x18FF1081, true, &[0x0a, 0x1f, 0])));
        let f = CanFrame::data_frame(0x123, false, &[0xDE, 0xAD]);
        let mut s = String::new();
        write_frame(&mut s, 12_000_250_999, &f);
        assert_eq!(s, "< frame 123 12.000250 DEAD >");
        assert_eq!(
            parse(&s).unwrap(),
            Msg::Frame {
                t_ns: 12_000_250_000,
                frame: f
            }
        );
        let mut s = String::new();
        write_send(&mut s, &f);
        assert_eq!(s, "< send 123 2 de ad >");
    }

    #[test]
    fn empty_payload_keeps_the_data_field() {
        let mut s = String::new();
        write_frame(&mut s, 1_000_000_000, &CanFrame::data_frame(0x7FF, false, &[]));
        assert_eq!(s, "< frame 7FF 1.000000  >");
        assert!(matches!(parse(&s).unwrap(), Msg::Frame { .. }));
    }

    #[test]
    fn rejects_bad_fields() {
        assert!(parse("< send 123 9 1 2 3 4 5 6 7 8 9 >").is_err());
        assert!(parse("< send 1234 1 0 >").is_err());
        assert!(parse("< send 123 2 1 >").is_err());
        assert!(parse("send 123 0").is_err());
        assert!(parse("< frame 123 x.5 00 >").is_err());
        // Multi-byte characters of even byte length used to panic on slicing.
        assert!(parse("< frame 123 1.0 €0 >").is_err());
        assert!(parse("< frame 123 1.0 é >").is_err());
        assert!(parse("< send +FF 1 0 >").is_err());
        assert!(parse("< send 123 1 +f >").is_err());
        assert!(parse("< send 123 +1 0 >").is_err());
    }

    #[test]
    fn splitter_handles_split_reads() {
        let mut sp = Splitter::default();
        let mut got = Vec::new();
        sp.feed(b"< hi >< op", |m| got.push(m.unwrap().to_string()));
        sp.feed(b"en can0 >", |m| got.push(m.unwrap().to_string()));
        assert_eq!(got, ["< hi >", "< open can0 >"]);
    }

    proptest! {
        #[test]
        fn never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let mut sp = Splitter::default();
            sp.feed(&bytes, |m| { if let Ok(s) = m { let _ = parse(s); } });
        }

        #[test]
        fn never_panics_on_frame_like_text(data in "\\PC{0,20}") {
            let _ = parse(&format!("< frame 123 1.0 {data} >"));
            let _ = parse(&format!("< send 123 2 {data} >"));
        }

        #[test]
        fn send_round_trips(id in 0u32..0x2000_0000, ext in any::<bool>(), data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let id = if ext { id } else { id & 0x7FF };
            let f = CanFrame::data_frame(id, ext, &data);
            let mut s = String::new();
            write_send(&mut s, &f);
            prop_assert_eq!(parse(&s).unwrap(), Msg::Send(f));
        }
    }
}
