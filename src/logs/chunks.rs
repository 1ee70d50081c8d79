//! MCAP chunk decompression in pure Rust: `"zstd"` chunks by `ruzstd`, `"lz4"` chunks (LZ4
//! frames) by `lz4_flex`, registered on the `mcap` reader in place of its C-library decoders.
//!
//! Each decoder takes one whole chunk at a time: it asks the reader for every compressed byte of
//! the chunk (the reader caps the request at the chunk's compressed size), decodes them in one
//! go, and hands the decoded records out in the pieces the reader asks for. Memory is therefore
//! the largest chunk, compressed plus decoded, never the bag.

use std::io::Read;

use mcap::McapError;
use mcap::sans_io::decompressor::{DecompressResult, Decompressor};

/// The decoders for [`mcap::io::MessageReader::add_decompressor`].
pub(super) fn decompressors() -> [WholeChunk; 2] {
    [WholeChunk::new(Format::Zstd), WholeChunk::new(Format::Lz4)]
}

/// A chunk compression this module decodes.
#[derive(Debug, Clone, Copy)]
pub(super) enum Format {
    /// Zstandard frames (skippable frames skipped), decoded by `ruzstd`.
    Zstd,
    /// LZ4 frames, decoded by `lz4_flex`.
    Lz4,
}

/// A [`Decompressor`] that decodes a whole chunk on its first call.
pub(super) struct WholeChunk {
    format: Format,
    /// Kept across chunks so its buffers are allocated once.
    zstd: ruzstd::decoding::FrameDecoder,
    /// The decoded chunk, `out[given..]` not yet handed to the reader.
    out: Vec<u8>,
    given: usize,
    decoded: bool,
}

impl WholeChunk {
    pub(super) fn new(format: Format) -> Self {
        Self {
            format,
            zstd: ruzstd::decoding::FrameDecoder::new(),
            out: Vec::new(),
            given: 0,
            decoded: false,
        }
    }

    fn decode(&mut self, src: &[u8]) -> Result<(), String> {
        self.out.clear();
        match self.format {
            Format::Zstd => zstd_frames(&mut self.zstd, src, &mut self.out),
            Format::Lz4 => lz4_flex::frame::FrameDecoder::new(src)
                .read_to_end(&mut self.out)
                .map(drop)
                .map_err(|e| e.to_string()),
        }
    }
}

/// Append the decoding of the zstd frames `src` (one or more, skippable ones skipped) to `out`,
/// checking each frame's content checksum when it has one.
fn zstd_frames(
    decoder: &mut ruzstd::decoding::FrameDecoder,
    mut src: &[u8],
    out: &mut Vec<u8>,
) -> Result<(), String> {
    use ruzstd::decoding::BlockDecodingStrategy;
    use ruzstd::decoding::errors::{FrameDecoderError, ReadFrameHeaderError};
    while !src.is_empty() {
        match decoder.init(&mut src) {
            Ok(()) => {}
            Err(FrameDecoderError::ReadFrameHeaderError(ReadFrameHeaderError::SkipFrame {
                length,
                ..
            })) => {
                src = src
                    .get(length as usize..)
                    .ok_or("a skippable frame runs past the chunk's end")?;
                continue;
            }
            Err(e) => return Err(e.to_string()),
        }
        decoder
            .decode_blocks(&mut src, BlockDecodingStrategy::All)
            .map_err(|e| e.to_string())?;
        decoder
            .collect_to_writer(&mut *out)
            .map_err(|e| e.to_string())?;
        if let (Some(saved), Some(calculated)) = (
            decoder.get_checksum_from_data(),
            decoder.get_calculated_checksum(),
        ) && saved != calculated
        {
            return Err(format!(
                "frame checksum {saved:08x}, but the decoded data's is {calculated:08x}"
            ));
        }
    }
    Ok(())
}

impl Decompressor for WholeChunk {
    /// The whole chunk before the first call (the reader caps this at what the chunk has
    /// left), nothing after it.
    fn next_read_size(&self) -> usize {
        if self.decoded { 0 } else { usize::MAX }
    }

    fn decompress(&mut self, src: &[u8], dst: &mut [u8]) -> mcap::McapResult<DecompressResult> {
        let mut consumed = 0;
        if !self.decoded {
            self.decode(src).map_err(|reason| {
                McapError::DecompressionError(format!("{} chunk: {reason}", self.name()))
            })?;
            self.decoded = true;
            self.given = 0;
            consumed = src.len();
        }
        let rest = &self.out[self.given..];
        if rest.is_empty() && !dst.is_empty() {
            return Err(McapError::DecompressionError(format!(
                "{} chunk decodes to {} bytes, fewer than its header's uncompressed size",
                self.name(),
                self.out.len()
            )));
        }
        let wrote = rest.len().min(dst.len());
        dst[..wrote].copy_from_slice(&rest[..wrote]);
        self.given += wrote;
        Ok(DecompressResult { consumed, wrote })
    }

    fn reset(&mut self) -> mcap::McapResult<()> {
        self.out.clear();
        self.given = 0;
        self.decoded = false;
        Ok(())
    }

    fn name(&self) -> &'static str {
        match self.format {
            Format::Zstd => "zstd",
            Format::Lz4 => "lz4",
        }
    }
}
