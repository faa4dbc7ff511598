//! The alarm log: one JSON line per alarm, written by one named thread fed through a bounded
//! channel (a connection blocks only if 1,024 alarms are waiting to be written).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::Serialize;

/// Alarms waiting to be written before senders block.
pub const CHANNEL_CAPACITY: usize = 1024;

/// One alarm.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AlarmEvent {
    /// Wall-clock time of the alarm, seconds since the Unix epoch.
    pub time_unix_secs: f64,
    /// The monitor's id of the client connection.
    pub connection: u64,
    /// The client's address.
    pub peer: String,
    /// Episode index on that connection.
    pub episode: u64,
    /// Inference index in the episode.
    pub step: usize,
    /// The detector's failure score.
    pub score: f32,
    /// The band δ_t at this inference.
    pub threshold: f64,
}

impl AlarmEvent {
    /// Seconds since the Unix epoch, now.
    pub fn now_unix_secs() -> f64 {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0)
    }
}

/// Where alarms are sent; cheap to clone (one per connection).
#[derive(Debug, Clone)]
pub struct AlarmLog {
    tx: SyncSender<AlarmEvent>,
}

/// Errors opening the log.
#[derive(Debug, thiserror::Error)]
pub enum AlarmLogError {
    /// Opening or writing the log file failed.
    #[error("{path}: {source}")]
    Io {
        /// The log file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

fn writer_loop(rx: Receiver<AlarmEvent>, mut file: std::fs::File, path: PathBuf) {
    for event in rx {
        let line = match serde_json::to_string(&event) {
            Ok(l) => l,
            Err(e) => {
                tracing::error!(error = %e, "monitor: cannot serialise an alarm: {e}");
                continue;
            }
        };
        // One write per line, flushed: a crash loses at most the alarm being written.
        if let Err(e) = writeln!(file, "{line}").and_then(|_| file.flush()) {
            tracing::error!(path = %path.display(), error = %e, "monitor: writing {}: {e}", path.display());
        }
    }
}

impl AlarmLog {
    /// Appends to `path` (created if missing) from a thread named `monitor-alarm-log`, which
    /// ends when every [`AlarmLog`] clone is dropped.
    pub fn open(path: &Path) -> Result<AlarmLog, AlarmLogError> {
        let io = |source| AlarmLogError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(io)?;
        let (tx, rx) = sync_channel(CHANNEL_CAPACITY);
        let owned = path.to_path_buf();
        std::thread::Builder::new()
            .name("monitor-alarm-log".into())
            .spawn(move || writer_loop(rx, file, owned))
            .map_err(io)?;
        Ok(AlarmLog { tx })
    }

    /// Queues one alarm (blocks while the channel is full).
    pub fn send(&self, event: AlarmEvent) {
        if self.tx.send(event).is_err() {
            tracing::warn!("monitor: the alarm log writer has stopped; alarm not logged");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alarms_become_json_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("alarms.jsonl");
        let log = AlarmLog::open(&path).unwrap();
        for step in [3, 7] {
            log.send(AlarmEvent {
                time_unix_secs: 1.5,
                connection: 2,
                peer: "127.0.0.1:9".into(),
                episode: 1,
                step,
                score: 0.75,
                threshold: f64::INFINITY,
            });
        }
        drop(log);
        // The writer drains the channel, then ends; wait for the file to have both lines.
        let mut text = String::new();
        for _ in 0..200 {
            text = std::fs::read_to_string(&path).unwrap();
            if text.lines().count() == 2 {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert_eq!(lines[1]["step"], 7);
        assert_eq!(lines[0]["connection"], 2);
        assert_eq!(lines[0]["episode"], 1);
        assert_eq!(lines[0]["score"], 0.75);
        // A band that never alarms is written as null, not as invalid JSON.
        assert!(lines[0]["threshold"].is_null());
        let e = AlarmLog::open(&dir.path().join("no/such/dir/a.jsonl")).unwrap_err();
        assert!(e.to_string().contains("no/such/dir"), "{e}");
    }
}
