//! The one MCAP reader of quadsim: every tool that reads a flight log (the flight's rows and
//! figures, the fleet's tracks and figures, the replay, the summary) reads its messages here.
//!
//! A log is its first file and its later segments (`flight.001.mcap`, ... see
//! [`super::segments`]), read in file order as one. A file cut short (its writer was killed)
//! is read up to its last complete record: [`ReadEnd`] says so, and where the read stopped.
//! The records are decompressed into one reused buffer and handed on in place, without a copy
//! per message.

use super::LogError;
use mcap::records::{op, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::HashMap;
use std::path::Path;

/// One message of a flight log, borrowed from the reader's buffer.
#[derive(Debug, Clone, Copy)]
pub struct Message<'a> {
    pub topic: &'a str,
    /// The channel's message encoding: `json` or `protobuf` ([`Message::json`] decodes either).
    pub encoding: &'a str,
    /// The MCAP sequence number (per topic, as the writer numbered it).
    pub sequence: u32,
    /// Log time: the simulation time, ns.
    pub log_time: u64,
    pub data: &'a [u8],
}

impl Message<'_> {
    /// The message in its JSON form: a JSON message parsed; a protobuf message of a one-vehicle
    /// topic decoded ([`super::proto::decode`]) to the fields and values its JSON form had.
    /// None for the fleet topics (protobuf, one message per tick: `read::decode_fleet_*`).
    pub fn json(&self) -> Result<Option<serde_json::Value>, LogError> {
        match self.encoding {
            "json" => Ok(Some(serde_json::from_slice(self.data)?)),
            "protobuf" => super::proto::decode_topic(self.topic, self.data).transpose(),
            _ => Ok(None),
        }
    }
}

/// How a read of a log ended.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadEnd {
    /// A file had no footer or stopped mid-record (its writer was killed).
    pub truncated: bool,
    /// Where the read of a file stopped early, if it did.
    pub read_error: Option<String>,
}

impl ReadEnd {
    fn add(&mut self, file: FileEnd) {
        self.truncated |= file.truncated;
        if self.read_error.is_none() {
            self.read_error = file.read_error;
        }
    }
}

/// Topic and message encoding by channel id.
type Channels = HashMap<u16, (String, String)>;

/// How one file's read ended.
#[derive(Debug, Default)]
struct FileEnd {
    truncated: bool,
    read_error: Option<String>,
}

fn read_bytes(file: &Path) -> Result<Vec<u8>, LogError> {
    std::fs::read(file).map_err(|source| LogError::Io {
        path: file.display().to_string(),
        source,
    })
}

/// Hands every message of the log `path` (and its later segments) to `visit`, in file order.
/// An error of `visit` ends the read and is returned.
pub fn for_each_message<E: From<LogError>>(
    path: &Path,
    mut visit: impl FnMut(Message<'_>) -> Result<(), E>,
) -> Result<ReadEnd, E> {
    let mut end = ReadEnd::default();
    for file in super::segments(path) {
        let bytes = read_bytes(&file)?;
        let mut file_end = FileEnd {
            truncated: mcap::read::footer(&bytes).is_err(),
            read_error: None,
        };
        let options = LinearReaderOptions::default().with_skip_end_magic(true);
        if let Some(e) = scan(&bytes, options, &mut Channels::new(), &mut visit)? {
            file_end.truncated = true;
            file_end.read_error = Some(e);
        }
        end.add(file_end);
    }
    Ok(end)
}

/// Folds the messages of the log `path` (and its later segments) into an `A` per run of
/// chunks, on up to eight threads, and merges the parts in file order (`merge(earlier,
/// later)`). A finished file is read through its chunk index, in parallel, and only when one of
/// its channels is `wanted`; a file cut short is read from its start, on one thread.
pub fn fold_messages<A, F, M>(
    path: &Path,
    wanted: impl Fn(&str) -> bool,
    fold: F,
    merge: M,
) -> Result<(A, ReadEnd), LogError>
where
    A: Default + Send,
    F: Fn(&mut A, Message<'_>) -> Result<(), LogError> + Sync,
    M: Fn(A, A) -> A,
{
    let mut end = ReadEnd::default();
    let mut total: Option<A> = None;
    for file in super::segments(path) {
        let bytes = read_bytes(&file)?;
        let finished = mcap::read::footer(&bytes).is_ok();
        let summary = if finished {
            mcap::Summary::read(&bytes).ok().flatten()
        } else {
            None
        };
        let part = match summary {
            Some(s) if !s.chunk_indexes.is_empty() => {
                if s.channels.values().any(|c| wanted(&c.topic)) {
                    fold_indexed(&bytes, &s, &fold, &merge)?
                } else {
                    A::default()
                }
            }
            _ => {
                let mut acc = A::default();
                let mut file_end = FileEnd {
                    truncated: !finished,
                    read_error: None,
                };
                let options = LinearReaderOptions::default().with_skip_end_magic(true);
                let mut visit = |m: Message<'_>| fold(&mut acc, m);
                if let Some(e) = scan(&bytes, options, &mut Channels::new(), &mut visit)? {
                    file_end.truncated = true;
                    file_end.read_error = Some(e);
                }
                end.add(file_end);
                acc
            }
        };
        total = Some(match total {
            None => part,
            Some(t) => merge(t, part),
        });
    }
    Ok((total.unwrap_or_default(), end))
}

/// Hands every message of the MCAP records in `bytes` to `visit`, linking them to `channels`
/// (which the channel records found add to). Returns why the read stopped early, if it did.
fn scan<E: From<LogError>>(
    bytes: &[u8],
    options: LinearReaderOptions,
    channels: &mut Channels,
    visit: &mut impl FnMut(Message<'_>) -> Result<(), E>,
) -> Result<Option<String>, E> {
    let mut reader = LinearReader::new_with_options(options);
    let mut rest = bytes;
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(n)) => {
                let n = n.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            Ok(LinearReadEvent::Record { opcode, data }) => match opcode {
                op::MESSAGE => {
                    let record = mcap::parse_record(opcode, data).map_err(LogError::from)?;
                    let Record::Message { header, data } = record else {
                        continue;
                    };
                    if let Some((topic, encoding)) = channels.get(&header.channel_id) {
                        visit(Message {
                            topic,
                            encoding,
                            sequence: header.sequence,
                            log_time: header.log_time,
                            data: data.as_ref(),
                        })?;
                    }
                }
                op::CHANNEL => {
                    let record = mcap::parse_record(opcode, data).map_err(LogError::from)?;
                    if let Record::Channel(c) = record {
                        channels.insert(c.id, (c.topic, c.message_encoding));
                    }
                }
                op::DATA_END => break,
                _ => {}
            },
            Err(e) => return Ok(Some(e.to_string())),
        }
    }
    Ok(None)
}

/// A finished file folded through its chunk index, one contiguous run of chunks per thread.
fn fold_indexed<A, F, M>(
    bytes: &[u8],
    summary: &mcap::Summary,
    fold: &F,
    merge: &M,
) -> Result<A, LogError>
where
    A: Default + Send,
    F: Fn(&mut A, Message<'_>) -> Result<(), LogError> + Sync,
    M: Fn(A, A) -> A,
{
    let mut chunks: Vec<_> = summary.chunk_indexes.iter().collect();
    chunks.sort_by_key(|c| c.chunk_start_offset);
    let channels: Channels = summary
        .channels
        .iter()
        .map(|(&id, c)| (id, (c.topic.clone(), c.message_encoding.clone())))
        .collect();
    let threads = std::thread::available_parallelism()
        .map_or(1, usize::from)
        .clamp(1, 8)
        .min(chunks.len().max(1));
    let per_thread = chunks.len().div_ceil(threads).max(1);
    let parts: Vec<Result<A, LogError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = chunks
            .chunks(per_thread)
            .map(|run| {
                let mut channels = channels.clone();
                scope.spawn(move || {
                    let mut acc = A::default();
                    let (first, last) = (run[0], run[run.len() - 1]);
                    let start = usize::try_from(first.chunk_start_offset).unwrap_or(usize::MAX);
                    let end = usize::try_from(last.chunk_start_offset + last.chunk_length)
                        .unwrap_or(usize::MAX);
                    let Some(slice) = bytes.get(start..end) else {
                        return Err(LogError::Mcap(mcap::McapError::BadIndex));
                    };
                    let options = LinearReaderOptions::default()
                        .with_skip_start_magic(true)
                        .with_skip_end_magic(true);
                    // The slice ends after a chunk, not at the end of the data: the reader's
                    // complaint about that end is no error.
                    let mut visit = |m: Message<'_>| fold(&mut acc, m);
                    let _ = scan(slice, options, &mut channels, &mut visit)?;
                    Ok(acc)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("a flight log reader thread panicked"))
            .collect()
    });
    let mut total: Option<A> = None;
    for part in parts {
        let part = part?;
        total = Some(match total {
            None => part,
            Some(t) => merge(t, part),
        });
    }
    Ok(total.unwrap_or_default())
}
