//! Test vectors for `shovel-daq.dbc`: encodes a fixed set of messages with the firmware's own
//! protocol code (every message, every multiplexer page, edge values: raw minimum and maximum,
//! negatives, every flag bit) and prints one JSON object per line:
//!
//! `{"name": "SampleA", "id": <29-bit id>, "data": "<16 hex digits>", "expected": {<signal>: <physical>},
//! "choices": {<signal>: "<VAL_ name>"}}`
//!
//! `tests/python/check_dbc.py` decodes each frame with cantools and the DBC and compares. Expected
//! values are computed from the message the firmware *decodes* from the frame (what the host sees),
//! with the protocol's scale constants, so a DBC that disagrees with the code fails.
//!
//! Run: `cargo run -q -p shovel-firmware --example dbc_vectors | python tests/python/check_dbc.py`.

use shovel_firmware::protocol::{
    error_flags, sample_flags, Command, CommandCode, Frame, Message, NodeState, RunMeta, SampleA, SampleB, Status,
    UploadBlock, UploadCode, UploadCtl, UploadData, FORCE_RAW_MAX, FORCE_RAW_MIN, FORCE_SCALE_N, HOST_SA, TEMP_SCALE_C,
    UNIT_SA,
};
use std::fmt::Write as _;
use std::process::ExitCode;

/// A physical value as JSON: integers stay integers, scaled values are printed with Rust's shortest
/// round-trip form (never an exponent), which Python reads back to the same double.
enum Val {
    Int(i64),
    Float(f64),
}

fn int(v: impl Into<i64>) -> Val {
    Val::Int(v.into())
}

fn scaled(raw: impl Into<f64>, scale: f64) -> Val {
    Val::Float(raw.into() * scale)
}

fn bit(flags: u16, mask: u16) -> Val {
    Val::Int(i64::from(flags & mask != 0))
}

/// The name of an enum variant from its `Debug` form (`BlockEnd { .. }` → `BlockEnd`).
fn variant<T: core::fmt::Debug>(v: &T) -> String {
    let s = format!("{v:?}");
    s.split([' ', '{', '(']).next().unwrap_or_default().to_string()
}

/// What the DBC must decode from a frame: message name, signals with physical values, VAL_ names.
type Expected = (&'static str, Vec<(&'static str, Val)>, Vec<(&'static str, String)>);

/// The DBC view of a decoded message.
fn expected(m: &Message) -> Expected {
    match *m {
        Message::Command(c) => (
            "Command",
            vec![("Code", int(c.code as u8)), ("Arg", int(c.arg))],
            vec![("Code", variant(&c.code))],
        ),
        Message::Status(s) => {
            let e = s.errors;
            (
                "Status",
                vec![
                    ("Seq", int(s.seq)),
                    ("State", int(s.state as u8)),
                    ("AdcTimeout", bit(e, error_flags::ADC_TIMEOUT)),
                    ("Overrange", bit(e, error_flags::OVERRANGE)),
                    ("JournalFull", bit(e, error_flags::JOURNAL_FULL)),
                    ("JournalIo", bit(e, error_flags::JOURNAL_IO)),
                    ("TxOverflow", bit(e, error_flags::TX_OVERFLOW)),
                    ("CalibrationError", bit(e, error_flags::CALIBRATION)),
                    ("ShuntFail", bit(e, error_flags::SHUNT_FAIL)),
                    ("ErrorsReserved", int((e >> 7) & 0x1F)),
                    ("BufferFill", scaled(s.buffer_fill_half_pct, 0.5)),
                    ("Dropped", int(s.dropped)),
                    ("Run", int(s.run)),
                ],
                vec![("State", variant(&s.state))],
            )
        }
        Message::RunMeta(p) => {
            let (page, page_name, sigs) = match p {
                RunMeta::Ident {
                    session,
                    run,
                    output_rate_hz,
                    filter_kind,
                } => (
                    0u8,
                    "Ident".to_string(),
                    vec![
                        ("Session", int(session)),
                        ("Run", int(run)),
                        ("OutputRate", int(output_rate_hz)),
                        ("FilterKind", int(filter_kind)),
                    ],
                ),
                RunMeta::Versions { calib_hash, fw_version } => (
                    1,
                    "Versions".into(),
                    vec![("CalibHash", int(calib_hash)), ("FwVersion", int(fw_version))],
                ),
                RunMeta::Filter {
                    cutoff_centi_hz,
                    adc_rate_hz,
                    decimation,
                } => (
                    2,
                    "Filter".into(),
                    vec![
                        ("Cutoff", scaled(cutoff_centi_hz, 0.01)),
                        ("AdcRate", int(adc_rate_hz)),
                        ("Decimation", int(decimation)),
                    ],
                ),
                RunMeta::Times {
                    start_time_s,
                    tare_age_s,
                    channels,
                } => (
                    3,
                    "Times".into(),
                    vec![
                        ("StartTime", int(start_time_s)),
                        ("TareAge", int(tare_age_s)),
                        ("Channels", int(channels)),
                    ],
                ),
                RunMeta::Channel {
                    channel,
                    tare_nv_per_v,
                    shunt_dev_centi_pct,
                    shunt_flags,
                } => {
                    const NAMES: [[&str; 3]; 3] = [
                        ["Ch0Tare", "Ch0ShuntDev", "Ch0ShuntFlags"],
                        ["Ch1Tare", "Ch1ShuntDev", "Ch1ShuntFlags"],
                        ["Ch2Tare", "Ch2ShuntDev", "Ch2ShuntFlags"],
                    ];
                    let n = NAMES[usize::from(channel.min(2))];
                    (
                        4 + channel,
                        format!("Channel{channel}"),
                        vec![
                            // nV/V raw, mV/V physical.
                            (n[0], scaled(tare_nv_per_v, 1e-6)),
                            (n[1], scaled(shunt_dev_centi_pct, 0.01)),
                            (n[2], int(shunt_flags)),
                        ],
                    )
                }
            };
            let mut all = vec![("Page", int(page))];
            all.extend(sigs);
            ("RunMeta", all, vec![("Page", page_name)])
        }
        Message::SampleA(s) => (
            "SampleA",
            vec![
                ("Seq", int(s.seq)),
                ("Index", int(s.index)),
                ("Draft", scaled(s.draft_raw, FORCE_SCALE_N)),
                ("Vertical", scaled(s.vertical_raw, FORCE_SCALE_N)),
            ],
            vec![],
        ),
        Message::SampleB(s) => {
            let f = u16::from(s.flags);
            (
                "SampleB",
                vec![
                    ("Seq", int(s.seq)),
                    ("Index", int(s.index)),
                    ("Lateral", scaled(s.lateral_raw, FORCE_SCALE_N)),
                    ("BridgeTemp", scaled(s.temp_raw, TEMP_SCALE_C)),
                    ("DraftOverrange", bit(f, sample_flags::DRAFT_OVERRANGE.into())),
                    ("VerticalOverrange", bit(f, sample_flags::VERTICAL_OVERRANGE.into())),
                    ("LateralOverrange", bit(f, sample_flags::LATERAL_OVERRANGE.into())),
                    ("TempInvalid", bit(f, sample_flags::TEMP_INVALID.into())),
                ],
                vec![],
            )
        }
        Message::UploadCtl(u) => (
            "UploadCtl",
            vec![
                ("Code", int(u.code as u8)),
                ("Run", int(u.run)),
                ("Block", int(u.block)),
            ],
            vec![("Code", variant(&u.code))],
        ),
        Message::UploadData(p) => {
            const NAMES: [&str; 7] = ["Data0", "Data1", "Data2", "Data3", "Data4", "Data5", "Data6"];
            let mut all = vec![("Packet", int(p.packet))];
            all.extend(NAMES.iter().zip(p.bytes).map(|(n, b)| (*n, int(b))));
            ("UploadData", all, vec![])
        }
        Message::UploadBlock(b) => {
            let (kind, sigs) = match b {
                UploadBlock::BlockEnd { block, len, crc } => (
                    0u8,
                    vec![("EndLen", int(len)), ("EndBlock", int(block)), ("EndCrc", int(crc))],
                ),
                UploadBlock::RunInfo { run, total_len } => {
                    (1, vec![("InfoRun", int(run)), ("InfoTotalLen", int(total_len))])
                }
                UploadBlock::RunEntry { run, session, samples } => (
                    2,
                    vec![
                        ("EntryRun", int(run)),
                        ("EntrySession", int(session)),
                        ("EntrySamples", int(samples)),
                    ],
                ),
                UploadBlock::ListEnd { count } => (3, vec![("ListCount", int(count))]),
                UploadBlock::NotFound { run } => (4, vec![("NotFoundRun", int(run))]),
            };
            let mut all = vec![("Kind", int(kind))];
            all.extend(sigs);
            ("UploadBlock", all, vec![("Kind", variant(&b))])
        }
    }
}

/// The vectors: (message, sender, whether decode(encode(m)) must equal m exactly).
fn vectors() -> Vec<(Message, u8, bool)> {
    let mut v = Vec::new();
    let codes = [
        CommandCode::Arm,
        CommandCode::Start,
        CommandCode::Stop,
        CommandCode::Tare,
        CommandCode::ShuntCheck,
        CommandCode::Disarm,
        CommandCode::SendMeta,
    ];
    for (i, code) in codes.into_iter().enumerate() {
        let arg = [0u16, u16::MAX, 1234][i % 3];
        v.push((Message::Command(Command { code, arg }), HOST_SA, true));
    }
    let states = [
        NodeState::Idle,
        NodeState::Armed,
        NodeState::Logging,
        NodeState::Uploading,
        NodeState::Fault,
    ];
    let errors = [
        0u16,
        0x07F,
        0xFFF,
        error_flags::OVERRANGE | error_flags::SHUNT_FAIL,
        error_flags::ADC_TIMEOUT,
    ];
    for (i, state) in states.into_iter().enumerate() {
        v.push((
            Message::Status(Status {
                seq: [0u8, 255, 1, 128, 254][i],
                state,
                errors: errors[i],
                buffer_fill_half_pct: [0u8, 200, 255, 1, 100][i],
                dropped: [0u16, u16::MAX, 7, 0, 1][i],
                run: [0u16, u16::MAX, 3, 0x8000, 42][i],
            }),
            UNIT_SA,
            true,
        ));
    }
    let meta = [
        RunMeta::Ident {
            session: 0,
            run: 0,
            output_rate_hz: 200,
            filter_kind: 1,
        },
        RunMeta::Ident {
            session: u16::MAX,
            run: u16::MAX,
            output_rate_hz: u16::MAX,
            filter_kind: u8::MAX,
        },
        RunMeta::Versions {
            calib_hash: 0xDEAD_BEEF,
            fw_version: shovel_firmware::FW_VERSION,
        },
        RunMeta::Versions {
            calib_hash: u32::MAX,
            fw_version: 0xFF_FFFF,
        },
        RunMeta::Filter {
            cutoff_centi_hz: 8000,
            adc_rate_hz: 1600,
            decimation: 8,
        },
        RunMeta::Filter {
            cutoff_centi_hz: 0xFF_FFFF,
            adc_rate_hz: 0xFF_FFFF,
            decimation: u8::MAX,
        },
        RunMeta::Filter {
            cutoff_centi_hz: 1,
            adc_rate_hz: 0,
            decimation: 0,
        },
        RunMeta::Times {
            start_time_s: 1_757_654_400,
            tare_age_s: 12,
            channels: 3,
        },
        RunMeta::Times {
            start_time_s: u32::MAX,
            tare_age_s: u16::MAX,
            channels: u8::MAX,
        },
        RunMeta::Channel {
            channel: 0,
            tare_nv_per_v: i32::MIN,
            shunt_dev_centi_pct: i16::MIN,
            shunt_flags: 0,
        },
        RunMeta::Channel {
            channel: 0,
            tare_nv_per_v: -1,
            shunt_dev_centi_pct: -1,
            shunt_flags: 1,
        },
        RunMeta::Channel {
            channel: 1,
            tare_nv_per_v: i32::MAX,
            shunt_dev_centi_pct: i16::MAX,
            shunt_flags: 3,
        },
        RunMeta::Channel {
            channel: 1,
            tare_nv_per_v: 0,
            shunt_dev_centi_pct: 0,
            shunt_flags: 0,
        },
        RunMeta::Channel {
            channel: 2,
            tare_nv_per_v: -123_456,
            shunt_dev_centi_pct: 25,
            shunt_flags: 3,
        },
        RunMeta::Channel {
            channel: 2,
            tare_nv_per_v: 2_000_000,
            shunt_dev_centi_pct: -2500,
            shunt_flags: 2,
        },
    ];
    v.extend(meta.into_iter().map(|m| (Message::RunMeta(m), UNIT_SA, true)));
    let forces = [
        (FORCE_RAW_MIN, FORCE_RAW_MAX),
        (FORCE_RAW_MAX, FORCE_RAW_MIN),
        (0, -1),
        (-1, 1),
        // The study's mean measured draft, 2397.62 N → 47952 × 0.05 N.
        (47_952, -20_000),
    ];
    for (i, (a, b)) in forces.into_iter().enumerate() {
        let seq = [0u8, 255, 1, 127, 128][i];
        let index = [0u16, u16::MAX, 1, 0x8000, 0x7FFF][i];
        v.push((
            Message::SampleA(SampleA {
                seq,
                index,
                draft_raw: a,
                vertical_raw: b,
            }),
            UNIT_SA,
            true,
        ));
        v.push((
            Message::SampleB(SampleB {
                seq,
                index,
                lateral_raw: b,
                temp_raw: [i16::MIN, i16::MAX, 0, -1, 2534][i],
                flags: [0u8, 0xF, 1, 2, 4][i],
            }),
            UNIT_SA,
            true,
        ));
    }
    v.push((
        Message::SampleB(SampleB {
            seq: 9,
            index: 9,
            lateral_raw: -3,
            temp_raw: -2500,
            flags: 8,
        }),
        UNIT_SA,
        true,
    ));
    let ctl = [
        UploadCtl {
            code: UploadCode::List,
            run: 0,
            block: 0,
        },
        UploadCtl {
            code: UploadCode::Start,
            run: u16::MAX,
            block: u16::MAX,
        },
        UploadCtl {
            code: UploadCode::Ack,
            run: 3,
            block: 17,
        },
        UploadCtl {
            code: UploadCode::Abort,
            run: 0x8000,
            block: 1,
        },
    ];
    v.extend(ctl.into_iter().map(|c| (Message::UploadCtl(c), HOST_SA, true)));
    v.push((
        Message::UploadData(UploadData {
            packet: 0,
            bytes: [0; 7],
        }),
        UNIT_SA,
        true,
    ));
    v.push((
        Message::UploadData(UploadData {
            packet: 63,
            bytes: [0xFF; 7],
        }),
        UNIT_SA,
        true,
    ));
    v.push((
        Message::UploadData(UploadData {
            packet: 31,
            bytes: [0x01, 0x23, 0x45, 0x67, 0x89, 0xAB, 0xCD],
        }),
        UNIT_SA,
        true,
    ));
    let blocks = [
        (
            UploadBlock::BlockEnd {
                block: 0,
                len: 448,
                crc: 0xCBF4_3926,
            },
            true,
        ),
        (
            UploadBlock::BlockEnd {
                block: u16::MAX,
                len: 0xFFF,
                crc: u32::MAX,
            },
            true,
        ),
        (
            UploadBlock::BlockEnd {
                block: 1,
                len: 0,
                crc: 0,
            },
            true,
        ),
        (
            UploadBlock::RunInfo {
                run: 7,
                total_len: u32::MAX,
            },
            true,
        ),
        (UploadBlock::RunInfo { run: 0, total_len: 0 }, true),
        (
            UploadBlock::RunEntry {
                run: u16::MAX,
                session: u16::MAX,
                samples: 65_535,
            },
            true,
        ),
        // Saturates to 65535 on the wire.
        (
            UploadBlock::RunEntry {
                run: 1,
                session: 2,
                samples: 1_000_000,
            },
            false,
        ),
        (UploadBlock::ListEnd { count: 0 }, true),
        (UploadBlock::ListEnd { count: u16::MAX }, true),
        (UploadBlock::NotFound { run: 12_345 }, true),
    ];
    v.extend(
        blocks
            .into_iter()
            .map(|(b, exact)| (Message::UploadBlock(b), UNIT_SA, exact)),
    );
    v
}

fn json_line(frame: &Frame, m: &Message) -> String {
    let (name, sigs, choices) = expected(m);
    let mut s = format!("{{\"name\": \"{name}\", \"id\": {}, \"data\": \"", frame.id);
    for b in frame.payload() {
        let _ = write!(s, "{b:02X}");
    }
    s.push_str("\", \"expected\": {");
    for (i, (n, v)) in sigs.iter().enumerate() {
        let sep = if i == 0 { "" } else { ", " };
        let _ = match v {
            Val::Int(x) => write!(s, "{sep}\"{n}\": {x}"),
            Val::Float(x) => write!(s, "{sep}\"{n}\": {x}"),
        };
    }
    s.push_str("}, \"choices\": {");
    for (i, (n, c)) in choices.iter().enumerate() {
        let sep = if i == 0 { "" } else { ", " };
        let _ = write!(s, "{sep}\"{n}\": \"{c}\"");
    }
    s.push_str("}}");
    s
}

fn main() -> ExitCode {
    let mut failed = false;
    for (msg, sa, exact) in vectors() {
        let frame = msg.encode(sa);
        match Message::decode(&frame) {
            Ok((decoded, from)) if from == sa && (!exact || decoded == msg) => {
                println!("{}", json_line(&frame, &decoded))
            }
            other => {
                eprintln!("firmware round trip failed for {msg:?}: {other:?}");
                failed = true;
            }
        }
    }
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
