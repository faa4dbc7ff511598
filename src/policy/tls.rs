//! TLS for `wss://` and `https://` policy servers: rustls with the ring provider, Mozilla's roots
//! (webpki-roots) plus an optional PEM bundle (`tls_ca_file`, e.g. a self-signed server's cert).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, ServerName};
use rustls::{ClientConfig, ClientConnection, RootCertStore, StreamOwned};

use super::PolicyError;

/// rustls' ring provider. rustls 0.23.48 deprecates it for lacking post-quantum key exchange;
/// the alternative (aws-lc-rs) needs cmake and a C toolchain setup this project does not
/// assume, and classical ECDHE is what policy servers offer today.
#[allow(deprecated)]
fn ring_provider() -> rustls::crypto::CryptoProvider {
    rustls::crypto::ring::default_provider()
}

/// Makes ring the process-wide rustls provider (ureq's rustls backend uses it). Idempotent.
pub fn install_provider() {
    // Fails only when a provider is already installed, which is what we want.
    let _ = ring_provider().install_default();
}

/// The extra trusted certificates of a PEM file.
pub fn load_ca_file(path: &Path) -> Result<Vec<CertificateDer<'static>>, PolicyError> {
    let err = |detail: String| PolicyError::Config {
        path: path.display().to_string(),
        detail,
    };
    let certs: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(path)
        .map_err(|e| err(format!("tls_ca_file: {e}")))?
        .collect::<Result<_, _>>()
        .map_err(|e| err(format!("tls_ca_file: {e}")))?;
    if certs.is_empty() {
        return Err(err("tls_ca_file holds no PEM certificate".into()));
    }
    Ok(certs)
}

/// A client config trusting Mozilla's roots and the certificates of `ca_file`.
pub fn client_config(ca_file: Option<&Path>) -> Result<Arc<ClientConfig>, PolicyError> {
    install_provider();
    let mut roots = RootCertStore {
        roots: webpki_roots::TLS_SERVER_ROOTS.to_vec(),
    };
    if let Some(path) = ca_file {
        for cert in load_ca_file(path)? {
            roots.add(cert).map_err(|e| PolicyError::Config {
                path: path.display().to_string(),
                detail: format!("tls_ca_file: {e}"),
            })?;
        }
    }
    let config = ClientConfig::builder_with_provider(Arc::new(ring_provider()))
        .with_safe_default_protocol_versions()
        .map_err(|e| PolicyError::Config {
            path: "tls".into(),
            detail: e.to_string(),
        })?
        .with_root_certificates(roots)
        .with_no_client_auth();
    Ok(Arc::new(config))
}

/// A socket whose reads stop at a deadline. Before every read the socket timeout is set to
/// the smaller of the per-read timeout and what is left until the deadline, so a deadline
/// bounds a whole reply however the server splits it, trickles it byte by byte or pads it with
/// pings (TLS reads go through here too, record by record).
#[derive(Debug)]
pub struct DeadlineTcp {
    tcp: TcpStream,
    timeout: Option<Duration>,
    deadline: Option<Instant>,
}

impl DeadlineTcp {
    /// Wraps a socket; no deadline, no per-read timeout until set.
    pub fn new(tcp: TcpStream) -> Self {
        Self {
            tcp,
            timeout: None,
            deadline: None,
        }
    }
}

impl Read for DeadlineTcp {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let left = self
            .deadline
            .map(|d| d.saturating_duration_since(Instant::now()));
        if left.is_some_and(|l| l.is_zero()) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                "the reply deadline passed",
            ));
        }
        let timeout = match (self.timeout, left) {
            (Some(t), Some(l)) => Some(t.min(l)),
            (t, l) => t.or(l),
        };
        self.tcp.set_read_timeout(timeout)?;
        self.tcp.read(buf)
    }
}

impl Write for DeadlineTcp {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.tcp.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.tcp.flush()
    }
}

/// A TCP connection, plain or inside TLS.
#[derive(Debug)]
pub enum Stream {
    /// Plain TCP (`ws://`, `http://`).
    Plain(DeadlineTcp),
    /// TLS over TCP (`wss://`, `https://`).
    Tls(Box<StreamOwned<ClientConnection, DeadlineTcp>>),
}

impl Stream {
    /// A plain connection.
    pub fn plain(tcp: TcpStream) -> Stream {
        Stream::Plain(DeadlineTcp::new(tcp))
    }

    /// Wraps `tcp` in a TLS client session for `host` (the handshake runs on first use).
    pub fn tls(
        tcp: TcpStream,
        host: &str,
        config: Arc<ClientConfig>,
        address: &str,
    ) -> Result<Stream, PolicyError> {
        let name = ServerName::try_from(host.to_string()).map_err(|e| PolicyError::BadAddress {
            address: address.to_string(),
            reason: format!("`{host}` is not a TLS server name: {e}"),
        })?;
        let conn = ClientConnection::new(config, name).map_err(|e| PolicyError::Io {
            address: address.to_string(),
            detail: format!("TLS: {e}"),
        })?;
        Ok(Stream::Tls(Box::new(StreamOwned::new(
            conn,
            DeadlineTcp::new(tcp),
        ))))
    }

    fn socket(&mut self) -> &mut DeadlineTcp {
        match self {
            Stream::Plain(s) => s,
            Stream::Tls(s) => s.get_mut(),
        }
    }

    /// The socket underneath.
    pub fn tcp(&self) -> &TcpStream {
        match self {
            Stream::Plain(s) => &s.tcp,
            Stream::Tls(s) => &s.get_ref().tcp,
        }
    }

    /// Sets the timeout of each read and of each write.
    pub fn set_timeouts(&mut self, timeout: Duration) -> std::io::Result<()> {
        let s = self.socket();
        s.timeout = Some(timeout);
        s.tcp.set_read_timeout(Some(timeout))?;
        s.tcp.set_write_timeout(Some(timeout))
    }

    /// Reads fail with `TimedOut` once `deadline` has passed (`None`: no deadline).
    pub fn set_deadline(&mut self, deadline: Option<Instant>) {
        self.socket().deadline = deadline;
    }
}

impl Read for Stream {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Stream::Plain(s) => s.read(buf),
            Stream::Tls(s) => s.read(buf),
        }
    }
}

impl Write for Stream {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            Stream::Plain(s) => s.write(buf),
            Stream::Tls(s) => s.write(buf),
        }
    }
    fn flush(&mut self) -> std::io::Result<()> {
        match self {
            Stream::Plain(s) => s.flush(),
            Stream::Tls(s) => s.flush(),
        }
    }
}
