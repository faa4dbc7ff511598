//! Admission of connections to `serve` and `monitor` (issue 28): idle sockets cannot starve a
//! server.
//!
//! - Every accepted connection counts toward `--max-connections` from the moment it is
//!   accepted, before its websocket handshake, not once the handshake is done.
//! - A handshake (the HTTP request head) must arrive within [`HANDSHAKE_SECS`] in all, however
//!   it is trickled ([`read_head_within`]).
//! - When every slot is taken, the oldest connection still in its handshake gives way to the
//!   new one (it is shut down); only when every slot holds an established session is the new
//!   connection refused with HTTP 503. A real client sends its request head at once, so a
//!   flood of idle sockets evicts only idle sockets.
//!
//! Threads and file descriptors therefore stay bounded by the limit, whatever connects.

use std::collections::BTreeMap;
use std::io::Read as _;
use std::net::{Shutdown, TcpStream};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

/// Seconds a connection has to send its whole request head.
pub const HANDSHAKE_SECS: f64 = 5.0;
/// The default of `--max-connections` in `serve` and `monitor`.
pub const DEFAULT_MAX_CONNECTIONS: usize = 64;

const MAX_HEAD_BYTES: usize = 16 * 1024;

#[derive(Debug, Default)]
struct State {
    next: u64,
    /// Connections in their handshake, oldest first, with a clone of their socket to evict.
    pending: BTreeMap<u64, TcpStream>,
    established: usize,
}

/// The connection slots of one server.
#[derive(Debug)]
pub struct Admission {
    max: usize,
    state: Mutex<State>,
}

/// One admitted connection's slot; freed when dropped.
#[derive(Debug)]
pub struct Ticket {
    admission: Arc<Admission>,
    id: u64,
    established: bool,
}

impl Admission {
    /// Slots for `max` connections (at least 1).
    pub fn new(max: usize) -> Arc<Self> {
        Arc::new(Self {
            max: max.max(1),
            state: Mutex::new(State::default()),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Admits a just-accepted connection, evicting the oldest unfinished handshake when every
    /// slot is taken; `None` when every slot holds an established session (answer 503).
    pub fn admit(self: &Arc<Self>, stream: &TcpStream) -> Option<Ticket> {
        let clone = stream.try_clone().ok()?;
        let mut s = self.lock();
        if s.pending.len() + s.established >= self.max {
            let oldest = *s.pending.keys().next()?;
            if let Some(victim) = s.pending.remove(&oldest) {
                let _ = victim.shutdown(Shutdown::Both);
            }
        }
        let id = s.next;
        s.next += 1;
        s.pending.insert(id, clone);
        Some(Ticket {
            admission: Arc::clone(self),
            id,
            established: false,
        })
    }

    /// Connections counted now: `(in their handshake, established)`.
    pub fn counts(&self) -> (usize, usize) {
        let s = self.lock();
        (s.pending.len(), s.established)
    }
}

impl Ticket {
    /// Marks the handshake done: the slot can no longer be evicted. False when the
    /// connection was evicted meanwhile (the caller drops it).
    pub fn establish(&mut self) -> bool {
        if self.established {
            return true;
        }
        let mut s = self.admission.lock();
        if s.pending.remove(&self.id).is_none() {
            return false;
        }
        s.established += 1;
        self.established = true;
        true
    }
}

impl Drop for Ticket {
    fn drop(&mut self) {
        let mut s = self.admission.lock();
        if self.established {
            s.established = s.established.saturating_sub(1);
        } else {
            s.pending.remove(&self.id);
        }
    }
}

/// Reads the HTTP request head (up to the blank line) within [`HANDSHAKE_SECS`] in all: every
/// read gets the time left until the deadline. Leaves the stream's read timeout unset.
pub fn read_head_within(stream: &mut TcpStream) -> std::io::Result<Vec<u8>> {
    let deadline = Instant::now() + Duration::from_secs_f64(HANDSHAKE_SECS);
    let mut head = Vec::with_capacity(1024);
    let mut buf = [0u8; 1024];
    let out = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break Err(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                format!("no request head within {HANDSHAKE_SECS} s"),
            ));
        }
        stream.set_read_timeout(Some(left))?;
        let n = match stream.read(&mut buf) {
            Ok(n) => n,
            Err(e) => break Err(e),
        };
        if n == 0 {
            break Err(std::io::Error::new(
                std::io::ErrorKind::UnexpectedEof,
                "connection closed before the request head ended",
            ));
        }
        head.extend_from_slice(&buf[..n]);
        if head.windows(4).any(|w| w == b"\r\n\r\n") {
            break Ok(head);
        }
        if head.len() > MAX_HEAD_BYTES {
            break Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                "request head too large",
            ));
        }
    };
    let _ = stream.set_read_timeout(None);
    out
}

/// Waits a little after a failed `accept` (EMFILE and the like), so the loop does not spin.
pub fn accept_failed(e: &std::io::Error) {
    tracing::debug!(error = %e, "accept failed");
    std::thread::sleep(Duration::from_millis(20));
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    fn pair(l: &TcpListener) -> (TcpStream, TcpStream) {
        let c = TcpStream::connect(l.local_addr().unwrap()).unwrap();
        let (s, _) = l.accept().unwrap();
        (c, s)
    }

    #[test]
    fn the_oldest_handshake_gives_way_and_established_sessions_do_not() {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let adm = Admission::new(2);
        let (_c1, s1) = pair(&l);
        let (_c2, s2) = pair(&l);
        let (_c3, s3) = pair(&l);
        let mut t1 = adm.admit(&s1).unwrap();
        let mut t2 = adm.admit(&s2).unwrap();
        assert_eq!(adm.counts(), (2, 0));
        // Full: the third evicts the first (still in its handshake).
        let mut t3 = adm.admit(&s3).unwrap();
        assert_eq!(adm.counts(), (2, 0));
        assert!(!t1.establish(), "an evicted connection cannot establish");
        let mut b = [0u8; 1];
        let mut s1r = s1.try_clone().unwrap();
        assert_eq!(
            s1r.read(&mut b).unwrap_or(0),
            0,
            "the evicted socket is shut down"
        );
        assert!(t2.establish() && t3.establish());
        assert_eq!(adm.counts(), (0, 2));
        let (_c4, s4) = pair(&l);
        assert!(adm.admit(&s4).is_none(), "every slot holds a session: 503");
        drop(t2);
        assert_eq!(adm.counts(), (0, 1));
        drop(t1);
        assert!(adm.admit(&s4).is_some());
    }

    #[test]
    fn a_trickled_head_is_cut_at_the_deadline() {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let (mut c, mut s) = pair(&l);
        use std::io::Write as _;
        c.write_all(b"GET / HTTP/1.1\r\n").unwrap();
        let t0 = Instant::now();
        let e = read_head_within(&mut s).unwrap_err();
        assert!(
            t0.elapsed() >= Duration::from_secs_f64(HANDSHAKE_SECS * 0.9),
            "{e}"
        );
        assert!(
            t0.elapsed() < Duration::from_secs_f64(HANDSHAKE_SECS + 3.0),
            "{e}"
        );
    }
}
