//! The fast way through an MCAP file that ends in a summary (as rosbag2's
//! MCAP storage, the `mcap` CLI and maght write them): the chunk indexes
//! say where every chunk is, so the chunks are read, decompressed and
//! decoded on every core, each worker into buffers it reuses, and merged in
//! file order. The result is the streaming reader's, message for message.
//!
//! This is an accelerator only: whenever the file is not what its summary
//! says (no summary or statistics, a chunk that does not parse or
//! decompress, a message on a channel the summary lacks, a message that
//! does not decode, a count that differs from the statistics), [`read`]
//! answers `None` and the caller streams the file, whose reader names what
//! is wrong.

use super::decode::TopicData;
use mcap::records::{self, ChunkIndex, Record, op};
use mcap::sans_io::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// The largest MCAP record or (uncompressed) chunk read, by either
/// reader: 512 MiB. A corrupt length is an error, not an allocation of
/// whatever it claims.
pub(super) const MAX_RECORD_BYTES: usize = 1 << 29;

/// An opcode and a record length: what precedes every record's body.
const RECORD_PREFIX: usize = 9;

/// Every message of one MCAP file by topic, decoded where maght uses its
/// kind, read through the chunk index; `None` where the file has to be
/// streamed instead.
pub(super) fn read(path: &Path) -> Option<BTreeMap<String, TopicData>> {
    let summary = summary(path)?;
    let expected = summary.stats.as_ref()?.message_count;
    let channels = Channels::new(&summary)?;
    let mut chunks: Vec<&ChunkIndex> = summary.chunk_indexes.iter().collect();
    if chunks.is_empty() {
        return None;
    }
    chunks.sort_by_key(|c| c.chunk_start_offset);

    // Runs of consecutive chunks, a few per thread: each run is one
    // worker's (one file handle, decompressor and pair of buffers), and
    // several per thread leave room for stealing.
    let run = chunks
        .len()
        .div_ceil(4 * rayon::current_num_threads())
        .max(1);
    let decoded: Vec<Vec<TopicData>> = chunks
        .par_chunks(run)
        .map(|run| {
            let mut worker = Worker::new(path)?;
            run.iter()
                .map(|chunk| worker.chunk(chunk, &channels))
                .collect::<Option<Vec<_>>>()
        })
        .collect::<Option<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect();

    // Chunk by chunk into one topic's vectors, made once at their final
    // size (growing them costs as much as decoding), topics side by side.
    let mut columns: Vec<Vec<TopicData>> = channels.topics.iter().map(|_| Vec::new()).collect();
    for chunk in decoded {
        for (column, data) in columns.iter_mut().zip(chunk) {
            column.push(data);
        }
    }
    let merged: Vec<TopicData> = columns
        .into_par_iter()
        .zip(&channels.topics)
        .map(|(column, (_, schema, encoding))| {
            let mut data = TopicData::new(schema.clone(), encoding.clone());
            data.mag
                .reserve_exact(column.iter().map(|c| c.mag.len()).sum());
            data.poses
                .reserve_exact(column.iter().map(|c| c.poses.len()).sum());
            for later in column {
                data.append(later);
            }
            data
        })
        .collect();
    let total: u64 = merged.iter().map(|d| d.messages as u64).sum();
    let topics: BTreeMap<String, TopicData> = channels
        .topics
        .iter()
        .zip(merged)
        .filter(|(_, data)| data.messages > 0)
        .map(|((topic, _, _), data)| (topic.clone(), data))
        .collect();
    // Messages outside the indexed chunks (or a summary that lies) would
    // be missing: the statistics say how many there are.
    (total == expected).then_some(topics)
}

/// The file's summary section, if it has one that parses and the file
/// starts as an MCAP file does (magic, then a header record that fits).
fn summary(path: &Path) -> Option<mcap::Summary> {
    let mut file = File::open(path).ok()?;
    let size = file.metadata().ok()?.len();
    let mut start = [0u8; mcap::MAGIC.len() + RECORD_PREFIX];
    file.read_exact(&mut start).ok()?;
    let (magic, first) = start.split_at(mcap::MAGIC.len());
    let (opcode, header) = (first[0], record_length(first)?);
    let fits = header < size.saturating_sub(start.len() as u64);
    if magic != mcap::MAGIC || opcode != op::HEADER || !fits {
        return None;
    }
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(size)
            .with_record_length_limit(MAX_RECORD_BYTES),
    );
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(n) => {
                let got = file.read(reader.insert(n)).ok()?;
                reader.notify_read(got);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let at = file.seek(to).ok()?;
                reader.notify_seeked(at);
            }
        }
    }
    reader.finish()
}

/// The summary's channels as topic slots: channels of the same topic
/// share one slot, so that their messages interleave in file order.
struct Channels {
    /// Slot of each channel id.
    slot: Vec<Option<usize>>,
    /// Topic name, schema name and message encoding of each slot.
    topics: Vec<(String, Option<String>, String)>,
}

impl Channels {
    /// `None` where two channels of one topic differ in schema or encoding
    /// (the streaming reader keeps the first one seen in the file, which
    /// only the file order can tell).
    fn new(summary: &mcap::Summary) -> Option<Self> {
        let mut ids: Vec<u16> = summary.channels.keys().copied().collect();
        ids.sort_unstable();
        let size = ids.last().map_or(0, |&id| usize::from(id) + 1);
        let mut slot = vec![None; size];
        let mut topics: Vec<(String, Option<String>, String)> = Vec::new();
        for id in ids {
            let channel = &summary.channels[&id];
            let entry = (
                channel.topic.clone(),
                channel.schema.as_ref().map(|s| s.name.clone()),
                channel.message_encoding.clone(),
            );
            let at = match topics.iter().position(|t| t.0 == entry.0) {
                Some(at) if topics[at] == entry => at,
                Some(_) => return None,
                None => {
                    topics.push(entry);
                    topics.len() - 1
                }
            };
            slot[usize::from(id)] = Some(at);
        }
        Some(Channels { slot, topics })
    }
}

/// One worker's file handle, decompressor and buffers, reused chunk after
/// chunk (fresh buffers per chunk cost page faults comparable to the
/// decompression itself).
struct Worker {
    file: File,
    zstd: zstd::bulk::Decompressor<'static>,
    raw: Vec<u8>,
    plain: Vec<u8>,
}

impl Worker {
    fn new(path: &Path) -> Option<Self> {
        Some(Worker {
            file: File::open(path).ok()?,
            zstd: zstd::bulk::Decompressor::new().ok()?,
            raw: Vec::new(),
            plain: Vec::new(),
        })
    }

    /// The messages of one chunk by topic slot, indexed from 0 within it.
    fn chunk(&mut self, index: &ChunkIndex, channels: &Channels) -> Option<Vec<TopicData>> {
        let length = usize::try_from(index.chunk_length).ok()?;
        if !(RECORD_PREFIX..=MAX_RECORD_BYTES).contains(&length) {
            return None;
        }
        self.raw.clear();
        self.file
            .seek(SeekFrom::Start(index.chunk_start_offset))
            .ok()?;
        (&mut self.file)
            .take(length as u64)
            .read_to_end(&mut self.raw)
            .ok()?;
        let (opcode, body) = record(&self.raw)?;
        if opcode != op::CHUNK || body.len() + RECORD_PREFIX != length {
            return None;
        }
        let Ok(Record::Chunk { header, data }) = mcap::parse_record(op::CHUNK, body) else {
            return None;
        };
        decompress(&header, &data, &mut self.zstd, &mut self.plain)?;

        // Messages per topic first (a walk over the record headers), so
        // that each topic's vectors are made once at their size.
        let mut counts = vec![0usize; channels.topics.len()];
        for (opcode, body) in records(&self.plain) {
            if opcode? == op::MESSAGE {
                let (channel, _) = message(body)?;
                counts[(*channels.slot.get(usize::from(channel))?)?] += 1;
            }
        }
        let mut out: Vec<TopicData> = channels
            .topics
            .iter()
            .zip(&counts)
            .map(|((_, schema, encoding), &count)| {
                TopicData::with_capacity(schema.clone(), encoding.clone(), count)
            })
            .collect();
        for (opcode, body) in records(&self.plain) {
            if opcode? != op::MESSAGE {
                continue;
            }
            let (channel, data) = message(body)?;
            out[(*channels.slot.get(usize::from(channel))?)?]
                .push(data)
                .ok()?;
        }
        Some(out)
    }
}

/// The records of a decompressed chunk as (opcode, body); a record cut
/// short gives `None` as its opcode, and ends the walk.
fn records(mut bytes: &[u8]) -> impl Iterator<Item = (Option<u8>, &[u8])> {
    std::iter::from_fn(move || {
        if bytes.is_empty() {
            return None;
        }
        match record(bytes) {
            Some((opcode, body)) => {
                bytes = &bytes[RECORD_PREFIX + body.len()..];
                Some((Some(opcode), body))
            }
            None => {
                bytes = &[];
                Some((None, &[][..]))
            }
        }
    })
}

/// A message record's channel id and data. The record's fixed layout
/// (MCAP spec: channel id `u16`, sequence `u32`, log and publish times
/// `u64`, then the data) is read in place: the `mcap` crate's record parser
/// copies the header field by field, a tenth of this reader's time.
fn message(body: &[u8]) -> Option<(u16, &[u8])> {
    const HEADER: usize = 2 + 4 + 8 + 8;
    let channel = u16::from_le_bytes(body.get(..2)?.try_into().ok()?);
    Some((channel, body.get(HEADER..)?))
}

/// The opcode and body of the record at the start of `bytes`.
fn record(bytes: &[u8]) -> Option<(u8, &[u8])> {
    let length = record_length(bytes)?;
    let end = RECORD_PREFIX.checked_add(usize::try_from(length).ok()?)?;
    Some((bytes[0], bytes.get(RECORD_PREFIX..end)?))
}

/// The length field of the record at the start of `bytes` (the `u64`
/// after its opcode).
fn record_length(bytes: &[u8]) -> Option<u64> {
    Some(u64::from_le_bytes(
        bytes.get(1..RECORD_PREFIX)?.try_into().ok()?,
    ))
}

/// A chunk's records into `plain`: stored, zstd or lz4, as MCAP allows.
fn decompress(
    header: &records::ChunkHeader,
    data: &[u8],
    zstd: &mut zstd::bulk::Decompressor<'static>,
    plain: &mut Vec<u8>,
) -> Option<()> {
    let size = usize::try_from(header.uncompressed_size).ok()?;
    if size > MAX_RECORD_BYTES {
        return None;
    }
    plain.clear();
    match header.compression.as_str() {
        "" => plain.extend_from_slice(data),
        "zstd" => {
            plain.reserve(size);
            zstd.decompress_to_buffer(data, plain).ok()?;
        }
        "lz4" => {
            plain.reserve(size);
            lz4::Decoder::new(data)
                .ok()?
                .take(size as u64 + 1)
                .read_to_end(plain)
                .ok()?;
        }
        _ => return None,
    }
    (plain.len() == size).then_some(())
}
