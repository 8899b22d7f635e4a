//! Block transfer of a stored run over CAN: the unit's [`UploadServer`] and the host's
//! [`UploadClient`], both here so the protocol exists once.
//!
//! The bytes of a run are the exact encodings (header, payload, CRC; no flash padding) of all
//! journal records carrying that run number, in journal order; `Session` records carry no run and
//! are never part of one. They travel in blocks of [`UPLOAD_BLOCK_SIZE`] bytes:
//!
//! ```text
//! host                                   unit
//! UploadCtl Start{run, block b}  ──────▶
//!                                ◀────── RunInfo{run, total_len}   (or NotFound{run})
//!                                ◀────── UploadData packet 0..n    (7 bytes each, last zero-padded)
//!                                ◀────── BlockEnd{b, len, crc}
//! UploadCtl Ack{run, b}          ──────▶
//!                                ◀────── packets of block b+1, BlockEnd{b+1, ..}
//! ...                                    (the ack of the last block ends the transfer)
//! ```
//!
//! Data packets carry no block number, so the client takes packets only while it expects a block
//! and relies on the block's length and CRC-32. A block with missing packets or a bad CRC is asked
//! for again with `Start{run, b}`; the same request resumes a transfer after a link drop.

use crate::crc::crc32;
use crate::journal::{Journal, JournalError, RecordKind, RECORD_BUF_LEN};
use crate::protocol::{
    Message, UploadBlock, UploadCode, UploadCtl, UploadData, UPLOAD_BLOCK_SIZE, UPLOAD_PACKETS_PER_BLOCK,
};
use embedded_storage::nor_flash::NorFlash;

/// Payload bytes of one data packet.
pub const PACKET_BYTES: usize = 7;

/// Consecutive failed attempts at one block after which the client gives up.
pub const MAX_RETRIES: u8 = 16;

/// Number of blocks a run of `total_len` bytes takes.
pub fn block_count(total_len: u32) -> u32 {
    total_len.div_ceil(UPLOAD_BLOCK_SIZE as u32)
}

/// Bytes in block `block` of a run of `total_len` bytes (0 past the end).
pub fn block_len(total_len: u32, block: u16) -> u16 {
    let start = u32::from(block) * UPLOAD_BLOCK_SIZE as u32;
    total_len.saturating_sub(start).min(UPLOAD_BLOCK_SIZE as u32) as u16
}

/// Where the server reads next: `read_record(offset)` yields the record, `skip` bytes of whose
/// encoding are already sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Cursor {
    offset: u32,
    skip: u16,
}

/// A block being transferred.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Transfer {
    run: u16,
    total: u32,
    block: u16,
    /// Cursor just past this block.
    next: Cursor,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ServerState {
    Idle,
    /// Listing runs; the next one is looked for from `offset`.
    List {
        offset: u32,
        count: u16,
    },
    /// A `Start` to answer.
    Start {
        run: u16,
        block: u16,
    },
    /// Sending the packets of the block held in the buffer, then its `BlockEnd`.
    Send {
        t: Transfer,
        packet: u8,
        len: u16,
        crc: u32,
    },
    /// Block sent, waiting for its ack.
    WaitAck {
        t: Transfer,
    },
    /// Block acked: load the next one.
    Advance {
        t: Transfer,
    },
}

/// The unit side of the upload: answers [`UploadCtl`] messages from the journal.
#[derive(Clone, Debug)]
pub struct UploadServer {
    state: ServerState,
    /// A message produced but not yet accepted by the transmit queue.
    pending: Option<Message>,
    buf: [u8; UPLOAD_BLOCK_SIZE],
}

impl Default for UploadServer {
    fn default() -> Self {
        Self::new()
    }
}

impl UploadServer {
    /// An idle server.
    pub const fn new() -> Self {
        UploadServer {
            state: ServerState::Idle,
            pending: None,
            buf: [0; UPLOAD_BLOCK_SIZE],
        }
    }

    /// True while a list or transfer is in progress (including waiting for an ack).
    pub fn is_active(&self) -> bool {
        self.state != ServerState::Idle || self.pending.is_some()
    }

    /// Takes a control message from the host; the work happens in [`UploadServer::poll`].
    pub fn on_ctl(&mut self, ctl: UploadCtl) {
        match ctl.code {
            UploadCode::List => {
                self.pending = None;
                self.state = ServerState::List { offset: 0, count: 0 };
            }
            UploadCode::Start => {
                // Whatever was in flight belongs to the old request.
                self.pending = None;
                self.state = ServerState::Start {
                    run: ctl.run,
                    block: ctl.block,
                };
            }
            UploadCode::Ack => {
                // Only the ack of the block just sent moves on; stale or early acks are ignored.
                if let ServerState::WaitAck { t } = self.state {
                    if ctl.run == t.run && ctl.block == t.block {
                        self.state = ServerState::Advance { t };
                    }
                }
            }
            UploadCode::Abort => {
                self.pending = None;
                self.state = ServerState::Idle;
            }
        }
    }

    /// Sends what is due through `tx` until it refuses a message (queue full: the same message is
    /// offered again on the next call) or there is nothing more to send.
    pub fn poll<F: NorFlash>(&mut self, journal: &mut Journal<F>, tx: &mut impl FnMut(Message) -> bool) {
        loop {
            if let Some(m) = self.pending {
                if !tx(m) {
                    return;
                }
                self.pending = None;
            }
            match self.step(journal) {
                Some(m) => self.pending = Some(m),
                None => return,
            }
        }
    }

    /// Advances the state machine to its next message.
    fn step<F: NorFlash>(&mut self, journal: &mut Journal<F>) -> Option<Message> {
        loop {
            match self.state {
                ServerState::Idle | ServerState::WaitAck { .. } => return None,
                ServerState::List { offset, count } => {
                    return Some(Message::UploadBlock(match journal.run_at(offset) {
                        Ok(Some((info, next))) => {
                            self.state = ServerState::List {
                                offset: next,
                                count: count.saturating_add(1),
                            };
                            UploadBlock::RunEntry {
                                run: info.run,
                                session: info.session,
                                samples: info.samples,
                            }
                        }
                        // A read error ends the list with what was found.
                        Ok(None) | Err(_) => {
                            self.state = ServerState::Idle;
                            UploadBlock::ListEnd { count }
                        }
                    }));
                }
                ServerState::Start { run, block } => {
                    self.state = ServerState::Idle;
                    let not_found = Some(Message::UploadBlock(UploadBlock::NotFound { run }));
                    let Ok(Some((total, cursor))) = locate(journal, run, block) else {
                        return not_found;
                    };
                    let info = Some(Message::UploadBlock(UploadBlock::RunInfo { run, total_len: total }));
                    // A resume point at or past the end: nothing left to send.
                    let Some(cursor) = cursor else { return info };
                    let t = Transfer {
                        run,
                        total,
                        block,
                        next: cursor,
                    };
                    // Load the block before announcing the run, so a read error is a NotFound.
                    return match self.load(journal, t) {
                        Ok(state) => {
                            self.state = state;
                            info
                        }
                        Err(_) => not_found,
                    };
                }
                ServerState::Send { t, packet, len, crc } => {
                    let from = usize::from(packet) * PACKET_BYTES;
                    if from < usize::from(len) {
                        let to = (from + PACKET_BYTES).min(usize::from(len));
                        let mut bytes = [0u8; PACKET_BYTES];
                        bytes[..to - from].copy_from_slice(&self.buf[from..to]);
                        self.state = ServerState::Send {
                            t,
                            packet: packet + 1,
                            len,
                            crc,
                        };
                        return Some(Message::UploadData(UploadData { packet, bytes }));
                    }
                    self.state = ServerState::WaitAck { t };
                    return Some(Message::UploadBlock(UploadBlock::BlockEnd {
                        block: t.block,
                        len,
                        crc,
                    }));
                }
                ServerState::Advance { t } => {
                    self.state = ServerState::Idle;
                    let block = t.block.checked_add(1)?;
                    if block_len(t.total, block) == 0 {
                        // The last block was acked: done.
                        return None;
                    }
                    match self.load(journal, Transfer { block, ..t }) {
                        Ok(state) => self.state = state,
                        Err(_) => return Some(Message::UploadBlock(UploadBlock::NotFound { run: t.run })),
                    }
                }
            }
        }
    }

    /// Reads block `t.block` (starting at `t.next`) into the buffer; returns the state that sends it.
    fn load<F: NorFlash>(&mut self, journal: &mut Journal<F>, t: Transfer) -> Result<ServerState, JournalError> {
        let want = usize::from(block_len(t.total, t.block));
        let mut rec = [0u8; RECORD_BUF_LEN];
        let (mut n, mut cur) = (0, t.next);
        while n < want {
            // The run is shorter than announced (journal erased meanwhile): give up.
            let (h, next) = journal.read_record(cur.offset, &mut rec)?.ok_or(JournalError::Flash)?;
            let enc_len = h.encoded_len();
            let skip = usize::from(cur.skip);
            if h.kind == RecordKind::Session || h.run != t.run || skip >= enc_len {
                cur = Cursor { offset: next, skip: 0 };
                continue;
            }
            let take = (enc_len - skip).min(want - n);
            self.buf[n..n + take].copy_from_slice(&rec[skip..skip + take]);
            n += take;
            cur = if skip + take == enc_len {
                Cursor { offset: next, skip: 0 }
            } else {
                Cursor {
                    offset: cur.offset,
                    skip: (skip + take) as u16,
                }
            };
        }
        let crc = crc32(&self.buf[..want]);
        Ok(ServerState::Send {
            t: Transfer { next: cur, ..t },
            packet: 0,
            len: want as u16,
            crc,
        })
    }
}

/// Total bytes of `run` and the cursor at the start of `block` (`None` if the block is past the
/// end); `None` overall if the journal holds no record of the run.
fn locate<F: NorFlash>(
    journal: &mut Journal<F>,
    run: u16,
    block: u16,
) -> Result<Option<(u32, Option<Cursor>)>, JournalError> {
    let seek = u32::from(block) * UPLOAD_BLOCK_SIZE as u32;
    let mut rec = [0u8; RECORD_BUF_LEN];
    let (mut offset, mut total, mut found, mut cursor) = (0, 0u32, false, None);
    while let Some((h, next)) = journal.read_record(offset, &mut rec)? {
        if h.kind != RecordKind::Session && h.run == run {
            found = true;
            let len = h.encoded_len() as u32;
            if cursor.is_none() && seek < total + len {
                cursor = Some(Cursor {
                    offset,
                    skip: (seek - total) as u16,
                });
            }
            total = total.saturating_add(len);
        }
        offset = next;
    }
    Ok(found.then_some((total, cursor)))
}

/// Why a client gave up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FailReason {
    /// The unit has no such run (or could not read it).
    NotFound,
    /// One block failed [`MAX_RETRIES`] times in a row.
    TooManyRetries,
    /// The unit announced a different size for the run than before.
    LengthChanged,
}

/// What the caller of [`UploadClient`] should do next.
#[derive(Debug, PartialEq, Eq)]
pub enum ClientEvent<'a> {
    /// Nothing to do.
    Nothing,
    /// Send this control message to the unit.
    Send(UploadCtl),
    /// A verified block: append `bytes` to the output, then send [`UploadClient::ack`].
    Block {
        /// Block number.
        index: u16,
        /// The block's bytes.
        bytes: &'a [u8],
    },
    /// The whole run has been received.
    Done,
    /// The transfer cannot complete.
    Failed(FailReason),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    /// Waiting for `RunInfo` after a `Start`.
    AwaitInfo,
    /// Collecting the packets of `next_block`.
    Receiving,
    /// `next_block` verified, waiting for the caller to take it and ack.
    Verified,
    Done,
    Failed(FailReason),
}

/// The host side of the upload of one run.
///
/// ```text
/// send(client.start());
/// loop {
///     match client.on_message(msg) {           // or client.on_timeout() when the link is quiet
///         ClientEvent::Block { bytes, .. } => { out.extend(bytes); send(client.ack()?); }
///         ClientEvent::Send(ctl) => send(ctl),
///         ClientEvent::Done => break,
///         ClientEvent::Failed(why) => return Err(why),
///         ClientEvent::Nothing => {}
///     }
///     if client.is_done() { break }
/// }
/// ```
/// To continue an interrupted upload later, keep the output and [`UploadClient::next_block`],
/// then use [`UploadClient::resume`].
#[derive(Clone, Debug)]
pub struct UploadClient {
    run: u16,
    next_block: u16,
    total_len: Option<u32>,
    phase: Phase,
    /// Packets of `next_block` received so far.
    got: u64,
    buf: [u8; UPLOAD_BLOCK_SIZE],
    retries: u8,
}

impl UploadClient {
    /// A client for `run` from its first block.
    pub fn new(run: u16) -> Self {
        Self::resume(run, 0)
    }

    /// A client for `run` whose blocks before `next_block` are already stored.
    pub fn resume(run: u16, next_block: u16) -> Self {
        UploadClient {
            run,
            next_block,
            total_len: None,
            phase: Phase::AwaitInfo,
            got: 0,
            buf: [0; UPLOAD_BLOCK_SIZE],
            retries: 0,
        }
    }

    /// The request that starts (or resumes) the transfer at the next block not yet acknowledged.
    pub fn start(&self) -> UploadCtl {
        UploadCtl {
            code: UploadCode::Start,
            run: self.run,
            block: self.next_block,
        }
    }

    /// Run being uploaded.
    pub fn run(&self) -> u16 {
        self.run
    }

    /// First block not yet acknowledged (all before it were handed out as [`ClientEvent::Block`]).
    pub fn next_block(&self) -> u16 {
        self.next_block
    }

    /// Size of the run once the unit announced it.
    pub fn total_len(&self) -> Option<u32> {
        self.total_len
    }

    /// True once every block was received and acknowledged.
    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done
    }

    /// Takes a message from the unit.
    pub fn on_message(&mut self, msg: Message) -> ClientEvent<'_> {
        match self.phase {
            Phase::Done => return ClientEvent::Done,
            Phase::Failed(why) => return ClientEvent::Failed(why),
            _ => {}
        }
        match msg {
            Message::UploadBlock(UploadBlock::NotFound { run }) if run == self.run => {
                self.phase = Phase::Failed(FailReason::NotFound);
                ClientEvent::Failed(FailReason::NotFound)
            }
            Message::UploadBlock(UploadBlock::RunInfo { run, total_len }) if run == self.run => {
                if self.total_len.is_some_and(|t| t != total_len) {
                    self.phase = Phase::Failed(FailReason::LengthChanged);
                    return ClientEvent::Failed(FailReason::LengthChanged);
                }
                self.total_len = Some(total_len);
                if u32::from(self.next_block) >= block_count(total_len) {
                    self.phase = Phase::Done;
                    return ClientEvent::Done;
                }
                if self.phase == Phase::AwaitInfo {
                    // Packets already held for this block stay: a repeat carries the same bytes.
                    self.phase = Phase::Receiving;
                }
                ClientEvent::Nothing
            }
            Message::UploadData(d) if self.phase == Phase::Receiving => {
                let i = usize::from(d.packet);
                if i < UPLOAD_PACKETS_PER_BLOCK {
                    self.buf[i * PACKET_BYTES..(i + 1) * PACKET_BYTES].copy_from_slice(&d.bytes);
                    self.got |= 1 << i;
                }
                ClientEvent::Nothing
            }
            Message::UploadBlock(UploadBlock::BlockEnd { block, len, crc }) if self.phase == Phase::Receiving => {
                self.on_block_end(block, len, crc)
            }
            _ => ClientEvent::Nothing,
        }
    }

    fn on_block_end(&mut self, block: u16, len: u16, crc: u32) -> ClientEvent<'_> {
        let expected_len = self.total_len.map_or(0, |t| block_len(t, self.next_block));
        if block != self.next_block || len != expected_len {
            // Not the block we are collecting: what we hold may be a mixture.
            self.got = 0;
            return self.rerequest();
        }
        let packets = usize::from(len).div_ceil(PACKET_BYTES);
        let need = if packets >= 64 { u64::MAX } else { (1u64 << packets) - 1 };
        if self.got & need != need {
            // Keep what arrived; the repeat fills the holes.
            return self.rerequest();
        }
        let bytes = &self.buf[..usize::from(len)];
        if crc32(bytes) != crc {
            // Some packet is wrong and we cannot tell which: start the block afresh.
            self.got = 0;
            return self.rerequest();
        }
        self.phase = Phase::Verified;
        self.retries = 0;
        ClientEvent::Block {
            index: block,
            bytes: &self.buf[..usize::from(len)],
        }
    }

    /// Asks for `next_block` again, or gives up after too many tries.
    fn rerequest(&mut self) -> ClientEvent<'_> {
        self.retries = self.retries.saturating_add(1);
        if self.retries > MAX_RETRIES {
            self.phase = Phase::Failed(FailReason::TooManyRetries);
            return ClientEvent::Failed(FailReason::TooManyRetries);
        }
        self.phase = Phase::AwaitInfo;
        ClientEvent::Send(self.start())
    }

    /// Acknowledges the block last handed out as [`ClientEvent::Block`] (call once it is stored)
    /// and moves on to the next; `None` if there is no such block.
    pub fn ack(&mut self) -> Option<UploadCtl> {
        if self.phase != Phase::Verified {
            return None;
        }
        let ctl = UploadCtl {
            code: UploadCode::Ack,
            run: self.run,
            block: self.next_block,
        };
        self.got = 0;
        let total = self.total_len.unwrap_or(0);
        match self.next_block.checked_add(1) {
            Some(b) if u32::from(b) < block_count(total) => {
                self.next_block = b;
                // The unit sends the next block straight after the ack, without a RunInfo.
                self.phase = Phase::Receiving;
            }
            next => {
                self.next_block = next.unwrap_or(u16::MAX);
                self.phase = Phase::Done;
            }
        }
        Some(ctl)
    }

    /// Nothing arrived for a while: ask again from the next unacknowledged block.
    pub fn on_timeout(&mut self) -> ClientEvent<'_> {
        match self.phase {
            Phase::Done => ClientEvent::Done,
            Phase::Failed(why) => ClientEvent::Failed(why),
            // The caller still has a verified block to store and ack: not a link problem.
            Phase::Verified => ClientEvent::Nothing,
            Phase::AwaitInfo | Phase::Receiving => self.rerequest(),
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;
    use crate::journal::{decode_record, RamFlash, RunSummary, Samples, StoredSample, HEADER_LEN};
    use crate::protocol::{Frame, HOST_SA, UNIT_SA};
    use std::collections::VecDeque;
    use std::vec::Vec;

    type Flash = RamFlash<16384>;

    fn sample(i: u32) -> StoredSample {
        let i = i as i32;
        StoredSample {
            draft_raw: 41 * i - 9000,
            vertical_raw: 5 * i,
            lateral_raw: -3 * i,
            temp_raw: (1800 + i) as i16,
            flags: (i % 16) as u8,
        }
    }

    fn samples(from: u32, n: u32) -> Vec<StoredSample> {
        (from..from + n).map(sample).collect()
    }

    /// Appends a run with `batches` sample records (sizes given); `end` writes its RunEnd.
    fn add_run(j: &mut Journal<&mut Flash>, batches: &[u32], end: bool) -> u16 {
        let run = j.next_run();
        j.append(RecordKind::RunStart, run, b"run metadata").unwrap();
        let mut index = 0;
        for &n in batches {
            j.append_samples(run, index, &samples(index, n)).unwrap();
            index += n;
        }
        if end {
            j.append_run_end(
                run,
                RunSummary {
                    samples: index,
                    dropped: 0,
                },
            )
            .unwrap();
        }
        run
    }

    /// Session 1: runs 1 (small) and 2 (big, 14 blocks); session 2: run 3, cut (no RunEnd).
    fn journal(flash: &mut Flash) -> Journal<&mut Flash> {
        let mut j = Journal::mount(flash, 0, 16384).unwrap();
        j.start_session().unwrap();
        add_run(&mut j, &[32, 3], true);
        let mut big = [32u32; 13];
        big[12] = 5;
        add_run(&mut j, &big, true);
        j.start_session().unwrap();
        add_run(&mut j, &[32, 32], false);
        j
    }

    /// The run's bytes straight from the flash image, by the definition: every record of the run
    /// (not Session), encoding without padding, in flash order.
    fn expected_bytes(image: &[u8], run: u16) -> Vec<u8> {
        let (mut out, mut at) = (Vec::new(), 0);
        while at + 4 <= image.len() {
            match decode_record(&image[at..]) {
                Ok((h, _, used)) => {
                    if h.kind != RecordKind::Session && h.run == run {
                        out.extend_from_slice(&image[at..at + used]);
                    }
                    at += used.next_multiple_of(4);
                }
                Err(_) => at += 4,
            }
        }
        out
    }

    /// Splits uploaded bytes into records; returns (kinds, all samples in order).
    fn parse_upload(bytes: &[u8]) -> (Vec<RecordKind>, Vec<(u32, StoredSample)>) {
        let (mut kinds, mut all, mut at) = (Vec::new(), Vec::new(), 0);
        while at < bytes.len() {
            let (h, payload, used) = decode_record(&bytes[at..]).unwrap();
            kinds.push(h.kind);
            if h.kind == RecordKind::Samples {
                all.extend(Samples::parse(payload).unwrap());
            }
            at += used;
        }
        (kinds, all)
    }

    /// A CAN link in memory: frames are encoded and decoded as on the wire.
    struct Link {
        up: VecDeque<Frame>,
        down: VecDeque<Frame>,
        /// Unit transmit queue depth.
        cap: usize,
        /// Drop every n-th frame in each direction (0: none).
        drop_every: usize,
        /// Corrupt a payload byte of this unit→host frame (1-based count).
        corrupt_down: Option<usize>,
        /// Frames from this unit→host count on are lost, both ways (a dead link).
        dead_after: Option<usize>,
        sent_up: usize,
        sent_down: usize,
        log_up: Vec<UploadCtl>,
        log_down: Vec<Message>,
    }

    impl Link {
        fn new() -> Self {
            Link {
                up: VecDeque::new(),
                down: VecDeque::new(),
                cap: 8,
                drop_every: 0,
                corrupt_down: None,
                dead_after: None,
                sent_up: 0,
                sent_down: 0,
                log_up: Vec::new(),
                log_down: Vec::new(),
            }
        }

        fn dead(&self) -> bool {
            self.dead_after.is_some_and(|n| self.sent_down >= n)
        }

        fn host_send(&mut self, ctl: UploadCtl) {
            self.sent_up += 1;
            self.log_up.push(ctl);
            if self.dead() || (self.drop_every > 0 && self.sent_up.is_multiple_of(self.drop_every)) {
                return;
            }
            self.up.push_back(Message::UploadCtl(ctl).encode(HOST_SA));
        }

        fn unit_send(&mut self, m: Message) -> bool {
            if self.down.len() >= self.cap {
                return false;
            }
            self.sent_down += 1;
            self.log_down.push(m);
            if self.dead() || (self.drop_every > 0 && self.sent_down.is_multiple_of(self.drop_every)) {
                return true;
            }
            let mut f = m.encode(UNIT_SA);
            if self.corrupt_down == Some(self.sent_down) {
                f.data[4] ^= 0x40;
            }
            self.down.push_back(f);
            true
        }
    }

    /// Runs the upload until the client is done or fails; appends the blocks to `out`.
    fn drive(
        j: &mut Journal<&mut Flash>,
        server: &mut UploadServer,
        client: &mut UploadClient,
        link: &mut Link,
        out: &mut Vec<u8>,
    ) -> Result<(), FailReason> {
        link.host_send(client.start());
        for _ in 0..200_000 {
            while let Some(f) = link.up.pop_front() {
                if let Ok((Message::UploadCtl(c), HOST_SA)) = Message::decode(&f) {
                    server.on_ctl(c);
                }
            }
            server.poll(j, &mut |m| link.unit_send(m));
            // The link is quiet when the unit has nothing queued right after polling.
            let ev = match link.down.pop_front() {
                Some(f) => match Message::decode(&f) {
                    Ok((m, UNIT_SA)) => client.on_message(m),
                    _ => ClientEvent::Nothing,
                },
                None => client.on_timeout(),
            };
            match ev {
                ClientEvent::Block { bytes, .. } => {
                    out.extend_from_slice(bytes);
                    let ack = client.ack().unwrap();
                    link.host_send(ack);
                }
                ClientEvent::Send(c) => link.host_send(c),
                ClientEvent::Done => return Ok(()),
                ClientEvent::Failed(why) => return Err(why),
                ClientEvent::Nothing => {}
            }
            if client.is_done() {
                return Ok(());
            }
        }
        panic!("upload made no progress");
    }

    /// Delivers what is still in flight to the unit.
    fn settle(j: &mut Journal<&mut Flash>, server: &mut UploadServer, link: &mut Link) {
        while let Some(f) = link.up.pop_front() {
            if let Ok((Message::UploadCtl(c), _)) = Message::decode(&f) {
                server.on_ctl(c);
            }
            server.poll(j, &mut |m| link.unit_send(m));
        }
    }

    fn block_ends(log: &[Message]) -> Vec<u16> {
        log.iter()
            .filter_map(|m| match m {
                Message::UploadBlock(UploadBlock::BlockEnd { block, .. }) => Some(*block),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn block_arithmetic() {
        assert_eq!(
            (block_count(0), block_count(1), block_count(448), block_count(449)),
            (0, 1, 1, 2)
        );
        assert_eq!((block_len(449, 0), block_len(449, 1), block_len(449, 2)), (448, 1, 0));
        assert_eq!(block_len(u32::MAX, u16::MAX), 448);
    }

    #[test]
    fn full_transfer_equals_the_run_bytes() {
        let mut flash = Flash::new();
        let mut j = journal(&mut flash);
        let image = j.flash().bytes().to_vec();
        let expected = expected_bytes(&image, 2);
        // RunStart + 13 Samples records + RunEnd: 12 full, one of 5 samples.
        let len = (14 + 12 + 4) + 12 * (14 + 6 + 32 * 15 + 4) + (14 + 6 + 5 * 15 + 4) + (14 + 8 + 4);
        assert_eq!(expected.len(), len);
        let (mut server, mut client, mut link, mut out) =
            (UploadServer::new(), UploadClient::new(2), Link::new(), Vec::new());
        drive(&mut j, &mut server, &mut client, &mut link, &mut out).unwrap();
        assert_eq!(out, expected);
        assert_eq!(client.total_len(), Some(len as u32));
        assert_eq!(
            block_ends(&link.log_down),
            (0..block_count(len as u32) as u16).collect::<Vec<_>>()
        );
        settle(&mut j, &mut server, &mut link);
        assert!(!server.is_active());
        assert!(link.down.is_empty());
        let (kinds, got) = parse_upload(&out);
        assert_eq!(kinds.first(), Some(&RecordKind::RunStart));
        assert_eq!(kinds.last(), Some(&RecordKind::RunEnd));
        let want: Vec<(u32, StoredSample)> = (0..389).map(|i| (i, sample(i))).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn a_full_transmit_queue_resumes_exactly_where_it_stopped() {
        let mut logs = Vec::new();
        for cap in [1, 3, 1000] {
            let mut flash = Flash::new();
            let mut j = journal(&mut flash);
            let (mut server, mut client, mut link, mut out) =
                (UploadServer::new(), UploadClient::new(1), Link::new(), Vec::new());
            link.cap = cap;
            drive(&mut j, &mut server, &mut client, &mut link, &mut out).unwrap();
            assert_eq!(out, expected_bytes(j.flash().bytes(), 1));
            logs.push(link.log_down);
        }
        assert_eq!(logs[0], logs[2]);
        assert_eq!(logs[1], logs[2]);
    }

    #[test]
    fn lossy_link_still_completes_identically() {
        let mut flash = Flash::new();
        let mut j = journal(&mut flash);
        let expected = expected_bytes(j.flash().bytes(), 2);
        let (mut server, mut client, mut link, mut out) =
            (UploadServer::new(), UploadClient::new(2), Link::new(), Vec::new());
        link.drop_every = 17;
        drive(&mut j, &mut server, &mut client, &mut link, &mut out).unwrap();
        assert_eq!(out, expected);
        // Frames really were lost in both directions.
        assert!(link.sent_up >= 17 && link.sent_down > expected.len() / 7);
    }

    #[test]
    fn link_drop_then_resume_does_not_resend_acked_blocks() {
        let mut flash = Flash::new();
        let mut j = journal(&mut flash);
        let expected = expected_bytes(j.flash().bytes(), 2);
        let mut server = UploadServer::new();
        let (mut client, mut link, mut out) = (UploadClient::new(2), Link::new(), Vec::new());
        // The link dies in the middle of block 5 (each block is 64 packets + BlockEnd).
        link.dead_after = Some(1 + 5 * 65 + 30);
        let r = drive(&mut j, &mut server, &mut client, &mut link, &mut out);
        assert_eq!(r, Err(FailReason::TooManyRetries));
        let acked = client.next_block();
        assert_eq!(acked, 5);
        assert_eq!(out.len(), 5 * UPLOAD_BLOCK_SIZE);

        // Later, a new host session picks up from what it stored; the unit was left mid-block.
        let (mut client, mut link) = (UploadClient::resume(2, acked), Link::new());
        drive(&mut j, &mut server, &mut client, &mut link, &mut out).unwrap();
        assert_eq!(out, expected);
        assert_eq!(
            link.log_up[0],
            UploadCtl {
                code: UploadCode::Start,
                run: 2,
                block: 5
            }
        );
        assert_eq!(block_ends(&link.log_down), (5..14).collect::<Vec<_>>());
    }

    #[test]
    fn corrupted_packet_is_caught_by_the_crc_and_the_block_re_requested() {
        let mut flash = Flash::new();
        let mut j = journal(&mut flash);
        let expected = expected_bytes(j.flash().bytes(), 2);
        let (mut server, mut client, mut link, mut out) =
            (UploadServer::new(), UploadClient::new(2), Link::new(), Vec::new());
        // Frame 1 is RunInfo, then 65 frames a block: this is packet 10 of block 2.
        link.corrupt_down = Some(1 + 2 * 65 + 11);
        drive(&mut j, &mut server, &mut client, &mut link, &mut out).unwrap();
        assert!(matches!(
            link.log_down[2 * 65 + 11],
            Message::UploadData(UploadData { packet: 10, .. })
        ));
        assert_eq!(out, expected);
        let restart = UploadCtl {
            code: UploadCode::Start,
            run: 2,
            block: 2,
        };
        assert_eq!(link.log_up.iter().filter(|&&c| c == restart).count(), 1);
        let mut sent = block_ends(&link.log_down);
        assert_eq!(sent.iter().filter(|&&b| b == 2).count(), 2);
        sent.dedup();
        assert_eq!(sent, (0..14).collect::<Vec<_>>());
    }

    #[test]
    fn a_run_cut_by_power_loss_uploads_what_survived() {
        let mut flash = Flash::new();
        let j = journal(&mut flash);
        let cut = j.used() as usize - 100; // inside run 3's second Samples record
        flash.bytes_mut()[cut..].fill(0xFF);
        let mut j = Journal::mount(&mut flash, 0, 16384).unwrap();
        let mut runs = Vec::new();
        j.runs(|r| runs.push(r)).unwrap();
        let run3 = runs[2];
        assert_eq!((run3.run, run3.session, run3.samples, run3.complete), (3, 2, 32, false));
        let expected = expected_bytes(j.flash().bytes(), 3);
        assert_eq!(expected.len() as u32, run3.bytes);
        let (mut server, mut client, mut link, mut out) =
            (UploadServer::new(), UploadClient::new(3), Link::new(), Vec::new());
        drive(&mut j, &mut server, &mut client, &mut link, &mut out).unwrap();
        assert_eq!(out, expected);
        let (kinds, got) = parse_upload(&out);
        assert_eq!(kinds, [RecordKind::RunStart, RecordKind::Samples]);
        assert_eq!(got, (0..32).map(|i| (i, sample(i))).collect::<Vec<_>>());
        assert_eq!(&out[HEADER_LEN..HEADER_LEN + 12], b"run metadata");
    }

    #[test]
    fn list_names_every_run_even_through_a_full_queue() {
        let mut flash = Flash::new();
        let mut j = journal(&mut flash);
        let mut server = UploadServer::new();
        server.on_ctl(UploadCtl {
            code: UploadCode::List,
            run: 0,
            block: 0,
        });
        let mut got = Vec::new();
        // A queue that takes one message per poll.
        for _ in 0..20 {
            let mut room = true;
            server.poll(&mut j, &mut |m| {
                core::mem::replace(&mut room, false) && {
                    got.push(m);
                    true
                }
            });
        }
        let entry = |run, session, samples| Message::UploadBlock(UploadBlock::RunEntry { run, session, samples });
        assert_eq!(
            got,
            [
                entry(1, 1, 35),
                entry(2, 1, 389),
                entry(3, 2, 64),
                Message::UploadBlock(UploadBlock::ListEnd { count: 3 })
            ]
        );
    }

    #[test]
    fn unknown_run_fails_and_resume_at_the_end_is_done() {
        let mut flash = Flash::new();
        let mut j = journal(&mut flash);
        let mut server = UploadServer::new();
        let (mut client, mut link, mut out) = (UploadClient::new(9), Link::new(), Vec::new());
        assert_eq!(
            drive(&mut j, &mut server, &mut client, &mut link, &mut out),
            Err(FailReason::NotFound)
        );
        // Session records carry run 0, which is never a run.
        let mut client = UploadClient::new(0);
        assert_eq!(
            drive(&mut j, &mut server, &mut client, &mut Link::new(), &mut out),
            Err(FailReason::NotFound)
        );
        let total = expected_bytes(j.flash().bytes(), 1).len() as u32;
        let mut client = UploadClient::resume(1, block_count(total) as u16);
        drive(&mut j, &mut server, &mut client, &mut Link::new(), &mut out).unwrap();
        assert!(out.is_empty() && client.is_done());
        assert!(!server.is_active());
    }

    #[test]
    fn client_rejects_foreign_and_inconsistent_messages() {
        let mut c = UploadClient::new(4);
        let info = |total_len| Message::UploadBlock(UploadBlock::RunInfo { run: 4, total_len });
        // Nothing is taken before RunInfo, and messages about other runs are ignored.
        assert_eq!(
            c.on_message(Message::UploadData(UploadData {
                packet: 0,
                bytes: [1; 7]
            })),
            ClientEvent::Nothing
        );
        assert_eq!(
            c.on_message(Message::UploadBlock(UploadBlock::NotFound { run: 5 })),
            ClientEvent::Nothing
        );
        assert_eq!(c.on_message(info(10)), ClientEvent::Nothing);
        assert_eq!(c.ack(), None);
        for (packet, b) in [(0u8, [1, 2, 3, 4, 5, 6, 7]), (1, [8, 9, 10, 0, 0, 0, 0])] {
            c.on_message(Message::UploadData(UploadData { packet, bytes: b }));
        }
        let data: [u8; 10] = core::array::from_fn(|i| i as u8 + 1);
        let end = |len, crc| Message::UploadBlock(UploadBlock::BlockEnd { block: 0, len, crc });
        // Wrong length for a 10-byte run: re-requested.
        let again = ClientEvent::Send(UploadCtl {
            code: UploadCode::Start,
            run: 4,
            block: 0,
        });
        assert_eq!(c.on_message(end(9, crc32(&data[..9]))), again);
        c.on_message(info(10));
        for (packet, b) in [(0u8, [1, 2, 3, 4, 5, 6, 7]), (1, [8, 9, 10, 0, 0, 0, 0])] {
            c.on_message(Message::UploadData(UploadData { packet, bytes: b }));
        }
        assert_eq!(
            c.on_message(end(10, crc32(&data))),
            ClientEvent::Block { index: 0, bytes: &data }
        );
        assert_eq!(c.on_timeout(), ClientEvent::Nothing);
        assert_eq!(
            c.ack(),
            Some(UploadCtl {
                code: UploadCode::Ack,
                run: 4,
                block: 0
            })
        );
        assert!(c.is_done());
        assert_eq!(c.on_message(info(10)), ClientEvent::Done);
        // A run whose size changes between requests is refused.
        let mut c = UploadClient::resume(4, 1);
        c.on_message(info(1000));
        c.on_timeout();
        assert_eq!(c.on_message(info(999)), ClientEvent::Failed(FailReason::LengthChanged));
    }
}
