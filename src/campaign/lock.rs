//! One campaign run per directory at a time.
//!
//! A whole run holds an exclusive lock on `DIR/.lock`; a shard run `i/n` holds a shared lock on
//! `DIR/.lock` (shards of one campaign run side by side) and an exclusive one on
//! `DIR/.lock-shard-i-of-n` (one process per shard). The locks are `flock(2)` locks, which the
//! kernel drops when their process dies, even by `kill -9`. Each lock file also records its
//! holder (PID, host, process start time): the refusal names it, and a record left behind by a
//! process that no longer runs (its PID is gone, or now belongs to a process that started at
//! another time) is recognised as stale and taken over. On a file system that ignores `flock`,
//! the record of a live holder on this host still refuses a second run.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Why a lock was not taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// A live process holds the lock.
    #[error(
        "{} is held by {holder}: another campaign is running on this directory; wait for it or use another --out",
        path.display()
    )]
    Held {
        /// The lock file.
        path: PathBuf,
        /// The holder, e.g. `PID 123 on host`.
        holder: String,
    },
    /// Creating, reading or removing the lock file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The lock file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// Who holds a lock.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Holder {
    /// Process id of the holder.
    pub pid: u32,
    /// Host name of the holder.
    pub host: String,
    /// Start time of the process in clock ticks since boot (`/proc/PID/stat`, field 22).
    pub start: u64,
}

impl Holder {
    /// This process.
    pub fn me() -> Holder {
        let pid = std::process::id();
        Holder {
            pid,
            host: hostname(),
            start: start_time(pid).unwrap_or(0),
        }
    }

    fn to_line(&self) -> String {
        format!("pid={} host={} start={}\n", self.pid, self.host, self.start)
    }

    fn parse(text: &str) -> Option<Holder> {
        let mut pid = None;
        let mut host = None;
        let mut start = None;
        for word in text.split_whitespace() {
            match word.split_once('=') {
                Some(("pid", v)) => pid = v.parse().ok(),
                Some(("host", v)) => host = Some(v.to_string()),
                Some(("start", v)) => start = v.parse().ok(),
                _ => {}
            }
        }
        Some(Holder {
            pid: pid?,
            host: host?,
            start: start?,
        })
    }

    /// Whether the recorded process still runs. On another host this cannot be told, so it is
    /// taken as alive.
    pub fn is_alive(&self) -> bool {
        if self.host != hostname() {
            return true;
        }
        match start_time(self.pid) {
            None => false,
            Some(start) => start == self.start,
        }
    }
}

impl std::fmt::Display for Holder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PID {} on {}", self.pid, self.host)
    }
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .ok()
        .filter(|h| !h.is_empty() && !h.contains(char::is_whitespace))
        .unwrap_or_else(|| "unknown-host".to_string())
}

/// Field 22 of `/proc/PID/stat` (after the parenthesised command name, which may hold spaces).
fn start_time(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after = &stat[stat.rfind(')')? + 1..];
    after.split_whitespace().nth(19)?.parse().ok()
}

/// A held campaign lock; released when dropped (and by the kernel if the process dies).
#[derive(Debug)]
pub struct CampaignLock {
    /// Files held, the recorded one first.
    files: Vec<(PathBuf, File)>,
    /// The stale holder taken over, if any.
    pub took_over: Option<Holder>,
}

impl Drop for CampaignLock {
    fn drop(&mut self) {
        // Clear the record; the file stays, so no process can lock a file that was unlinked.
        if let Some((_, f)) = self.files.first_mut() {
            let _ = f.set_len(0);
        }
    }
}

/// The lock files of a run: `.lock`, and `.lock-shard-i-of-n` for a shard.
pub fn lock_paths(dir: &Path, shard: Option<(usize, usize)>) -> (PathBuf, Option<PathBuf>) {
    (
        dir.join(".lock"),
        shard.map(|(i, n)| dir.join(format!(".lock-shard-{i}-of-{n}"))),
    )
}

fn open(path: &Path) -> Result<File, LockError> {
    OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|source| LockError::Io {
            path: path.to_path_buf(),
            source,
        })
}

fn read_holder(file: &mut File) -> Option<Holder> {
    let mut text = String::new();
    file.seek(SeekFrom::Start(0)).ok()?;
    file.take(4096).read_to_string(&mut text).ok()?;
    Holder::parse(&text)
}

/// Takes the campaign lock of `dir` for a whole run (`shard: None`) or for shard `(i, n)`.
pub fn acquire(dir: &Path, shard: Option<(usize, usize)>) -> Result<CampaignLock, LockError> {
    let (main, shard_path) = lock_paths(dir, shard);
    let mut main_file = open(&main)?;
    let locked = match shard {
        None => main_file.try_lock(),
        Some(_) => main_file.try_lock_shared(),
    };
    let io = |path: &Path, source| LockError::Io {
        path: path.to_path_buf(),
        source,
    };
    match locked {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let holder = read_holder(&mut main_file).map_or_else(
                || "the shards of a sharded run".to_string(),
                |h| h.to_string(),
            );
            return Err(LockError::Held { path: main, holder });
        }
        Err(TryLockError::Error(e)) => return Err(io(&main, e)),
    }
    // The recorded file: `.lock` for a whole run, the shard's own file for a shard.
    let (rec_path, mut rec_file, extra) = match shard_path {
        None => (main, main_file, None),
        Some(p) => {
            let mut f = open(&p)?;
            match f.try_lock() {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => {
                    let holder = read_holder(&mut f)
                        .map_or_else(|| "another process".to_string(), |h| h.to_string());
                    return Err(LockError::Held { path: p, holder });
                }
                Err(TryLockError::Error(e)) => return Err(io(&p, e)),
            }
            (p, f, Some((main, main_file)))
        }
    };
    let previous = read_holder(&mut rec_file);
    let me = Holder::me();
    if let Some(h) = &previous
        && *h != me
        && h.is_alive()
    {
        // The flock was free, yet the recorded holder runs: a file system without flock.
        return Err(LockError::Held {
            path: rec_path,
            holder: h.to_string(),
        });
    }
    rec_file
        .set_len(0)
        .and_then(|()| rec_file.seek(SeekFrom::Start(0)))
        .and_then(|_| rec_file.write_all(me.to_line().as_bytes()))
        .and_then(|()| rec_file.sync_data())
        .map_err(|e| io(&rec_path, e))?;
    let mut files = vec![(rec_path, rec_file)];
    files.extend(extra);
    Ok(CampaignLock {
        files,
        took_over: previous.filter(|h| *h != me),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_runs_exclude_everything_shards_only_their_own_index() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let whole = acquire(d, None).unwrap();
        assert!(matches!(acquire(d, None), Err(LockError::Held { .. })));
        assert!(matches!(
            acquire(d, Some((0, 2))),
            Err(LockError::Held { .. })
        ));
        drop(whole);
        let s0 = acquire(d, Some((0, 2))).unwrap();
        let s1 = acquire(d, Some((1, 2))).unwrap();
        let again = acquire(d, Some((0, 2))).unwrap_err();
        assert!(again.to_string().contains(".lock-shard-0-of-2"), "{again}");
        assert!(matches!(acquire(d, None), Err(LockError::Held { .. })));
        drop((s0, s1));
        assert!(acquire(d, None).is_ok());
    }

    #[test]
    fn a_record_of_a_dead_process_is_stale_and_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        let dead = Holder {
            pid: u32::MAX - 1,
            host: hostname(),
            start: 1,
        };
        assert!(!dead.is_alive());
        std::fs::write(dir.path().join(".lock"), dead.to_line()).unwrap();
        let lock = acquire(dir.path(), None).unwrap();
        assert_eq!(lock.took_over, Some(dead));
        let text = std::fs::read_to_string(dir.path().join(".lock")).unwrap();
        assert_eq!(Holder::parse(&text), Some(Holder::me()));
        drop(lock);
        assert_eq!(
            std::fs::read_to_string(dir.path().join(".lock")).unwrap(),
            ""
        );
    }

    #[test]
    fn a_record_of_a_live_process_refuses_even_without_flock() {
        // PID 1 runs and started at its own start time: a live holder.
        let dir = tempfile::tempdir().unwrap();
        let live = Holder {
            pid: 1,
            host: hostname(),
            start: start_time(1).unwrap(),
        };
        assert!(live.is_alive());
        std::fs::write(dir.path().join(".lock"), live.to_line()).unwrap();
        let e = acquire(dir.path(), None).unwrap_err().to_string();
        assert!(e.contains("PID 1 on"), "{e}");
    }
}
