//! openpi websocket client (blocking, tungstenite). Protocol (SPEC §6): on connect the server
//! sends one binary frame with msgpack(metadata); then each request is a binary frame with
//! msgpack(obs), each reply a binary frame with msgpack({"actions", "policy_timing", ...}).
//! A text frame is the server's traceback; it is followed by a close with code 1011.

use std::io::ErrorKind;
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

use tungstenite::client::IntoClientRequest;

use super::tls::Stream;
use tungstenite::error::{CapacityError, ProtocolError};
use tungstenite::protocol::WebSocketConfig;
use tungstenite::{HandshakeError, Message, WebSocket};

use super::msgpack_numpy as mn;
use super::openpi::{self, ReplyError};
use super::{Inference, Observation, Policy, PolicyAddress, PolicyConfig, PolicyError, Timing};

/// A connected openpi websocket policy.
pub struct WebSocketPolicy {
    address: String,
    cfg: PolicyConfig,
    ws: Option<WebSocket<Stream>>,
    metadata: serde_json::Value,
}

/// Maps a tungstenite error to a [`PolicyError`].
pub(crate) fn map_ws_error(
    address: &str,
    phase: &'static str,
    timeout_secs: f64,
    e: tungstenite::Error,
) -> PolicyError {
    use tungstenite::Error as E;
    match e {
        E::Io(io) => match io.kind() {
            ErrorKind::WouldBlock | ErrorKind::TimedOut => PolicyError::Timeout {
                address: address.to_string(),
                phase,
                timeout_secs,
            },
            ErrorKind::ConnectionReset
            | ErrorKind::ConnectionAborted
            | ErrorKind::BrokenPipe
            | ErrorKind::UnexpectedEof => PolicyError::Closed {
                address: address.to_string(),
                code: None,
                reason: format!("connection lost while {phase}: {io}"),
            },
            _ => PolicyError::Io {
                address: address.to_string(),
                detail: format!("{phase}: {io}"),
            },
        },
        E::ConnectionClosed | E::AlreadyClosed => PolicyError::Closed {
            address: address.to_string(),
            code: None,
            reason: format!("connection closed while {phase}"),
        },
        E::Protocol(ProtocolError::HandshakeIncomplete) => PolicyError::Closed {
            address: address.to_string(),
            code: None,
            reason: format!(
                "the server closed the connection before the handshake ended ({phase})"
            ),
        },
        E::Protocol(ProtocolError::ResetWithoutClosingHandshake) => PolicyError::Closed {
            address: address.to_string(),
            code: None,
            reason: format!("connection reset without a closing handshake while {phase}"),
        },
        E::Capacity(CapacityError::MessageTooLong { size, max_size }) => {
            PolicyError::FrameTooLarge {
                limit: max_size,
                size,
            }
        }
        E::Protocol(p) => PolicyError::Malformed {
            address: address.to_string(),
            detail: format!("websocket protocol violation while {phase}: {p}"),
        },
        E::Utf8(detail) => PolicyError::Malformed {
            address: address.to_string(),
            detail: format!("invalid UTF-8 text frame while {phase}: {detail}"),
        },
        other => PolicyError::Io {
            address: address.to_string(),
            detail: format!("{phase}: {other}"),
        },
    }
}

fn secs(s: f64) -> Duration {
    super::config::duration(s)
}

impl WebSocketPolicy {
    /// Connects (with retries and backoff), performs the handshake and reads the metadata frame.
    pub fn connect(address: &str, cfg: &PolicyConfig) -> Result<Self, PolicyError> {
        let mut p = Self {
            address: address.to_string(),
            cfg: cfg.clone(),
            ws: None,
            metadata: serde_json::Value::Null,
        };
        p.open()?;
        Ok(p)
    }

    /// The server's metadata frame as JSON (arrays summarised).
    pub fn server_metadata(&self) -> &serde_json::Value {
        &self.metadata
    }

    fn open(&mut self) -> Result<(), PolicyError> {
        let raw = connect_raw(&self.address, &self.cfg)?;
        self.metadata = openpi::value_to_json(&raw.metadata);
        self.ws = Some(raw.ws);
        Ok(())
    }

    /// After a text frame, waits briefly for the close frame to learn its code.
    fn read_close_code(ws: &mut WebSocket<Stream>) -> Option<u16> {
        ws.get_mut()
            .set_deadline(Some(Instant::now() + Duration::from_secs(1)));
        for _ in 0..4 {
            match ws.read() {
                Ok(Message::Close(frame)) => return frame.map(|f| u16::from(f.code)),
                Ok(_) => continue,
                Err(_) => return None,
            }
        }
        None
    }

    fn round_trip(&mut self, obs: &Observation) -> Result<Inference, PolicyError> {
        let address = self.address.clone();
        let timeout = self.cfg.read_timeout_secs;
        let ws = self.ws.as_mut().ok_or_else(|| PolicyError::Closed {
            address: address.clone(),
            code: None,
            reason: "not connected (an earlier error closed the connection)".into(),
        })?;
        let t0 = Instant::now();
        // `read_timeout_secs` bounds the whole reply: sending, pings, partial frames and all.
        ws.get_mut().set_deadline(Some(t0 + secs(timeout)));
        let payload = mn::pack(&openpi::obs_to_value(obs));
        ws.send(Message::Binary(payload.into()))
            .map_err(|e| map_ws_error(&address, "sending the observation", timeout, e))?;
        loop {
            let msg = ws
                .read()
                .map_err(|e| map_ws_error(&address, "waiting for actions", timeout, e))?;
            match msg {
                Message::Binary(b) => {
                    let v = mn::unpack(&b).map_err(|e| PolicyError::Malformed {
                        address: address.clone(),
                        detail: format!("reply frame of {} bytes: {e}", b.len()),
                    })?;
                    let reply =
                        openpi::value_to_reply(&v, &self.cfg.hidden_key).map_err(|e| match e {
                            ReplyError::Malformed(detail) => PolicyError::Malformed {
                                address: address.clone(),
                                detail,
                            },
                            ReplyError::Actions(err) => err,
                        })?;
                    ws.get_mut().set_deadline(None);
                    return Ok(Inference {
                        actions: reply.actions,
                        hidden: reply.hidden,
                        timing: Timing {
                            infer_ms: t0.elapsed().as_secs_f64() * 1e3,
                            server_ms: reply.server_ms,
                        },
                    });
                }
                Message::Text(t) => {
                    let close_code = Self::read_close_code(ws);
                    return Err(PolicyError::ServerError {
                        address,
                        message: t.to_string(),
                        close_code,
                    });
                }
                Message::Close(frame) => {
                    return Err(PolicyError::Closed {
                        address,
                        code: frame.as_ref().map(|f| u16::from(f.code)),
                        reason: frame.map(|f| f.reason.to_string()).unwrap_or_default(),
                    });
                }
                Message::Ping(_) | Message::Pong(_) | Message::Frame(_) => continue,
            }
        }
    }
}

/// An open openpi websocket with its metadata frame, read and write timeouts set to
/// `cfg.read_timeout_secs`: for proxies that relay frames as they are.
pub struct RawConnection {
    /// The websocket.
    pub ws: WebSocket<Stream>,
    /// The server's metadata frame.
    pub metadata: rmpv::Value,
}

/// Connects (with retries and backoff), performs the handshake and reads the metadata frame.
pub fn connect_raw(address: &str, cfg: &PolicyConfig) -> Result<RawConnection, PolicyError> {
    let address = address.to_string();
    let (host, port, path, tls) = match PolicyAddress::parse(&address)? {
        PolicyAddress::WebSocket {
            host,
            port,
            path,
            tls,
        } => (host, port, path, tls),
        _ => {
            return Err(PolicyError::BadAddress {
                address,
                reason: "not a ws:// address".into(),
            });
        }
    };
    let (stream, attempts) = connect_tcp(&address, &host, port, cfg)?;
    let io_err = |e: std::io::Error| PolicyError::Io {
        address: address.clone(),
        detail: e.to_string(),
    };
    stream.set_nodelay(true).map_err(io_err)?;
    let mut stream = if tls {
        let config = super::tls::client_config(cfg.tls_ca_file.as_deref())?;
        Stream::tls(stream, &host, config, &address)?
    } else {
        Stream::plain(stream)
    };
    // The TLS and websocket handshakes and the metadata frame, together, within the
    // connect timeout.
    let connect_timeout = secs(cfg.connect_timeout_secs);
    stream.set_timeouts(connect_timeout).map_err(io_err)?;
    stream.set_deadline(Some(Instant::now() + connect_timeout));
    let request = client_request(&address, &host, port, &path, tls, cfg)?;
    let mut ws = handshake(&address, attempts, request, stream, cfg)?;
    let metadata = read_metadata(&mut ws, &address, cfg)?;
    let read_timeout = secs(cfg.read_timeout_secs);
    ws.get_mut().set_deadline(None);
    ws.get_mut().set_timeouts(read_timeout).map_err(io_err)?;
    Ok(RawConnection { ws, metadata })
}

/// A TCP connection to `host:port`, retried with exponential backoff; also the attempts made.
fn connect_tcp(
    address: &str,
    host: &str,
    port: u16,
    cfg: &PolicyConfig,
) -> Result<(TcpStream, u32), PolicyError> {
    let connect_timeout = secs(cfg.connect_timeout_secs);
    let mut last_err = String::new();
    let mut attempts = 0;
    let mut stream = None;
    while attempts < cfg.connect_attempts {
        if attempts > 0 {
            let wait = cfg.retry_backoff_secs * 2f64.powi(attempts as i32 - 1);
            std::thread::sleep(secs(wait.min(30.0)));
        }
        attempts += 1;
        let addrs: Vec<SocketAddr> = match (host, port).to_socket_addrs() {
            Ok(a) => a.collect(),
            Err(e) => {
                last_err = format!("cannot resolve {host}: {e}");
                continue;
            }
        };
        for a in &addrs {
            match TcpStream::connect_timeout(a, connect_timeout) {
                Ok(s) => {
                    stream = Some(s);
                    break;
                }
                Err(e) => last_err = format!("{a}: {e}"),
            }
        }
        if stream.is_some() {
            break;
        }
    }
    let Some(stream) = stream else {
        return Err(PolicyError::Connect {
            address: address.to_string(),
            attempts,
            detail: last_err,
        });
    };
    Ok((stream, attempts))
}

/// The websocket upgrade request, with the API key if one is set.
fn client_request(
    address: &str,
    host: &str,
    port: u16,
    path: &str,
    tls: bool,
    cfg: &PolicyConfig,
) -> Result<tungstenite::handshake::client::Request, PolicyError> {
    let url = format!(
        "{}://{}:{port}{path}",
        if tls { "wss" } else { "ws" },
        if host.contains(':') {
            format!("[{host}]")
        } else {
            host.to_string()
        }
    );
    let mut request = url
        .as_str()
        .into_client_request()
        .map_err(|e| PolicyError::BadAddress {
            address: address.to_string(),
            reason: e.to_string(),
        })?;
    if let Some(key) = &cfg.api_key {
        let value =
            tungstenite::http::HeaderValue::from_str(&format!("Api-Key {key}")).map_err(|_| {
                PolicyError::Config {
                    path: "api_key".into(),
                    detail: "the API key holds characters not allowed in an HTTP header".into(),
                }
            })?;
        request.headers_mut().insert("Authorization", value);
    }
    Ok(request)
}

/// The websocket handshake over `stream`, refusals and timeouts mapped to policy errors.
fn handshake(
    address: &str,
    attempts: u32,
    request: tungstenite::handshake::client::Request,
    stream: Stream,
    cfg: &PolicyConfig,
) -> Result<WebSocket<Stream>, PolicyError> {
    let ws_cfg = WebSocketConfig::default()
        .max_message_size(Some(cfg.max_frame_bytes))
        .max_frame_size(Some(cfg.max_frame_bytes));
    let (ws, _resp) = match tungstenite::client::client_with_config(request, stream, Some(ws_cfg)) {
        Ok(ok) => ok,
        Err(HandshakeError::Failure(tungstenite::Error::Http(resp))) => {
            let body = resp
                .body()
                .as_ref()
                .map(|b| String::from_utf8_lossy(b).into_owned())
                .unwrap_or_default();
            return Err(PolicyError::Connect {
                address: address.to_string(),
                attempts,
                detail: format!("handshake refused with HTTP {}: {body}", resp.status()),
            });
        }
        Err(HandshakeError::Failure(e)) => {
            return Err(map_ws_error(
                address,
                "in the websocket handshake",
                cfg.connect_timeout_secs,
                e,
            ));
        }
        Err(HandshakeError::Interrupted(_)) => {
            return Err(PolicyError::Timeout {
                address: address.to_string(),
                phase: "in the websocket handshake",
                timeout_secs: cfg.connect_timeout_secs,
            });
        }
    };
    Ok(ws)
}

/// Reads frames until the server's metadata frame (msgpack), skipping pings.
fn read_metadata(
    ws: &mut WebSocket<Stream>,
    address: &str,
    cfg: &PolicyConfig,
) -> Result<rmpv::Value, PolicyError> {
    loop {
        match ws.read() {
            Ok(Message::Binary(b)) => {
                let v = mn::unpack(&b).map_err(|e| PolicyError::Malformed {
                    address: address.to_string(),
                    detail: format!("metadata frame: {e}"),
                })?;
                return Ok(v);
            }
            Ok(Message::Text(t)) => {
                return Err(PolicyError::ServerError {
                    address: address.to_string(),
                    message: t.to_string(),
                    close_code: None,
                });
            }
            Ok(Message::Close(frame)) => {
                return Err(PolicyError::Closed {
                    address: address.to_string(),
                    code: frame.as_ref().map(|f| u16::from(f.code)),
                    reason: frame.map(|f| f.reason.to_string()).unwrap_or_default(),
                });
            }
            Ok(_) => continue,
            Err(e) => {
                return Err(map_ws_error(
                    address,
                    "waiting for the metadata frame",
                    cfg.connect_timeout_secs,
                    e,
                ));
            }
        }
    }
}

impl Policy for WebSocketPolicy {
    fn metadata(&self) -> serde_json::Value {
        self.metadata.clone()
    }

    /// openpi has no reset message; this reconnects when an earlier error dropped the link.
    fn reset(&mut self, _task: &str, _prompt: &str) -> Result<(), PolicyError> {
        if self.ws.is_none() {
            self.open()?;
        }
        Ok(())
    }

    fn infer(&mut self, obs: &Observation) -> Result<Inference, PolicyError> {
        let result = self.round_trip(obs);
        if result.is_err() {
            // Any error leaves the stream in an unknown state: drop it.
            if let Some(mut ws) = self.ws.take() {
                let _ = ws.close(None);
                let _ = ws.flush();
            }
        }
        result
    }
}

impl Drop for WebSocketPolicy {
    fn drop(&mut self) {
        if let Some(ws) = self.ws.as_mut() {
            ws.get_mut()
                .set_deadline(Some(Instant::now() + Duration::from_millis(200)));
            let _ = ws.close(None);
            let _ = ws.flush();
        }
    }
}
