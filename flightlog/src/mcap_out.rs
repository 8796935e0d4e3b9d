//! The flight log's own MCAP writer: records built straight into the open chunk's buffer on the
//! caller's thread ([`Chunk`]), each chunk compressed whole in one call (zstd's or lz4's
//! one-shot compressor, its context reused) and written with its message indexes
//! ([`McapFile`]), then the summary (schemas, channels, statistics, chunk indexes, summary
//! offsets) and the footer: the same records the `mcap` crate's writer makes, read by the same
//! readers (the `mcap` crate, Foxglove, `mcap` CLI). The crate's writer writes every record
//! into the compression stream in small pieces (most of the writer's time went to that, not to
//! compressing); a chunk built here is a plain buffer, so the thread that compresses it does
//! nothing else, and the thread that logs only appends bytes.
//!
//! Each chunk record is written in one piece with its sizes known (no placeholder header to
//! patch), so a file cut short ends at a chunk boundary or inside one record, which a streaming
//! reader stops at.

use crate::LogError;
use std::io::Write;

/// The file's magic, at its start and its end.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// A message record's length without its data: channel, sequence, log and publish time.
const MESSAGE_HEAD: usize = 2 + 4 + 8 + 8;

/// How a log's chunks are compressed. Foxglove, the `mcap` crate and the `mcap` CLI read all
/// three. Chosen by [`ChunkCompression::ENV`] (`zstd`, `zstd:<level>`, `lz4`, `none`), else
/// [`ChunkCompression::default`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkCompression {
    /// Chunks stored as they are.
    None,
    /// zstd at this level (negative: zstd's fast levels, faster and larger).
    Zstd(i32),
    /// LZ4 frames (the fastest, the largest files).
    Lz4,
}

impl Default for ChunkCompression {
    /// zstd level -1, its fastest-but-one: as small as level 1 on these records (their doubles
    /// hold few matches for level 1's deeper search to find) and about 1.5 times faster.
    fn default() -> Self {
        ChunkCompression::Zstd(-1)
    }
}

impl ChunkCompression {
    /// The environment variable that chooses the compression of every log a process writes
    /// (inherited by the processes of `quadsim run`).
    pub const ENV: &'static str = "QUADSIM_LOG_COMPRESSION";

    /// `zstd` (level -1), `zstd:<level>` (-7..=19), `lz4` or `none`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim() {
            "none" | "" => Some(ChunkCompression::None),
            "lz4" => Some(ChunkCompression::Lz4),
            "zstd" => Some(ChunkCompression::Zstd(-1)),
            s => {
                let level: i32 = s.strip_prefix("zstd:")?.parse().ok()?;
                (-7..=19)
                    .contains(&level)
                    .then_some(ChunkCompression::Zstd(level))
            }
        }
    }

    /// The compression [`ChunkCompression::ENV`] asks for, or the default when it is unset; an
    /// error when it is set to something else.
    pub fn from_env() -> Result<Self, LogError> {
        match std::env::var(Self::ENV) {
            Err(_) => Ok(Self::default()),
            Ok(s) => Self::parse(&s).ok_or_else(|| LogError::Io {
                path: format!("${}", Self::ENV),
                source: std::io::Error::other(format!(
                    "{s:?} is not a chunk compression (zstd, zstd:<level>, lz4 or none)"
                )),
            }),
        }
    }

    /// The name in the chunk records.
    fn name(self) -> &'static str {
        match self {
            ChunkCompression::None => "",
            ChunkCompression::Zstd(_) => "zstd",
            ChunkCompression::Lz4 => "lz4",
        }
    }
}

/// An open chunk: its records as they will be in the file before compression, and their
/// message index.
#[derive(Default)]
pub(crate) struct Chunk {
    records: Vec<u8>,
    start: u64,
    end: u64,
    /// Per channel id, (log time, offset in `records`) of each of its messages.
    index: Vec<Vec<[u64; 2]>>,
}

impl Chunk {
    pub(crate) fn with_capacity(bytes: usize) -> Self {
        Self {
            records: Vec::with_capacity(bytes),
            start: u64::MAX,
            end: 0,
            index: Vec::new(),
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.records.len()
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// Appends a message record.
    #[inline]
    pub(crate) fn message(&mut self, channel: u16, sequence: u32, log_time: u64, data: &[u8]) {
        let offset = self.records.len() as u64;
        let r = &mut self.records;
        r.reserve(9 + MESSAGE_HEAD + data.len());
        r.push(op::MESSAGE);
        r.extend_from_slice(&((MESSAGE_HEAD + data.len()) as u64).to_le_bytes());
        r.extend_from_slice(&channel.to_le_bytes());
        r.extend_from_slice(&sequence.to_le_bytes());
        r.extend_from_slice(&log_time.to_le_bytes());
        r.extend_from_slice(&log_time.to_le_bytes());
        r.extend_from_slice(data);
        self.start = self.start.min(log_time);
        self.end = self.end.max(log_time);
        let ch = usize::from(channel);
        if ch >= self.index.len() {
            self.index.resize_with(ch + 1, Vec::new);
        }
        self.index[ch].push([log_time, offset]);
    }

    /// Empties the chunk, keeping its buffers.
    pub(crate) fn clear(&mut self) {
        self.records.clear();
        self.start = u64::MAX;
        self.end = 0;
        for i in &mut self.index {
            i.clear();
        }
    }
}

fn put_str(b: &mut Vec<u8>, s: &str) {
    b.extend_from_slice(&(s.len() as u32).to_le_bytes());
    b.extend_from_slice(s.as_bytes());
}

/// A record `op` with body `body` appended to `b`.
fn record(b: &mut Vec<u8>, op: u8, body: impl FnOnce(&mut Vec<u8>)) {
    b.push(op);
    let at = b.len();
    b.extend_from_slice(&[0; 8]);
    body(b);
    let len = (b.len() - at - 8) as u64;
    b[at..at + 8].copy_from_slice(&len.to_le_bytes());
}

/// The compressor of a file's chunks, its context kept from one chunk to the next.
enum Packer {
    None,
    Zstd(Box<zstd::bulk::Compressor<'static>>),
    Lz4,
}

/// An MCAP file being written: its header, schemas and channels first (uncompressed, in the data
/// section), then one chunk at a time ([`McapFile::write_chunk`]), then the summary and footer
/// ([`McapFile::finish`]). A file dropped unfinished is finished then (as the `mcap` crate's
/// writer does), unless a write failed.
pub(crate) struct McapFile<W: Write> {
    w: Option<W>,
    /// Bytes written so far.
    pos: u64,
    /// CRC of the data section so far.
    crc: crc32fast::Hasher,
    compression: ChunkCompression,
    packer: Packer,
    /// The compressed chunk, and the records written around it.
    packed: Vec<u8>,
    scratch: Vec<u8>,
    /// The summary's schema and channel records, as written in the data section.
    schemas: Vec<u8>,
    channels: Vec<u8>,
    /// Schemas added (name, encoding, data), their ids 1, 2, ...
    schema_list: Vec<(String, String, Vec<u8>)>,
    channel_count: u16,
    chunk_indexes: Vec<u8>,
    chunk_count: u32,
    /// Messages per channel id.
    messages: Vec<u64>,
    bounds: Option<(u64, u64)>,
    finished: bool,
    failed: bool,
}

impl<W: Write> McapFile<W> {
    /// Starts a file: magic and header.
    pub(crate) fn new(w: W, library: &str) -> Result<Self, LogError> {
        let mut f = Self {
            w: Some(w),
            pos: 0,
            crc: crc32fast::Hasher::new(),
            compression: ChunkCompression::default(),
            packer: Packer::None,
            packed: Vec::new(),
            scratch: Vec::new(),
            schemas: Vec::new(),
            channels: Vec::new(),
            schema_list: Vec::new(),
            channel_count: 0,
            chunk_indexes: Vec::new(),
            chunk_count: 0,
            messages: Vec::new(),
            bounds: None,
            finished: false,
            failed: false,
        };
        f.set_compression(ChunkCompression::default())?;
        let mut b = Vec::with_capacity(64);
        b.extend_from_slice(MAGIC);
        record(&mut b, op::HEADER, |b| {
            put_str(b, "");
            put_str(b, library);
        });
        f.put(&b)?;
        Ok(f)
    }

    /// The compression of the chunks written from now on.
    pub(crate) fn set_compression(&mut self, c: ChunkCompression) -> Result<(), LogError> {
        if c == self.compression && !matches!(self.packer, Packer::None) {
            return Ok(());
        }
        self.packer = match c {
            ChunkCompression::None => Packer::None,
            ChunkCompression::Lz4 => Packer::Lz4,
            ChunkCompression::Zstd(level) => Packer::Zstd(Box::new(
                zstd::bulk::Compressor::new(level).map_err(io_error)?,
            )),
        };
        self.compression = c;
        Ok(())
    }

    /// Adds a schema (one of the same content added before keeps its id) and returns its id.
    pub(crate) fn add_schema(
        &mut self,
        name: &str,
        encoding: &str,
        data: &[u8],
    ) -> Result<u16, LogError> {
        if let Some(i) = self
            .schema_list
            .iter()
            .position(|(n, e, d)| n == name && e == encoding && d == data)
        {
            return Ok(i as u16 + 1);
        }
        self.schema_list
            .push((name.to_string(), encoding.to_string(), data.to_vec()));
        let id = self.schema_list.len() as u16;
        let mut b = Vec::with_capacity(data.len() + 64);
        record(&mut b, op::SCHEMA, |b| {
            b.extend_from_slice(&id.to_le_bytes());
            put_str(b, name);
            put_str(b, encoding);
            b.extend_from_slice(&(data.len() as u32).to_le_bytes());
            b.extend_from_slice(data);
        });
        self.put(&b)?;
        self.schemas.extend_from_slice(&b);
        Ok(id)
    }

    /// Adds a channel (ids 0, 1, ...) and returns its id.
    pub(crate) fn add_channel(
        &mut self,
        schema: u16,
        topic: &str,
        encoding: &str,
    ) -> Result<u16, LogError> {
        let id = self.channel_count;
        self.channel_count += 1;
        let mut b = Vec::with_capacity(64);
        record(&mut b, op::CHANNEL, |b| {
            b.extend_from_slice(&id.to_le_bytes());
            b.extend_from_slice(&schema.to_le_bytes());
            put_str(b, topic);
            put_str(b, encoding);
            b.extend_from_slice(&0u32.to_le_bytes());
        });
        self.put(&b)?;
        self.channels.extend_from_slice(&b);
        Ok(id)
    }

    /// Writes bytes of the data section.
    fn put(&mut self, b: &[u8]) -> Result<(), LogError> {
        let Some(w) = self.w.as_mut() else {
            return Err(io_error(std::io::Error::other("the file is gone")));
        };
        if self.failed {
            return Err(io_error(std::io::Error::other(
                "a write to the file failed before",
            )));
        }
        if let Err(e) = w.write_all(b) {
            self.failed = true;
            return Err(io_error(e));
        }
        self.crc.update(b);
        self.pos += b.len() as u64;
        Ok(())
    }

    /// Compresses `chunk` and writes it, with its message indexes; the chunk is left empty.
    pub(crate) fn write_chunk(&mut self, chunk: &mut Chunk) -> Result<(), LogError> {
        if chunk.is_empty() {
            return Ok(());
        }
        let records = &chunk.records;
        let mut packed = std::mem::take(&mut self.packed);
        packed.clear();
        let data: &[u8] = match &mut self.packer {
            Packer::None => records,
            Packer::Zstd(z) => {
                packed.reserve(zstd::zstd_safe::compress_bound(records.len()));
                z.compress_to_buffer(records.as_slice(), &mut packed)
                    .map_err(io_error)?;
                &packed
            }
            Packer::Lz4 => {
                let mut enc = lz4::EncoderBuilder::new()
                    .level(0)
                    .block_checksum(lz4::liblz4::BlockChecksum::NoBlockChecksum)
                    .build(packed)
                    .map_err(io_error)?;
                enc.write_all(records).map_err(io_error)?;
                let (p, done) = enc.finish();
                done.map_err(io_error)?;
                packed = p;
                &packed
            }
        };
        let uncompressed_crc = crc32fast::hash(records);
        let name = self.compression.name();
        let chunk_start = self.pos;
        let mut head = std::mem::take(&mut self.scratch);
        head.clear();
        head.push(op::CHUNK);
        let body = 8 + 8 + 8 + 4 + 4 + name.len() + 8 + data.len();
        head.extend_from_slice(&(body as u64).to_le_bytes());
        head.extend_from_slice(&chunk.start.to_le_bytes());
        head.extend_from_slice(&chunk.end.to_le_bytes());
        head.extend_from_slice(&(records.len() as u64).to_le_bytes());
        head.extend_from_slice(&uncompressed_crc.to_le_bytes());
        put_str(&mut head, name);
        head.extend_from_slice(&(data.len() as u64).to_le_bytes());
        let written = self.put(&head).and_then(|()| self.put(data));
        let (compressed_size, uncompressed_size) = (data.len() as u64, records.len() as u64);
        self.packed = packed;
        written?;
        let chunk_length = self.pos - chunk_start;
        // The message indexes, by channel id.
        head.clear();
        let mut offsets = Vec::with_capacity(16 * 10);
        for (ch, entries) in chunk.index.iter().enumerate() {
            if entries.is_empty() {
                continue;
            }
            if ch >= self.messages.len() {
                self.messages.resize(ch + 1, 0);
            }
            self.messages[ch] += entries.len() as u64;
            offsets.extend_from_slice(&(ch as u16).to_le_bytes());
            offsets.extend_from_slice(&(self.pos + head.len() as u64).to_le_bytes());
            record(&mut head, op::MESSAGE_INDEX, |b| {
                b.extend_from_slice(&(ch as u16).to_le_bytes());
                b.extend_from_slice(&((16 * entries.len()) as u32).to_le_bytes());
                for [t, o] in entries {
                    b.extend_from_slice(&t.to_le_bytes());
                    b.extend_from_slice(&o.to_le_bytes());
                }
            });
        }
        let message_index_length = head.len() as u64;
        let written = self.put(&head);
        self.scratch = head;
        written?;
        record(&mut self.chunk_indexes, op::CHUNK_INDEX, |b| {
            b.extend_from_slice(&chunk.start.to_le_bytes());
            b.extend_from_slice(&chunk.end.to_le_bytes());
            b.extend_from_slice(&chunk_start.to_le_bytes());
            b.extend_from_slice(&chunk_length.to_le_bytes());
            b.extend_from_slice(&(offsets.len() as u32).to_le_bytes());
            b.extend_from_slice(&offsets);
            b.extend_from_slice(&message_index_length.to_le_bytes());
            put_str(b, name);
            b.extend_from_slice(&compressed_size.to_le_bytes());
            b.extend_from_slice(&uncompressed_size.to_le_bytes());
        });
        self.chunk_count += 1;
        self.bounds = Some(match self.bounds {
            None => (chunk.start, chunk.end),
            Some((a, b)) => (a.min(chunk.start), b.max(chunk.end)),
        });
        chunk.clear();
        Ok(())
    }

    /// Flushes what is written to the underlying writer.
    pub(crate) fn flush(&mut self) -> Result<(), LogError> {
        match self.w.as_mut() {
            Some(w) => w.flush().map_err(|e| {
                self.failed = true;
                io_error(e)
            }),
            None => Ok(()),
        }
    }

    /// Writes the data end, the summary and the footer, and flushes.
    pub(crate) fn finish(&mut self) -> Result<(), LogError> {
        if self.finished {
            return Ok(());
        }
        self.finished = true;
        let mut b = Vec::new();
        let crc = std::mem::take(&mut self.crc).finalize();
        record(&mut b, op::DATA_END, |b| {
            b.extend_from_slice(&crc.to_le_bytes())
        });
        let summary_start = self.pos + b.len() as u64;
        let mut offsets = Vec::new();
        let mut group = |b: &mut Vec<u8>, op: u8, bytes: &[u8]| {
            if !bytes.is_empty() {
                let start = self.pos + b.len() as u64;
                b.extend_from_slice(bytes);
                offsets.push((op, start, bytes.len() as u64));
            }
        };
        group(&mut b, op::SCHEMA, &self.schemas);
        group(&mut b, op::CHANNEL, &self.channels);
        let mut stats = Vec::new();
        let (first, last) = self.bounds.unwrap_or((0, 0));
        record(&mut stats, op::STATISTICS, |s| {
            s.extend_from_slice(&self.messages.iter().sum::<u64>().to_le_bytes());
            s.extend_from_slice(&(self.schema_list.len() as u16).to_le_bytes());
            s.extend_from_slice(&u32::from(self.channel_count).to_le_bytes());
            s.extend_from_slice(&0u32.to_le_bytes());
            s.extend_from_slice(&0u32.to_le_bytes());
            s.extend_from_slice(&self.chunk_count.to_le_bytes());
            s.extend_from_slice(&first.to_le_bytes());
            s.extend_from_slice(&last.to_le_bytes());
            let counts = self.messages.iter().filter(|&&n| n > 0).count();
            s.extend_from_slice(&((counts * 10) as u32).to_le_bytes());
            for (ch, &n) in self.messages.iter().enumerate() {
                if n > 0 {
                    s.extend_from_slice(&(ch as u16).to_le_bytes());
                    s.extend_from_slice(&n.to_le_bytes());
                }
            }
        });
        group(&mut b, op::STATISTICS, &stats);
        group(&mut b, op::CHUNK_INDEX, &self.chunk_indexes);
        let summary_offset_start = self.pos + b.len() as u64;
        for (op, start, length) in offsets {
            record(&mut b, op::SUMMARY_OFFSET, |b| {
                b.push(op);
                b.extend_from_slice(&start.to_le_bytes());
                b.extend_from_slice(&length.to_le_bytes());
            });
        }
        b.push(op::FOOTER);
        b.extend_from_slice(&20u64.to_le_bytes());
        b.extend_from_slice(&summary_start.to_le_bytes());
        b.extend_from_slice(&summary_offset_start.to_le_bytes());
        let summary_crc = crc32fast::hash(&b[(summary_start - self.pos) as usize..]);
        b.extend_from_slice(&summary_crc.to_le_bytes());
        b.extend_from_slice(MAGIC);
        self.put(&b)?;
        self.flush()
    }

    /// The underlying writer (the file finished or not).
    #[cfg(test)]
    pub(crate) fn into_inner(mut self) -> W {
        self.finished = true;
        self.w.take().expect("the writer is there until taken")
    }
}

impl<W: Write> Drop for McapFile<W> {
    fn drop(&mut self) {
        if !self.finished && !self.failed && self.w.is_some() {
            let _ = self.finish();
        }
    }
}

fn io_error(source: std::io::Error) -> LogError {
    LogError::Io {
        path: "(the flight log's MCAP writer)".into(),
        source,
    }
}
