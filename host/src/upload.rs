//! `shovel upload`: fetches a stored run from a unit's journal with the firmware's block-transfer
//! client (CRC per block, ack, resume). Verified blocks are appended to `<out>.part`; an interrupted
//! upload resumes from the blocks already there; the finished file is checked record by record and
//! only then renamed to `<out>`.

use crate::bus::{AnyBus, BusSpec, CanBus};
use crate::decode::{DecodedRun, RunDecoder};
use crate::frame::CanFrame;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use shovel_firmware::journal::{self, RecordKind, RunSummary, Samples};
use shovel_firmware::protocol::{
    self, Message, UploadBlock, UploadCode, UploadCtl, HOST_SA, UNIT_SA, UPLOAD_BLOCK_SIZE,
};
use shovel_firmware::upload::{ClientEvent, UploadClient};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A stored run as the unit lists it.
#[derive(Clone, Debug, Serialize, PartialEq, Eq)]
pub struct StoredRun {
    /// Run number.
    pub run: u16,
    /// Session it was recorded in.
    pub session: u16,
    /// Samples stored (saturating at 65535 in the listing).
    pub samples: u32,
}

/// Result of an upload.
#[derive(Clone, Debug, Serialize)]
pub struct UploadReport {
    /// Run number.
    pub run: u16,
    /// Output file.
    pub file: String,
    /// Bytes.
    pub bytes: u64,
    /// Blocks transferred in this invocation.
    pub blocks: u64,
    /// Re-requests after a timeout or a bad block.
    pub retries: u64,
    /// Block the transfer resumed from (0 for a fresh one).
    pub resumed_from_block: u16,
}

/// Decodes the bytes of an uploaded run (the concatenated journal records) into a run.
pub fn decode_run_bytes(bytes: &[u8]) -> Result<DecodedRun> {
    let mut dec = RunDecoder::new();
    let mut at = 0usize;
    let mut run_no = None;
    while at < bytes.len() {
        let (h, payload, used) =
            journal::decode_record(&bytes[at..]).map_err(|e| anyhow::anyhow!("record at byte {at}: {e}"))?;
        if *run_no.get_or_insert(h.run) != h.run {
            bail!(
                "record at byte {at} belongs to run {}, not run {}",
                h.run,
                run_no.unwrap_or(0)
            );
        }
        match h.kind {
            RecordKind::RunStart => {
                for page in payload.chunks_exact(8) {
                    let mut data = [0u8; 8];
                    data.copy_from_slice(page);
                    let f = protocol::Frame {
                        id: protocol::make_id(protocol::pgn::RUN_META, UNIT_SA),
                        len: 8,
                        data,
                    };
                    match Message::decode(&f) {
                        Ok((Message::RunMeta(m), _)) => dec.meta.apply(m),
                        _ => bail!("record at byte {at}: run metadata page is not valid"),
                    }
                }
            }
            RecordKind::Samples => {
                let s = Samples::parse(payload).map_err(|e| anyhow::anyhow!("record at byte {at}: {e}"))?;
                for (index, sample) in s {
                    dec.push_stored(u64::from(index), &sample)
                        .map_err(|e| anyhow::anyhow!("record at byte {at}: {e}"))?;
                }
            }
            RecordKind::RunEnd => {
                let s = RunSummary::decode(payload).map_err(|e| anyhow::anyhow!("record at byte {at}: {e}"))?;
                dec.stats.unit_dropped = u64::from(s.dropped);
            }
            RecordKind::Session => {}
        }
        at += used;
    }
    Ok(dec.finish())
}

fn ctl_frame(ctl: UploadCtl) -> CanFrame {
    Message::UploadCtl(ctl).encode(HOST_SA).into()
}

/// Waits for the next upload message from the unit, or `None` on timeout. Status and sample frames
/// do not count: the timeout measures the transfer's progress.
async fn next_msg(bus: &mut AnyBus, timeout: Duration) -> Result<Option<Message>> {
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        let r = match tokio::time::timeout_at(deadline, bus.recv()).await {
            Err(_) => return Ok(None),
            Ok(r) => r?,
        };
        let Some(pf) = r.frame.to_protocol() else { continue };
        if let Ok((m @ (Message::UploadData(_) | Message::UploadBlock(_)), UNIT_SA)) = Message::decode(&pf) {
            return Ok(Some(m));
        }
    }
}

/// Lists the runs stored on the unit.
pub async fn list(bus: &BusSpec, timeout: Duration) -> Result<Vec<StoredRun>> {
    let mut b = AnyBus::open(bus).await?;
    b.send(&ctl_frame(UploadCtl {
        code: UploadCode::List,
        run: 0,
        block: 0,
    }))
    .await?;
    let mut runs = Vec::new();
    loop {
        match next_msg(&mut b, timeout * 4).await? {
            None => bail!("the unit did not answer the run list within {:?}", timeout * 4),
            Some(Message::UploadBlock(UploadBlock::RunEntry { run, session, samples })) => {
                runs.push(StoredRun { run, session, samples })
            }
            Some(Message::UploadBlock(UploadBlock::ListEnd { .. })) => return Ok(runs),
            Some(_) => {}
        }
    }
}

fn part_path(out: &Path) -> PathBuf {
    let mut p = out.as_os_str().to_owned();
    p.push(".part");
    PathBuf::from(p)
}

/// Fetches run `run` into `out`, resuming from `<out>.part` if an earlier attempt left one.
/// `stop_after` ends the transfer after that many blocks, leaving `<out>.part` for a later resume
/// (what a link drop does; used to test resuming).
pub async fn fetch(
    bus: &BusSpec,
    run: u16,
    out: &Path,
    timeout: Duration,
    stop_after: Option<u64>,
) -> Result<UploadReport> {
    let part = part_path(out);
    let have = std::fs::metadata(&part).map(|m| m.len()).unwrap_or(0);
    // Only whole verified blocks count; a tail torn by a crash is cut off and fetched again.
    let resume_block = u16::try_from(have / UPLOAD_BLOCK_SIZE as u64)
        .with_context(|| format!("{}: longer than any run; delete it", part.display()))?;
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&part)
        .with_context(|| format!("{}: cannot open", part.display()))?;
    file.set_len(u64::from(resume_block) * UPLOAD_BLOCK_SIZE as u64)?;
    let mut b = AnyBus::open(bus).await?;
    let mut client = if resume_block == 0 {
        UploadClient::new(run)
    } else {
        UploadClient::resume(run, resume_block)
    };
    b.send(&ctl_frame(client.start())).await?;
    let (mut blocks, mut retries, mut quiet) = (0u64, 0u64, 0u32);
    loop {
        let ev = match next_msg(&mut b, timeout).await? {
            Some(m) => {
                quiet = 0;
                client.on_message(m)
            }
            None => {
                quiet += 1;
                if quiet > 40 {
                    bail!(
                        "the unit stopped answering (run {run}); `shovel upload` again resumes at block {}",
                        client.next_block()
                    );
                }
                retries += 1;
                client.on_timeout()
            }
        };
        match ev {
            ClientEvent::Nothing => {}
            ClientEvent::Send(ctl) => {
                if ctl.code == UploadCode::Start && quiet == 0 {
                    retries += 1;
                }
                b.send(&ctl_frame(ctl)).await?
            }
            ClientEvent::Block { bytes, .. } => {
                file.write_all(bytes)?;
                blocks += 1;
                // Syncing every block would cost a disk flush per 448 bytes; a crash loses at most
                // the unsynced blocks, which the next upload fetches again.
                if blocks % 64 == 0 {
                    file.sync_data()?;
                }
                if stop_after.is_some_and(|n| blocks >= n) {
                    bail!(
                        "stopped after {blocks} blocks as asked; `shovel upload` again resumes at block {}",
                        client.next_block() + 1
                    );
                }
                if let Some(ack) = client.ack() {
                    b.send(&ctl_frame(ack)).await?;
                }
                if client.is_done() {
                    break;
                }
            }
            ClientEvent::Done => break,
            ClientEvent::Failed(why) => bail!("upload of run {run} failed: {why:?}"),
        }
    }
    file.sync_data()?;
    drop(file);
    let bytes = std::fs::read(&part)?;
    decode_run_bytes(&bytes).with_context(|| format!("{}: the uploaded run does not verify", part.display()))?;
    std::fs::rename(&part, out).with_context(|| format!("renaming to {}", out.display()))?;
    Ok(UploadReport {
        run,
        file: out.display().to_string(),
        bytes: bytes.len() as u64,
        blocks,
        retries,
        resumed_from_block: resume_block,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use shovel_firmware::journal::{encode_record, encode_samples, StoredSample};

    fn samples_record(first_index: u32, seq: u32) -> Vec<u8> {
        let mut payload = [0u8; 64];
        let n = encode_samples(first_index, &[StoredSample::default()], &mut payload).unwrap();
        let mut out = [0u8; 128];
        let len = encode_record(RecordKind::Samples, 1, 2, seq, &payload[..n], &mut out).unwrap();
        out[..len].to_vec()
    }

    #[test]
    fn a_crafted_index_far_from_the_others_is_an_error_naming_the_record() {
        // Two valid records whose indices lie four billion samples apart used to ask for ~200 GB.
        let mut bytes = samples_record(0xFFFF_FFFE, 0);
        let second_at = bytes.len();
        bytes.extend(samples_record(0, 1));
        let e = format!("{:#}", decode_run_bytes(&bytes).unwrap_err());
        assert!(
            e.contains(&format!("record at byte {second_at}")) && e.contains("samples from the run"),
            "{e}"
        );
        // The same records close together decode.
        let mut bytes = samples_record(0, 0);
        bytes.extend(samples_record(1, 1));
        assert_eq!(decode_run_bytes(&bytes).unwrap().samples.len(), 2);
    }
}
