//! Crash-safe, append-only journal of runs on NOR flash.
//!
//! The journal is a sequence of self-checking records written one after another into a flash
//! region. Every record, little-endian:
//!
//! | bytes | field                                                      |
//! |-------|------------------------------------------------------------|
//! | 2     | magic `0x4853` (`"SH"` on flash)                           |
//! | 1     | kind ([`RecordKind`])                                      |
//! | 1     | flags (written 0, ignored when read)                       |
//! | 2     | payload length in bytes                                    |
//! | 2     | session (power-cycle counter)                              |
//! | 2     | run                                                        |
//! | 4     | seq: record number, strictly increasing over the journal   |
//! | len   | payload                                                    |
//! | 4     | CRC-32 ([`crate::crc::crc32`]) over header and payload     |
//!
//! then padded with `0xFF` up to the flash's write size (at least 4 bytes). Records are never
//! rewritten, so a power cut can only damage the record being written. [`Journal::mount`] scans the
//! whole region: a record that fails its checks is skipped by searching forward, word by word, for
//! the next record whose magic and CRC are valid, and new records go after the last programmed word
//! so nothing is ever written over partly programmed bytes.
//!
//! Payloads: `Session` carries nothing, `RunStart` opaque run metadata, `Samples` a first sample
//! index (u32), a count (u16) and that many [`StoredSample`]s, `RunEnd` a [`RunSummary`].

use crate::crc::crc32;
use embedded_storage::nor_flash::{
    check_erase, check_read, check_write, ErrorType, NorFlash, NorFlashErrorKind, ReadNorFlash,
};

/// Record magic, `"SH"` when read as bytes.
pub const MAGIC: u16 = 0x4853;
/// Bytes of a record header.
pub const HEADER_LEN: usize = 14;
/// Bytes of the trailing CRC.
pub const CRC_LEN: usize = 4;
/// Largest payload a record may carry.
pub const MAX_PAYLOAD: usize = 512;
/// Largest record encoding (header, payload, CRC; without padding).
pub const MAX_RECORD_LEN: usize = HEADER_LEN + MAX_PAYLOAD + CRC_LEN;
/// Largest write/read granularity the journal supports.
const MAX_ALIGN: usize = 64;
/// Buffer size [`Journal::read_record`] needs: the largest record rounded up to the largest alignment.
pub const RECORD_BUF_LEN: usize = round_up(MAX_RECORD_LEN, MAX_ALIGN);
/// Bytes of one encoded [`StoredSample`].
pub const SAMPLE_LEN: usize = 15;
/// Bytes of the `Samples` payload before its samples (first index u32, count u16).
pub const SAMPLES_HEADER_LEN: usize = 6;
/// Most samples one `Samples` record holds (keeps a record within [`MAX_PAYLOAD`]).
pub const MAX_SAMPLES_PER_RECORD: usize = 32;
/// Bytes of a `RunEnd` payload.
pub const RUN_END_LEN: usize = 8;
/// Flash words are 4 bytes; records start on a word (or a larger write unit).
const WORD: usize = 4;
/// Bytes read at once while scanning for records.
const SCAN_CHUNK: usize = 64;

const _: () = assert!(SAMPLES_HEADER_LEN + MAX_SAMPLES_PER_RECORD * SAMPLE_LEN <= MAX_PAYLOAD);

const fn round_up(n: usize, align: usize) -> usize {
    n.div_ceil(align) * align
}

/// What a record holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum RecordKind {
    /// A power cycle began (no payload).
    Session = 1,
    /// A run began; the payload is the node's run metadata, opaque to the journal.
    RunStart = 2,
    /// A batch of samples of a run.
    Samples = 3,
    /// A run ended normally; the payload is a [`RunSummary`].
    RunEnd = 4,
}

impl RecordKind {
    /// The kind with this code, if any.
    pub fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            1 => RecordKind::Session,
            2 => RecordKind::RunStart,
            3 => RecordKind::Samples,
            4 => RecordKind::RunEnd,
            _ => return None,
        })
    }
}

/// The header of a record.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct RecordHeader {
    /// What the record holds.
    pub kind: RecordKind,
    /// Flag bits (written 0).
    pub flags: u8,
    /// Payload length in bytes.
    pub len: u16,
    /// Session (power cycle) the record was written in.
    pub session: u16,
    /// Run the record belongs to (0 for `Session` records).
    pub run: u16,
    /// Record number, strictly increasing over the journal.
    pub seq: u32,
}

impl RecordHeader {
    /// Bytes of the whole record encoding: header, payload and CRC, without flash padding.
    pub fn encoded_len(&self) -> usize {
        HEADER_LEN + usize::from(self.len) + CRC_LEN
    }

    /// The 14 header bytes.
    pub fn encode(&self) -> [u8; HEADER_LEN] {
        let mut h = [0u8; HEADER_LEN];
        h[0..2].copy_from_slice(&MAGIC.to_le_bytes());
        h[2] = self.kind as u8;
        h[3] = self.flags;
        h[4..6].copy_from_slice(&self.len.to_le_bytes());
        h[6..8].copy_from_slice(&self.session.to_le_bytes());
        h[8..10].copy_from_slice(&self.run.to_le_bytes());
        h[10..14].copy_from_slice(&self.seq.to_le_bytes());
        h
    }
}

/// Why bytes are not a valid record.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordError {
    /// The first two bytes are not [`MAGIC`].
    BadMagic,
    /// Fewer bytes than the header or the header's length needs.
    Truncated,
    /// The CRC does not match.
    Crc {
        /// CRC stored in the record.
        expected: u32,
        /// CRC computed over the record's header and payload.
        got: u32,
    },
    /// The kind byte is not a [`RecordKind`].
    BadKind,
    /// The payload length (or a `Samples` count) does not fit the kind.
    BadLen,
}

impl core::fmt::Display for RecordError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RecordError::BadMagic => f.write_str("bad record magic"),
            RecordError::Truncated => f.write_str("record truncated"),
            RecordError::Crc { expected, got } => {
                write!(f, "record CRC {got:08X}, stored {expected:08X}")
            }
            RecordError::BadKind => f.write_str("unknown record kind"),
            RecordError::BadLen => f.write_str("payload length does not fit the record kind"),
        }
    }
}

/// Why a journal operation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JournalError {
    /// No room left for the record.
    Full,
    /// The flash reported an error, or the region does not fit the flash's geometry.
    Flash,
    /// The payload exceeds [`MAX_PAYLOAD`] (or a sample batch [`MAX_SAMPLES_PER_RECORD`]), or a
    /// buffer is too small.
    TooLong,
    /// The payload does not have the shape its kind requires (readers would reject the record).
    BadPayload,
}

impl core::fmt::Display for JournalError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            JournalError::Full => "journal full",
            JournalError::Flash => "flash error",
            JournalError::TooLong => "payload or buffer size out of range",
            JournalError::BadPayload => "payload does not fit the record kind",
        })
    }
}

/// Length rules a kind imposes before the payload is looked at.
fn check_len(kind: RecordKind, len: usize) -> Result<(), RecordError> {
    let ok = len <= MAX_PAYLOAD
        && match kind {
            RecordKind::Session => len == 0,
            RecordKind::RunStart => true,
            RecordKind::Samples => {
                len >= SAMPLES_HEADER_LEN
                    && (len - SAMPLES_HEADER_LEN).is_multiple_of(SAMPLE_LEN)
                    && (len - SAMPLES_HEADER_LEN) / SAMPLE_LEN <= MAX_SAMPLES_PER_RECORD
            }
            RecordKind::RunEnd => len == RUN_END_LEN,
        };
    if ok {
        Ok(())
    } else {
        Err(RecordError::BadLen)
    }
}

/// Full payload rules of a kind (length and, for `Samples`, the count field).
fn check_payload(kind: RecordKind, payload: &[u8]) -> Result<(), RecordError> {
    check_len(kind, payload.len())?;
    if kind == RecordKind::Samples {
        Samples::parse(payload)?;
    }
    Ok(())
}

/// Parses and checks the header fields (magic, kind, length) of `bytes[..HEADER_LEN]`.
fn parse_header(bytes: &[u8]) -> Result<RecordHeader, RecordError> {
    let h: &[u8; HEADER_LEN] = bytes
        .get(..HEADER_LEN)
        .and_then(|h| h.try_into().ok())
        .ok_or(RecordError::Truncated)?;
    if u16::from_le_bytes([h[0], h[1]]) != MAGIC {
        return Err(RecordError::BadMagic);
    }
    let kind = RecordKind::from_u8(h[2]).ok_or(RecordError::BadKind)?;
    let len = u16::from_le_bytes([h[4], h[5]]);
    check_len(kind, usize::from(len))?;
    Ok(RecordHeader {
        kind,
        flags: h[3],
        len,
        session: u16::from_le_bytes([h[6], h[7]]),
        run: u16::from_le_bytes([h[8], h[9]]),
        seq: u32::from_le_bytes([h[10], h[11], h[12], h[13]]),
    })
}

/// Decodes the record at the start of `bytes`: its header, its payload and the bytes it occupies
/// (without flash padding). Never panics; any input that is not a whole valid record is an error.
pub fn decode_record(bytes: &[u8]) -> Result<(RecordHeader, &[u8], usize), RecordError> {
    let header = parse_header(bytes)?;
    let total = header.encoded_len();
    let body = bytes.get(..total).ok_or(RecordError::Truncated)?;
    let (signed, crc) = body.split_at(total - CRC_LEN);
    let expected = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    let got = crc32(signed);
    if expected != got {
        return Err(RecordError::Crc { expected, got });
    }
    let payload = &signed[HEADER_LEN..];
    check_payload(header.kind, payload)?;
    Ok((header, payload, total))
}

/// Encodes a record (header, payload, CRC; no padding) into `out`; returns its length.
pub fn encode_record(
    kind: RecordKind,
    session: u16,
    run: u16,
    seq: u32,
    payload: &[u8],
    out: &mut [u8],
) -> Result<usize, JournalError> {
    if payload.len() > MAX_PAYLOAD {
        return Err(JournalError::TooLong);
    }
    check_payload(kind, payload).map_err(|_| JournalError::BadPayload)?;
    let header = RecordHeader {
        kind,
        flags: 0,
        len: payload.len() as u16,
        session,
        run,
        seq,
    };
    let total = header.encoded_len();
    let out = out.get_mut(..total).ok_or(JournalError::TooLong)?;
    out[..HEADER_LEN].copy_from_slice(&header.encode());
    out[HEADER_LEN..total - CRC_LEN].copy_from_slice(payload);
    let crc = crc32(&out[..total - CRC_LEN]);
    out[total - CRC_LEN..].copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

/// One stored output sample, in the raw units of the sample frames ([`crate::protocol::SampleA`],
/// [`crate::protocol::SampleB`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct StoredSample {
    /// Draft, raw ×0.05 N.
    pub draft_raw: i32,
    /// Vertical force, raw ×0.05 N.
    pub vertical_raw: i32,
    /// Lateral force, raw ×0.05 N.
    pub lateral_raw: i32,
    /// Bridge temperature, raw ×0.01 °C.
    pub temp_raw: i16,
    /// [`crate::protocol::sample_flags`] bits.
    pub flags: u8,
}

impl StoredSample {
    /// The 15-byte little-endian encoding: draft, vertical, lateral (i32 each), temperature (i16),
    /// flags (u8).
    pub fn encode(&self) -> [u8; SAMPLE_LEN] {
        let mut b = [0u8; SAMPLE_LEN];
        b[0..4].copy_from_slice(&self.draft_raw.to_le_bytes());
        b[4..8].copy_from_slice(&self.vertical_raw.to_le_bytes());
        b[8..12].copy_from_slice(&self.lateral_raw.to_le_bytes());
        b[12..14].copy_from_slice(&self.temp_raw.to_le_bytes());
        b[14] = self.flags;
        b
    }

    /// Decodes the 15-byte encoding.
    pub fn decode(b: &[u8; SAMPLE_LEN]) -> Self {
        StoredSample {
            draft_raw: i32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            vertical_raw: i32::from_le_bytes([b[4], b[5], b[6], b[7]]),
            lateral_raw: i32::from_le_bytes([b[8], b[9], b[10], b[11]]),
            temp_raw: i16::from_le_bytes([b[12], b[13]]),
            flags: b[14],
        }
    }
}

/// Encodes a `Samples` payload into `out`; returns its length.
pub fn encode_samples(first_index: u32, samples: &[StoredSample], out: &mut [u8]) -> Result<usize, JournalError> {
    if samples.len() > MAX_SAMPLES_PER_RECORD {
        return Err(JournalError::TooLong);
    }
    let len = SAMPLES_HEADER_LEN + samples.len() * SAMPLE_LEN;
    let out = out.get_mut(..len).ok_or(JournalError::TooLong)?;
    out[0..4].copy_from_slice(&first_index.to_le_bytes());
    out[4..6].copy_from_slice(&(samples.len() as u16).to_le_bytes());
    for (chunk, s) in out[SAMPLES_HEADER_LEN..].chunks_exact_mut(SAMPLE_LEN).zip(samples) {
        chunk.copy_from_slice(&s.encode());
    }
    Ok(len)
}

/// Iterator over the samples of a `Samples` payload, yielding (run sample index, sample).
#[derive(Clone, Debug)]
pub struct Samples<'a> {
    first_index: u32,
    next: u32,
    rest: &'a [u8],
}

impl<'a> Samples<'a> {
    /// Checks a `Samples` payload: the count field must match the payload length.
    pub fn parse(payload: &'a [u8]) -> Result<Self, RecordError> {
        if payload.len() < SAMPLES_HEADER_LEN {
            return Err(RecordError::Truncated);
        }
        let first_index = u32::from_le_bytes([payload[0], payload[1], payload[2], payload[3]]);
        let count = usize::from(u16::from_le_bytes([payload[4], payload[5]]));
        let rest = &payload[SAMPLES_HEADER_LEN..];
        if count > MAX_SAMPLES_PER_RECORD || rest.len() != count * SAMPLE_LEN {
            return Err(RecordError::BadLen);
        }
        Ok(Samples {
            first_index,
            next: first_index,
            rest,
        })
    }

    /// Run sample index of the first sample of the record.
    pub fn first_index(&self) -> u32 {
        self.first_index
    }
}

impl Iterator for Samples<'_> {
    type Item = (u32, StoredSample);

    fn next(&mut self) -> Option<Self::Item> {
        let (head, rest) = self.rest.split_first_chunk::<SAMPLE_LEN>()?;
        self.rest = rest;
        let index = self.next;
        self.next = self.next.wrapping_add(1);
        Some((index, StoredSample::decode(head)))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = self.rest.len() / SAMPLE_LEN;
        (n, Some(n))
    }
}

impl ExactSizeIterator for Samples<'_> {}

/// Payload of a `RunEnd` record.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct RunSummary {
    /// Samples the node produced in the run.
    pub samples: u32,
    /// Samples that were not journaled.
    pub dropped: u32,
}

impl RunSummary {
    /// The 8-byte payload: samples u32, dropped u32.
    pub fn encode(&self) -> [u8; RUN_END_LEN] {
        let mut b = [0u8; RUN_END_LEN];
        b[0..4].copy_from_slice(&self.samples.to_le_bytes());
        b[4..8].copy_from_slice(&self.dropped.to_le_bytes());
        b
    }

    /// Decodes a `RunEnd` payload.
    pub fn decode(payload: &[u8]) -> Result<Self, RecordError> {
        let b: &[u8; RUN_END_LEN] = payload.try_into().map_err(|_| RecordError::BadLen)?;
        Ok(RunSummary {
            samples: u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            dropped: u32::from_le_bytes([b[4], b[5], b[6], b[7]]),
        })
    }
}

/// A stored run as [`Journal::runs`] lists it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RunInfo {
    /// Run number.
    pub run: u16,
    /// Session of the run's first record.
    pub session: u16,
    /// Samples stored in its `Samples` records.
    pub samples: u32,
    /// Samples known missing: the `RunEnd` count, or the gaps between stored sample indices when
    /// those are more (or the run has no `RunEnd`).
    pub dropped: u32,
    /// The run has its `RunEnd` record (false for a run cut by power loss).
    pub complete: bool,
    /// Total bytes of the run's record encodings (what an upload transfers).
    pub bytes: u32,
    /// Journal offset of the run's first record.
    pub offset: u32,
}

/// A simulated NOR flash held in RAM: 1-byte reads, 4-byte writes that AND bits into what is there
/// like real NOR, 4 KiB erase sectors that set bytes to `0xFF`. Out-of-bounds or misaligned
/// accesses are errors. Tests and the host rig cut power by editing [`RamFlash::bytes_mut`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RamFlash<const N: usize> {
    bytes: [u8; N],
}

impl<const N: usize> Default for RamFlash<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> RamFlash<N> {
    /// An erased flash.
    pub const fn new() -> Self {
        RamFlash { bytes: [0xFF; N] }
    }

    /// The flash contents.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The flash contents, writable without the NOR rules (to simulate power loss or corruption).
    pub fn bytes_mut(&mut self) -> &mut [u8] {
        &mut self.bytes
    }
}

impl<const N: usize> ErrorType for RamFlash<N> {
    type Error = NorFlashErrorKind;
}

impl<const N: usize> ReadNorFlash for RamFlash<N> {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), Self::Error> {
        check_read(self, offset, bytes.len())?;
        let at = offset as usize;
        bytes.copy_from_slice(&self.bytes[at..at + bytes.len()]);
        Ok(())
    }

    fn capacity(&self) -> usize {
        N
    }
}

impl<const N: usize> NorFlash for RamFlash<N> {
    const WRITE_SIZE: usize = 4;
    const ERASE_SIZE: usize = 4096;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), Self::Error> {
        check_erase(self, from, to)?;
        self.bytes[from as usize..to as usize].fill(0xFF);
        Ok(())
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), Self::Error> {
        check_write(self, offset, bytes.len())?;
        let at = offset as usize;
        for (cell, b) in self.bytes[at..at + bytes.len()].iter_mut().zip(bytes) {
            // Programming can only clear bits.
            *cell &= b;
        }
        Ok(())
    }
}

/// A record found by scanning.
#[derive(Clone, Copy, Debug)]
struct Found {
    header: RecordHeader,
    /// Offset of the record.
    start: u32,
    /// Offset just past its padding.
    next: u32,
}

/// The journal on a flash region.
///
/// Pass `&mut flash` as `F` to keep ownership of the flash.
#[derive(Debug)]
pub struct Journal<F> {
    flash: F,
    base: u32,
    size: u32,
    /// Record alignment and resync step: the larger of a word and the flash's read/write sizes.
    align: u32,
    /// Offset (from `base`) where the next record goes.
    write: u32,
    next_seq: u32,
    session: u16,
    max_run: u16,
    records: u32,
    damaged: u32,
}

impl<F: NorFlash> Journal<F> {
    /// Mounts the journal on `size` bytes of `flash` from `base` (both multiples of the erase size)
    /// and scans it; damaged records are skipped.
    pub fn mount(flash: F, base: u32, size: u32) -> Result<Self, JournalError> {
        let align = WORD.max(F::READ_SIZE).max(F::WRITE_SIZE);
        let erase = F::ERASE_SIZE;
        let end = base.checked_add(size).ok_or(JournalError::Flash)?;
        let geometry_ok = align.is_power_of_two()
            && align <= MAX_ALIGN
            && erase > 0
            && size > 0
            && (base as usize).is_multiple_of(erase)
            && (size as usize).is_multiple_of(erase)
            && (size as usize).is_multiple_of(align)
            && end as usize <= flash.capacity();
        if !geometry_ok {
            return Err(JournalError::Flash);
        }
        let mut j = Journal {
            flash,
            base,
            size,
            align: align as u32,
            write: 0,
            next_seq: 0,
            session: 0,
            max_run: 0,
            records: 0,
            damaged: 0,
        };
        j.rescan()?;
        Ok(j)
    }

    /// Rebuilds the in-RAM state from the flash contents.
    fn rescan(&mut self) -> Result<(), JournalError> {
        let mut buf = [0u8; RECORD_BUF_LEN];
        let (mut p, mut last_used) = (0u32, 0u32);
        let mut max_seq: Option<u32> = None;
        let (mut session, mut max_run, mut records, mut damaged) = (0u16, 0u16, 0u32, 0u32);
        loop {
            let mut skipped = false;
            let found = self.find_record(p, self.size, &mut buf, &mut last_used, &mut skipped)?;
            damaged += u32::from(skipped);
            let Some(f) = found else { break };
            let h = f.header;
            max_seq = Some(max_seq.map_or(h.seq, |s| s.max(h.seq)));
            session = session.max(h.session);
            max_run = max_run.max(h.run);
            records += 1;
            last_used = last_used.max(f.next);
            p = f.next;
        }
        self.write = last_used;
        self.next_seq = max_seq.map_or(0, |s| s.wrapping_add(1));
        self.session = session;
        self.max_run = max_run;
        self.records = records;
        self.damaged = damaged;
        Ok(())
    }

    fn read(&mut self, offset: u32, buf: &mut [u8]) -> Result<(), JournalError> {
        self.flash
            .read(self.base + offset, buf)
            .map_err(|_| JournalError::Flash)
    }

    /// The first valid record at or after `from` and wholly before `end`, its padded bytes left in
    /// `buf` (at least [`RECORD_BUF_LEN`] long). Every programmed word skipped on the way raises
    /// `last_used` past it and sets `skipped`.
    fn find_record(
        &mut self,
        from: u32,
        end: u32,
        buf: &mut [u8],
        last_used: &mut u32,
        skipped: &mut bool,
    ) -> Result<Option<Found>, JournalError> {
        let a = self.align;
        let mut chunk = [0u8; SCAN_CHUNK];
        let Some(mut p) = from.checked_next_multiple_of(a) else {
            return Ok(None);
        };
        while p < end && end - p >= a {
            let n = (SCAN_CHUNK as u32).min((end - p) / a * a);
            self.read(p, &mut chunk[..n as usize])?;
            for q in (0..n).step_by(a as usize) {
                let unit = &chunk[q as usize..(q + a) as usize];
                if unit.iter().all(|&b| b == 0xFF) {
                    continue;
                }
                if unit[..2] == MAGIC.to_le_bytes() {
                    if let Some(f) = self.try_record(p + q, end, buf)? {
                        return Ok(Some(f));
                    }
                }
                *last_used = (*last_used).max(p + q + a);
                *skipped = true;
            }
            p += n;
        }
        Ok(None)
    }

    /// The record at `at` if it is valid and ends before `end`.
    fn try_record(&mut self, at: u32, end: u32, buf: &mut [u8]) -> Result<Option<Found>, JournalError> {
        let a = self.align as usize;
        let room = (end - at) as usize;
        let head = round_up(HEADER_LEN, a);
        if room < head || buf.len() < RECORD_BUF_LEN {
            return Ok(None);
        }
        self.read(at, &mut buf[..head])?;
        let Ok(header) = parse_header(&buf[..HEADER_LEN]) else {
            return Ok(None);
        };
        let padded = round_up(header.encoded_len(), a);
        if room < padded {
            return Ok(None);
        }
        self.read(at + head as u32, &mut buf[head..padded])?;
        if decode_record(&buf[..header.encoded_len()]).is_err() {
            return Ok(None);
        }
        Ok(Some(Found {
            header,
            start: at,
            next: at + padded as u32,
        }))
    }

    /// Writes a record after the last programmed word.
    fn write_record(&mut self, kind: RecordKind, session: u16, run: u16, payload: &[u8]) -> Result<(), JournalError> {
        let mut buf = [0xFFu8; RECORD_BUF_LEN];
        let total = encode_record(kind, session, run, self.next_seq, payload, &mut buf)?;
        let padded = round_up(total, self.align as usize);
        if ((self.size - self.write) as usize) < padded {
            return Err(JournalError::Full);
        }
        let at = self.write;
        // Advance first: a failed write may still have programmed some of these bytes.
        self.write += padded as u32;
        self.next_seq = self.next_seq.wrapping_add(1);
        self.flash
            .write(self.base + at, &buf[..padded])
            .map_err(|_| JournalError::Flash)?;
        self.records += 1;
        self.max_run = self.max_run.max(run);
        Ok(())
    }

    /// Starts a new session (power cycle): writes a `Session` record numbered one above the highest
    /// session seen; later records carry it. Returns the session number.
    pub fn start_session(&mut self) -> Result<u16, JournalError> {
        // The session belongs to this power cycle even if its record cannot be written.
        self.session = self.session.wrapping_add(1);
        self.write_record(RecordKind::Session, self.session, 0, &[])?;
        Ok(self.session)
    }

    /// Appends a record of `kind` for `run` in the current session. The payload must have the
    /// shape of its kind ([`JournalError::BadPayload`] otherwise), at most [`MAX_PAYLOAD`] bytes.
    pub fn append(&mut self, kind: RecordKind, run: u16, payload: &[u8]) -> Result<(), JournalError> {
        self.write_record(kind, self.session, run, payload)
    }

    /// Appends a `Samples` record of up to [`MAX_SAMPLES_PER_RECORD`] samples.
    pub fn append_samples(&mut self, run: u16, first_index: u32, samples: &[StoredSample]) -> Result<(), JournalError> {
        let mut buf = [0u8; MAX_PAYLOAD];
        let n = encode_samples(first_index, samples, &mut buf)?;
        self.append(RecordKind::Samples, run, &buf[..n])
    }

    /// Appends the `RunEnd` record of `run`.
    pub fn append_run_end(&mut self, run: u16, summary: RunSummary) -> Result<(), JournalError> {
        self.append(RecordKind::RunEnd, run, &summary.encode())
    }

    /// The session records are being written in (0 before any session was started on an empty
    /// journal).
    pub fn session(&self) -> u16 {
        self.session
    }

    /// Number for a new run: one above the highest run seen.
    pub fn next_run(&self) -> u16 {
        self.max_run.wrapping_add(1)
    }

    /// Fraction of the region used, 0–1.
    pub fn fill(&self) -> f32 {
        self.write as f32 / self.size as f32
    }

    /// Bytes of the region used (offset where the next record goes).
    pub fn used(&self) -> u32 {
        self.write
    }

    /// Size of the region in bytes.
    pub fn size(&self) -> u32 {
        self.size
    }

    /// Valid records in the journal.
    pub fn record_count(&self) -> u32 {
        self.records
    }

    /// Damaged stretches (programmed bytes that are not a valid record) found at mount.
    pub fn damaged_regions(&self) -> u32 {
        self.damaged
    }

    /// Erases the whole region. The session number in RAM is kept, so records written afterwards
    /// still carry this power cycle's session.
    pub fn erase_all(&mut self) -> Result<(), JournalError> {
        let session = self.session;
        let erased = self
            .flash
            .erase(self.base, self.base + self.size)
            .map_err(|_| JournalError::Flash);
        // Even a failed erase changed the flash: take the state from what is there now.
        let rescanned = self.rescan();
        self.session = self.session.max(session);
        erased.and(rescanned)
    }

    /// Reads the first valid record at or after journal offset `offset` (skipping damage) into
    /// `buf`, which must hold [`RECORD_BUF_LEN`] bytes. `buf[..header.encoded_len()]` is then the
    /// record's exact encoding, its payload `buf[HEADER_LEN..HEADER_LEN + len]`. Returns the header
    /// and the offset to read the next record from, or `None` past the last record.
    pub fn read_record(&mut self, offset: u32, buf: &mut [u8]) -> Result<Option<(RecordHeader, u32)>, JournalError> {
        if buf.len() < RECORD_BUF_LEN {
            return Err(JournalError::TooLong);
        }
        let (mut last_used, mut skipped) = (0, false);
        let found = self.find_record(offset, self.write, buf, &mut last_used, &mut skipped)?;
        Ok(found.map(|f| (f.header, f.next)))
    }

    /// The run whose first record is the first non-`Session` record at or after `offset`, and the
    /// offset to look for the following run from. A run is a stretch of consecutive records with
    /// the same run number (`Session` records in between are ignored), as the node writes them.
    pub fn run_at(&mut self, offset: u32) -> Result<Option<(RunInfo, u32)>, JournalError> {
        let mut buf = [0u8; RECORD_BUF_LEN];
        let (mut last_used, mut skipped) = (0, false);
        let mut p = offset;
        let mut cur: Option<RunInfo> = None;
        let mut summary: Option<RunSummary> = None;
        let (mut expected, mut gaps) = (None::<u32>, 0u32);
        while let Some(f) = self.find_record(p, self.write, &mut buf, &mut last_used, &mut skipped)? {
            let h = f.header;
            p = f.next;
            if h.kind == RecordKind::Session {
                continue;
            }
            if cur.is_some_and(|c| c.run != h.run) {
                // The next run begins here.
                p = f.start;
                break;
            }
            let info = cur.get_or_insert(RunInfo {
                run: h.run,
                session: h.session,
                samples: 0,
                dropped: 0,
                complete: false,
                bytes: 0,
                offset: f.start,
            });
            info.bytes = info.bytes.saturating_add(h.encoded_len() as u32);
            let payload = &buf[HEADER_LEN..HEADER_LEN + usize::from(h.len)];
            match h.kind {
                RecordKind::Samples => {
                    if let Ok(s) = Samples::parse(payload) {
                        let n = s.len() as u32;
                        if let Some(e) = expected {
                            // Only forward jumps are gaps; a repeated index is not a loss.
                            if s.first_index() > e {
                                gaps = gaps.saturating_add(s.first_index() - e);
                            }
                        }
                        expected = Some(s.first_index().wrapping_add(n));
                        info.samples = info.samples.saturating_add(n);
                    }
                }
                RecordKind::RunEnd => {
                    info.complete = true;
                    summary = RunSummary::decode(payload).ok();
                }
                _ => {}
            }
        }
        Ok(cur.map(|mut c| {
            c.dropped = summary.map_or(0, |s| s.dropped).max(gaps);
            (c, p)
        }))
    }

    /// Calls `f` for every stored run, in journal order (see [`Journal::run_at`]).
    pub fn runs(&mut self, mut f: impl FnMut(RunInfo)) -> Result<(), JournalError> {
        let mut offset = 0;
        while let Some((info, next)) = self.run_at(offset)? {
            f(info);
            offset = next;
        }
        Ok(())
    }

    /// The flash.
    pub fn flash(&self) -> &F {
        &self.flash
    }

    /// Unmounts the journal, giving the flash back.
    pub fn into_flash(self) -> F {
        self.flash
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;
    use proptest::prelude::*;
    use std::vec::Vec;

    type Flash = RamFlash<4096>;

    /// A deterministic, varied sample (signs, temperatures, flags all change).
    fn sample(i: u32) -> StoredSample {
        let i = i as i32;
        StoredSample {
            draft_raw: 37 * i - 5000,
            vertical_raw: -11 * i,
            lateral_raw: 3 * i - 7,
            temp_raw: (2150 + i) as i16,
            flags: (i % 16) as u8,
        }
    }

    fn samples(from: u32, n: u32) -> Vec<StoredSample> {
        (from..from + n).map(sample).collect()
    }

    /// Bytes a record of `payload_len` occupies on a 4-byte-write flash, from the layout spec.
    fn on_flash(payload_len: usize) -> usize {
        (14 + payload_len + 4).div_ceil(4) * 4
    }

    /// Every record the public read API returns: (offset, exact encoding).
    fn records<F: NorFlash>(j: &mut Journal<F>) -> Vec<(u32, Vec<u8>)> {
        let mut buf = [0u8; RECORD_BUF_LEN];
        let (mut out, mut off) = (Vec::new(), 0);
        while let Some((h, next)) = j.read_record(off, &mut buf).unwrap() {
            let len = h.encoded_len();
            out.push((next - len.next_multiple_of(4) as u32, buf[..len].to_vec()));
            off = next;
        }
        out
    }

    fn header_of(rec: &[u8]) -> RecordHeader {
        decode_record(rec).unwrap().0
    }

    /// Session, RunStart, three Samples records (32, 7 and 1 samples), RunEnd.
    fn write_run<F: NorFlash>(j: &mut Journal<F>) {
        j.start_session().unwrap();
        let run = j.next_run();
        j.append(RecordKind::RunStart, run, b"fw=1.0 cal=42").unwrap();
        let mut index = 0;
        for n in [32, 7, 1] {
            j.append_samples(run, index, &samples(index, n)).unwrap();
            index += n;
        }
        j.append_run_end(
            run,
            RunSummary {
                samples: index,
                dropped: 0,
            },
        )
        .unwrap();
    }

    #[test]
    fn ram_flash_behaves_like_nor() {
        let mut f = RamFlash::<8192>::new();
        assert!(f.bytes().iter().all(|&b| b == 0xFF));
        f.write(8, &[0x0F, 0xF0, 0xAA, 0x55]).unwrap();
        f.write(8, &[0xF0, 0xF0, 0xFF, 0x00]).unwrap();
        // Programming only clears bits: the result is the AND of both writes.
        assert_eq!(&f.bytes()[8..12], &[0x00, 0xF0, 0xAA, 0x00]);
        assert_eq!(f.write(6, &[0; 4]), Err(NorFlashErrorKind::NotAligned));
        assert_eq!(f.write(8, &[0; 3]), Err(NorFlashErrorKind::NotAligned));
        assert_eq!(f.write(8192, &[0; 4]), Err(NorFlashErrorKind::OutOfBounds));
        let mut b = [0u8; 3];
        f.read(9, &mut b).unwrap();
        assert_eq!(b, [0xF0, 0xAA, 0x00]);
        assert_eq!(f.read(8190, &mut b), Err(NorFlashErrorKind::OutOfBounds));
        assert_eq!(f.erase(0, 100), Err(NorFlashErrorKind::NotAligned));
        assert_eq!(f.erase(0, 12288), Err(NorFlashErrorKind::OutOfBounds));
        f.erase(0, 4096).unwrap();
        assert!(f.bytes().iter().all(|&b| b == 0xFF));
    }

    #[test]
    fn session_record_has_the_specified_layout() {
        let mut flash = Flash::new();
        let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
        assert_eq!(j.start_session(), Ok(1));
        let header = [0x53, 0x48, 1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0];
        let crc = crate::crc::crc32(&header).to_le_bytes();
        let bytes = flash.bytes();
        assert_eq!(&bytes[..14], &header);
        assert_eq!(&bytes[14..18], &crc);
        // Padded to the 4-byte write size, then erased flash.
        assert_eq!(&bytes[18..24], &[0xFF; 6]);
    }

    #[test]
    fn samples_payload_has_the_specified_layout() {
        let s = StoredSample {
            draft_raw: -2,
            vertical_raw: 0x0001_2345,
            lateral_raw: -(1 << 19),
            temp_raw: -2500,
            flags: 0x0A,
        };
        let mut out = [0u8; 64];
        let n = encode_samples(0x0102_0304, &[s], &mut out).unwrap();
        let expected = [
            0x04, 0x03, 0x02, 0x01, 0x01, 0x00, // first index, count
            0xFE, 0xFF, 0xFF, 0xFF, // draft -2
            0x45, 0x23, 0x01, 0x00, // vertical
            0x00, 0x00, 0xF8, 0xFF, // lateral -2^19
            0x3C, 0xF6, // temperature -2500 = 0xF63C
            0x0A, // flags
        ];
        assert_eq!(&out[..n], &expected);
        let mut it = Samples::parse(&out[..n]).unwrap();
        assert_eq!(it.first_index(), 0x0102_0304);
        assert_eq!(it.len(), 1);
        assert_eq!(it.next(), Some((0x0102_0304, s)));
        assert_eq!(it.next(), None);
        // A count that disagrees with the length is rejected.
        out[4] = 2;
        assert_eq!(Samples::parse(&out[..n]).err(), Some(RecordError::BadLen));
    }

    #[test]
    fn decode_record_names_what_failed() {
        let mut rec = [0u8; 64];
        let n = encode_record(
            RecordKind::RunEnd,
            3,
            7,
            9,
            &RunSummary { samples: 5, dropped: 1 }.encode(),
            &mut rec,
        )
        .unwrap();
        assert_eq!(n, 14 + 8 + 4);
        let (h, payload, used) = decode_record(&rec[..n + 5]).unwrap();
        assert_eq!(
            h,
            RecordHeader {
                kind: RecordKind::RunEnd,
                flags: 0,
                len: 8,
                session: 3,
                run: 7,
                seq: 9
            }
        );
        assert_eq!(used, n);
        assert_eq!(RunSummary::decode(payload), Ok(RunSummary { samples: 5, dropped: 1 }));

        assert_eq!(decode_record(&rec[..13]).err(), Some(RecordError::Truncated));
        assert_eq!(decode_record(&rec[..n - 1]).err(), Some(RecordError::Truncated));
        let mut bad = rec;
        bad[0] = 0x54;
        assert_eq!(decode_record(&bad).err(), Some(RecordError::BadMagic));
        let mut bad = rec;
        bad[2] = 9;
        assert_eq!(decode_record(&bad).err(), Some(RecordError::BadKind));
        let mut bad = rec;
        bad[4] = 7; // a RunEnd payload is 8 bytes
        assert_eq!(decode_record(&bad).err(), Some(RecordError::BadLen));
        let mut bad = rec;
        bad[16] ^= 0x01;
        let stored = u32::from_le_bytes([rec[22], rec[23], rec[24], rec[25]]);
        assert_eq!(
            decode_record(&bad).err(),
            Some(RecordError::Crc {
                expected: stored,
                got: crate::crc::crc32(&bad[..22])
            })
        );
    }

    #[test]
    fn sessions_and_runs_continue_across_mounts() {
        let mut flash = Flash::new();
        let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
        assert_eq!((j.record_count(), j.next_run(), j.session(), j.fill()), (0, 1, 0, 0.0));
        write_run(&mut j);
        let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
        assert_eq!((j.record_count(), j.next_run(), j.session()), (6, 2, 1));
        assert_eq!(j.damaged_regions(), 0);
        assert_eq!(j.start_session(), Ok(2));
        let seqs: Vec<u32> = records(&mut j).iter().map(|r| header_of(&r.1).seq).collect();
        assert_eq!(seqs, [0, 1, 2, 3, 4, 5, 6]);
    }

    #[test]
    fn runs_are_listed_with_counts_including_a_cut_run() {
        let mut flash = Flash::new();
        let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
        j.start_session().unwrap();
        j.append(RecordKind::RunStart, 1, b"m").unwrap();
        j.append_samples(1, 0, &samples(0, 32)).unwrap();
        j.append_samples(1, 32, &samples(32, 8)).unwrap();
        j.append_run_end(
            1,
            RunSummary {
                samples: 43,
                dropped: 3,
            },
        )
        .unwrap();
        j.start_session().unwrap();
        j.append(RecordKind::RunStart, 2, b"meta").unwrap();
        j.append_samples(2, 0, &samples(0, 10)).unwrap();
        // Five samples were never stored: indices 10–14.
        j.append_samples(2, 15, &samples(15, 5)).unwrap();
        let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
        let mut runs = Vec::new();
        j.runs(|r| runs.push(r)).unwrap();
        let run1_bytes = (18 + 1) + (24 + 32 * 15) + (24 + 8 * 15) + 26;
        let run2_bytes = (18 + 4) + (24 + 10 * 15) + (24 + 5 * 15);
        let run2_offset =
            on_flash(0) + on_flash(1) + on_flash(6 + 32 * 15) + on_flash(6 + 8 * 15) + on_flash(8) + on_flash(0);
        assert_eq!(
            runs,
            [
                RunInfo {
                    run: 1,
                    session: 1,
                    samples: 40,
                    dropped: 3,
                    complete: true,
                    bytes: run1_bytes,
                    offset: 20
                },
                RunInfo {
                    run: 2,
                    session: 2,
                    samples: 15,
                    dropped: 5,
                    complete: false,
                    bytes: run2_bytes,
                    offset: run2_offset as u32,
                },
            ]
        );
        assert_eq!(j.next_run(), 3);
    }

    #[test]
    fn limits_and_errors() {
        let mut flash = Flash::new();
        let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
        assert_eq!(
            j.append(RecordKind::RunStart, 1, &[0; MAX_PAYLOAD + 1]),
            Err(JournalError::TooLong)
        );
        assert_eq!(j.append(RecordKind::Samples, 1, &[0; 7]), Err(JournalError::BadPayload));
        assert_eq!(j.append(RecordKind::RunEnd, 1, &[0; 7]), Err(JournalError::BadPayload));
        assert_eq!(j.append(RecordKind::Session, 1, &[0; 1]), Err(JournalError::BadPayload));
        assert_eq!(j.append_samples(1, 0, &samples(0, 33)), Err(JournalError::TooLong));
        let mut small = [0u8; RECORD_BUF_LEN - 1];
        assert_eq!(j.read_record(0, &mut small), Err(JournalError::TooLong));
        assert_eq!(j.record_count(), 0);
        // A full record of 32 samples takes 14 + 486 + 4 = 504 bytes: eight fit in 4096.
        for i in 0..8 {
            j.append_samples(1, i * 32, &samples(i * 32, 32)).unwrap();
        }
        assert_eq!(j.append_samples(1, 256, &samples(256, 32)), Err(JournalError::Full));
        assert_eq!(j.fill(), 4032.0 / 4096.0);
        // A smaller record still fits in the 64 bytes left.
        j.append_run_end(
            1,
            RunSummary {
                samples: 256,
                dropped: 32,
            },
        )
        .unwrap();
        assert_eq!(j.used(), 4032 + 28);
        j.erase_all().unwrap();
        assert_eq!((j.record_count(), j.used(), j.next_run()), (0, 0, 1));
        assert!(flash.bytes().iter().all(|&b| b == 0xFF));
    }

    #[test]
    fn region_must_fit_the_flash_geometry() {
        let mut flash = RamFlash::<8192>::new();
        assert!(Journal::mount(&mut flash, 100, 4096).is_err());
        assert!(Journal::mount(&mut flash, 0, 0).is_err());
        assert!(Journal::mount(&mut flash, 0, 5000).is_err());
        assert!(Journal::mount(&mut flash, 4096, 8192).is_err());
        assert!(Journal::mount(&mut flash, u32::MAX - 4095, 8192).is_err());
        // A journal in the second sector leaves the first one alone.
        let mut j = Journal::mount(&mut flash, 4096, 4096).unwrap();
        write_run(&mut j);
        j.erase_all().unwrap();
        write_run(&mut j);
        assert!(flash.bytes()[..4096].iter().all(|&b| b == 0xFF));
        assert_eq!(&flash.bytes()[4096..4098], &[0x53, 0x48]);
    }

    /// Fixed-seed xorshift32, for garbage that is the same on every run.
    fn garbage(seed: u32, out: &mut [u8]) {
        let mut x = seed | 1;
        for b in out {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            *b = x as u8;
        }
    }

    #[derive(Clone, Copy, Debug, PartialEq)]
    enum Damage {
        /// Power cut: bytes from k on never programmed.
        Truncate,
        /// One bit of byte k flipped.
        BitFlip,
        /// Byte k inverted.
        Invert,
        /// Bytes from k to the end of the written area are random.
        GarbleTail,
    }

    #[test]
    fn every_cut_and_corruption_point_recovers_what_was_intact() {
        let mut flash = Flash::new();
        let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
        write_run(&mut j);
        let written = records(&mut j);
        let end = j.used() as usize;
        let image = flash.bytes().to_vec();
        // The records sit where the layout puts them.
        let sizes = [
            on_flash(0),
            on_flash(13),
            on_flash(6 + 32 * 15),
            on_flash(6 + 7 * 15),
            on_flash(6 + 15),
            on_flash(8),
        ];
        let mut offset = 0;
        for (rec, size) in written.iter().zip(sizes) {
            assert_eq!(rec.0 as usize, offset);
            offset += size;
        }
        assert_eq!((written.len(), end), (6, offset));

        for k in 0..end {
            for damage in [Damage::Truncate, Damage::BitFlip, Damage::Invert, Damage::GarbleTail] {
                let mut flash = Flash::new();
                let bytes = flash.bytes_mut();
                bytes.copy_from_slice(&image);
                match damage {
                    Damage::Truncate => bytes[k..].fill(0xFF),
                    Damage::BitFlip => bytes[k] ^= 1 << (k % 8),
                    Damage::Invert => bytes[k] = !bytes[k],
                    Damage::GarbleTail => garbage(0x5EED_0000 ^ k as u32, &mut bytes[k..end]),
                }
                let ctx = || std::format!("{damage:?} at byte {k}");
                let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
                let got = records(&mut j);
                for r in &got {
                    assert!(written.contains(r), "{}: invented record at {}", ctx(), r.0);
                }
                for w in &written {
                    let wholly_before = w.0 as usize + w.1.len() <= k;
                    let hit = (w.0 as usize..w.0 as usize + w.1.len()).contains(&k);
                    let single_byte = matches!(damage, Damage::BitFlip | Damage::Invert);
                    if wholly_before || (single_byte && !hit) {
                        assert!(got.contains(w), "{}: lost record at {}", ctx(), w.0);
                    }
                }

                // Carry on after recovery: a new session and a new run.
                let max_session = got.iter().map(|r| header_of(&r.1).session).max().unwrap_or(0);
                let max_run = got.iter().map(|r| header_of(&r.1).run).max().unwrap_or(0);
                assert_eq!(j.start_session(), Ok(max_session + 1), "{}", ctx());
                let run = j.next_run();
                assert_eq!(run, max_run + 1, "{}", ctx());
                j.append_samples(run, 0, &samples(0, 3)).unwrap();
                let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
                let again = records(&mut j);
                assert_eq!(again.len(), got.len() + 2, "{}", ctx());
                assert_eq!(&again[..got.len()], &got[..], "{}", ctx());
                let session = header_of(&again[got.len()].1);
                assert_eq!((session.kind, session.session), (RecordKind::Session, max_session + 1));
                let (h, payload, _) = decode_record(&again[got.len() + 1].1).unwrap();
                assert_eq!((h.kind, h.run, h.session), (RecordKind::Samples, run, max_session + 1));
                let stored: Vec<StoredSample> = Samples::parse(payload).unwrap().map(|(_, s)| s).collect();
                assert_eq!(stored, samples(0, 3));
                let seqs: Vec<u32> = again.iter().map(|r| header_of(&r.1).seq).collect();
                assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{}: seq {seqs:?}", ctx());
            }
        }
    }

    /// Offset just past the last word holding a programmed (non-0xFF) byte.
    fn flash_end_of_programmed(bytes: &[u8]) -> usize {
        bytes
            .iter()
            .rposition(|&b| b != 0xFF)
            .map_or(0, |i| (i + 1).next_multiple_of(4))
    }

    proptest! {
        #[test]
        fn decode_record_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            if let Ok((h, payload, used)) = decode_record(&bytes) {
                prop_assert!(used <= bytes.len());
                let mut again = [0u8; MAX_RECORD_LEN];
                let n = encode_record(h.kind, h.session, h.run, h.seq, payload, &mut again).unwrap();
                prop_assert_eq!(n, used);
                // Flags are carried but written as zero.
                if h.flags == 0 {
                    prop_assert_eq!(&again[..n], &bytes[..n]);
                }
            }
        }

        #[test]
        fn a_header_with_a_good_magic_never_panics(
            kind in 0u8..6,
            len in 0u16..600,
            rest in proptest::collection::vec(any::<u8>(), 0..600),
        ) {
            let mut bytes = std::vec![0x53, 0x48, kind, 0];
            bytes.extend_from_slice(&len.to_le_bytes());
            bytes.extend_from_slice(&rest);
            let _ = decode_record(&bytes);
        }

        #[test]
        fn mount_never_panics_on_random_flash(
            junk in proptest::collection::vec(any::<u8>(), 0..3000),
            magics in proptest::collection::vec((0usize..750, 0u8..6, 0u16..600), 0..40),
        ) {
            let mut flash = Flash::new();
            let bytes = flash.bytes_mut();
            bytes[..junk.len()].copy_from_slice(&junk);
            // Plant plausible headers so the record parser, not just the magic check, is exercised.
            for (word, kind, len) in magics {
                let at = word * 4;
                if at + 6 <= junk.len() {
                    bytes[at..at + 2].copy_from_slice(&MAGIC.to_le_bytes());
                    bytes[at + 2] = kind;
                    bytes[at + 4..at + 6].copy_from_slice(&len.to_le_bytes());
                }
            }
            let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
            // Nothing may ever be written over programmed bytes.
            let programmed_end = flash_end_of_programmed(j.flash().bytes());
            prop_assert!(j.used() as usize >= programmed_end);
            let found = records(&mut j);
            let mut runs = 0;
            j.runs(|_| runs += 1).unwrap();
            prop_assert!(runs <= found.len());
            let before = found.len();
            match j.start_session() {
                Ok(_) => {
                    let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
                    prop_assert_eq!(records(&mut j).len(), before + 1);
                }
                Err(e) => prop_assert_eq!(e, JournalError::Full),
            }
        }

        #[test]
        fn a_record_amid_garbage_is_found(
            junk in proptest::collection::vec(any::<u8>(), 0..2000),
            at_word in 0usize..500,
            n in 0u32..=32,
        ) {
            let mut rec = [0u8; MAX_RECORD_LEN];
            let mut payload = [0u8; MAX_PAYLOAD];
            let p = encode_samples(7, &samples(7, n), &mut payload).unwrap();
            let len = encode_record(RecordKind::Samples, 4, 5, 6, &payload[..p], &mut rec).unwrap();
            let mut flash = Flash::new();
            let bytes = flash.bytes_mut();
            bytes[..junk.len()].copy_from_slice(&junk);
            let at = (at_word * 4).min(4096 - 520);
            bytes[at..at + len].copy_from_slice(&rec[..len]);
            let mut j = Journal::mount(&mut flash, 0, 4096).unwrap();
            let found = records(&mut j);
            prop_assert!(found.iter().any(|r| r.0 as usize == at && r.1 == rec[..len]));
        }
    }
}
