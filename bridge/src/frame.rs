//! The frame a sample travels in over Zenoh (a header, then the contract's fixed-layout
//! entries, unchanged) and the casts between the entries of a wire type and their bytes.

use iceoryx2::prelude::ZeroCopySend;
use shared_types::wire::{Described, Header, Layout, Stamped};
use shared_types::{ActuatorCommand, CycleReport, ReferenceRequest, ReferenceSample, VehicleState};

/// Bytes of the [`Frame`] header in front of a sample's entries.
pub const FRAME_HEADER: usize = 24;
/// First four bytes of every frame ("QSB2": quadsim bridge, frame layout 2: a frame of a
/// service that [packs](crate::Service::packs) carries several one-entry samples).
pub const FRAME_MAGIC: u32 = u32::from_le_bytes(*b"QSB2");

/// One sample over Zenoh: a 24-byte header (magic, entries, the exporter's sequence number of
/// the service, when the exporter sent it on CLOCK_MONOTONIC) and the entries as the
/// contract's fixed-layout bytes, unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    pub seq: u64,
    pub sent_ns: u64,
    pub entries: u32,
    pub payload: &'a [u8],
}

/// Why a frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("a frame of {0} bytes is shorter than its header")]
    Short(usize),
    #[error("a frame does not start with the bridge's magic (another program on the key?)")]
    Magic,
    #[error("a frame of {entries} entries of {entry} bytes has {bytes} bytes of entries")]
    Length {
        entries: u32,
        entry: usize,
        bytes: usize,
    },
    #[error("a frame of {entries} entries, at most {max} for this fleet")]
    Entries { entries: u32, max: usize },
}

/// Writes the frame header of a sample into `out` (cleared), then its entries' bytes.
pub fn encode(out: &mut Vec<u8>, seq: u64, sent_ns: u64, entries: u32, payload: &[u8]) {
    out.clear();
    out.extend_from_slice(&FRAME_MAGIC.to_le_bytes());
    out.extend_from_slice(&entries.to_le_bytes());
    out.extend_from_slice(&seq.to_le_bytes());
    out.extend_from_slice(&sent_ns.to_le_bytes());
    out.extend_from_slice(payload);
}

/// Reads a frame of entries of `entry` bytes, at most `max_entries` of them.
pub fn decode(bytes: &[u8], entry: usize, max_entries: usize) -> Result<Frame<'_>, FrameError> {
    if bytes.len() < FRAME_HEADER {
        return Err(FrameError::Short(bytes.len()));
    }
    let word = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap_or([0; 8]));
    let magic = u32::from_le_bytes(bytes[0..4].try_into().unwrap_or([0; 4]));
    if magic != FRAME_MAGIC {
        return Err(FrameError::Magic);
    }
    let entries = u32::from_le_bytes(bytes[4..8].try_into().unwrap_or([0; 4]));
    let payload = &bytes[FRAME_HEADER..];
    if entries as usize > max_entries || entries == 0 {
        return Err(FrameError::Entries {
            entries,
            max: max_entries,
        });
    }
    if payload.len() != entries as usize * entry {
        return Err(FrameError::Length {
            entries,
            entry,
            bytes: payload.len(),
        });
    }
    Ok(Frame {
        seq: word(8),
        sent_ns: word(16),
        entries,
        payload,
    })
}

/// A wire type of the contract, whose entries travel as their bytes.
///
/// # Safety
///
/// An implementor is `#[repr(C)]` and made of plain numbers (integers, floats, arrays of
/// them, [`Header`]) without padding: every byte of a value is initialized, and every byte
/// pattern of its size is a value. [`bytes_of`] and [`read_entries`] rely on both.
pub unsafe trait Wire:
    std::fmt::Debug + ZeroCopySend + Copy + Default + Stamped + Described + Send + 'static
{
}

/// Does the sum of the fields' sizes make the whole size (no padding between or after them)?
const fn unpadded(layout: &Layout) -> bool {
    let mut sum = 0;
    let mut i = 0;
    while i < layout.fields.len() {
        sum += layout.fields[i].size;
        i += 1;
    }
    sum == layout.size
}

const _: () = assert!(unpadded(&Header::LAYOUT), "quadsim::Header has padding");

macro_rules! wire {
    ($($t:ty),*) => {$(
        const _: () = assert!(
            unpadded(&<$t as Described>::LAYOUT),
            concat!(stringify!($t), " has padding: its bytes cannot travel as they are")
        );
        // SAFETY: shared-types defines it `#[repr(C)]` of plain numbers and a `Header` (the
        // test `the_wire_types_are_plain_numbers_without_padding` checks the field types), and
        // the assertion above proves it has no padding.
        unsafe impl Wire for $t {}
    )*};
}
wire!(
    VehicleState,
    ActuatorCommand,
    ReferenceSample,
    ReferenceRequest,
    CycleReport
);

/// The bytes of `entries`, as they lie in memory (a frame's payload).
pub fn bytes_of<T: Wire>(entries: &[T]) -> &[u8] {
    // SAFETY: the pointer and length cover exactly the memory of the slice, which stays
    // borrowed for the result's lifetime; every byte of it is initialized (`Wire`: no
    // padding); u8 needs no alignment.
    unsafe {
        std::slice::from_raw_parts(
            entries.as_ptr().cast::<u8>(),
            std::mem::size_of_val(entries),
        )
    }
}

/// Copies the whole entries of `bytes` (a payload checked by [`decode`]) into `out[..n]`, at
/// most `out.len()` of them; returns n. A trailing partial entry is ignored.
pub fn read_entries<T: Wire>(bytes: &[u8], out: &mut [T]) -> usize {
    let n = (bytes.len() / std::mem::size_of::<T>()).min(out.len());
    // SAFETY: the copy stays within both buffers (n * size_of::<T>() <= bytes.len(), n <=
    // out.len()), which do not overlap (one is borrowed shared, the other exclusively); the
    // destination is aligned for T as the slice it is; any bytes make a valid T (`Wire`:
    // plain numbers). u8 needs no alignment at the source.
    unsafe {
        std::ptr::copy_nonoverlapping(
            bytes.as_ptr(),
            out.as_mut_ptr().cast::<u8>(),
            n * std::mem::size_of::<T>(),
        );
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::LAYOUTS;

    #[test]
    fn frames_round_trip_and_bad_frames_are_refused() {
        let payload = vec![7u8; 3 * 16];
        let mut buf = Vec::new();
        encode(&mut buf, 41, 123_456, 3, &payload);
        let f = decode(&buf, 16, 4).unwrap();
        assert_eq!((f.seq, f.sent_ns, f.entries), (41, 123_456, 3));
        assert_eq!(f.payload, &payload[..]);
        assert_eq!(
            decode(&buf, 16, 2),
            Err(FrameError::Entries { entries: 3, max: 2 })
        );
        assert!(matches!(
            decode(&buf, 15, 4),
            Err(FrameError::Length { .. })
        ));
        assert_eq!(decode(&buf[..10], 16, 4), Err(FrameError::Short(10)));
        buf[0] ^= 1;
        assert_eq!(decode(&buf, 16, 4), Err(FrameError::Magic));
    }

    fn state(k: u64) -> VehicleState {
        let mut s = VehicleState {
            header: Header::new(k, k * 1_000_000),
            ..Default::default()
        };
        s.header.vehicle = k as u32;
        s.header.flags = 0xA5A5_0000 | k as u32;
        s.position = [k as f64, -1.5, f64::MIN_POSITIVE];
        s.rotor_speeds = [1.0, 2.0, f64::NAN, -0.0];
        s
    }

    #[test]
    fn entries_round_trip_through_their_bytes_and_a_frame() {
        let sent: Vec<VehicleState> = (0..3).map(state).collect();
        let bytes = bytes_of(&sent);
        assert_eq!(bytes.len(), 3 * std::mem::size_of::<VehicleState>());
        let mut frame = Vec::new();
        encode(&mut frame, 7, 99, 3, bytes);
        let f = decode(&frame, std::mem::size_of::<VehicleState>(), 4).unwrap();
        let mut got = vec![VehicleState::default(); 4];
        assert_eq!(read_entries(f.payload, &mut got), 3);
        // Bit for bit (a NaN is not equal to itself).
        assert_eq!(bytes_of(&got[..3]), bytes);
        assert_eq!(got[2].header, sent[2].header);
        assert_eq!(got[3], VehicleState::default(), "untouched past n");
        assert!(bytes_of::<VehicleState>(&[]).is_empty());
    }

    #[test]
    fn reading_entries_stops_at_the_buffer_and_at_the_last_whole_entry() {
        let sent: Vec<VehicleState> = (0..3).map(state).collect();
        let bytes = bytes_of(&sent);
        let mut two = [VehicleState::default(); 2];
        assert_eq!(read_entries(bytes, &mut two), 2);
        assert_eq!(bytes_of(&two), &bytes[..bytes.len() / 3 * 2]);
        let mut all = [VehicleState::default(); 3];
        assert_eq!(read_entries(&bytes[..bytes.len() - 1], &mut all), 2);
        assert_eq!(all[2], VehicleState::default());
        assert_eq!(read_entries(&bytes[..10], &mut all), 0);
    }

    #[test]
    fn the_wire_types_are_plain_numbers_without_padding() {
        let plain = |ty: &str| {
            let element = ty
                .strip_prefix('[')
                .and_then(|t| t.split_once(';'))
                .map_or(ty, |(e, _)| e);
            matches!(
                element,
                "u8" | "u16"
                    | "u32"
                    | "u64"
                    | "i8"
                    | "i16"
                    | "i32"
                    | "i64"
                    | "f32"
                    | "f64"
                    | "Header"
            )
        };
        let wire = [
            VehicleState::LAYOUT,
            ActuatorCommand::LAYOUT,
            ReferenceSample::LAYOUT,
            ReferenceRequest::LAYOUT,
            CycleReport::LAYOUT,
            Header::LAYOUT,
        ];
        for layout in wire {
            assert!(unpadded(&layout), "{}", layout.name);
            for f in layout.fields {
                assert!(plain(f.ty), "{}.{}: {}", layout.name, f.name, f.ty);
            }
        }
        assert!(LAYOUTS.iter().all(unpadded));
    }
}
