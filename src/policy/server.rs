//! Serves any in-process [`Policy`] over the openpi websocket protocol: one thread per
//! connection, each with its own policy instance; `GET /healthz` answers 200; on a policy
//! error the server sends a text frame with the message and closes with 1011.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tungstenite::protocol::WebSocketConfig;
use tungstenite::protocol::frame::CloseFrame;
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::{Message, WebSocket};

pub mod admission;

use super::msgpack_numpy as mn;
use super::{Policy, PolicyError, openpi};

/// Makes one policy per connection.
pub type PolicyFactory = Arc<dyn Fn() -> Result<Box<dyn Policy>, PolicyError> + Send + Sync>;

/// Server settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerConfig {
    /// Reply key of the hidden state.
    pub hidden_key: String,
    /// Largest incoming message.
    pub max_frame_bytes: usize,
    /// Connections served at once, handshakes included ([`admission`]).
    pub max_connections: usize,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            hidden_key: "hidden_state".into(),
            max_frame_bytes: 64 << 20,
            max_connections: admission::DEFAULT_MAX_CONNECTIONS,
        }
    }
}

/// A bound, not yet running server.
pub struct PolicyServer {
    listener: TcpListener,
    factory: PolicyFactory,
    cfg: ServerConfig,
    stop: Arc<AtomicBool>,
}

/// A server running on a background thread (tests and embedding).
pub struct ServerHandle {
    /// The address the server listens on (the bound port when 0 was asked).
    pub addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ServerHandle {
    /// `ws://ADDR`.
    pub fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }

    /// Stops accepting connections and joins the accept thread.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        // Wake the accept call.
        let _ = TcpStream::connect_timeout(&self.addr, Duration::from_millis(200));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for ServerHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// A stream that first replays bytes already read (the HTTP request head).
pub(crate) struct Replay {
    head: Vec<u8>,
    pos: usize,
    inner: TcpStream,
}

impl Replay {
    /// Wraps `inner`, replaying `head` first.
    pub(crate) fn new(head: Vec<u8>, inner: TcpStream) -> Self {
        Self {
            head,
            pos: 0,
            inner,
        }
    }

    /// The socket.
    pub(crate) fn tcp(&self) -> &TcpStream {
        &self.inner
    }
}

impl Read for Replay {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.pos < self.head.len() {
            let n = buf.len().min(self.head.len() - self.pos);
            buf[..n].copy_from_slice(&self.head[self.pos..self.pos + n]);
            self.pos += n;
            return Ok(n);
        }
        self.inner.read(buf)
    }
}

impl Write for Replay {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

pub(crate) fn http_reply(stream: &mut TcpStream, status: &str, body: &str) {
    let _ = write!(
        stream,
        "HTTP/1.1 {status}\r\nContent-Type: text/plain\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    let _ = stream.flush();
}

pub(crate) fn close_with_error(ws: &mut WebSocket<Replay>, message: &str) {
    let _ = ws.send(Message::text(message.to_string()));
    let _ = ws.close(Some(CloseFrame {
        code: CloseCode::Error,
        reason: "Internal server error. Traceback included in previous frame.".into(),
    }));
    // Drain until the peer acknowledges the close (or goes away).
    for _ in 0..8 {
        if ws.read().is_err() {
            break;
        }
    }
}

fn handle(
    mut stream: TcpStream,
    factory: PolicyFactory,
    cfg: ServerConfig,
    mut ticket: admission::Ticket,
) {
    let _ = stream.set_nodelay(true);
    let head = match admission::read_head_within(&mut stream) {
        Ok(h) => h,
        Err(_) => return,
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
    let _ = stream.set_read_timeout(None);
    let ws_cfg = WebSocketConfig::default()
        .max_message_size(Some(cfg.max_frame_bytes))
        .max_frame_size(Some(cfg.max_frame_bytes));
    let replay = Replay {
        head,
        pos: 0,
        inner: stream,
    };
    let Ok(mut ws) = tungstenite::accept_with_config(replay, Some(ws_cfg)) else {
        return;
    };
    if !ticket.establish() {
        return;
    }
    let mut policy = match factory() {
        Ok(p) => p,
        Err(e) => {
            close_with_error(&mut ws, &format!("cannot create the policy: {e}"));
            return;
        }
    };
    let meta = openpi::json_to_value(&policy.metadata());
    if ws.send(Message::Binary(mn::pack(&meta).into())).is_err() {
        return;
    }
    loop {
        let msg = match ws.read() {
            Ok(m) => m,
            Err(_) => return,
        };
        let bytes = match msg {
            Message::Binary(b) => b,
            Message::Close(_) => {
                let _ = ws.flush();
                return;
            }
            Message::Ping(_) | Message::Pong(_) | Message::Frame(_) => continue,
            Message::Text(_) => {
                close_with_error(&mut ws, "expected a binary msgpack frame, got text");
                return;
            }
        };
        let t0 = Instant::now();
        let obs = match mn::unpack(&bytes)
            .map_err(|e| e.to_string())
            .and_then(|v| openpi::value_to_obs(&v))
        {
            Ok(o) => o,
            Err(e) => {
                close_with_error(&mut ws, &format!("bad observation: {e}"));
                return;
            }
        };
        match policy.infer(&obs) {
            Ok(inf) => {
                let ms = t0.elapsed().as_secs_f64() * 1e3;
                let reply = openpi::inference_to_value(&inf, &cfg.hidden_key, ms);
                if ws.send(Message::Binary(mn::pack(&reply).into())).is_err() {
                    return;
                }
            }
            Err(e) => {
                close_with_error(&mut ws, &format!("policy error: {e}"));
                return;
            }
        }
    }
}

impl PolicyServer {
    /// Binds `addr` (e.g. `127.0.0.1:8000`; port 0 picks a free one).
    pub fn bind(addr: &str, factory: PolicyFactory, cfg: ServerConfig) -> std::io::Result<Self> {
        Ok(Self {
            listener: TcpListener::bind(addr)?,
            factory,
            cfg,
            stop: Arc::new(AtomicBool::new(false)),
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// Accepts connections until stopped, one thread per connection (`policy-conn-N`).
    pub fn serve(self) {
        if let Ok(addr) = self.listener.local_addr() {
            tracing::debug!(%addr, "serve: listening");
        }
        let mut id = 0u64;
        let slots = admission::Admission::new(self.cfg.max_connections);
        for conn in self.listener.incoming() {
            if self.stop.load(Ordering::SeqCst) {
                break;
            }
            let mut stream = match conn {
                Ok(s) => s,
                Err(e) => {
                    admission::accept_failed(&e);
                    continue;
                }
            };
            if let Ok(peer) = stream.peer_addr() {
                tracing::debug!(conn = id, %peer, "serve: accepted a connection");
            }
            let Some(ticket) = slots.admit(&stream) else {
                let _ = stream.set_write_timeout(Some(Duration::from_secs(1)));
                http_reply(
                    &mut stream,
                    "503 Service Unavailable",
                    "the server serves its maximum number of connections\n",
                );
                continue;
            };
            let factory = Arc::clone(&self.factory);
            let cfg = self.cfg.clone();
            let spawned = std::thread::Builder::new()
                .name(format!("policy-conn-{id}"))
                .spawn(move || handle(stream, factory, cfg, ticket));
            id += 1;
            // The stream was moved into the closure: it is dropped (the client sees the
            // connection close) when the thread cannot start.
            if let Err(e) = spawned {
                tracing::error!(conn = id - 1, error = %e, "serve: cannot start a connection thread: {e}");
            }
        }
    }

    /// Runs [`serve`](Self::serve) on a thread named `policy-accept`.
    pub fn spawn(self) -> std::io::Result<ServerHandle> {
        let addr = self.local_addr()?;
        let stop = Arc::clone(&self.stop);
        let thread = std::thread::Builder::new()
            .name("policy-accept".into())
            .spawn(move || self.serve())?;
        Ok(ServerHandle {
            addr,
            stop,
            thread: Some(thread),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::scripted::ScriptedNoise;
    use crate::policy::websocket::WebSocketPolicy;
    use crate::policy::{Image, Inference, Observation, PolicyConfig};

    struct Failing;
    impl Policy for Failing {
        fn metadata(&self) -> serde_json::Value {
            serde_json::json!({"policy": "failing"})
        }
        fn reset(&mut self, _: &str, _: &str) -> Result<(), PolicyError> {
            Ok(())
        }
        fn infer(&mut self, _: &Observation) -> Result<Inference, PolicyError> {
            Err(PolicyError::InProcess {
                name: "failing".into(),
                detail: "boom".into(),
            })
        }
    }

    fn obs() -> Observation {
        Observation {
            agentview: Some(Image::black(8, 8)),
            wrist: Some(Image::black(8, 8)),
            state: [-0.2, 0.0, 1.1, 3.1, 0.0, 0.0, 0.04, -0.04],
            prompt: "pick up the black bowl".into(),
        }
    }

    #[test]
    fn client_server_round_trip_matches_in_process() {
        let factory: PolicyFactory =
            Arc::new(|| Ok(Box::new(ScriptedNoise::new(1, 16, 10)) as Box<dyn Policy>));
        let server = PolicyServer::bind("127.0.0.1:0", factory, ServerConfig::default())
            .unwrap()
            .spawn()
            .unwrap();
        let cfg = PolicyConfig::default();
        let mut client = WebSocketPolicy::connect(&server.url(), &cfg).unwrap();
        assert_eq!(client.metadata()["policy"], "scripted-noise");
        let remote = client.infer(&obs()).unwrap();
        let local = ScriptedNoise::new(1, 16, 10).infer(&obs()).unwrap();
        assert_eq!(remote.actions, local.actions);
        assert_eq!(remote.hidden, local.hidden);
        assert!(remote.timing.server_ms.is_some());
        server.stop();
    }

    #[test]
    fn policy_error_becomes_text_frame_and_1011() {
        let factory: PolicyFactory = Arc::new(|| Ok(Box::new(Failing) as Box<dyn Policy>));
        let server = PolicyServer::bind("127.0.0.1:0", factory, ServerConfig::default())
            .unwrap()
            .spawn()
            .unwrap();
        let mut client = WebSocketPolicy::connect(&server.url(), &PolicyConfig::default()).unwrap();
        match client.infer(&obs()) {
            Err(PolicyError::ServerError {
                message,
                close_code,
                ..
            }) => {
                assert!(message.contains("boom"), "{message}");
                assert_eq!(close_code, Some(1011));
            }
            other => panic!("expected ServerError, got {other:?}"),
        }
    }

    #[test]
    fn healthz_answers_200() {
        let factory: PolicyFactory = Arc::new(|| Ok(Box::new(Failing) as Box<dyn Policy>));
        let server = PolicyServer::bind("127.0.0.1:0", factory, ServerConfig::default())
            .unwrap()
            .spawn()
            .unwrap();
        let mut s = TcpStream::connect(server.addr).unwrap();
        s.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            .unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        assert!(out.starts_with("HTTP/1.1 200"), "{out}");
    }

    #[test]
    fn api_key_header_is_sent() {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        let t = std::thread::spawn(move || {
            let (mut s, _) = l.accept().unwrap();
            let head = String::from_utf8(admission::read_head_within(&mut s).unwrap()).unwrap();
            std::thread::sleep(Duration::from_millis(1500));
            head
        });
        let cfg = PolicyConfig {
            api_key: Some("s3cret".into()),
            connect_timeout_secs: 0.5,
            ..PolicyConfig::default()
        };
        // The fake server never answers the handshake: the client times out.
        let r = WebSocketPolicy::connect(&format!("ws://{addr}"), &cfg);
        assert!(
            matches!(r, Err(PolicyError::Timeout { .. })),
            "{:?}",
            r.err()
        );
        let head = t.join().unwrap();
        assert!(
            head.contains("Authorization: Api-Key s3cret\r\n")
                || head.contains("authorization: Api-Key s3cret\r\n"),
            "{head}"
        );
    }

    #[test]
    fn connect_failure_after_retries() {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        drop(l);
        let cfg = PolicyConfig {
            connect_attempts: 2,
            retry_backoff_secs: 0.01,
            ..PolicyConfig::default()
        };
        match WebSocketPolicy::connect(&format!("ws://{addr}"), &cfg) {
            Err(PolicyError::Connect { attempts: 2, .. }) => {}
            Err(e) => panic!("expected Connect, got {e}"),
            Ok(_) => panic!("expected Connect error"),
        }
    }
}
