//! The tractor's messages we log beside our own: ISO 11783-7 Ground-based Speed and Distance
//! (GBSD, PGN 65097 = 0xFE49), broadcast by the tractor ECU every 100 ms. Bytes 1–2 machine speed
//! (SPN 1859, 0.001 m/s per bit), bytes 3–6 distance (SPN 1860, 0.001 m per bit, wrapping), byte 8
//! bits 1–2 direction (SPN 1864: 00 reverse, 01 forward). All-ones means "not available" (J1939).
//! We never send tractor messages on a real implement bus; the rig's tractor does, on the virtual one.

/// PGN of Ground-based Speed and Distance.
pub const PGN_GBSD: u32 = 0xFE49;
/// Default priority of GBSD (ISO 11783-7).
pub const GBSD_PRIORITY: u32 = 3;
/// The tractor ECU's preferred source address.
pub const TECU_ADDRESS: u8 = 0xF0;

/// One decoded GBSD message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gbsd {
    /// Ground-based machine speed, m/s.
    pub speed_m_per_s: f64,
    /// Ground-based distance counter, m (wraps at 4 211 081.215 m).
    pub distance_m: f64,
    /// Travelling forward.
    pub forward: bool,
}

/// The 29-bit identifier of GBSD from `sa`.
pub const fn gbsd_id(sa: u8) -> u32 {
    (GBSD_PRIORITY << 26) | (PGN_GBSD << 8) | sa as u32
}

/// Is `id` (29-bit) a GBSD message from any source?
pub fn is_gbsd(id: u32) -> bool {
    (id >> 8) & 0x3FFFF == PGN_GBSD
}

/// Encodes GBSD; speed and distance are clamped into their ranges.
pub fn encode_gbsd(m: &Gbsd) -> [u8; 8] {
    let speed = (m.speed_m_per_s.abs() / 0.001).round().clamp(0.0, 64_255.0) as u16;
    let dist = (m.distance_m / 0.001).round().rem_euclid(4_211_081_216.0) as u32;
    let mut d = [0xFFu8; 8];
    d[0..2].copy_from_slice(&speed.to_le_bytes());
    d[2..6].copy_from_slice(&dist.to_le_bytes());
    // Byte 8: direction in bits 1–2, the other fields of the byte "not available".
    d[7] = 0xFC | u8::from(m.forward);
    d
}

/// Decodes GBSD; `None` when the payload is short or speed is "not available"/error.
pub fn decode_gbsd(data: &[u8]) -> Option<Gbsd> {
    if data.len() < 8 {
        return None;
    }
    let speed = u16::from_le_bytes([data[0], data[1]]);
    if speed > 64_255 {
        return None;
    }
    let dist = u32::from_le_bytes([data[2], data[3], data[4], data[5]]);
    let distance_m = if dist > 4_211_081_215 {
        f64::NAN
    } else {
        f64::from(dist) * 0.001
    };
    Some(Gbsd {
        speed_m_per_s: f64::from(speed) * 0.001,
        distance_m,
        forward: data[7] & 0x03 == 0x01,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn id_is_pgn_65097_priority_3() {
        let id = gbsd_id(TECU_ADDRESS);
        assert_eq!(id, 0x0CFE49F0);
        assert!(is_gbsd(id));
        assert!(!is_gbsd(0x18FF2A81));
    }

    #[test]
    fn not_available_is_none() {
        assert_eq!(decode_gbsd(&[0xFF; 8]), None);
        assert_eq!(decode_gbsd(&[0; 4]), None);
    }

    proptest! {
        #[test]
        fn round_trip_within_resolution(v in 0.0f64..64.0, x in 0.0f64..4.0e6, fwd in any::<bool>()) {
            let d = decode_gbsd(&encode_gbsd(&Gbsd { speed_m_per_s: v, distance_m: x, forward: fwd })).unwrap();
            prop_assert!((d.speed_m_per_s - v).abs() <= 0.0005 + 1e-12);
            prop_assert!((d.distance_m - x).abs() <= 0.0005 + 1e-9);
            prop_assert_eq!(d.forward, fwd);
        }

        #[test]
        fn any_payload_decodes_without_panic(data in proptest::collection::vec(any::<u8>(), 0..9)) {
            let _ = decode_gbsd(&data);
        }
    }
}
