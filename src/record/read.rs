//! Reading rollout files back: size limits, chunk checks, the messages and the metadata.

use super::*;

/// Reads a finished rollout. `.partial` files and files without metadata are errors.
pub fn read_rollout(path: &Path) -> Result<RolloutRecord, RecordError> {
    if path.as_os_str().to_string_lossy().ends_with(PARTIAL_SUFFIX) {
        return Err(RecordError::Partial {
            path: path.to_path_buf(),
        });
    }
    use std::io::Read as _;
    let io = |detail: String| RecordError::Io {
        path: path.to_path_buf(),
        detail,
    };
    if let Ok(m) = std::fs::metadata(path)
        && m.len() > MAX_RECORD_BYTES
    {
        return Err(io(format!(
            "{} bytes, larger than {MAX_RECORD_BYTES}; not a rollout record",
            m.len()
        )));
    }
    let mut buf = Vec::new();
    crate::files::open_regular(path)
        .map_err(|e| io(e.detail()))?
        .take(MAX_RECORD_BYTES + 1)
        .read_to_end(&mut buf)
        .map_err(|e| io(e.to_string()))?;
    if buf.len() as u64 > MAX_RECORD_BYTES {
        return Err(io(format!(
            "larger than {MAX_RECORD_BYTES} bytes; not a rollout record"
        )));
    }
    read_rollout_bytes(&buf, path)
}

/// Largest record file read (a 220-step episode with raw 256 px frames of two cameras is
/// under 100 MB).
pub const MAX_RECORD_BYTES: u64 = 4 << 30;

/// Largest uncompressed chunk accepted. The writer's chunks are under 1 MiB; a message larger
/// than that gets a chunk of its own, and the largest message safecast writes is a hidden state
/// of at most 8 MiB.
pub const MAX_CHUNK_BYTES: u64 = 32 << 20;

/// Walks the top-level records without decoding them and refuses a chunk that claims more
/// than [`MAX_CHUNK_BYTES`] uncompressed, before the MCAP reader allocates that much.
fn check_chunk_sizes(buf: &[u8], path: &Path) -> Result<(), RecordError> {
    let u64_at = |at: usize| -> Option<u64> {
        let b: [u8; 8] = buf.get(at..at.checked_add(8)?)?.try_into().ok()?;
        Some(u64::from_le_bytes(b))
    };
    let mut pos = 8; // the magic
    while let (Some(&op), Some(len)) = (buf.get(pos), u64_at(pos + 1)) {
        let body = pos + 9;
        if op == 0x06
            && let Some(size) = u64_at(body + 16)
            && size > MAX_CHUNK_BYTES
        {
            return Err(RecordError::Mcap {
                path: path.to_path_buf(),
                detail: format!(
                    "a chunk at byte {pos} claims {size} bytes uncompressed, over the limit of \
                     {MAX_CHUNK_BYTES}"
                ),
            });
        }
        match usize::try_from(len).ok().and_then(|l| body.checked_add(l)) {
            Some(end) if op != 0x02 && end <= buf.len() => pos = end,
            _ => break,
        }
    }
    Ok(())
}

/// The messages of an MCAP buffer, read with a record length limit of [`MAX_CHUNK_BYTES`] (so
/// no length a record claims, inside a chunk or out, is allocated beyond it) and fed at most
/// 1 MiB at a time.
struct Messages<'a> {
    reader: mcap::sans_io::MessageReader,
    rest: &'a [u8],
}

fn messages(buf: &[u8]) -> Messages<'_> {
    let options = mcap::sans_io::LinearReaderOptions::default()
        .with_record_length_limit(MAX_CHUNK_BYTES as usize);
    Messages {
        reader: mcap::sans_io::MessageReader::new_with_options(options),
        rest: buf,
    }
}

impl Iterator for Messages<'_> {
    type Item = mcap::McapResult<mcap::Message<'static>>;

    fn next(&mut self) -> Option<Self::Item> {
        use mcap::sans_io::MessageReadEvent;
        loop {
            match self.reader.next_event()? {
                Err(e) => return Some(Err(e)),
                Ok(MessageReadEvent::Message(m)) => return Some(Ok(m)),
                Ok(MessageReadEvent::ReadRequest(want)) => {
                    let n = want.min(self.rest.len()).min(1 << 20);
                    self.reader.insert(n).copy_from_slice(&self.rest[..n]);
                    self.reader.notify_read(n);
                    self.rest = &self.rest[n..];
                }
            }
        }
    }
}

/// `mcap::read::Summary::read` with a record length limit of [`MAX_CHUNK_BYTES`] and reads
/// of at most 1 MiB.
fn read_summary(buf: &[u8]) -> mcap::McapResult<Option<mcap::read::Summary>> {
    use mcap::sans_io::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(buf.len() as u64)
            .with_record_length_limit(MAX_CHUNK_BYTES as usize),
    );
    let mut pos = 0usize;
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(want) => {
                let rest = buf.get(pos..).unwrap_or_default();
                let n = want.min(rest.len()).min(1 << 20);
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                pos += n;
            }
            SummaryReadEvent::SeekRequest(to) => {
                let target = match to {
                    std::io::SeekFrom::Start(p) => Some(p),
                    std::io::SeekFrom::End(d) => (buf.len() as u64).checked_add_signed(d),
                    std::io::SeekFrom::Current(d) => (pos as u64).checked_add_signed(d),
                };
                pos = target
                    .and_then(|p| usize::try_from(p).ok())
                    .filter(|&p| p <= buf.len())
                    .ok_or(mcap::McapError::BadFooter)?;
                reader.notify_seeked(pos as u64);
            }
        }
    }
    Ok(reader.finish())
}

/// Decodes the bytes of a finished rollout; `path` is used in error messages.
pub fn read_rollout_bytes(buf: &[u8], path: &Path) -> Result<RolloutRecord, RecordError> {
    check_chunk_sizes(buf, path)?;
    let mcap_err = |e: mcap::McapError| RecordError::Mcap {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    let bad = |topic: &str, index: usize, detail: String| RecordError::BadMessage {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        index,
        detail,
    };
    let mut meta: Option<RolloutMeta> = None;
    if let Some(summary) = read_summary(buf).map_err(mcap_err)? {
        for idx in summary
            .metadata_indexes
            .iter()
            .filter(|i| i.name == METADATA_NAME)
        {
            let m = mcap::read::metadata(buf, idx).map_err(mcap_err)?;
            if let Some(j) = m.metadata.get("json") {
                meta =
                    Some(serde_json::from_str(j).map_err(|e| bad("metadata", 0, e.to_string()))?);
            }
        }
    }
    let mut steps = Vec::new();
    let mut hidden = Vec::new();
    let mut frames = Vec::new();
    let mut monitor_scores = Vec::new();
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut meta_msg: Option<RolloutMeta> = None;
    for msg in messages(buf) {
        let msg = msg.map_err(mcap_err)?;
        let topic = msg.channel.topic.as_str();
        let n = counts.entry(topic.to_string()).or_insert(0);
        let index = *n as usize;
        *n += 1;
        match topic {
            TOPIC_STEP => steps.push(
                serde_json::from_slice::<StepRecord>(&msg.data)
                    .map_err(|e| bad(topic, index, e.to_string()))?,
            ),
            TOPIC_HIDDEN => {
                let (step, inference, h) =
                    decode_hidden(&msg.data).map_err(|e| bad(topic, index, e))?;
                hidden.push(HiddenRecord {
                    step,
                    inference,
                    hidden: h,
                });
            }
            TOPIC_MONITOR => monitor_scores.push(
                serde_json::from_slice::<MonitorScore>(&msg.data)
                    .map_err(|e| bad(topic, index, e.to_string()))?,
            ),
            TOPIC_META => {
                meta_msg = Some(
                    serde_json::from_slice(&msg.data)
                        .map_err(|e| bad(topic, index, e.to_string()))?,
                );
            }
            t if t.starts_with(TOPIC_CAMERA_PREFIX) => {
                let v: serde_json::Value = serde_json::from_slice(&msg.data)
                    .map_err(|e| bad(topic, index, e.to_string()))?;
                let data = v["data"]
                    .as_str()
                    .and_then(|s| base64::engine::general_purpose::STANDARD.decode(s).ok())
                    .ok_or_else(|| bad(topic, index, "data is not base64".into()))?;
                let format = v["format"]
                    .as_str()
                    .or_else(|| v["encoding"].as_str())
                    .unwrap_or_default()
                    .to_string();
                let dt = msg
                    .channel
                    .metadata
                    .get("control_dt_secs")
                    .and_then(|v| v.parse::<f64>().ok())
                    .filter(|v| *v > 0.0)
                    .unwrap_or(0.05);
                let step = (msg.log_time as f64 / 1e9 / dt).round() as u32;
                frames.push(FrameRecord {
                    camera: t[TOPIC_CAMERA_PREFIX.len()..].to_string(),
                    step,
                    format,
                    data,
                });
            }
            _ => {}
        }
    }
    let meta = meta.or(meta_msg).ok_or_else(|| RecordError::MissingMeta {
        path: path.to_path_buf(),
    })?;
    Ok(RolloutRecord {
        meta,
        steps,
        hidden,
        frames,
        monitor_scores,
        message_counts: counts,
    })
}

/// Finished rollout files (`*.mcap`, never `*.partial`) in a directory, sorted by name.
pub fn list_rollouts(dir: &Path) -> Result<Vec<PathBuf>, RecordError> {
    let rd = std::fs::read_dir(dir).map_err(|e| RecordError::Io {
        path: dir.to_path_buf(),
        detail: e.to_string(),
    })?;
    let mut out: Vec<PathBuf> = rd
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    out.sort();
    Ok(out)
}
