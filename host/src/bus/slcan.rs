//! Lawicel SLCAN ("serial-line CAN") adapters: a pure codec, a receive-timestamp unwrapper and
//! [`SlcanBus`], a [`CanBus`] over a serial port.
//!
//! The protocol (Lawicel CAN232/CANUSB manuals; CanHacker protocol text): every command and every
//! frame is ASCII ended by CR. The adapter answers a command with CR (OK) or BEL (0x07, error);
//! some Lawicel-compatible firmwares answer a transmitted frame with `z` CR (`t`/`r`) or `Z` CR
//! (`T`/`R`) instead, so all three count as an acknowledgement. Frames use one letter each way:
//!
//! | line | frame |
//! |---|---|
//! | `tIIIL` + `DD`×L | 11-bit data frame, L = 0–8 |
//! | `TIIIIIIIIL` + `DD`×L | 29-bit data frame |
//! | `rIIIL` | 11-bit remote frame requesting L bytes |
//! | `RIIIIIIIIL` | 29-bit remote frame |
//!
//! With `Z1` the adapter appends four hex digits to each *received* frame: a millisecond counter
//! 0x0000–0xEA5F that wraps every 60 000 ms. [`TimestampUnwrapper`] turns it into a monotonic
//! time anchored to the host clock.
//!
//! [`SlcanBus::open`] configures the adapter the way `slcand -o -c -s<n>` does (`C`, `S<n>`) and
//! additionally asks for timestamps (`Z1`) before opening the channel (`O`).

use crate::bus::{now_ns, CanBus, Received};
use crate::frame::{self, CanFrame};
use anyhow::{bail, Context, Result};
use std::collections::VecDeque;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPortBuilderExt, SerialStream};

/// Carriage return: ends every command and frame line; on its own it is the adapter's "OK".
pub const CR: u8 = b'\r';
/// Bell: the adapter's "error" reply (sent instead of CR).
pub const BEL: u8 = 0x07;

/// Period of the `Z1` receive timestamp in milliseconds: the counter runs 0x0000–0xEA5F.
pub const TIMESTAMP_PERIOD_MS: u16 = 60_000;

/// Bit rates selected by `S0`…`S8`, in bit/s; the index is the digit after `S`.
///
/// This is the Lawicel table, which the Linux kernel (`slcan_bitrate_const`) and can-utils
/// `slcand` share: **S7 is 800 kbit/s**. python-can's `slcan` interface maps 750 000 bit/s to
/// `S7` (`can/interfaces/slcan.py`, `_BITRATES`); that is a python-can quirk, not the protocol,
/// so 750 000 bit/s is rejected here rather than silently run at 800 kbit/s.
pub const BITRATES: [u32; 9] = [
    10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000,
];

/// Longest line the [`LineDecoder`] keeps; the longest valid one, an extended 8-byte data frame
/// with a timestamp, is 30 characters.
pub const MAX_LINE: usize = 64;

/// Why something could not be encoded to or decoded from SLCAN.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SlcanError {
    /// No `S<n>` code for this bit rate.
    #[error("{}", unsupported_bitrate_message(*.0))]
    UnsupportedBitrate(u32),
    /// The frame cannot be sent over SLCAN.
    #[error("SLCAN cannot carry this frame: {0}")]
    Unencodable(&'static str),
    /// A `t`/`T`/`r`/`R` line that is not a valid frame.
    #[error("malformed SLCAN frame `{line}`: {why}")]
    BadFrame {
        /// The line as received (escaped for printing).
        line: String,
        /// What is wrong with it.
        why: &'static str,
    },
    /// More than [`MAX_LINE`] bytes arrived without a CR.
    #[error("SLCAN line longer than {MAX_LINE} bytes without a CR")]
    LineTooLong,
}

fn unsupported_bitrate_message(bitrate: u32) -> String {
    let mut s = format!(
        "SLCAN has no standard bit-rate code for {bitrate} bit/s; S0–S8 are 10k, 20k, 50k, 100k, \
         125k, 250k, 500k, 800k and 1M bit/s"
    );
    if bitrate == 750_000 {
        s.push_str(" (python-can maps 750 kbit/s to S7, but S7 is 800 kbit/s on Lawicel adapters)");
    }
    s
}

/// The `S<n>` digit (0–8) for a CAN bit rate in bit/s.
pub fn bitrate_code(bitrate: u32) -> Result<u8, SlcanError> {
    BITRATES
        .iter()
        .position(|&b| b == bitrate)
        .map(|n| n as u8)
        .ok_or(SlcanError::UnsupportedBitrate(bitrate))
}

/// One message from the adapter.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Message {
    /// A bare CR: the last command succeeded.
    Ok,
    /// BEL: the last command failed.
    Error,
    /// `z` or `Z`: a transmitted frame was accepted.
    TxAck,
    /// A received frame.
    Frame(Decoded),
    /// Any other line (version, serial number, status flags, vendor extensions), without the CR.
    Other(Vec<u8>),
}

/// A received frame and its optional adapter timestamp.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decoded {
    /// The frame (classic; `RTR` frames carry the requested length in `len` and no data).
    pub frame: CanFrame,
    /// The `Z1` millisecond counter (0–59 999), if the line carried one.
    pub timestamp_ms: Option<u16>,
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

fn push_hex(out: &mut Vec<u8>, value: u32, digits: u32) {
    for i in (0..digits).rev() {
        out.push(HEX[((value >> (4 * i)) & 0xF) as usize]);
    }
}

fn hex_digit(c: u8) -> Option<u32> {
    match c {
        b'0'..=b'9' => Some(u32::from(c - b'0')),
        b'a'..=b'f' => Some(u32::from(c - b'a') + 10),
        b'A'..=b'F' => Some(u32::from(c - b'A') + 10),
        _ => None,
    }
}

/// Parses 1–8 hex digits (either case). `from_str_radix` would also accept a leading `+`.
fn parse_hex(s: &[u8]) -> Option<u32> {
    if s.is_empty() || s.len() > 8 {
        return None;
    }
    s.iter().try_fold(0u32, |acc, &c| Some((acc << 4) | hex_digit(c)?))
}

/// Encodes a classic frame as the SLCAN transmit command, CR included, with upper-case hex.
///
/// Fails for FD and error frames, more than 8 bytes, and identifiers that do not fit 11 bits
/// (standard) or 29 bits (extended).
pub fn encode_frame(f: &CanFrame) -> Result<Vec<u8>, SlcanError> {
    if let Some(why) = f.classic_problem() {
        return Err(SlcanError::Unencodable(why));
    }
    let ext = f.flags & frame::EXT != 0;
    let rtr = f.flags & frame::RTR != 0;
    let mut out = Vec::with_capacity(1 + 8 + 1 + 16 + 1);
    out.push(match (ext, rtr) {
        (false, false) => b't',
        (true, false) => b'T',
        (false, true) => b'r',
        (true, true) => b'R',
    });
    push_hex(&mut out, f.id, if ext { 8 } else { 3 });
    out.push(b'0' + f.len);
    if !rtr {
        for &b in &f.data[..usize::from(f.len)] {
            push_hex(&mut out, u32::from(b), 2);
        }
    }
    out.push(CR);
    Ok(out)
}

/// Decodes one line from the adapter, without its terminating CR.
///
/// An empty line is [`Message::Ok`], a lone BEL [`Message::Error`], `z`/`Z` [`Message::TxAck`],
/// `t`/`T`/`r`/`R` a frame (an error if malformed), anything else [`Message::Other`].
pub fn decode_line(line: &[u8]) -> Result<Message, SlcanError> {
    match line {
        [] => Ok(Message::Ok),
        [BEL] => Ok(Message::Error),
        [b'z'] | [b'Z'] => Ok(Message::TxAck),
        [b't' | b'T' | b'r' | b'R', ..] => decode_frame(line).map(Message::Frame),
        _ => Ok(Message::Other(line.to_vec())),
    }
}

/// Decodes a `t`/`T`/`r`/`R` frame line (without CR), with or without a 4-digit timestamp.
pub fn decode_frame(line: &[u8]) -> Result<Decoded, SlcanError> {
    let bad = |why| SlcanError::BadFrame {
        line: String::from_utf8_lossy(line).escape_debug().to_string(),
        why,
    };
    let (ext, rtr) = match line.first() {
        Some(b't') => (false, false),
        Some(b'T') => (true, false),
        Some(b'r') => (false, true),
        Some(b'R') => (true, true),
        _ => return Err(bad("does not start with t, T, r or R")),
    };
    let id_len = if ext { 8 } else { 3 };
    let id_hex = line
        .get(1..1 + id_len)
        .ok_or_else(|| bad("too short for the identifier"))?;
    let id = parse_hex(id_hex).ok_or_else(|| bad("identifier is not hex"))?;
    if (ext && id > 0x1FFF_FFFF) || (!ext && id > 0x7FF) {
        return Err(bad("identifier out of range"));
    }
    let len = match line.get(1 + id_len) {
        Some(&c @ b'0'..=b'8') => c - b'0',
        Some(_) => return Err(bad("length digit is not 0-8")),
        None => return Err(bad("no length digit")),
    };
    let mut f = CanFrame {
        id,
        flags: 0,
        len,
        data: [0; 64],
    };
    if ext {
        f.flags |= frame::EXT;
    }
    let mut pos = 2 + id_len;
    if rtr {
        f.flags |= frame::RTR;
    } else {
        for d in &mut f.data[..usize::from(len)] {
            let byte = line
                .get(pos..pos + 2)
                .ok_or_else(|| bad("fewer data bytes than the length digit says"))?;
            *d = parse_hex(byte).ok_or_else(|| bad("data is not hex"))? as u8;
            pos += 2;
        }
    }
    let timestamp_ms = match &line[pos..] {
        [] => None,
        ts if ts.len() == 4 => {
            let v = parse_hex(ts).ok_or_else(|| bad("timestamp is not hex"))?;
            if v >= u32::from(TIMESTAMP_PERIOD_MS) {
                return Err(bad("timestamp above 0xEA5F (59 999 ms)"));
            }
            Some(v as u16)
        }
        _ => return Err(bad("trailing characters (expected nothing or a 4-digit timestamp)")),
    };
    Ok(Decoded { frame: f, timestamp_ms })
}

/// Splits the adapter's byte stream into messages; bytes may arrive in any chunks.
///
/// CR ends a line; BEL is a complete reply by itself (it replaces the CR) and discards any
/// unterminated bytes before it; LF is ignored (some adapters send CR LF). Lines longer than
/// [`MAX_LINE`] are dropped with [`SlcanError::LineTooLong`], so memory stays bounded on noise.
#[derive(Debug, Default)]
pub struct LineDecoder {
    line: Vec<u8>,
    overflow: bool,
    out: VecDeque<Result<Message, SlcanError>>,
}

impl LineDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds received bytes; complete messages become available from [`Self::next_message`].
    pub fn push(&mut self, bytes: &[u8]) {
        for &b in bytes {
            match b {
                CR => {
                    let m = if self.overflow {
                        Err(SlcanError::LineTooLong)
                    } else {
                        decode_line(&self.line)
                    };
                    self.out.push_back(m);
                    self.line.clear();
                    self.overflow = false;
                }
                BEL => {
                    self.line.clear();
                    self.overflow = false;
                    self.out.push_back(Ok(Message::Error));
                }
                b'\n' => {}
                _ if self.line.len() < MAX_LINE => self.line.push(b),
                _ => self.overflow = true,
            }
        }
    }

    /// The next complete message, or `None` until more bytes arrive.
    pub fn next_message(&mut self) -> Option<Result<Message, SlcanError>> {
        self.out.pop_front()
    }

    /// Bytes of an unterminated line held so far.
    pub fn pending(&self) -> usize {
        self.line.len()
    }
}

/// Turns the wrapping `Z1` millisecond counter into a monotonic time on the host's time scale.
///
/// The first frame is anchored to its host receive time; later frames get that anchor plus the
/// adapter time elapsed since, in whole milliseconds. Between two frames the counter only gives
/// the elapsed time modulo 60 000 ms: a frame 61 s after the previous one looks exactly like one
/// 1 s after it. So the number of whole wraps is taken from the host: the one that brings the
/// adapter interval closest to the host interval between the two receive times (never negative).
/// That is right whenever the host's receive delays of two consecutive frames differ by less than
/// 30 s, however long the gap; for frames closer than 30 s it is simply the shortest step forward
/// on the counter. A reader that stalls more than 30 s between reading two frames (while the
/// serial buffer holds the second) would get one wrap too many.
///
/// The result follows the adapter's crystal, so it drifts from the host clock by the crystal's
/// error (about 0.36 s per hour at 100 ppm); it is not re-anchored.
#[derive(Clone, Debug, Default)]
pub struct TimestampUnwrapper {
    state: Option<UnwrapState>,
}

#[derive(Clone, Copy, Debug)]
struct UnwrapState {
    anchor_ns: i64,
    elapsed_ms: i64,
    last_counter: u16,
    last_host_ns: i64,
}

impl TimestampUnwrapper {
    /// An unwrapper that anchors at the next frame.
    pub fn new() -> Self {
        Self::default()
    }

    /// The time in ns (on the scale of `host_ns`) of a frame stamped `counter_ms` by the adapter
    /// and received by the host at `host_ns`. Never less than the previous result.
    pub fn timestamp_ns(&mut self, counter_ms: u16, host_ns: i64) -> i64 {
        let period = i64::from(TIMESTAMP_PERIOD_MS);
        let counter = counter_ms % TIMESTAMP_PERIOD_MS;
        let Some(s) = &mut self.state else {
            self.state = Some(UnwrapState {
                anchor_ns: host_ns,
                elapsed_ms: 0,
                last_counter: counter,
                last_host_ns: host_ns,
            });
            return host_ns;
        };
        // Shortest forward step on the counter, then whole wraps from the host interval, rounded.
        let step = (i64::from(counter) - i64::from(s.last_counter)).rem_euclid(period);
        let host_ms = host_ns.saturating_sub(s.last_host_ns) / 1_000_000;
        let wraps = (host_ms.saturating_sub(step).saturating_add(period / 2))
            .div_euclid(period)
            .max(0);
        s.elapsed_ms = s
            .elapsed_ms
            .saturating_add(step)
            .saturating_add(wraps.saturating_mul(period));
        s.last_counter = counter;
        s.last_host_ns = host_ns;
        s.anchor_ns.saturating_add(s.elapsed_ms.saturating_mul(1_000_000))
    }
}

/// Host receive time: a monotonic clock on the Unix-epoch scale, so a wall-clock step (NTP, a
/// user setting the date) cannot add a phantom timestamp wrap or reorder frames.
#[derive(Clone, Copy, Debug)]
struct HostClock {
    base: Instant,
    base_ns: i64,
}

impl HostClock {
    fn new() -> Self {
        HostClock {
            base: Instant::now(),
            base_ns: now_ns(),
        }
    }
    fn now(&self) -> i64 {
        let dt = i64::try_from(self.base.elapsed().as_nanos()).unwrap_or(i64::MAX);
        self.base_ns.saturating_add(dt)
    }
}

/// Counters of what [`SlcanBus`] skipped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SlcanStats {
    /// BEL replies received while the channel was open (any since the last [`CanBus::send`]
    /// returned fail the next one).
    pub tx_errors: u64,
    /// Lines that were not valid messages (noise, malformed frames); they are skipped.
    pub bad_lines: u64,
    /// Received frames dropped because more than [`SlcanBus::QUEUE_LIMIT`] were waiting while the
    /// caller only sent.
    pub dropped: u64,
}

/// How long `open` waits for the reply to `C`, which a closed adapter may not send (or answers
/// with BEL).
const CLOSE_REPLY_TIMEOUT: Duration = Duration::from_millis(300);
/// How long `open` waits for the replies to `S<n>`, `Z1` and `O`.
const REPLY_TIMEOUT: Duration = Duration::from_secs(1);

/// An SLCAN adapter on a serial port, open on the bus.
///
/// Frames are sent without waiting for the adapter's acknowledgement (as `slcand` and python-can
/// do, so throughput is not bound by the USB round trip); a BEL that comes back fails the `send`
/// that reads it (each `send` takes in what has arrived, so a send-only caller never lets the
/// adapter's output back up), which may be the one after the frame it answers. `recv` is cancel-safe: dropping its future loses no data. On drop, `C` is written
/// (if the port takes it without blocking) so the adapter leaves the bus.
#[derive(Debug)]
pub struct SlcanBus {
    port: SerialStream,
    path: String,
    decoder: LineDecoder,
    queue: VecDeque<Received>,
    clock: HostClock,
    unwrapper: TimestampUnwrapper,
    timestamps: bool,
    tx_error_pending: bool,
    stats: SlcanStats,
}

impl SlcanBus {
    /// Received frames kept while the caller only sends, before the oldest are dropped.
    pub const QUEUE_LIMIT: usize = 65_536;

    /// Opens the adapter at `path` (serial `baud` rate, 8N1) and puts it on the bus at `bitrate`
    /// bit/s: `C` (close; a missing or BEL reply is tolerated, a fresh adapter is already closed),
    /// `S<n>`, `Z1` (timestamps; if refused, frames get host receive times) and `O` (open), each
    /// but `C` requiring a CR reply within 1 s.
    pub async fn open(path: &str, bitrate: u32, baud: u32) -> Result<Self> {
        let code = bitrate_code(bitrate).with_context(|| format!("SLCAN adapter {path}"))?;
        let port = tokio_serial::new(path, baud)
            .open_native_async()
            .with_context(|| format!("opening serial port {path} at {baud} Bd for SLCAN"))?;
        let mut bus = SlcanBus {
            port,
            path: path.to_string(),
            decoder: LineDecoder::new(),
            queue: VecDeque::new(),
            clock: HostClock::new(),
            unwrapper: TimestampUnwrapper::new(),
            timestamps: false,
            tx_error_pending: false,
            stats: SlcanStats::default(),
        };
        // Whatever the adapter said before we came is not a reply to us.
        bus.drain_available(false)?;
        bus.decoder = LineDecoder::new();
        bus.write(b"C\r").await?;
        bus.await_reply(CLOSE_REPLY_TIMEOUT).await?;
        let s_cmd = [b'S', b'0' + code, CR];
        match bus.await_command(&s_cmd).await? {
            Some(true) => {}
            Some(false) => {
                bail!("SLCAN adapter on {path} refused bit rate {bitrate} bit/s: it answered BEL to `S{code}`")
            }
            None => bail!(
                "SLCAN adapter on {path} did not answer `S{code}` within {} ms \
                 (is it an SLCAN adapter, and is {baud} Bd its serial rate?)",
                REPLY_TIMEOUT.as_millis()
            ),
        }
        match bus.await_command(b"Z1\r").await? {
            Some(ok) => bus.timestamps = ok,
            None => bail!(
                "SLCAN adapter on {path} did not answer `Z1` within {} ms",
                REPLY_TIMEOUT.as_millis()
            ),
        }
        match bus.await_command(b"O\r").await? {
            Some(true) => {}
            Some(false) => bail!(
                "SLCAN adapter on {path} refused to open the CAN channel: it answered BEL (error) \
                 to `O` (bus off, or a channel already open elsewhere?)"
            ),
            None => bail!(
                "SLCAN adapter on {path} did not answer `O` within {} ms",
                REPLY_TIMEOUT.as_millis()
            ),
        }
        // Frames that came in the same read as the reply to `O` are the first of the session.
        let now = bus.clock.now();
        bus.ingest(now);
        Ok(bus)
    }

    /// The serial device path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// True if the adapter accepted `Z1`; frames without a timestamp get host receive times anyway.
    pub fn adapter_timestamps(&self) -> bool {
        self.timestamps
    }

    /// What has been skipped so far.
    pub fn stats(&self) -> SlcanStats {
        self.stats
    }

    async fn write(&mut self, bytes: &[u8]) -> Result<()> {
        self.port
            .write_all(bytes)
            .await
            .with_context(|| format!("writing to SLCAN adapter on {}", self.path))
    }

    /// Writes a command and waits for CR (`Some(true)`), BEL (`Some(false)`) or the timeout.
    async fn await_command(&mut self, cmd: &[u8]) -> Result<Option<bool>> {
        self.write(cmd).await?;
        self.await_reply(REPLY_TIMEOUT).await
    }

    /// Waits for CR or BEL; frames and other lines before it are not replies and are dropped
    /// (the channel is closed while configuring). Later messages stay in the decoder.
    async fn await_reply(&mut self, timeout: Duration) -> Result<Option<bool>> {
        let deadline = tokio::time::Instant::now() + timeout;
        let mut buf = [0u8; 256];
        loop {
            while let Some(m) = self.decoder.next_message() {
                match m {
                    Ok(Message::Ok) => return Ok(Some(true)),
                    Ok(Message::Error) => return Ok(Some(false)),
                    _ => {}
                }
            }
            match tokio::time::timeout_at(deadline, self.port.read(&mut buf)).await {
                Err(_) => return Ok(None),
                Ok(Ok(0)) => bail!("SLCAN adapter on {}: serial port closed", self.path),
                Ok(Ok(n)) => self.decoder.push(&buf[..n]),
                Ok(Err(e)) => return Err(e).with_context(|| format!("reading from SLCAN adapter on {}", self.path)),
            }
        }
    }

    /// Moves decoded messages into the receive queue, stamping frames.
    fn ingest(&mut self, host_ns: i64) {
        while let Some(m) = self.decoder.next_message() {
            match m {
                Ok(Message::Frame(d)) => {
                    let t_ns = match d.timestamp_ms {
                        Some(c) => self.unwrapper.timestamp_ns(c, host_ns),
                        None => host_ns,
                    };
                    if self.queue.len() >= Self::QUEUE_LIMIT {
                        self.queue.pop_front();
                        self.stats.dropped += 1;
                    }
                    self.queue.push_back(Received { t_ns, frame: d.frame });
                }
                Ok(Message::Error) => {
                    self.stats.tx_errors += 1;
                    self.tx_error_pending = true;
                }
                Ok(Message::Ok | Message::TxAck | Message::Other(_)) => {}
                Err(_) => self.stats.bad_lines += 1,
            }
        }
    }

    /// Reads whatever is already waiting, without blocking; `ingest` stamps frames if asked.
    fn drain_available(&mut self, ingest: bool) -> Result<()> {
        let mut buf = [0u8; 1024];
        // Bounded so a flood cannot keep `send` from returning.
        for _ in 0..64 {
            match self.port.try_read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    let now = self.clock.now();
                    self.decoder.push(&buf[..n]);
                    if ingest {
                        self.ingest(now);
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e).with_context(|| format!("reading from SLCAN adapter on {}", self.path)),
            }
        }
        Ok(())
    }
}

impl CanBus for SlcanBus {
    fn check(&self, frame: &CanFrame) -> Result<()> {
        encode_frame(frame)
            .map(drop)
            .with_context(|| format!("SLCAN adapter on {}", self.path))
    }

    async fn send(&mut self, frame: &CanFrame) -> Result<()> {
        let line =
            encode_frame(frame).with_context(|| format!("sending {frame:?} to SLCAN adapter on {}", self.path))?;
        self.write(&line).await?;
        // Take in acks and frames now: a send-only caller must not let the adapter's output
        // back up.
        self.drain_available(true)?;
        if std::mem::take(&mut self.tx_error_pending) {
            bail!(
                "SLCAN adapter on {} answered a transmitted frame with BEL (error): bus off, \
                 no other node acknowledging, or its transmit buffer full",
                self.path
            );
        }
        Ok(())
    }

    async fn recv(&mut self) -> Result<Received> {
        let mut buf = [0u8; 1024];
        loop {
            if let Some(r) = self.queue.pop_front() {
                return Ok(r);
            }
            let n = self
                .port
                .read(&mut buf)
                .await
                .with_context(|| format!("reading from SLCAN adapter on {}", self.path))?;
            if n == 0 {
                bail!("SLCAN adapter on {}: serial port closed", self.path);
            }
            let now = self.clock.now();
            self.decoder.push(&buf[..n]);
            self.ingest(now);
        }
    }
}

impl Drop for SlcanBus {
    fn drop(&mut self) {
        // Best effort: take the adapter off the bus; never block or fail in drop.
        let _ = self.port.try_write(b"C\r");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::collection::vec as pvec;
    use proptest::prelude::*;

    fn decode(s: &str) -> Result<Message, SlcanError> {
        decode_line(s.as_bytes())
    }

    fn frame_msg(f: CanFrame, ts: Option<u16>) -> Result<Message, SlcanError> {
        Ok(Message::Frame(Decoded {
            frame: f,
            timestamp_ms: ts,
        }))
    }

    fn remote(id: u32, ext: bool, len: u8) -> CanFrame {
        CanFrame {
            id,
            flags: frame::RTR | if ext { frame::EXT } else { 0 },
            len,
            data: [0; 64],
        }
    }

    #[test]
    fn bitrate_table_is_lawicel() {
        // Lawicel / CanHacker: S0 10k … S6 500k, S7 800k, S8 1M.
        assert_eq!(bitrate_code(10_000), Ok(0));
        assert_eq!(bitrate_code(125_000), Ok(4));
        assert_eq!(bitrate_code(250_000), Ok(5));
        assert_eq!(bitrate_code(500_000), Ok(6));
        assert_eq!(bitrate_code(800_000), Ok(7));
        assert_eq!(bitrate_code(1_000_000), Ok(8));
        assert_eq!(bitrate_code(83_333), Err(SlcanError::UnsupportedBitrate(83_333)));
        let e = bitrate_code(750_000).unwrap_err().to_string();
        assert!(
            e.contains("750000") && e.contains("800k") && e.contains("python-can"),
            "{e}"
        );
    }

    #[test]
    fn encodes_the_manuals_examples() {
        // Lawicel: `t10021133` = 11-bit id 0x100, 2 bytes 0x11 0x33.
        assert_eq!(
            encode_frame(&CanFrame::data_frame(0x100, false, &[0x11, 0x33])).unwrap(),
            b"t10021133\r"
        );
        assert_eq!(
            encode_frame(&CanFrame::data_frame(0x7FF, false, &[])).unwrap(),
            b"t7FF0\r"
        );
        assert_eq!(
            encode_frame(&CanFrame::data_frame(0x18FF_50E5, true, &[1, 2, 3, 4, 5, 6, 7, 0xFF])).unwrap(),
            b"T18FF50E5801020304050607FF\r"
        );
        assert_eq!(encode_frame(&remote(0x123, false, 4)).unwrap(), b"r1234\r");
        assert_eq!(encode_frame(&remote(0x1234_5678, true, 0)).unwrap(), b"R123456780\r");
    }

    #[test]
    fn refuses_what_slcan_cannot_carry() {
        let mut fd = CanFrame::data_frame(1, true, &[0; 8]);
        fd.flags |= frame::FD;
        assert!(encode_frame(&fd).is_err());
        let mut err = CanFrame::data_frame(0x80, true, &[0; 8]);
        err.flags |= frame::ERR;
        assert!(encode_frame(&err).is_err());
        assert!(encode_frame(&CanFrame::data_frame(0x800, false, &[])).is_err());
        assert!(encode_frame(&CanFrame::data_frame(0x2000_0000, true, &[])).is_err());
        let mut long = CanFrame::data_frame(1, false, &[]);
        long.len = 9;
        assert!(encode_frame(&long).is_err());
    }

    #[test]
    fn decodes_frames_replies_and_timestamps() {
        assert_eq!(
            decode("t10021133"),
            frame_msg(CanFrame::data_frame(0x100, false, &[0x11, 0x33]), None)
        );
        // Timestamp bounds from the protocol: 0x0000 … 0xEA5F (59 999 ms).
        assert_eq!(
            decode("t10021133EA5F"),
            frame_msg(CanFrame::data_frame(0x100, false, &[0x11, 0x33]), Some(59_999))
        );
        assert_eq!(
            decode("t1000ea5f"),
            frame_msg(CanFrame::data_frame(0x100, false, &[]), Some(59_999))
        );
        assert!(decode("t10021133EA60").is_err());
        assert_eq!(
            decode("T1FFFFFFF3aabbcc0000"),
            frame_msg(CanFrame::data_frame(0x1FFF_FFFF, true, &[0xAA, 0xBB, 0xCC]), Some(0))
        );
        assert_eq!(decode("r7FF8"), frame_msg(remote(0x7FF, false, 8), None));
        assert_eq!(decode("R0000001220001"), frame_msg(remote(0x12, true, 2), Some(1)));
        assert_eq!(decode(""), Ok(Message::Ok));
        assert_eq!(decode("\x07"), Ok(Message::Error));
        assert_eq!(decode("z"), Ok(Message::TxAck));
        assert_eq!(decode("Z"), Ok(Message::TxAck));
        assert_eq!(decode("V1013"), Ok(Message::Other(b"V1013".to_vec())));
    }

    #[test]
    fn rejects_malformed_frames() {
        for bad in [
            "t",
            "t12",
            "t123",
            "t1239",
            "t8000",
            "t1232001",
            "t123211",
            "t1231GG",
            "t1230+1",
            "t1230123",
            "t12301234X",
            "T2000000000",
            "T1234567",
            "r1230AB",
            "R12345678",
            "t+230",
            "T+0000000",
        ] {
            assert!(decode(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn decoder_handles_split_lines_bel_and_noise() {
        let mut d = LineDecoder::new();
        d.push(b"t10");
        assert_eq!(d.next_message(), None);
        d.push(b"02113");
        d.push(b"3\r\rz\r\x07V10");
        assert_eq!(
            d.next_message(),
            Some(frame_msg(CanFrame::data_frame(0x100, false, &[0x11, 0x33]), None))
        );
        assert_eq!(d.next_message(), Some(Ok(Message::Ok)));
        assert_eq!(d.next_message(), Some(Ok(Message::TxAck)));
        assert_eq!(d.next_message(), Some(Ok(Message::Error)));
        assert_eq!(d.next_message(), None);
        assert_eq!(d.pending(), 3);
        d.push(b"13\r\n");
        assert_eq!(d.next_message(), Some(Ok(Message::Other(b"V1013".to_vec()))));
        d.push(&[b'x'; 200]);
        d.push(b"\rt1230\r");
        assert_eq!(d.next_message(), Some(Err(SlcanError::LineTooLong)));
        assert_eq!(
            d.next_message(),
            Some(frame_msg(CanFrame::data_frame(0x123, false, &[]), None))
        );
        assert!(d.pending() == 0 && d.next_message().is_none());
    }

    const MS: i64 = 1_000_000;

    #[test]
    fn unwrapper_follows_wraps() {
        let mut u = TimestampUnwrapper::new();
        let h0 = 1_700_000_000_000 * MS;
        assert_eq!(u.timestamp_ns(59_990, h0), h0);
        // 59 990 → 5 crosses the wrap at 0xEA5F: 15 ms later.
        assert_eq!(u.timestamp_ns(5, h0 + 15 * MS), h0 + 15 * MS);
        // Host delivery jitter (a late read) does not move the adapter time.
        assert_eq!(u.timestamp_ns(25, h0 + 200 * MS), h0 + 35 * MS);
        // Same millisecond: same time, not earlier.
        assert_eq!(u.timestamp_ns(25, h0 + 200 * MS), h0 + 35 * MS);
        // Two more wraps in quick succession (host times bunched by buffering).
        assert_eq!(u.timestamp_ns(30_025, h0 + 201 * MS), h0 + 30_035 * MS);
        assert_eq!(u.timestamp_ns(10, h0 + 202 * MS), h0 + 60_020 * MS);
        assert_eq!(u.timestamp_ns(40_000, h0 + 203 * MS), h0 + 100_010 * MS);
        assert_eq!(u.timestamp_ns(20_000, h0 + 204 * MS), h0 + 140_010 * MS);
    }

    #[test]
    fn unwrapper_uses_host_time_across_long_gaps() {
        let mut u = TimestampUnwrapper::new();
        let h0 = 1_000 * MS;
        u.timestamp_ns(1_000, h0);
        // 61 s of silence: the counter moved by only 1 000 ms; the host says one whole wrap more.
        assert_eq!(u.timestamp_ns(2_000, h0 + 61_000 * MS), h0 + 61_000 * MS);
        // 2 h 5 min 3 s later, host reading 2.5 s late: 125 wraps + 3 000 ms, not the host's 5 500.
        let gap = (2 * 3600 + 5 * 60 + 3) * 1000;
        assert_eq!(
            u.timestamp_ns(5_000, h0 + (61_000 + gap + 2_500) * MS),
            h0 + (61_000 + gap) * MS
        );
        // A host clock that runs backwards cannot make time run backwards.
        let before = u.timestamp_ns(5_001, h0);
        assert_eq!(before, h0 + (61_000 + gap + 1) * MS);
    }

    fn arb_classic() -> impl Strategy<Value = CanFrame> {
        (
            any::<u32>(),
            any::<bool>(),
            any::<bool>(),
            pvec(any::<u8>(), 0..=8),
            0u8..=8,
        )
            .prop_map(|(id, ext, rtr, data, rl)| {
                let id = if ext { id & 0x1FFF_FFFF } else { id & 0x7FF };
                if rtr {
                    remote(id, ext, rl)
                } else {
                    CanFrame::data_frame(id, ext, &data)
                }
            })
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(chunks in pvec(pvec(any::<u8>(), 0..80), 0..8)) {
            let mut d = LineDecoder::new();
            for c in &chunks {
                let _ = decode_line(c);
                let _ = decode_frame(c);
                d.push(c);
                while d.next_message().is_some() {}
                prop_assert!(d.pending() <= MAX_LINE);
            }
        }

        #[test]
        fn frame_like_lines_never_panic(head in "[tTrR][0-9A-Fa-f]{0,9}[0-9]?[0-9A-Fa-f+ ]{0,22}") {
            let _ = decode_line(head.as_bytes());
        }

        #[test]
        fn encode_decode_round_trip(f in arb_classic(), ts in proptest::option::of(0u16..60_000)) {
            let mut line = encode_frame(&f).unwrap();
            prop_assert_eq!(line.pop(), Some(CR));
            if let Some(t) = ts {
                line.extend_from_slice(format!("{t:04X}").as_bytes());
            }
            prop_assert_eq!(decode_line(&line), Ok(Message::Frame(Decoded { frame: f, timestamp_ms: ts })));
        }

        #[test]
        fn split_anywhere_gives_the_same_messages(frames in pvec(arb_classic(), 1..10), cuts in pvec(any::<usize>(), 0..10)) {
            let stream: Vec<u8> = frames.iter().flat_map(|f| encode_frame(f).unwrap()).collect();
            let mut cuts: Vec<usize> = cuts.iter().map(|c| c % (stream.len() + 1)).collect();
            cuts.sort_unstable();
            let mut d = LineDecoder::new();
            let mut at = 0;
            for c in cuts.into_iter().chain([stream.len()]) {
                d.push(&stream[at..c]);
                at = c;
            }
            for f in &frames {
                prop_assert_eq!(d.next_message(), Some(Ok(Message::Frame(Decoded { frame: *f, timestamp_ms: None }))));
            }
            prop_assert_eq!(d.next_message(), None);
        }

        #[test]
        fn unwrapped_time_is_monotonic_and_exact(steps in pvec((0i64..59_999, 0i64..30_000), 1..50)) {
            // Adapter steps under 60 s, each delivered 0–15 s late: the host interval is the step
            // plus a change in lateness well inside the ±30 s the wrap choice tolerates.
            let mut u = TimestampUnwrapper::new();
            let h0 = 5_000 * MS;
            let (mut adapter_ms, mut prev) = (0i64, u.timestamp_ns(0, h0));
            for (step, late) in steps {
                adapter_ms += step;
                let host = h0 + (adapter_ms + late / 2) * MS;
                let t = u.timestamp_ns((adapter_ms % 60_000) as u16, host);
                prop_assert!(t >= prev);
                prop_assert_eq!(t, h0 + adapter_ms * MS);
                prev = t;
            }
        }

        #[test]
        fn unwrapper_never_panics(events in pvec((any::<u16>(), any::<i64>()), 0..30)) {
            let mut u = TimestampUnwrapper::new();
            let mut prev = i64::MIN;
            for (c, h) in events {
                let t = u.timestamp_ns(c, h);
                if prev != i64::MIN {
                    prop_assert!(t >= prev);
                }
                prev = t;
            }
        }
    }
}
