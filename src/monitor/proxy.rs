//! `safecast monitor`: an openpi-protocol websocket proxy, client ↔ monitor ↔ upstream policy
//! server, that scores every reply's hidden state with a [`Watch`].
//!
//! One named thread per client connection (`monitor-conn-<id>`), each with its own upstream
//! connection, opened when the client connects so that the upstream's metadata frame can be
//! passed on (with [`KEY_MONITOR`] added). Requests are relayed one at a time, as openpi's
//! client makes them, so a connection holds at most one frame each way: nothing grows with
//! the number of inferences. Observations are forwarded byte for byte (unless they carry
//! [`KEY_EPISODE`], which is removed); replies get the `safecast/*` keys.
//!
//! When the upstream dies, does not answer within `read_timeout_secs`, or sends something that
//! is not an openpi reply, the client gets openpi's error contract: a text frame describing
//! the error, then a close with code 1011. Other connections are not affected.

use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use rmpv::{Integer, Value, ValueRef};
use tungstenite::protocol::WebSocketConfig;
use tungstenite::protocol::frame::CloseFrame;
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::{Message, WebSocket};

use super::alarm_log::{AlarmEvent, AlarmLog};
use super::{
    EpisodeWatch, KEY_ALARM, KEY_CONNECTION, KEY_EPISODE, KEY_FIRST_ALARM, KEY_MONITOR, KEY_SCORE,
    KEY_STEP, KEY_THRESHOLD, StepScore, Watch,
};
use crate::policy::msgpack_numpy::decode_array;
use crate::policy::openpi;
use crate::policy::server::admission::{Admission, Ticket, accept_failed, read_head_within};
use crate::policy::server::{Replay, close_with_error, http_reply};
use crate::policy::websocket::{RawConnection, connect_raw, map_ws_error};
use crate::policy::{PolicyConfig, hidden_from_array};

/// How often an idle connection checks whether the monitor is stopping.
const POLL: Duration = Duration::from_millis(200);
/// How long the client may take to answer the close frame of the error contract.
const CLOSE_WAIT: Duration = Duration::from_secs(1);

/// Reply keys the monitor owns (an upstream's own values under them are replaced).
const OWN_KEYS: [&str; 7] = [
    KEY_SCORE,
    KEY_THRESHOLD,
    KEY_ALARM,
    KEY_FIRST_ALARM,
    KEY_STEP,
    KEY_EPISODE,
    KEY_CONNECTION,
];

/// Proxy settings.
#[derive(Debug, Clone)]
pub struct ProxyConfig {
    /// `ws://HOST:PORT[/path]` or `wss://…` of the policy server.
    pub upstream: String,
    /// Upstream connection settings: timeouts (`read_timeout_secs` bounds each inference),
    /// API key, TLS roots, frame limit and the reply key of the hidden state.
    pub policy: PolicyConfig,
    /// Drop the hidden state from replies before they reach the client.
    pub strip_hidden: bool,
    /// Client connections served at once; more get HTTP 503.
    pub max_connections: usize,
}

struct Shared {
    watch: Arc<Watch>,
    cfg: ProxyConfig,
    log: Option<AlarmLog>,
    stop: AtomicBool,
    admission: Arc<Admission>,
    next_id: AtomicU64,
}

/// A bound, not yet running monitor.
pub struct MonitorProxy {
    listener: TcpListener,
    shared: Arc<Shared>,
}

/// A monitor running on a background thread (tests, benches, embedding).
pub struct MonitorHandle {
    /// The address the monitor listens on.
    pub addr: SocketAddr,
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl MonitorHandle {
    /// `ws://ADDR`.
    pub fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }

    /// Client connections counted now (in their handshake or established).
    pub fn active_connections(&self) -> usize {
        let (pending, established) = self.shared.admission.counts();
        pending + established
    }

    /// Stops accepting; open connections end at their next idle poll.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        let _ = TcpStream::connect_timeout(&self.addr, Duration::from_millis(200));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for MonitorHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

impl MonitorProxy {
    /// Binds `addr` (port 0 picks a free one).
    pub fn bind(
        addr: &str,
        watch: Arc<Watch>,
        cfg: ProxyConfig,
        log: Option<AlarmLog>,
    ) -> std::io::Result<Self> {
        let cfg_max = cfg.max_connections;
        Ok(Self {
            listener: TcpListener::bind(addr)?,
            shared: Arc::new(Shared {
                watch,
                cfg,
                log,
                stop: AtomicBool::new(false),
                admission: Admission::new(cfg_max),
                next_id: AtomicU64::new(0),
            }),
        })
    }

    /// The address the listener is bound to.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// Accepts connections until stopped, one named thread per connection.
    pub fn serve(self) {
        if let Ok(addr) = self.listener.local_addr() {
            tracing::debug!(%addr, upstream = %self.shared.cfg.upstream, "monitor: listening");
        }
        for conn in self.listener.incoming() {
            if self.shared.stop.load(Ordering::SeqCst) {
                break;
            }
            let mut stream = match conn {
                Ok(s) => s,
                Err(e) => {
                    accept_failed(&e);
                    continue;
                }
            };
            let id = self.shared.next_id.fetch_add(1, Ordering::SeqCst);
            if let Ok(peer) = stream.peer_addr() {
                tracing::debug!(conn = id, %peer, "monitor: accepted a connection");
            }
            let Some(ticket) = self.shared.admission.admit(&stream) else {
                let _ = stream.set_write_timeout(Some(CLOSE_WAIT));
                http_reply(
                    &mut stream,
                    "503 Service Unavailable",
                    "the monitor serves its maximum number of connections\n",
                );
                continue;
            };
            let shared = Arc::clone(&self.shared);
            let spawned = std::thread::Builder::new()
                .name(format!("monitor-conn-{id}"))
                .spawn(move || handle(stream, id, &shared, ticket));
            if let Err(e) = spawned {
                tracing::error!(conn = id, error = %e, "monitor: cannot start a connection thread: {e}");
            }
        }
    }

    /// Runs [`serve`](Self::serve) on a thread named `monitor-accept`.
    pub fn spawn(self) -> std::io::Result<MonitorHandle> {
        let addr = self.local_addr()?;
        let shared = Arc::clone(&self.shared);
        let thread = std::thread::Builder::new()
            .name("monitor-accept".into())
            .spawn(move || self.serve())?;
        Ok(MonitorHandle {
            addr,
            shared,
            thread: Some(thread),
        })
    }
}

fn handle(mut stream: TcpStream, id: u64, shared: &Shared, mut ticket: Ticket) {
    let _ = stream.set_nodelay(true);
    let peer = stream
        .peer_addr()
        .map_or_else(|_| "?".to_string(), |a| a.to_string());
    let Ok(head) = read_head_within(&mut stream) else {
        return;
    };
    let text = String::from_utf8_lossy(&head).to_ascii_lowercase();
    let path = text.split_whitespace().nth(1).unwrap_or("").to_string();
    let upgrade = text
        .lines()
        .any(|l| l.starts_with("upgrade:") && l.contains("websocket"));
    if !upgrade {
        if path == "/healthz" {
            http_reply(&mut stream, "200 OK", "OK\n");
        } else {
            http_reply(
                &mut stream,
                "400 Bad Request",
                "websocket upgrade expected\n",
            );
        }
        return;
    }
    let timeout = crate::policy::config::duration(shared.cfg.policy.read_timeout_secs);
    let _ = stream.set_read_timeout(None);
    let _ = stream.set_write_timeout(Some(timeout));
    let max = shared.cfg.policy.max_frame_bytes;
    let ws_cfg = WebSocketConfig::default()
        .max_message_size(Some(max))
        .max_frame_size(Some(max));
    let Ok(mut client) = tungstenite::accept_with_config(Replay::new(head, stream), Some(ws_cfg))
    else {
        return;
    };
    if !ticket.establish() {
        return;
    }
    // Bounded waits from here on: a client that never answers a close cannot pin this thread.
    let _ = client.get_ref().tcp().set_read_timeout(Some(CLOSE_WAIT));
    let upstream = match connect_raw(&shared.cfg.upstream, &shared.cfg.policy) {
        Ok(u) => u,
        Err(e) => {
            close_with_error(
                &mut client,
                &format!("safecast monitor: cannot reach the upstream policy server: {e}"),
            );
            return;
        }
    };
    let mut conn = Conn {
        id,
        peer,
        shared,
        client,
        upstream,
        episode: 0,
        episode_id: None,
        seen_obs: false,
        watch: shared.watch.episode(),
    };
    if let Err(msg) = conn.send_metadata() {
        conn.fail(&Fault::Error(msg));
        return;
    }
    let _ = conn.client.get_ref().tcp().set_read_timeout(Some(POLL));
    conn.relay();
}

/// Why a connection ends with the error contract.
enum Fault {
    /// The upstream's own traceback, passed on as it came.
    Upstream(String),
    /// The monitor's description of what went wrong.
    Error(String),
}

struct Conn<'a> {
    id: u64,
    peer: String,
    shared: &'a Shared,
    client: WebSocket<Replay>,
    upstream: RawConnection,
    /// Episode index on this connection.
    episode: u64,
    /// The last observation's [`KEY_EPISODE`] value.
    episode_id: Option<Value>,
    seen_obs: bool,
    watch: EpisodeWatch,
}

fn key_is(k: &ValueRef<'_>, name: &str) -> bool {
    match k {
        ValueRef::String(s) => s.as_str() == Some(name),
        ValueRef::Binary(b) => *b == name.as_bytes(),
        _ => false,
    }
}

fn int(v: u64) -> ValueRef<'static> {
    ValueRef::Integer(Integer::from(v))
}

impl Conn<'_> {
    fn send_metadata(&mut self) -> Result<(), String> {
        let mut meta = match std::mem::replace(&mut self.upstream.metadata, Value::Nil) {
            Value::Map(m) => m,
            other => {
                return Err(format!(
                    "safecast monitor: the upstream's metadata frame is not a map: {other}"
                ));
            }
        };
        meta.retain(|(k, _)| k.as_str() != Some(KEY_MONITOR));
        let mut describe = self.shared.watch.describe();
        describe["hidden_key"] = self.shared.cfg.policy.hidden_key.clone().into();
        describe["strip_hidden"] = self.shared.cfg.strip_hidden.into();
        describe["upstream"] = self.shared.cfg.upstream.clone().into();
        meta.push((Value::from(KEY_MONITOR), openpi::json_to_value(&describe)));
        let bytes = crate::policy::msgpack_numpy::pack(&Value::Map(meta));
        self.client
            .send(Message::Binary(bytes.into()))
            .map_err(|e| format!("sending the metadata frame: {e}"))
    }

    /// Relays requests until the client leaves, a fault ends the connection, or the monitor stops.
    fn relay(&mut self) {
        loop {
            let msg = match self.client.read() {
                Ok(m) => m,
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    if self.shared.stop.load(Ordering::SeqCst) {
                        return self.close_upstream();
                    }
                    continue;
                }
                Err(_) => return self.close_upstream(),
            };
            match msg {
                Message::Binary(obs) => {
                    if let Err(fault) = self.infer(obs) {
                        return self.fail(&fault);
                    }
                }
                Message::Text(_) => {
                    return self.fail(&Fault::Error(
                        "safecast monitor: expected a binary msgpack frame, got text".into(),
                    ));
                }
                Message::Close(_) => {
                    let _ = self.client.flush();
                    return self.close_upstream();
                }
                Message::Ping(_) | Message::Pong(_) | Message::Frame(_) => {}
            }
        }
    }

    /// Episode bookkeeping for one observation; returns the bytes to forward.
    fn episode_of(&mut self, obs: tungstenite::Bytes) -> tungstenite::Bytes {
        let mut rd: &[u8] = &obs;
        let parsed = rmpv::decode::read_value_ref_with_max_depth(&mut rd, 64);
        let (id, stripped) = match parsed {
            Ok(ValueRef::Map(entries)) if entries.iter().any(|(k, _)| key_is(k, KEY_EPISODE)) => {
                let id = entries
                    .iter()
                    .find(|(k, _)| key_is(k, KEY_EPISODE))
                    .map(|(_, v)| v.to_owned());
                let kept: Vec<(ValueRef<'_>, ValueRef<'_>)> = entries
                    .into_iter()
                    .filter(|(k, _)| !key_is(k, KEY_EPISODE))
                    .collect();
                let mut out = Vec::with_capacity(obs.len());
                // Writing into a Vec cannot fail.
                let _ = rmpv::encode::write_value_ref(&mut out, &ValueRef::Map(kept));
                (id, Some(out))
            }
            // Not a map, or no episode key: forwarded untouched (the upstream judges it).
            _ => (None, None),
        };
        if self.seen_obs && id != self.episode_id {
            self.episode += 1;
            self.watch = self.shared.watch.episode();
        }
        self.seen_obs = true;
        self.episode_id = id;
        stripped.map_or(obs, tungstenite::Bytes::from)
    }

    /// One request: forward, wait for the reply, score it, answer the client.
    fn infer(&mut self, obs: tungstenite::Bytes) -> Result<(), Fault> {
        let obs = self.episode_of(obs);
        let address = self.shared.cfg.upstream.clone();
        let timeout = self.shared.cfg.policy.read_timeout_secs;
        let lost = |phase: &'static str, e: tungstenite::Error| {
            Fault::Error(format!(
                "safecast monitor: {}",
                map_ws_error(&address, phase, timeout, e)
            ))
        };
        self.upstream
            .ws
            .send(Message::Binary(obs))
            .map_err(|e| lost("forwarding the observation", e))?;
        let reply = loop {
            match self.upstream.ws.read() {
                Ok(Message::Binary(b)) => break b,
                Ok(Message::Text(t)) => return Err(Fault::Upstream(t.to_string())),
                Ok(Message::Close(frame)) => {
                    let (code, reason) = frame.map_or((None, String::new()), |f| {
                        (Some(u16::from(f.code)), f.reason.to_string())
                    });
                    return Err(Fault::Error(format!(
                        "safecast monitor: the upstream policy server {address} closed the \
                         connection (code {code:?}) {reason}"
                    )));
                }
                Ok(_) => continue,
                Err(e) => return Err(lost("waiting for actions", e)),
            }
        };
        let (bytes, score) = self.score_reply(&reply).map_err(|detail| {
            Fault::Error(format!(
                "safecast monitor: bad reply from the upstream policy server {address}: {detail}"
            ))
        })?;
        if score.raised
            && let Some(log) = &self.shared.log
        {
            log.send(AlarmEvent {
                time_unix_secs: AlarmEvent::now_unix_secs(),
                connection: self.id,
                peer: self.peer.clone(),
                episode: self.episode,
                step: score.step,
                score: score.score,
                threshold: score.threshold,
            });
        }
        self.client
            .send(Message::Binary(bytes.into()))
            .map_err(|e| Fault::Error(format!("sending the reply to the client: {e}")))
    }

    /// Scores a reply and re-encodes it with the monitor's keys.
    fn score_reply(&mut self, reply: &[u8]) -> Result<(Vec<u8>, StepScore), String> {
        let mut rd = reply;
        let value = rmpv::decode::read_value_ref_with_max_depth(&mut rd, 64)
            .map_err(|e| format!("{} bytes that are not msgpack ({e})", reply.len()))?;
        if !rd.is_empty() {
            return Err(format!("{} bytes after the msgpack value", rd.len()));
        }
        let ValueRef::Map(entries) = value else {
            return Err("the reply is not a map".into());
        };
        let key = self.shared.cfg.policy.hidden_key.as_str();
        let hv = entries
            .iter()
            .find(|(k, _)| key_is(k, key))
            .map(|(_, v)| v.to_owned())
            .ok_or_else(|| {
                format!(
                    "no `{key}` in the reply; the monitor needs the hidden state (--hidden-key)"
                )
            })?;
        let arr = decode_array(&hv)
            .map_err(|e| format!("{key}: {e}"))?
            .ok_or_else(|| format!("`{key}` is not an ndarray"))?;
        let hidden = hidden_from_array(&arr.shape, arr.to_f32())?;
        let s = self
            .watch
            .observe(&self.shared.watch, &hidden)
            .map_err(|e| format!("{key}: {e}"))?;
        let strip = self.shared.cfg.strip_hidden;
        let dropped =
            |k: &ValueRef<'_>| (strip && key_is(k, key)) || OWN_KEYS.iter().any(|o| key_is(k, o));
        let mut out: Vec<(ValueRef<'_>, ValueRef<'_>)> =
            entries.into_iter().filter(|(k, _)| !dropped(k)).collect();
        let first = s.first_alarm_step.map_or(ValueRef::Nil, |t| int(t as u64));
        out.extend([
            (ValueRef::from(KEY_SCORE), ValueRef::F64(f64::from(s.score))),
            (ValueRef::from(KEY_THRESHOLD), ValueRef::F64(s.threshold)),
            (ValueRef::from(KEY_ALARM), ValueRef::Boolean(s.alarm)),
            (ValueRef::from(KEY_FIRST_ALARM), first),
            (ValueRef::from(KEY_STEP), int(s.step as u64)),
            (ValueRef::from(KEY_EPISODE), int(self.episode)),
            (ValueRef::from(KEY_CONNECTION), int(self.id)),
        ]);
        let mut bytes = Vec::with_capacity(reply.len() + 160);
        // Writing into a Vec cannot fail.
        let _ = rmpv::encode::write_value_ref(&mut bytes, &ValueRef::Map(out));
        Ok((bytes, s))
    }

    /// openpi's error contract to the client (text frame, close 1011), then drops the upstream.
    fn fail(&mut self, fault: &Fault) {
        let _ = self
            .client
            .get_ref()
            .tcp()
            .set_read_timeout(Some(CLOSE_WAIT));
        match fault {
            Fault::Error(msg) => close_with_error(&mut self.client, msg),
            Fault::Upstream(traceback) => {
                let _ = self.client.send(Message::text(traceback.clone()));
                let _ = self.client.close(Some(CloseFrame {
                    code: CloseCode::Error,
                    reason: "Internal server error. Traceback included in previous frame.".into(),
                }));
                for _ in 0..8 {
                    if self.client.read().is_err() {
                        break;
                    }
                }
            }
        }
        self.close_upstream();
    }

    fn close_upstream(&mut self) {
        let tcp = self.upstream.ws.get_ref().tcp();
        let _ = tcp.set_read_timeout(Some(Duration::from_millis(200)));
        let _ = tcp.set_write_timeout(Some(Duration::from_millis(200)));
        let _ = self.upstream.ws.close(None);
        let _ = self.upstream.ws.flush();
    }
}
