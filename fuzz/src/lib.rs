//! Helpers shared by the fuzz targets: a reader that turns fuzz bytes into typed values
//! (running out of input yields zeros, so every input is valid), a per-process scratch
//! folder for the readers that take paths, and PNG chunk-CRC repair so that mutated PNGs
//! reach the decoder instead of stopping at the checksum.

use std::path::Path;
use std::sync::OnceLock;

/// Reads typed values from the front of a fuzz input.
#[derive(Debug, Clone)]
pub struct Input<'a> {
    data: &'a [u8],
}

impl<'a> Input<'a> {
    /// A reader over `data`.
    pub fn new(data: &'a [u8]) -> Self {
        Self { data }
    }

    /// The next `N` bytes, zero-padded when the input runs out.
    pub fn array<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.data.len());
        out[..n].copy_from_slice(&self.data[..n]);
        self.data = &self.data[n..];
        out
    }

    /// A byte.
    pub fn u8(&mut self) -> u8 {
        self.array::<1>()[0]
    }

    /// A little-endian `u16`.
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.array())
    }

    /// A little-endian `u32`.
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.array())
    }

    /// A little-endian `i64`.
    pub fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.array())
    }

    /// A little-endian `f32` (any bits: NaN and infinities included).
    pub fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.array())
    }

    /// Up to `n` bytes.
    pub fn bytes(&mut self, n: usize) -> &'a [u8] {
        let (head, tail) = self.data.split_at(n.min(self.data.len()));
        self.data = tail;
        head
    }

    /// A section of at most `max` bytes, preceded by its `u32` length.
    pub fn section(&mut self, max: usize) -> &'a [u8] {
        let n = self.u32() as usize;
        self.bytes(n.min(max))
    }

    /// Everything that is left.
    pub fn rest(&mut self) -> &'a [u8] {
        std::mem::take(&mut self.data)
    }
}

/// A folder of this process for the readers that take paths (removed on a normal exit
/// only: libFuzzer ends with `exit`, which runs no destructors).
pub fn scratch_dir() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        tempfile::Builder::new()
            .prefix("sutureformer-fuzz-")
            .tempdir()
            .expect("a temporary folder for the fuzz inputs")
    })
    .path()
}

/// CRC-32 (ISO-HDLC, as PNG uses it) of `bytes`.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// Rewrites the CRC of every complete chunk of a PNG byte stream (after the 8-byte
/// signature) to the correct value; a truncated last chunk is left as it is.
pub fn fix_png_crcs(png: &mut [u8]) {
    let mut at = 8;
    while at + 12 <= png.len() {
        let len = u32::from_be_bytes([png[at], png[at + 1], png[at + 2], png[at + 3]]) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|&e| e + 4 <= png.len()) else {
            break;
        };
        let crc = crc32(&png[at + 4..end]);
        png[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
}

/// Writes `bytes` to `name` in the scratch folder and returns the path.
pub fn write_scratch(name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let path = scratch_dir().join(name);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).expect("scratch subfolder");
    }
    std::fs::write(&path, bytes).expect("writing a fuzz input to the scratch folder");
    path
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_of_known_strings() {
        // The check value of CRC-32/ISO-HDLC, and the CRC of a PNG IEND chunk type.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b"IEND"), 0xAE42_6082);
    }

    #[test]
    fn fix_png_crcs_repairs_complete_chunks_only() {
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        png.extend_from_slice(&[0, 0, 0, 0]);
        png.extend_from_slice(b"IEND");
        png.extend_from_slice(&[1, 2, 3, 4]);
        png.extend_from_slice(&[0, 0, 0, 9, b'x']);
        fix_png_crcs(&mut png);
        assert_eq!(&png[16..20], &0xAE42_6082u32.to_be_bytes());
        assert_eq!(&png[20..], &[0, 0, 0, 9, b'x']);
    }

    #[test]
    fn input_pads_with_zeros() {
        let mut r = Input::new(&[1, 2, 3]);
        assert_eq!(r.u16(), 0x0201);
        assert_eq!(r.u32(), 3);
        assert_eq!(r.u8(), 0);
        assert!(r.rest().is_empty());
        let mut r = Input::new(&[2, 0, 0, 0, 7, 8, 9]);
        assert_eq!(r.section(16), &[7, 8]);
        assert_eq!(r.section(16), &[] as &[u8]);
    }
}

/// The front of an `observe` target input: the frame and crop asked for, the time step,
/// the guidance mode, how much shorter the output buffers are, and the track (read with
/// [`Input`]; a set bit 0 of the byte after the track drops the last confidence, a
/// length mismatch).
#[derive(Debug, Clone)]
pub struct ObserveCase {
    /// Frame width and height.
    pub size: (u32, u32),
    /// Crop size.
    pub crop: usize,
    /// Crop centre.
    pub centre: (i64, i64),
    /// Time step of the guidance.
    pub t: usize,
    /// Causal (else window) guidance.
    pub causal: bool,
    /// Values the output buffers are short by.
    pub short: usize,
    /// Track points.
    pub points: Vec<(i64, i64)>,
    /// Their confidences (one fewer when the input says so).
    pub confidence: Vec<f32>,
}

impl ObserveCase {
    /// Reads a case from the front of `r`.
    pub fn read(r: &mut Input<'_>) -> Self {
        let size = (r.u32(), r.u32());
        let crop = r.u32() as usize;
        let centre = (r.i64(), r.i64());
        let t = usize::from(r.u16());
        let causal = r.u8() & 1 == 1;
        let short = usize::from(r.u8());
        let n = usize::from(r.u8() % 64);
        let mut points = Vec::with_capacity(n);
        let mut confidence = Vec::with_capacity(n);
        for _ in 0..n {
            points.push((r.i64(), r.i64()));
            confidence.push(r.f32());
        }
        if r.u8() & 1 == 1 {
            confidence.pop();
        }
        Self {
            size,
            crop,
            centre,
            t,
            causal,
            short,
            points,
            confidence,
        }
    }
}
