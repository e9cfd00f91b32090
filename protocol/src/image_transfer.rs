//! Image transfer bookkeeping for both ends of the link, without allocation (DESIGN section 4:
//! selective repeat, whole-image checksum).
//!
//! The lander announces a stored, compressed image with an
//! [`ImageManifest`], then sends it as chunks of [`IMAGE_CHUNK_LEN`]
//! bytes (the last one shorter): chunk `i` carries bytes `i * IMAGE_CHUNK_LEN ..`. The ground
//! records arrivals in a [`ChunkBitmap`] (via [`ImageReception`]), asks for what is missing with a
//! [`RetransmissionRequest`], and accepts the image only when its CRC-32/ISO-HDLC matches the
//! manifest; then it sends `AcknowledgeImage` and the lander frees the memory.
#![deny(clippy::indexing_slicing)]

use core::ops::Range;

use crc::{CRC_32_ISO_HDLC, Crc};
use heapless::Vec;

use crate::packet::TM_OVERHEAD;
use crate::telecommand::{ChunkRange, MAX_NAK_RANGES, RetransmissionRequest};
use crate::{Error, ImageChunk, ImageManifest, MTU};

/// Worst-case postcard bytes of an image chunk payload besides its data: message type (1),
/// image id varint (5), chunk index varint (3), data length varint (2).
pub const IMAGE_CHUNK_PAYLOAD_OVERHEAD: usize = 1 + 5 + 3 + 2;
/// Image bytes per chunk: what fills an [`MTU`]-sized telemetry packet exactly in the worst case.
pub const IMAGE_CHUNK_LEN: usize = MTU - TM_OVERHEAD - IMAGE_CHUNK_PAYLOAD_OVERHEAD;
/// Most chunks in one image (bitmap size: 256 bytes).
pub const MAX_IMAGE_CHUNKS: usize = 2048;
/// Largest compressed image one transfer carries (≈ 4.1 MB: a raw 1024 × 1024 × 16-bit frame
/// fits twice over).
pub const MAX_IMAGE_BYTES: usize = MAX_IMAGE_CHUNKS * IMAGE_CHUNK_LEN;

const BITMAP_WORDS: usize = MAX_IMAGE_CHUNKS / 32;

/// CRC-32/ISO-HDLC (the zlib/PNG CRC) of whole images.
pub const IMAGE_CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// CRC-32/ISO-HDLC of `data`, the manifest's `crc32`. For data read in pieces use
/// `IMAGE_CRC.digest()` and `update` each piece.
pub fn image_crc32(data: &[u8]) -> u32 {
    IMAGE_CRC.checksum(data)
}

/// Most bytes of a stored manifest record ([`encode_manifest_record`]).
pub const MANIFEST_RECORD_MAX_LEN: usize = 96;

/// An image manifest as the lander keeps it in mass memory beside its image (a reset rebuilds
/// the downlink table from these): the manifest's postcard encoding, then its CRC-32
/// (little-endian). Not telemetry: no key is involved, so a re-keying never makes a stored
/// manifest unreadable. Returns the length written to `out`.
pub fn encode_manifest_record(manifest: &ImageManifest, out: &mut [u8]) -> Result<usize, Error> {
    let capacity = out.len();
    let body = postcard::to_slice(manifest, out)
        .map_err(|_| Error::BufferTooSmall { capacity })?
        .len();
    let crc = IMAGE_CRC.checksum(out.get(..body).unwrap_or_default());
    out.get_mut(body..body + 4)
        .ok_or(Error::BufferTooSmall { capacity })?
        .copy_from_slice(&crc.to_le_bytes());
    Ok(body + 4)
}

/// The manifest of a stored manifest record, checked by its CRC-32 and read whole.
pub fn parse_manifest_record(bytes: &[u8]) -> Result<ImageManifest, Error> {
    let body_len = bytes.len().checked_sub(4).ok_or(Error::BadCrc)?;
    let (body, crc) = bytes.split_at_checked(body_len).ok_or(Error::BadCrc)?;
    if IMAGE_CRC.checksum(body).to_le_bytes() != crc {
        return Err(Error::BadCrc);
    }
    let (manifest, rest) = postcard::take_from_bytes::<ImageManifest>(body)
        .map_err(|e| Error::MalformedPayload(crate::PayloadFault::from_postcard(&e)))?;
    if !rest.is_empty() {
        return Err(Error::TrailingPayloadBytes { extra: rest.len() });
    }
    Ok(manifest)
}

/// Number of chunks of an image of `byte_len` bytes.
pub fn chunk_count(byte_len: u32) -> Result<u16, Error> {
    let len = byte_len as usize;
    if len > MAX_IMAGE_BYTES {
        return Err(Error::ImageTooLarge { len: byte_len });
    }
    Ok(len.div_ceil(IMAGE_CHUNK_LEN) as u16)
}

/// Byte range of chunk `index` in an image of `byte_len` bytes.
pub fn chunk_span(byte_len: u32, index: u16) -> Result<Range<usize>, Error> {
    let count = chunk_count(byte_len)?;
    if index >= count {
        return Err(Error::ChunkOutOfRange { index, count });
    }
    let start = usize::from(index) * IMAGE_CHUNK_LEN;
    let end = (start + IMAGE_CHUNK_LEN).min(byte_len as usize);
    Ok(start..end)
}

impl ImageChunk {
    /// Chunk `index` of `image` (the whole compressed image), for sending.
    pub fn from_image(image_id: u32, image: &[u8], index: u16) -> Result<Self, Error> {
        let byte_len =
            u32::try_from(image.len()).map_err(|_| Error::ImageTooLarge { len: u32::MAX })?;
        let span = chunk_span(byte_len, index)?;
        let bytes = image.get(span).ok_or(Error::ChunkOutOfRange {
            index,
            count: chunk_count(byte_len)?,
        })?;
        Self::new(image_id, index, bytes)
    }

    /// A chunk carrying `bytes` (at most [`IMAGE_CHUNK_LEN`]).
    pub fn new(image_id: u32, chunk_index: u16, bytes: &[u8]) -> Result<Self, Error> {
        let data = Vec::from_slice(bytes).map_err(|()| Error::ChunkLength {
            index: chunk_index,
            expected: IMAGE_CHUNK_LEN,
            got: bytes.len(),
        })?;
        Ok(Self {
            image_id,
            chunk_index,
            data,
        })
    }
}

impl ImageManifest {
    /// Number of chunks the image is sent in.
    pub fn chunk_count(&self) -> Result<u16, Error> {
        chunk_count(self.byte_len)
    }
}

/// Which chunks of one image have arrived: a fixed bitmap of [`MAX_IMAGE_CHUNKS`] bits.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkBitmap {
    words: [u32; BITMAP_WORDS],
    count: u16,
    received: u16,
}

impl ChunkBitmap {
    /// Nothing received of an image of `count` chunks.
    pub fn new(count: u16) -> Result<Self, Error> {
        if usize::from(count) > MAX_IMAGE_CHUNKS {
            return Err(Error::ImageTooLarge {
                len: u32::from(count).saturating_mul(IMAGE_CHUNK_LEN as u32),
            });
        }
        Ok(Self {
            words: [0; BITMAP_WORDS],
            count,
            received: 0,
        })
    }

    /// Records chunk `index`; returns whether it is new.
    pub fn mark(&mut self, index: u16) -> Result<bool, Error> {
        let (word, bit) = self.locate(index)?;
        let new = *word & bit == 0;
        *word |= bit;
        if new {
            self.received += 1;
        }
        Ok(new)
    }

    /// Whether chunk `index` has arrived (false if out of range).
    pub fn contains(&self, index: u16) -> bool {
        index < self.count
            && self
                .words
                .get(usize::from(index) / 32)
                .is_some_and(|w| w & (1 << (index % 32)) != 0)
    }

    /// Number of chunks of the image.
    pub const fn count(&self) -> u16 {
        self.count
    }

    /// Number of distinct chunks received.
    pub const fn received(&self) -> u16 {
        self.received
    }

    /// Whether every chunk has arrived.
    pub const fn is_complete(&self) -> bool {
        self.received == self.count
    }

    /// The missing chunks as ranges, in order, at most `N` of them (the rest go in the next
    /// request).
    pub fn missing_ranges<const N: usize>(&self) -> Vec<ChunkRange, N> {
        let mut ranges = Vec::new();
        let mut index = 0u16;
        while index < self.count {
            if self.contains(index) {
                index += 1;
                continue;
            }
            let first = index;
            while index < self.count && !self.contains(index) {
                index += 1;
            }
            let range = ChunkRange {
                first,
                count: index - first,
            };
            if ranges.push(range).is_err() {
                break;
            }
        }
        ranges
    }

    fn locate(&mut self, index: u16) -> Result<(&mut u32, u32), Error> {
        let count = self.count;
        if index >= count {
            return Err(Error::ChunkOutOfRange { index, count });
        }
        let word = self
            .words
            .get_mut(usize::from(index) / 32)
            .ok_or(Error::ChunkOutOfRange { index, count })?;
        Ok((word, 1 << (index % 32)))
    }
}

/// The ground's reassembly of one image into a caller buffer of at least `byte_len` bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageReception {
    manifest: ImageManifest,
    bitmap: ChunkBitmap,
}

impl ImageReception {
    /// Starts receiving the image `manifest` announces.
    pub fn new(manifest: ImageManifest) -> Result<Self, Error> {
        let bitmap = ChunkBitmap::new(manifest.chunk_count()?)?;
        Ok(Self { manifest, bitmap })
    }

    /// The manifest.
    pub const fn manifest(&self) -> &ImageManifest {
        &self.manifest
    }

    /// What has arrived.
    pub const fn bitmap(&self) -> &ChunkBitmap {
        &self.bitmap
    }

    /// Stores `chunk` at its place in `image` (at least `byte_len` long); returns whether it was
    /// new. Rejects chunks of another image, out of range or of the wrong length.
    pub fn accept(&mut self, chunk: &ImageChunk, image: &mut [u8]) -> Result<bool, Error> {
        if chunk.image_id != self.manifest.image_id {
            return Err(Error::WrongImage {
                expected: self.manifest.image_id,
                got: chunk.image_id,
            });
        }
        let span = chunk_span(self.manifest.byte_len, chunk.chunk_index)?;
        if span.len() != chunk.data.len() {
            return Err(Error::ChunkLength {
                index: chunk.chunk_index,
                expected: span.len(),
                got: chunk.data.len(),
            });
        }
        let capacity = image.len();
        let target = image
            .get_mut(span)
            .ok_or(Error::BufferTooSmall { capacity })?;
        target.copy_from_slice(&chunk.data);
        self.bitmap.mark(chunk.chunk_index)
    }

    /// The NAK for what is still missing (empty `missing` when complete).
    pub fn retransmission_request(&self) -> RetransmissionRequest {
        RetransmissionRequest {
            image_id: self.manifest.image_id,
            missing: self.bitmap.missing_ranges::<MAX_NAK_RANGES>(),
        }
    }

    /// Checks a complete image against the manifest's CRC-32; returns the image bytes.
    pub fn finish<'a>(&self, image: &'a [u8]) -> Result<&'a [u8], Error> {
        if !self.bitmap.is_complete() {
            return Err(Error::ImageIncomplete {
                received: self.bitmap.received(),
                count: self.bitmap.count(),
            });
        }
        let capacity = image.len();
        let bytes = image
            .get(..self.manifest.byte_len as usize)
            .ok_or(Error::BufferTooSmall { capacity })?;
        let computed = image_crc32(bytes);
        if computed != self.manifest.crc32 {
            return Err(Error::ImageCrcMismatch {
                expected: self.manifest.crc32,
                computed,
            });
        }
        Ok(bytes)
    }
}

/// Serde for chunk data as postcard "bytes" (varint length, raw bytes), so that decoding is a
/// copy rather than a byte-by-byte sequence visit.
pub(crate) mod chunk_bytes {
    use core::fmt;

    use heapless::Vec;
    use serde::de::{self, SeqAccess, Visitor};
    use serde::{Deserializer, Serializer};

    pub(crate) fn serialize<S: Serializer, const N: usize>(
        data: &Vec<u8, N>,
        serializer: S,
    ) -> Result<S::Ok, S::Error> {
        serializer.serialize_bytes(data)
    }

    pub(crate) fn deserialize<'de, D: Deserializer<'de>, const N: usize>(
        deserializer: D,
    ) -> Result<Vec<u8, N>, D::Error> {
        deserializer.deserialize_bytes(BytesVisitor::<N>)
    }

    struct BytesVisitor<const N: usize>;

    impl<'de, const N: usize> Visitor<'de> for BytesVisitor<N> {
        type Value = Vec<u8, N>;

        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            write!(f, "at most {N} bytes")
        }

        fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<Self::Value, E> {
            Vec::from_slice(v).map_err(|()| E::invalid_length(v.len(), &self))
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
            let mut out = Vec::new();
            while let Some(b) = seq.next_element::<u8>()? {
                out.push(b)
                    .map_err(|_| de::Error::invalid_length(out.len() + 1, &self))?;
            }
            Ok(out)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Camera, CodecId, MissionTime, PanTilt};

    fn manifest(byte_len: u32, crc32: u32) -> ImageManifest {
        ImageManifest {
            image_id: 7,
            pair_id: 3,
            camera: Camera::Left,
            ring: 0,
            segment: 1,
            encoder: PanTilt::default(),
            commanded: PanTilt::default(),
            captured_at: MissionTime::from_micros(5),
            width: 64,
            height: 64,
            bits_per_pixel: 8,
            codec: CodecId::Uncompressed,
            byte_len,
            crc32,
        }
    }

    #[test]
    fn manifest_record_roundtrips_and_refuses_damage() {
        let m = manifest(5000, 0x1234_5678);
        let mut buf = [0u8; MANIFEST_RECORD_MAX_LEN];
        let n = encode_manifest_record(&m, &mut buf).unwrap();
        assert_eq!(parse_manifest_record(&buf[..n]), Ok(m));
        for i in 0..n {
            let mut bad = buf;
            bad[i] ^= 0x10;
            assert!(parse_manifest_record(&bad[..n]).is_err(), "byte {i}");
        }
        assert!(parse_manifest_record(&buf[..n - 1]).is_err());
    }

    #[test]
    fn chunk_len_fills_the_mtu() {
        assert_eq!(IMAGE_CHUNK_LEN, 2000);
        assert_eq!(chunk_count(0), Ok(0));
        assert_eq!(chunk_count(2000), Ok(1));
        assert_eq!(chunk_count(2001), Ok(2));
        assert_eq!(chunk_span(2001, 1), Ok(2000..2001));
        assert_eq!(
            chunk_span(2001, 2),
            Err(Error::ChunkOutOfRange { index: 2, count: 2 })
        );
        assert!(chunk_count(MAX_IMAGE_BYTES as u32 + 1).is_err());
    }

    #[test]
    fn missing_ranges_list_the_gaps_in_order() {
        let mut b = ChunkBitmap::new(10).unwrap();
        for i in [0, 1, 4, 5, 9] {
            assert_eq!(b.mark(i), Ok(true));
        }
        assert_eq!(b.mark(4), Ok(false), "duplicates are not new");
        assert_eq!(b.received(), 5);
        let ranges = b.missing_ranges::<8>();
        assert_eq!(
            ranges.as_slice(),
            [
                ChunkRange { first: 2, count: 2 },
                ChunkRange { first: 6, count: 3 }
            ]
        );
        assert_eq!(b.missing_ranges::<1>().len(), 1, "bounded");
        assert_eq!(
            b.mark(10),
            Err(Error::ChunkOutOfRange {
                index: 10,
                count: 10
            })
        );
    }

    #[test]
    fn reception_reassembles_and_checks_crc() {
        let image: [u8; 5000] = core::array::from_fn(|i| (i * 7 % 251) as u8);
        let mut rx = ImageReception::new(manifest(5000, image_crc32(&image))).unwrap();
        let mut buf = [0u8; 5000];
        for i in [2u16, 0] {
            let chunk = ImageChunk::from_image(7, &image, i).unwrap();
            assert_eq!(rx.accept(&chunk, &mut buf), Ok(true));
        }
        let nak = rx.retransmission_request();
        assert_eq!(nak.missing.as_slice(), [ChunkRange { first: 1, count: 1 }]);
        assert!(rx.finish(&buf).is_err());
        let chunk = ImageChunk::from_image(7, &image, 1).unwrap();
        rx.accept(&chunk, &mut buf).unwrap();
        assert_eq!(rx.finish(&buf), Ok(&image[..]));
        buf[17] ^= 1;
        assert!(matches!(
            rx.finish(&buf),
            Err(Error::ImageCrcMismatch { .. })
        ));
    }

    #[test]
    fn reception_rejects_foreign_and_misfit_chunks() {
        let mut rx = ImageReception::new(manifest(3000, 0)).unwrap();
        let mut buf = [0u8; 3000];
        let other = ImageChunk::new(8, 0, &[0; 10]).unwrap();
        assert_eq!(
            rx.accept(&other, &mut buf),
            Err(Error::WrongImage {
                expected: 7,
                got: 8
            })
        );
        let short = ImageChunk::new(7, 0, &[0; 10]).unwrap();
        assert_eq!(
            rx.accept(&short, &mut buf),
            Err(Error::ChunkLength {
                index: 0,
                expected: 2000,
                got: 10
            })
        );
    }

    #[test]
    fn crc32_is_iso_hdlc() {
        assert_eq!(image_crc32(b"123456789"), 0xCBF4_3926);
    }
}
