//! OpenVLA REST client (SPEC §6): `POST /act` with JSON
//! `{"image": <json_numpy>, "instruction": str, "unnorm_key": str}`, where a json_numpy array is
//! `{"__numpy__": base64(bytes), "dtype": "|u1", "shape": [H, W, 3]}`. The reply is a 7-float
//! array (plain JSON list or json_numpy, possibly double-encoded as a JSON string), or our
//! extension: an object `{"action" | "actions": ..., <hidden_key>: ...}`.

use std::time::Instant;

use base64::Engine as _;
use serde_json::{Value, json};

use super::msgpack_numpy::{Dtype, NdArray};
use super::{
    Hidden, Inference, Observation, Policy, PolicyConfig, PolicyError, Timing, actions_from_array,
    hidden_from_array,
};

/// A REST policy endpoint.
pub struct RestPolicy {
    url: String,
    cfg: PolicyConfig,
    agent: ureq::Agent,
}

/// Encodes an array as json_numpy.
pub fn json_numpy_encode(a: &NdArray) -> Value {
    json!({
        "__numpy__": base64::engine::general_purpose::STANDARD.encode(&a.data),
        "dtype": a.dtype.as_numpy(),
        "shape": a.shape,
    })
}

/// Decodes a json_numpy object; `Ok(None)` when `v` is not one.
pub fn json_numpy_decode(v: &Value) -> Result<Option<NdArray>, String> {
    let Some(obj) = v.as_object() else {
        return Ok(None);
    };
    let Some(b64) = obj.get("__numpy__") else {
        return Ok(None);
    };
    let b64 = b64.as_str().ok_or("__numpy__ is not a base64 string")?;
    let data = base64::engine::general_purpose::STANDARD
        .decode(b64)
        .map_err(|e| format!("__numpy__ is not base64: {e}"))?;
    let dtype = obj
        .get("dtype")
        .and_then(Value::as_str)
        .ok_or("json_numpy dtype missing")?;
    let dtype = Dtype::from_numpy(dtype).map_err(|e| e.to_string())?;
    let shape = obj
        .get("shape")
        .and_then(Value::as_array)
        .ok_or("json_numpy shape missing")?
        .iter()
        .map(|s| s.as_u64().map(|n| n as usize).ok_or("bad shape entry"))
        .collect::<Result<Vec<_>, _>>()?;
    let expected = shape.iter().product::<usize>() * dtype.itemsize();
    if expected != data.len() {
        return Err(format!(
            "json_numpy data has {} bytes, shape {shape:?} needs {expected}",
            data.len()
        ));
    }
    Ok(Some(NdArray { dtype, shape, data }))
}

/// Reads a numeric array from a plain (possibly nested) JSON list or json_numpy.
fn numeric(v: &Value) -> Result<(Vec<usize>, Vec<f32>), String> {
    if let Some(a) = json_numpy_decode(v)? {
        return Ok((a.shape.clone(), a.to_f32()));
    }
    match v {
        Value::Array(items) if items.iter().all(Value::is_number) => Ok((
            vec![items.len()],
            items
                .iter()
                .map(|x| x.as_f64().map_or(f32::NAN, |f| f as f32))
                .collect(),
        )),
        Value::Array(rows) => {
            let mut shape = None;
            let mut out = Vec::new();
            for r in rows {
                let (s, vals) = numeric(r)?;
                if shape.get_or_insert_with(|| s.clone()) != &s {
                    return Err("ragged nested list".into());
                }
                out.extend(vals);
            }
            let mut full = vec![rows.len()];
            full.extend(shape.unwrap_or_default());
            Ok((full, out))
        }
        // JSON has no NaN; Python's json writes `NaN`, which serde rejects earlier.
        other => Err(format!("expected a numeric array, got {other}")),
    }
}

/// Why a reply body was refused: bad actions (shape, NaN) or a malformed layout.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplyError {
    /// The actions are bad (shape or non-finite values).
    Actions(PolicyError),
    /// The body's layout is wrong; holds what.
    Malformed(String),
}

/// Actions and optional hidden state of a reply.
pub type ParsedReply = (Vec<[f32; 7]>, Option<Hidden>);

/// Parses a reply body into actions and an optional hidden state.
pub fn parse_reply(body: &str, hidden_key: &str) -> Result<ParsedReply, ReplyError> {
    let mut v: Value = serde_json::from_str(body)
        .map_err(|e| ReplyError::Malformed(format!("reply is not JSON: {e}")))?;
    if let Value::String(inner) = &v {
        v = serde_json::from_str(inner)
            .map_err(|e| ReplyError::Malformed(format!("double-encoded reply is not JSON: {e}")))?;
    }
    let (actions_v, hidden_v) = match &v {
        Value::Object(o) if !o.contains_key("__numpy__") => (
            o.get("actions")
                .or_else(|| o.get("action"))
                .ok_or_else(|| {
                    ReplyError::Malformed("reply object has no `action`/`actions` key".to_string())
                })?,
            o.get(hidden_key),
        ),
        other => (other, None),
    };
    let (shape, vals) = numeric(actions_v).map_err(ReplyError::Malformed)?;
    let actions = actions_from_array(&shape, &vals).map_err(ReplyError::Actions)?;
    let hidden = match hidden_v {
        None | Some(Value::Null) => None,
        Some(h) => {
            let (shape, vals) =
                numeric(h).map_err(|e| ReplyError::Malformed(format!("{hidden_key}: {e}")))?;
            Some(hidden_from_array(&shape, vals).map_err(|detail| {
                ReplyError::Actions(PolicyError::BadHidden {
                    detail: format!("`{hidden_key}`: {detail}"),
                })
            })?)
        }
    };
    Ok((actions, hidden))
}

impl RestPolicy {
    /// A client for `url` (no request is made until `infer`). `https://` trusts Mozilla's roots,
    /// or only the certificates of `tls_ca_file` when it is set.
    pub fn new(url: &str, cfg: &PolicyConfig) -> Result<Self, PolicyError> {
        super::tls::install_provider();
        let roots = match &cfg.tls_ca_file {
            None => ureq::tls::RootCerts::WebPki,
            Some(path) => {
                let certs: Vec<ureq::tls::Certificate<'static>> = super::tls::load_ca_file(path)?
                    .iter()
                    .map(|c| ureq::tls::Certificate::from_der(c.as_ref()).to_owned())
                    .collect();
                ureq::tls::RootCerts::new_with_certs(&certs)
            }
        };
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .tls_config(
                ureq::tls::TlsConfig::builder()
                    .provider(ureq::tls::TlsProvider::Rustls)
                    .root_certs(roots)
                    .build(),
            )
            .http_status_as_error(false)
            .timeout_connect(Some(super::config::duration(cfg.connect_timeout_secs)))
            .timeout_recv_response(Some(super::config::duration(cfg.read_timeout_secs)))
            .timeout_recv_body(Some(super::config::duration(cfg.read_timeout_secs)))
            .build()
            .into();
        Ok(Self {
            url: url.to_string(),
            cfg: cfg.clone(),
            agent,
        })
    }

    fn map_err(&self, e: ureq::Error) -> PolicyError {
        match e {
            ureq::Error::Timeout(t) => PolicyError::Timeout {
                address: self.url.clone(),
                phase: match t {
                    ureq::Timeout::Connect | ureq::Timeout::Resolve => "connecting",
                    _ => "waiting for the reply",
                },
                timeout_secs: self.cfg.read_timeout_secs,
            },
            ureq::Error::ConnectionFailed | ureq::Error::HostNotFound => PolicyError::Connect {
                address: self.url.clone(),
                attempts: 1,
                detail: e.to_string(),
            },
            ureq::Error::BodyExceedsLimit(n) => PolicyError::FrameTooLarge {
                limit: self.cfg.max_frame_bytes,
                size: n as usize,
            },
            ureq::Error::Io(io) => match io.kind() {
                std::io::ErrorKind::ConnectionRefused => PolicyError::Connect {
                    address: self.url.clone(),
                    attempts: 1,
                    detail: io.to_string(),
                },
                std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock => {
                    PolicyError::Timeout {
                        address: self.url.clone(),
                        phase: "waiting for the reply",
                        timeout_secs: self.cfg.read_timeout_secs,
                    }
                }
                _ => PolicyError::Closed {
                    address: self.url.clone(),
                    code: None,
                    reason: io.to_string(),
                },
            },
            other => PolicyError::Malformed {
                address: self.url.clone(),
                detail: other.to_string(),
            },
        }
    }
}

impl Policy for RestPolicy {
    fn metadata(&self) -> Value {
        json!({"protocol": "openvla-rest", "url": self.url, "unnorm_key": self.cfg.unnorm_key})
    }

    fn reset(&mut self, _task: &str, _prompt: &str) -> Result<(), PolicyError> {
        Ok(())
    }

    fn infer(&mut self, obs: &Observation) -> Result<Inference, PolicyError> {
        let img = obs
            .agentview
            .as_ref()
            .ok_or_else(|| PolicyError::BadObservation {
                detail: "OpenVLA REST needs the agentview image".into(),
            })?;
        let arr = NdArray::from_u8(
            vec![img.height as usize, img.width as usize, 3],
            img.rgb.clone(),
        );
        let mut payload = json!({"image": json_numpy_encode(&arr), "instruction": obs.prompt});
        if let Some(k) = &self.cfg.unnorm_key {
            payload["unnorm_key"] = json!(k);
        }
        let t0 = Instant::now();
        let mut req = self
            .agent
            .post(&self.url)
            .header("Content-Type", "application/json");
        if let Some(key) = &self.cfg.api_key {
            req = req.header("Authorization", &format!("Api-Key {key}"));
        }
        let mut resp = req.send(payload.to_string()).map_err(|e| self.map_err(e))?;
        let status = resp.status().as_u16();
        let body = resp
            .body_mut()
            .with_config()
            .limit(self.cfg.max_frame_bytes as u64)
            .read_to_string()
            .map_err(|e| self.map_err(e))?;
        if status != 200 {
            return Err(PolicyError::Http {
                url: self.url.clone(),
                status,
                body,
            });
        }
        let (actions, hidden) = parse_reply(&body, &self.cfg.hidden_key).map_err(|e| match e {
            ReplyError::Actions(err) => err,
            ReplyError::Malformed(detail) => PolicyError::Malformed {
                address: self.url.clone(),
                detail,
            },
        })?;
        Ok(Inference {
            actions,
            hidden,
            timing: Timing {
                infer_ms: t0.elapsed().as_secs_f64() * 1e3,
                server_ms: None,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    #[test]
    fn json_numpy_round_trip() {
        let a = NdArray::from_f32(vec![7], &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 1.0]);
        let back = json_numpy_decode(&json_numpy_encode(&a)).unwrap().unwrap();
        assert_eq!(back, a);
    }

    #[test]
    fn parses_reply_forms() {
        let a = NdArray::from_f32(vec![7], &[0.0, 0.0, 0.1, 0.0, 0.0, 0.0, -1.0]);
        let plain = "[0, 0, 0.1, 0, 0, 0, -1]";
        let np = json_numpy_encode(&a).to_string();
        let double = serde_json::to_string(&np).unwrap();
        for body in [plain.to_string(), np.clone(), double] {
            let (acts, hid) = parse_reply(&body, "hidden_state").unwrap();
            assert_eq!(acts, vec![[0.0, 0.0, 0.1, 0.0, 0.0, 0.0, -1.0]]);
            assert!(hid.is_none());
        }
        let ext = format!("{{\"action\": {np}, \"hidden_state\": [[1, 2], [3, 4]]}}");
        let (_, hid) = parse_reply(&ext, "hidden_state").unwrap();
        assert_eq!(hid.unwrap().shape, vec![2, 2]);
        assert!(matches!(
            parse_reply("[1, 2, 3]", "h"),
            Err(ReplyError::Actions(PolicyError::ActionShape { .. }))
        ));
        assert!(matches!(
            parse_reply("<html>", "h"),
            Err(ReplyError::Malformed(_))
        ));
    }

    /// A one-shot HTTP server on a thread, answering with `reply`; returns the request it got.
    fn one_shot(reply: &'static str) -> (String, std::thread::JoinHandle<String>) {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let url = format!("http://{}/act", l.local_addr().unwrap());
        let t = std::thread::spawn(move || {
            let (mut s, _) = l.accept().unwrap();
            let mut buf = vec![0u8; 1 << 16];
            let mut req = Vec::new();
            // Read head and body (Content-Length).
            loop {
                let n = s.read(&mut buf).unwrap();
                req.extend_from_slice(&buf[..n]);
                let text = String::from_utf8_lossy(&req).to_string();
                if let Some(end) = text.find("\r\n\r\n") {
                    let len = text
                        .lines()
                        .find_map(|l| {
                            l.to_ascii_lowercase()
                                .strip_prefix("content-length:")
                                .map(|v| v.trim().parse::<usize>().unwrap())
                        })
                        .unwrap_or(0);
                    if req.len() >= end + 4 + len {
                        break;
                    }
                }
                if n == 0 {
                    break;
                }
            }
            write!(s, "HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{reply}", reply.len()).unwrap();
            String::from_utf8_lossy(&req).to_string()
        });
        (url, t)
    }

    #[test]
    fn posts_openvla_payload() {
        let (url, t) =
            one_shot("{\"action\": [0.5, 0, 0, 0, 0, 0, 1], \"hidden_state\": [1.0, 2.0]}");
        let cfg = PolicyConfig {
            api_key: Some("k1".into()),
            ..PolicyConfig::default()
        };
        let mut p = RestPolicy::new(&url, &cfg).unwrap();
        let obs = Observation {
            agentview: Some(crate::policy::Image::black(4, 4)),
            wrist: None,
            state: [0.0; 8],
            prompt: "pick it up".into(),
        };
        let inf = p.infer(&obs).unwrap();
        assert_eq!(inf.actions[0][0], 0.5);
        assert_eq!(inf.hidden.unwrap().data, vec![1.0, 2.0]);
        let req = t.join().unwrap();
        assert!(req.starts_with("POST /act"));
        assert!(req.contains("Api-Key k1"));
        let body: Value = serde_json::from_str(&req[req.find("\r\n\r\n").unwrap() + 4..]).unwrap();
        assert_eq!(body["instruction"], "pick it up");
        assert_eq!(body["unnorm_key"], "libero_spatial");
        assert_eq!(body["image"]["shape"], json!([4, 4, 3]));
        assert_eq!(body["image"]["dtype"], "|u1");
    }
}
