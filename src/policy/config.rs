//! Policy settings: a TOML file that only parses ([`PolicyConfigFile`]), resolved into
//! [`PolicyConfig`] with defaults, and address parsing ([`PolicyAddress`]).
//!
//! ```toml
//! [policy]
//! address = "ws://gpu-node:8000"
//! api_key_env = "SAFECAST_API_KEY"   # or api_key = "..."
//! connect_timeout_secs = 10.0
//! read_timeout_secs = 60.0
//! connect_attempts = 5
//! retry_backoff_secs = 0.5
//! max_frame_bytes = 67108864
//! hidden_key = "hidden_state"
//! replan_every = 5
//! temporal_ensemble = 0.01  # or "off"; default: the policy's metadata
//! image_size = 224          # 0 keeps the rendered size
//! rotate_180 = true
//! unnorm_key = "libero_spatial"   # OpenVLA REST only
//! seed = 0                  # in-process policies
//! hidden_dim = 64
//! horizon = 10
//! ```

use std::path::Path;

use super::{PolicyError, PreprocessConfig};

/// Longest timeout or back-off accepted (one day).
pub const MAX_SECS: f64 = 86_400.0;
/// A duration of `secs` seconds clamped to [1 ms, [`MAX_SECS`]] (NaN is 1 ms): every
/// timeout from a config or a flag becomes a `Duration` through this, so no value can make
/// `Duration::from_secs_f64` or `Instant + Duration` panic.
pub fn duration(secs: f64) -> std::time::Duration {
    let s = if secs.is_nan() {
        1e-3
    } else {
        secs.clamp(1e-3, MAX_SECS)
    };
    std::time::Duration::from_secs_f64(s)
}

/// Largest `max_frame_bytes` (1 GiB).
pub const MAX_FRAME_BYTES: usize = 1 << 30;
/// Largest `image_size` sent to a policy, in pixels.
pub const MAX_IMAGE_SIZE_PX: u32 = 1024;
/// Most connection attempts.
pub const MAX_CONNECT_ATTEMPTS: u32 = 100;

/// The `[policy]` table as written; every field is optional.
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfigFile {
    /// Policy address (see [`PolicyAddress`]).
    pub address: Option<String>,
    /// API key, written in the file.
    pub api_key: Option<String>,
    /// Name of the environment variable holding the API key (instead of `api_key`).
    pub api_key_env: Option<String>,
    /// PEM file of extra trusted certificates, relative to the config file.
    pub tls_ca_file: Option<String>,
    /// Connect timeout, seconds.
    pub connect_timeout_secs: Option<f64>,
    /// Read timeout per reply, seconds.
    pub read_timeout_secs: Option<f64>,
    /// Connection attempts, 1 to [`MAX_CONNECT_ATTEMPTS`].
    pub connect_attempts: Option<u32>,
    /// Base backoff between attempts, seconds (doubles each time).
    pub retry_backoff_secs: Option<f64>,
    /// Largest frame accepted, bytes, at most [`MAX_FRAME_BYTES`].
    pub max_frame_bytes: Option<usize>,
    /// Response key holding the hidden state.
    pub hidden_key: Option<String>,
    /// Steps played per chunk.
    pub replan_every: Option<usize>,
    /// Temporal ensembling: a decay m or `"off"` (see [`Ensemble`]).
    pub temporal_ensemble: Option<EnsembleValue>,
    /// Side of the square images sent, pixels, at most [`MAX_IMAGE_SIZE_PX`].
    pub image_size: Option<u32>,
    /// Rotate images by 180° before sending (openpi's LIBERO client does).
    pub rotate_180: Option<bool>,
    /// OpenVLA `unnorm_key`.
    pub unnorm_key: Option<String>,
    /// Seed of in-process policies.
    pub seed: Option<u64>,
    /// Hidden size of in-process policies.
    pub hidden_dim: Option<usize>,
    /// Chunk length H of in-process policies.
    pub horizon: Option<usize>,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Document {
    policy: PolicyConfigFile,
}

impl PolicyConfigFile {
    /// Parses a TOML document with a `[policy]` table.
    pub fn parse(text: &str, path: &str) -> Result<Self, PolicyError> {
        toml::from_str::<Document>(text)
            .map(|d| d.policy)
            .map_err(|e| PolicyError::Config {
                path: path.to_string(),
                detail: e.to_string(),
            })
    }

    /// Reads and parses a TOML file.
    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let text = crate::files::read_to_string_capped(path, crate::files::MAX_META_BYTES)
            .map_err(|e| PolicyError::Config {
                path: path.display().to_string(),
                detail: e.detail(),
            })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Applies defaults and checks ranges. `env` looks environment variables up (pass
    /// `|k| std::env::var(k).ok()`), so this stays testable.
    pub fn resolve(
        &self,
        path: &str,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<PolicyConfig, PolicyError> {
        let d = PolicyConfig::default();
        let err = |detail: String| PolicyError::Config {
            path: path.to_string(),
            detail,
        };
        let positive = |name: &str, v: Option<f64>, default: f64| -> Result<f64, PolicyError> {
            match v {
                None => Ok(default),
                Some(x) if x.is_finite() && x > 0.0 && x <= MAX_SECS => Ok(x),
                Some(x) => Err(err(format!(
                    "{name} must be a number of seconds in (0, {MAX_SECS}], got {x}"
                ))),
            }
        };
        let at_most = |name: &str, v: Option<usize>, limit: usize| -> Result<(), PolicyError> {
            match v {
                Some(x) if x > limit => Err(err(format!("{name} is {x}; the limit is {limit}"))),
                _ => Ok(()),
            }
        };
        at_most("hidden_dim", self.hidden_dim, super::MAX_HIDDEN_VALUES)?;
        at_most("horizon", self.horizon, super::MAX_CHUNK_ROWS)?;
        at_most("replan_every", self.replan_every, super::MAX_CHUNK_ROWS)?;
        at_most("max_frame_bytes", self.max_frame_bytes, MAX_FRAME_BYTES)?;
        at_most(
            "image_size",
            self.image_size.map(|v| v as usize),
            MAX_IMAGE_SIZE_PX as usize,
        )?;
        at_most(
            "connect_attempts",
            self.connect_attempts.map(|v| v as usize),
            MAX_CONNECT_ATTEMPTS as usize,
        )?;
        let api_key = match (&self.api_key, &self.api_key_env) {
            (Some(_), Some(_)) => {
                return Err(err("set either api_key or api_key_env, not both".into()));
            }
            (Some(k), None) => Some(k.clone()),
            (None, Some(var)) => Some(
                env(var)
                    .ok_or_else(|| err(format!("api_key_env names `{var}`, which is not set")))?,
            ),
            (None, None) => None,
        };
        if let Some(a) = &self.address {
            PolicyAddress::parse(a)?;
        }
        let replan_every = self.replan_every;
        if replan_every == Some(0) {
            return Err(err("replan_every must be at least 1".into()));
        }
        let hidden_dim = self.hidden_dim.unwrap_or(d.hidden_dim);
        let horizon = self.horizon.unwrap_or(d.horizon);
        if hidden_dim == 0 || horizon == 0 {
            return Err(err("hidden_dim and horizon must be at least 1".into()));
        }
        let hidden_key = self.hidden_key.clone().unwrap_or(d.hidden_key);
        if hidden_key.is_empty() {
            return Err(err("hidden_key must not be empty".into()));
        }
        // Relative to the config file, checked now so a typo fails before any episode.
        let tls_ca_file = match &self.tls_ca_file {
            None => None,
            Some(f) => {
                let p = Path::new(path).parent().unwrap_or(Path::new(".")).join(f);
                super::tls::load_ca_file(&p)?;
                Some(p)
            }
        };
        Ok(PolicyConfig {
            address: self.address.clone(),
            api_key,
            tls_ca_file,
            connect_timeout_secs: positive(
                "connect_timeout_secs",
                self.connect_timeout_secs,
                d.connect_timeout_secs,
            )?,
            read_timeout_secs: positive(
                "read_timeout_secs",
                self.read_timeout_secs,
                d.read_timeout_secs,
            )?,
            connect_attempts: self.connect_attempts.unwrap_or(d.connect_attempts).max(1),
            retry_backoff_secs: positive(
                "retry_backoff_secs",
                self.retry_backoff_secs,
                d.retry_backoff_secs,
            )?,
            max_frame_bytes: self.max_frame_bytes.unwrap_or(d.max_frame_bytes),
            hidden_key,
            replan_every,
            ensemble: match &self.temporal_ensemble {
                None => None,
                Some(v) => Some(
                    v.resolve()
                        .map_err(|e| err(format!("temporal_ensemble: {e}")))?,
                ),
            },
            preprocess: PreprocessConfig {
                rotate_180: self.rotate_180.unwrap_or(d.preprocess.rotate_180),
                size: match self.image_size {
                    None => d.preprocess.size,
                    Some(0) => None,
                    Some(s) => Some(s),
                },
            },
            unnorm_key: self.unnorm_key.clone().or(d.unnorm_key),
            seed: self.seed.unwrap_or(d.seed),
            hidden_dim,
            horizon,
        })
    }
}

/// Resolved policy settings.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyConfig {
    /// Address from the file, if any (a `--policy` flag overrides it).
    pub address: Option<String>,
    /// Sent as `Authorization: Api-Key <key>`.
    pub api_key: Option<String>,
    /// PEM certificates trusted for `wss://` / `https://` besides Mozilla's roots.
    pub tls_ca_file: Option<std::path::PathBuf>,
    /// Connect timeout, seconds.
    pub connect_timeout_secs: f64,
    /// Read timeout per reply, seconds.
    pub read_timeout_secs: f64,
    /// Connection attempts (≥ 1); waits `retry_backoff_secs × 2^k` between them.
    pub connect_attempts: u32,
    /// Base backoff between attempts, seconds.
    pub retry_backoff_secs: f64,
    /// Largest websocket message or HTTP body accepted.
    pub max_frame_bytes: usize,
    /// Response key holding the hidden state.
    pub hidden_key: String,
    /// Steps played per chunk; `None` takes the policy's own preference (its metadata's
    /// `replan_every`, see [`PolicyConfig::replan_for`]).
    pub replan_every: Option<usize>,
    /// Temporal ensembling of chunks; `None` takes the policy's own preference (see
    /// [`PolicyConfig::ensemble_for`]).
    pub ensemble: Option<Ensemble>,
    /// Image preprocessing before sending.
    pub preprocess: PreprocessConfig,
    /// OpenVLA `unnorm_key`.
    pub unnorm_key: Option<String>,
    /// Seed of in-process policies.
    pub seed: u64,
    /// Hidden size of in-process policies.
    pub hidden_dim: usize,
    /// Chunk length H of in-process policies.
    pub horizon: usize,
}

impl PolicyConfig {
    /// Steps played per chunk: the configured value, else the policy's metadata
    /// `replan_every` (the learned policy asks for 5), else [`super::DEFAULT_REPLAN_EVERY`].
    pub fn replan_for(&self, metadata: &serde_json::Value) -> usize {
        self.replan_every
            .or_else(|| {
                metadata
                    .get("replan_every")
                    .and_then(serde_json::Value::as_u64)
                    .and_then(|k| usize::try_from(k).ok())
                    .filter(|k| (1..=super::MAX_CHUNK_ROWS).contains(k))
            })
            .unwrap_or(super::DEFAULT_REPLAN_EVERY)
    }

    /// Temporal-ensemble decay: the configured choice, else the policy's metadata
    /// `temporal_ensemble` (a finite number), else none.
    pub fn ensemble_for(&self, metadata: &serde_json::Value) -> Option<f32> {
        self.ensemble
            .or_else(|| {
                metadata
                    .get("temporal_ensemble")
                    .and_then(serde_json::Value::as_f64)
                    .and_then(Ensemble::decay)
            })
            .and_then(Ensemble::as_decay)
    }
}

/// `temporal_ensemble` as written: a number or a string.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(untagged)]
pub enum EnsembleValue {
    /// A decay m.
    Decay(f64),
    /// `"off"` (or a number in quotes).
    Text(String),
}

impl EnsembleValue {
    fn resolve(&self) -> Result<Ensemble, String> {
        match self {
            Self::Decay(m) => Ensemble::decay(*m).ok_or_else(|| out_of_range(&m.to_string())),
            Self::Text(t) => t.parse(),
        }
    }
}

/// Largest |m| of a temporal-ensemble decay.
pub const MAX_ENSEMBLE_DECAY: f32 = 10.0;

/// Temporal ensembling of action chunks (ACT): each step plays the weighted mean of every
/// chunk's prediction for it, weight `exp(-m·i)`, i = 0 for the oldest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ensemble {
    /// Play chunks as they come.
    Off,
    /// Ensemble with decay m.
    Decay(f32),
}

impl std::str::FromStr for Ensemble {
    type Err = String;

    /// `off`, or a decay m with |m| ≤ [`MAX_ENSEMBLE_DECAY`].
    fn from_str(s: &str) -> Result<Self, String> {
        if s.eq_ignore_ascii_case("off") {
            return Ok(Self::Off);
        }
        s.parse::<f64>()
            .ok()
            .and_then(Self::decay)
            .ok_or_else(|| out_of_range(s))
    }
}

impl Ensemble {
    /// A decay m, if it is finite and |m| ≤ [`MAX_ENSEMBLE_DECAY`].
    pub fn decay(m: f64) -> Option<Self> {
        (m.is_finite() && m.abs() <= f64::from(MAX_ENSEMBLE_DECAY)).then_some(Self::Decay(m as f32))
    }

    /// The decay m, or `None` when off.
    pub fn as_decay(self) -> Option<f32> {
        match self {
            Self::Off => None,
            Self::Decay(m) => Some(m),
        }
    }
}

impl std::fmt::Display for Ensemble {
    /// `off`, or the decay as written back by [`Ensemble::from_str`](std::str::FromStr).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Off => f.write_str("off"),
            Self::Decay(m) => write!(f, "{m}"),
        }
    }
}

fn out_of_range(value: &str) -> String {
    format!(
        "`{value}` is neither `off` nor a decay between -{MAX_ENSEMBLE_DECAY} and {MAX_ENSEMBLE_DECAY}"
    )
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self {
            address: None,
            api_key: None,
            tls_ca_file: None,
            connect_timeout_secs: 10.0,
            read_timeout_secs: 60.0,
            connect_attempts: 5,
            retry_backoff_secs: 0.5,
            max_frame_bytes: 64 << 20,
            hidden_key: "hidden_state".into(),
            replan_every: None,
            ensemble: None,
            preprocess: PreprocessConfig::default(),
            unnorm_key: Some("libero_spatial".into()),
            seed: 0,
            hidden_dim: 64,
            horizon: 10,
        }
    }
}

/// Where a policy lives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PolicyAddress {
    /// openpi websocket server.
    WebSocket {
        /// Host name or IP.
        host: String,
        /// TCP port.
        port: u16,
        /// Request path, e.g. `/`.
        path: String,
        /// `wss://`.
        tls: bool,
    },
    /// OpenVLA-style REST endpoint (full URL, e.g. `http://host:8000/act`).
    Rest {
        /// The endpoint URL.
        url: String,
    },
    /// A policy compiled into safecast, by name.
    InProcess {
        /// The policy's name, e.g. `scripted-noise`.
        name: String,
    },
}

fn split_host_port(
    address: &str,
    rest: &str,
    default_port: u16,
) -> Result<(String, u16, String), PolicyError> {
    let bad = |reason: &str| PolicyError::BadAddress {
        address: address.to_string(),
        reason: reason.to_string(),
    };
    let (authority, path) = match rest.find('/') {
        Some(i) => (&rest[..i], &rest[i..]),
        None => (rest, ""),
    };
    if authority.is_empty() {
        return Err(bad("missing host"));
    }
    let (host, port) = if let Some(stripped) = authority.strip_prefix('[') {
        // [v6]:port
        let end = stripped
            .find(']')
            .ok_or_else(|| bad("unclosed `[` in host"))?;
        let host = &stripped[..end];
        let after = &stripped[end + 1..];
        let port = match after.strip_prefix(':') {
            Some(p) => p
                .parse::<u16>()
                .map_err(|_| bad("port is not a number 0-65535"))?,
            None if after.is_empty() => default_port,
            None => return Err(bad("junk after `]`")),
        };
        (host.to_string(), port)
    } else {
        match authority.rsplit_once(':') {
            Some((h, p)) => (
                h.to_string(),
                p.parse::<u16>()
                    .map_err(|_| bad("port is not a number 0-65535"))?,
            ),
            None => (authority.to_string(), default_port),
        }
    };
    if host.is_empty() {
        return Err(bad("missing host"));
    }
    Ok((host, port, path.to_string()))
}

impl PolicyAddress {
    /// Parses `ws://HOST[:PORT][/path]` (port 8000 by default), `http://HOST[:PORT]/path`, or a
    /// name of lowercase letters, digits and `-`.
    pub fn parse(address: &str) -> Result<Self, PolicyError> {
        let bad = |reason: &str| PolicyError::BadAddress {
            address: address.to_string(),
            reason: reason.to_string(),
        };
        for (scheme, tls, default_port) in [("ws://", false, 8000), ("wss://", true, 443)] {
            if let Some(rest) = address.strip_prefix(scheme) {
                let (host, port, path) = split_host_port(address, rest, default_port)?;
                return Ok(PolicyAddress::WebSocket {
                    host,
                    port,
                    path: if path.is_empty() { "/".into() } else { path },
                    tls,
                });
            }
        }
        if let Some(rest) = address
            .strip_prefix("http://")
            .or_else(|| address.strip_prefix("https://"))
        {
            let (_, _, path) = split_host_port(address, rest, 80)?;
            if path.is_empty() || path == "/" {
                return Err(bad(
                    "a REST address needs the endpoint path, e.g. http://HOST:8000/act",
                ));
            }
            return Ok(PolicyAddress::Rest {
                url: address.to_string(),
            });
        }
        if address.contains("://") {
            return Err(bad(
                "unknown scheme; use ws://, wss://, http://, https:// or an in-process name",
            ));
        }
        if address == "learned"
            || address
                .strip_prefix("learned:")
                .is_some_and(|d| !d.is_empty())
        {
            return Ok(PolicyAddress::InProcess {
                name: address.to_string(),
            });
        }
        if address.is_empty()
            || !address
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-')
        {
            return Err(bad(
                "not ws://HOST:PORT, http://HOST:PORT/act, or an in-process name like scripted-noise",
            ));
        }
        Ok(PolicyAddress::InProcess {
            name: address.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporal_ensemble_from_file_flag_or_metadata() {
        let resolve = |text: &str| {
            PolicyConfigFile::parse(text, "p.toml").and_then(|f| f.resolve("p.toml", |_| None))
        };
        let meta = serde_json::json!({"temporal_ensemble": 0.5});
        let c = resolve("[policy]\ntemporal_ensemble = 0.25\n").unwrap();
        assert_eq!(c.ensemble, Some(Ensemble::Decay(0.25)));
        assert_eq!(c.ensemble_for(&meta), Some(0.25));
        let c = resolve("[policy]\ntemporal_ensemble = \"off\"\n").unwrap();
        assert_eq!(c.ensemble_for(&meta), None);
        let c = resolve("[policy]\n").unwrap();
        assert_eq!(c.ensemble_for(&meta), Some(0.5));
        assert_eq!(c.ensemble_for(&serde_json::json!({})), None);
        assert_eq!(
            c.ensemble_for(&serde_json::json!({"temporal_ensemble": 1e9})),
            None
        );
        let e = resolve("[policy]\ntemporal_ensemble = \"sometimes\"\n").unwrap_err();
        assert!(e.to_string().contains("temporal_ensemble"), "{e}");
        assert!(resolve("[policy]\ntemporal_ensemble = 50.0\n").is_err());
        assert_eq!("-0.1".parse::<Ensemble>(), Ok(Ensemble::Decay(-0.1)));
        assert!("nan".parse::<Ensemble>().is_err());
    }

    #[test]
    fn parses_addresses() {
        assert_eq!(
            PolicyAddress::parse("ws://127.0.0.1:8765").unwrap(),
            PolicyAddress::WebSocket {
                host: "127.0.0.1".into(),
                port: 8765,
                path: "/".into(),
                tls: false,
            }
        );
        assert_eq!(
            PolicyAddress::parse("wss://gpu.example.org/ws").unwrap(),
            PolicyAddress::WebSocket {
                host: "gpu.example.org".into(),
                port: 443,
                path: "/ws".into(),
                tls: true,
            }
        );
        assert_eq!(
            PolicyAddress::parse("https://gpu.example.org/act").unwrap(),
            PolicyAddress::Rest {
                url: "https://gpu.example.org/act".into()
            }
        );
        assert_eq!(
            PolicyAddress::parse("ws://gpu").unwrap(),
            PolicyAddress::WebSocket {
                host: "gpu".into(),
                port: 8000,
                path: "/".into(),
                tls: false,
            }
        );
        assert_eq!(
            PolicyAddress::parse("ws://[::1]:9/x").unwrap(),
            PolicyAddress::WebSocket {
                host: "::1".into(),
                port: 9,
                path: "/x".into(),
                tls: false,
            }
        );
        assert_eq!(
            PolicyAddress::parse("http://h:8000/act").unwrap(),
            PolicyAddress::Rest {
                url: "http://h:8000/act".into()
            }
        );
        assert_eq!(
            PolicyAddress::parse("scripted-noise").unwrap(),
            PolicyAddress::InProcess {
                name: "scripted-noise".into()
            }
        );
        for bad in [
            "ws://",
            "ws://h:99999",
            "http://h:8000",
            "wss://",
            "ftp://x",
            "Bad Name",
            "",
        ] {
            assert!(
                matches!(
                    PolicyAddress::parse(bad),
                    Err(PolicyError::BadAddress { .. })
                ),
                "{bad}"
            );
        }
    }

    #[test]
    fn file_resolves_with_defaults_and_env() {
        let f = PolicyConfigFile::parse(
            "[policy]\naddress = \"ws://h:1\"\napi_key_env = \"K\"\nreplan_every = 8\nimage_size = 0\n",
            "p.toml",
        )
        .unwrap();
        let c = f
            .resolve("p.toml", |k| (k == "K").then(|| "secret".to_string()))
            .unwrap();
        assert_eq!(c.api_key.as_deref(), Some("secret"));
        assert_eq!(c.replan_every, Some(8));
        assert_eq!(c.preprocess.size, None);
        assert_eq!(c.hidden_key, "hidden_state");
        assert!(f.resolve("p.toml", |_| None).is_err());
    }

    #[test]
    fn rejects_unknown_fields_and_bad_values() {
        assert!(PolicyConfigFile::parse("[policy]\nadress = \"x\"\n", "p").is_err());
        let f = PolicyConfigFile::parse("[policy]\nread_timeout_secs = -1.0\n", "p").unwrap();
        assert!(f.resolve("p", |_| None).is_err());
        let f = PolicyConfigFile::parse("[policy]\nreplan_every = 0\n", "p").unwrap();
        assert!(f.resolve("p", |_| None).is_err());
    }
}
