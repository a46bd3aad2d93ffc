//! Binary camera frames: a fixed 32-byte little-endian header, then the pixels.
//!
//! | bytes | field |
//! |---|---|
//! | 0..4 | magic `TCPF` |
//! | 4 | header version (1) |
//! | 5 | pixel format ([`PixelFormat`]) |
//! | 6 | binning: 1 full resolution, n: each pixel is the mean of n x n sensor pixels (0 reads as 1) |
//! | 7 | reserved, 0 |
//! | 8..16 | frame id, u64 |
//! | 16..24 | capture timestamp, microseconds since the bridge started, u64 |
//! | 24..28 | width, u32 |
//! | 28..32 | height, u32 |
//! | 32.. | pixels, row-major, top row first ([`PixelFormat::Mono8`]), or one JPEG file of width x height ([`PixelFormat::Jpeg`]) |

use serde::{Deserialize, Serialize};

/// Magic bytes at the start of every binary frame message.
pub const MAGIC: [u8; 4] = *b"TCPF";
/// Header layout version.
pub const HEADER_VERSION: u8 = 1;
/// Size of the header in bytes.
pub const HEADER_LEN: usize = 32;
/// Largest accepted frame side, in pixels (guards allocations on bad input).
pub const MAX_SIDE: u32 = 16_384;

/// How the pixels after the header are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum PixelFormat {
    /// One byte per pixel, 0 = black.
    Mono8 = 1,
    /// A baseline JPEG file of the header's size: the observers' live view, lossy, which
    /// a browser decodes natively (the operator measures on [`PixelFormat::Mono8`]).
    Jpeg = 2,
}

impl PixelFormat {
    /// Bytes per pixel of a raw format; `None` for a compressed one.
    pub fn bytes_per_pixel(self) -> Option<usize> {
        match self {
            PixelFormat::Mono8 => Some(1),
            PixelFormat::Jpeg => None,
        }
    }
    fn from_u8(v: u8) -> Option<Self> {
        match v {
            1 => Some(PixelFormat::Mono8),
            2 => Some(PixelFormat::Jpeg),
            _ => None,
        }
    }
}

/// The header of a binary frame message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameHeader {
    /// Increasing id of the frame at its source.
    pub frame_id: u64,
    /// Capture time, microseconds since the bridge started.
    pub timestamp_us: u64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Pixel layout.
    pub format: PixelFormat,
    /// 1 for full resolution; n when each pixel is the mean of n x n sensor pixels
    /// (observers may get binned frames).
    pub binning: u8,
}

impl FrameHeader {
    /// Number of pixel bytes that follow this header, for a raw format (a JPEG's length
    /// is its own).
    pub fn payload_len(&self) -> Option<usize> {
        let bpp = self.format.bytes_per_pixel()?;
        Some(self.width as usize * self.height as usize * bpp)
    }
}

/// Why a binary message is not a valid frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Shorter than the header.
    #[error("frame message of {0} bytes is shorter than its {HEADER_LEN}-byte header")]
    Truncated(usize),
    /// Wrong magic or header version.
    #[error("binary message is not a tcpcal frame (bad magic or version)")]
    NotAFrame,
    /// Unknown pixel format byte.
    #[error("unknown pixel format {0}")]
    UnknownFormat(u8),
    /// Zero or oversized dimensions.
    #[error("frame size {0} x {1} is out of range")]
    BadSize(u32, u32),
    /// The pixel data does not match width x height.
    #[error("frame has {got} pixel bytes, header says {expected}")]
    LengthMismatch {
        /// From the header.
        expected: usize,
        /// In the message.
        got: usize,
    },
    /// A JPEG payload whose start of frame cannot be read.
    #[error("the frame's JPEG payload is not a baseline JPEG file")]
    BadJpeg,
    /// The JPEG's own size differs from the header's.
    #[error("the frame's JPEG is {0} x {1}, its header says otherwise")]
    JpegSizeMismatch(u32, u32),
}

/// Writes a frame message: header then pixels.
pub fn encode_frame(header: &FrameHeader, pixels: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + pixels.len());
    out.extend_from_slice(&MAGIC);
    out.push(HEADER_VERSION);
    out.push(header.format as u8);
    out.push(header.binning.max(1));
    out.push(0);
    out.extend_from_slice(&header.frame_id.to_le_bytes());
    out.extend_from_slice(&header.timestamp_us.to_le_bytes());
    out.extend_from_slice(&header.width.to_le_bytes());
    out.extend_from_slice(&header.height.to_le_bytes());
    out.extend_from_slice(pixels);
    out
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}

/// Parses a frame message into its header and a borrow of its pixels.
pub fn decode_frame(msg: &[u8]) -> Result<(FrameHeader, &[u8]), FrameError> {
    if msg.len() < HEADER_LEN {
        return Err(FrameError::Truncated(msg.len()));
    }
    if msg[0..4] != MAGIC || msg[4] != HEADER_VERSION {
        return Err(FrameError::NotAFrame);
    }
    let format = PixelFormat::from_u8(msg[5]).ok_or(FrameError::UnknownFormat(msg[5]))?;
    let header = FrameHeader {
        frame_id: u64_at(msg, 8),
        timestamp_us: u64_at(msg, 16),
        width: u32_at(msg, 24),
        height: u32_at(msg, 28),
        format,
        binning: msg[6].max(1),
    };
    if header.width == 0
        || header.height == 0
        || header.width > MAX_SIDE
        || header.height > MAX_SIDE
    {
        return Err(FrameError::BadSize(header.width, header.height));
    }
    let pixels = &msg[HEADER_LEN..];
    match header.payload_len() {
        Some(expected) if pixels.len() != expected => {
            return Err(FrameError::LengthMismatch {
                expected,
                got: pixels.len(),
            });
        }
        Some(_) => {}
        None => {
            let (w, h) = jpeg_size(pixels).ok_or(FrameError::BadJpeg)?;
            if (w, h) != (header.width, header.height) {
                return Err(FrameError::JpegSizeMismatch(w, h));
            }
        }
    }
    Ok((header, pixels))
}

/// Width and height from a JPEG's start-of-frame segment (`None` when there is none
/// before the scan, or the file is cut short).
pub fn jpeg_size(jpeg: &[u8]) -> Option<(u32, u32)> {
    if jpeg.get(..2)? != [0xFF, 0xD8] {
        return None;
    }
    let mut at = 2;
    loop {
        if *jpeg.get(at)? != 0xFF {
            return None;
        }
        let marker = *jpeg.get(at + 1)?;
        at += 2;
        match marker {
            // Fill bytes before a marker.
            0xFF => at -= 1,
            // Markers without a segment.
            0x01 | 0xD0..=0xD7 => {}
            // Start of frame (not DHT, JPG, DAC): length, precision, height, width.
            0xC0..=0xCF if !matches!(marker, 0xC4 | 0xC8 | 0xCC) => {
                let s = jpeg.get(at..at + 7)?;
                let h = u32::from(u16::from_be_bytes([s[3], s[4]]));
                let w = u32::from(u16::from_be_bytes([s[5], s[6]]));
                return Some((w, h));
            }
            // Start of scan or end of image before any frame.
            0xDA | 0xD9 => return None,
            _ => {
                let s = jpeg.get(at..at + 2)?;
                at += usize::from(u16::from_be_bytes([s[0], s[1]]));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> FrameHeader {
        FrameHeader {
            frame_id: 7,
            timestamp_us: 123_456,
            width: 3,
            height: 2,
            format: PixelFormat::Mono8,
            binning: 1,
        }
    }

    #[test]
    fn round_trip() {
        let px = [1u8, 2, 3, 4, 5, 6];
        let msg = encode_frame(&header(), &px);
        assert_eq!(msg.len(), HEADER_LEN + 6);
        let (h, p) = decode_frame(&msg).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(h, header());
        assert_eq!(p, &px);
    }

    #[test]
    fn rejects_bad_frames() {
        let px = [0u8; 6];
        let good = encode_frame(&header(), &px);
        assert_eq!(decode_frame(&good[..10]), Err(FrameError::Truncated(10)));
        let mut bad = good.clone();
        bad[0] = b'X';
        assert_eq!(decode_frame(&bad), Err(FrameError::NotAFrame));
        let mut bad = good.clone();
        bad[5] = 9;
        assert_eq!(decode_frame(&bad), Err(FrameError::UnknownFormat(9)));
        assert!(matches!(
            decode_frame(&good[..good.len() - 1]),
            Err(FrameError::LengthMismatch { .. })
        ));
        let big = FrameHeader {
            width: MAX_SIDE + 1,
            ..header()
        };
        assert!(matches!(
            decode_frame(&encode_frame(&big, &[])),
            Err(FrameError::BadSize(..))
        ));
    }

    /// The head of a JPEG file of 640 x 480: SOI, an APP0 segment, SOF0.
    fn jpeg_head() -> Vec<u8> {
        let mut j = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x04, b'J', b'F'];
        j.extend_from_slice(&[0xFF, 0xC0, 0x00, 0x0B, 8, 0x01, 0xE0, 0x02, 0x80, 1, 1]);
        j.extend_from_slice(&[0x11, 0x00, 0xFF, 0xD9]);
        j
    }

    #[test]
    fn a_jpeg_frame_carries_its_file_and_must_match_its_header() {
        let jpeg = jpeg_head();
        assert_eq!(jpeg_size(&jpeg), Some((640, 480)));
        let h = FrameHeader {
            width: 640,
            height: 480,
            format: PixelFormat::Jpeg,
            ..header()
        };
        let msg = encode_frame(&h, &jpeg);
        let (got, payload) = decode_frame(&msg).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((got, payload), (h, &jpeg[..]));
        let wrong = FrameHeader { width: 320, ..h };
        assert_eq!(
            decode_frame(&encode_frame(&wrong, &jpeg)),
            Err(FrameError::JpegSizeMismatch(640, 480))
        );
        for bad in [&jpeg[..9], &jpeg[2..], &[0xFF, 0xD8, 0xFF, 0xDA][..], &[]] {
            assert_eq!(
                decode_frame(&encode_frame(&h, bad)),
                Err(FrameError::BadJpeg),
                "{bad:?}"
            );
        }
    }
}
