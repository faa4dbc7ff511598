//! Driving the monitor proxy with known traffic: the latency bench (`safecast bench monitor`)
//! and the load check of `tests/monitor.rs` share it.
//!
//! Client `c` sends, at inference `i`, an observation that is a pure function of
//! `(c, i)` ([`observation`]) to a `scripted-noise` upstream behind the monitor. Because that
//! policy is a pure function of the observation, every reply can be checked on its own: its
//! actions must be the policy's for this client's observation, and its `safecast/*` keys the
//! score a local [`Watch`] gives this client's episode so far. A reply meant for another
//! connection, a dropped reply or a reordered one fails the check.

use std::time::{Duration, Instant};

use rmpv::Value;
use tungstenite::Message;

use super::{KEY_ALARM, KEY_CONNECTION, KEY_EPISODE, KEY_FIRST_ALARM, KEY_SCORE, KEY_STEP, Watch};
use crate::policy::msgpack_numpy::{self as mn, decode_array, map_get};
use crate::policy::scripted::ScriptedNoise;
use crate::policy::websocket::{RawConnection, connect_raw, map_ws_error};
use crate::policy::{Image, Observation, PolicyConfig, PolicyError, openpi};

/// What the clients send and what the upstream computes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Traffic {
    /// Side of both camera images (0: no images).
    pub image_px: u32,
    /// The upstream `scripted-noise` policy's seed, hidden width and horizon.
    pub seed: u64,
    /// Hidden width of the upstream policy.
    pub hidden_dim: usize,
    /// Chunk length of the upstream policy.
    pub horizon: usize,
}

impl Traffic {
    /// The upstream policy these replies come from.
    pub fn policy(&self) -> ScriptedNoise {
        ScriptedNoise::new(self.seed, self.hidden_dim, self.horizon)
    }
}

/// The observation client `c` sends at inference `i`.
pub fn observation(t: &Traffic, c: usize, i: usize) -> Observation {
    let image = |salt: usize| {
        (t.image_px > 0).then(|| {
            let n = (t.image_px * t.image_px * 3) as usize;
            Image {
                width: t.image_px,
                height: t.image_px,
                rgb: (0..n)
                    .map(|k| ((k * 7 + c * 31 + i * 13 + salt) % 251) as u8)
                    .collect(),
            }
        })
    };
    let (cf, f) = (c as f32, i as f32);
    Observation {
        agentview: image(0),
        wrist: image(101),
        state: [
            -0.25 + 0.01 * cf + 0.002 * f,
            0.05 - 0.003 * f,
            1.15 - 0.001 * cf,
            3.1,
            0.0,
            0.0,
            0.04,
            -0.04,
        ],
        prompt: format!("client {c}: pick up the black bowl"),
    }
}

/// An openpi websocket client that returns replies as msgpack values (all keys kept).
pub struct RawClient {
    conn: RawConnection,
    address: String,
    timeout_secs: f64,
}

impl RawClient {
    /// Opens a raw openpi connection to `address` and reads its metadata frame.
    pub fn connect(address: &str, cfg: &PolicyConfig) -> Result<RawClient, PolicyError> {
        Ok(RawClient {
            conn: connect_raw(address, cfg)?,
            address: address.to_string(),
            timeout_secs: cfg.read_timeout_secs,
        })
    }

    /// The server's metadata frame.
    pub fn metadata(&self) -> &Value {
        &self.conn.metadata
    }

    /// Sends a packed observation; returns the reply and the round-trip time in ms. A text
    /// frame is [`PolicyError::ServerError`] with the close code that followed it.
    pub fn infer_bytes(&mut self, payload: Vec<u8>) -> Result<(Value, f64), PolicyError> {
        let (address, timeout) = (self.address.clone(), self.timeout_secs);
        let ws = &mut self.conn.ws;
        let t0 = Instant::now();
        ws.send(Message::Binary(payload.into()))
            .map_err(|e| map_ws_error(&address, "sending the observation", timeout, e))?;
        loop {
            let msg = ws
                .read()
                .map_err(|e| map_ws_error(&address, "waiting for actions", timeout, e))?;
            match msg {
                Message::Binary(b) => {
                    let ms = t0.elapsed().as_secs_f64() * 1e3;
                    let v = mn::unpack(&b).map_err(|e| PolicyError::Malformed {
                        address: address.clone(),
                        detail: e.to_string(),
                    })?;
                    return Ok((v, ms));
                }
                Message::Text(t) => {
                    let _ = ws
                        .get_ref()
                        .tcp()
                        .set_read_timeout(Some(Duration::from_secs(2)));
                    let close_code = loop {
                        match ws.read() {
                            Ok(Message::Close(f)) => break f.map(|f| u16::from(f.code)),
                            Ok(_) => continue,
                            Err(_) => break None,
                        }
                    };
                    return Err(PolicyError::ServerError {
                        address,
                        message: t.to_string(),
                        close_code,
                    });
                }
                Message::Close(f) => {
                    return Err(PolicyError::Closed {
                        address,
                        code: f.as_ref().map(|f| u16::from(f.code)),
                        reason: f.map(|f| f.reason.to_string()).unwrap_or_default(),
                    });
                }
                _ => continue,
            }
        }
    }

    /// [`RawClient::infer_bytes`] of an observation.
    pub fn infer(&mut self, obs: &Observation) -> Result<(Value, f64), PolicyError> {
        self.infer_bytes(mn::pack(&openpi::obs_to_value(obs)))
    }
}

/// What one client saw.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClientReport {
    /// The client's index, from 0.
    pub client: usize,
    /// Replies received.
    pub replies: usize,
    /// Replies that failed a check (the first few are described in `problems`).
    pub mismatches: usize,
    /// Descriptions of the first few mismatches.
    pub problems: Vec<String>,
    /// The monitor's id of this client's connection, from the first reply.
    pub connection: Option<u64>,
    /// Replies that raised an episode's first alarm.
    pub alarms: usize,
    /// Round-trip time of each request, ms.
    pub latencies_ms: Vec<f64>,
}

fn f64_of(reply: &[(Value, Value)], key: &str) -> Option<f64> {
    map_get(reply, key).and_then(Value::as_f64)
}

fn u64_of(reply: &[(Value, Value)], key: &str) -> Option<u64> {
    map_get(reply, key).and_then(Value::as_u64)
}

/// Checks one reply of client `c` at inference `i`; `ep` is the local episode watch.
fn check(
    t: &Traffic,
    watch: &Watch,
    ep: &mut super::EpisodeWatch,
    obs: &Observation,
    reply: &Value,
    i: usize,
) -> Result<(Option<u64>, bool), String> {
    let map = reply.as_map().ok_or("reply is not a map")?;
    let policy = t.policy();
    let want_actions: Vec<f32> = policy.actions(obs).into_iter().flatten().collect();
    let got = map_get(map, openpi::KEY_ACTIONS)
        .and_then(|v| decode_array(v).ok().flatten())
        .ok_or("no actions")?;
    if got.to_f32() != want_actions {
        return Err(format!("inference {i}: actions are not this client's"));
    }
    let want = ep
        .observe(watch, &policy.hidden(obs))
        .map_err(|e| e.to_string())?;
    let score = f64_of(map, KEY_SCORE).ok_or("no safecast/score")?;
    if score != f64::from(want.score) {
        return Err(format!(
            "inference {i}: score {score}, this client's episode gives {}",
            want.score
        ));
    }
    if u64_of(map, KEY_STEP) != Some(i as u64) || u64_of(map, KEY_EPISODE) != Some(0) {
        return Err(format!(
            "inference {i}: safecast/step or safecast/episode is off"
        ));
    }
    let alarm = map_get(map, KEY_ALARM).and_then(Value::as_bool);
    let first = map_get(map, KEY_FIRST_ALARM).and_then(Value::as_u64);
    if alarm != Some(want.alarm) || first != want.first_alarm_step.map(|s| s as u64) {
        return Err(format!("inference {i}: alarm keys are not this episode's"));
    }
    Ok((u64_of(map, KEY_CONNECTION), want.raised))
}

/// Client `c` makes `n` inferences (one episode) through `address` and checks every reply.
pub fn drive(
    address: &str,
    cfg: &PolicyConfig,
    watch: &Watch,
    t: &Traffic,
    c: usize,
    n: usize,
) -> Result<ClientReport, PolicyError> {
    let mut client = RawClient::connect(address, cfg)?;
    let mut ep = watch.episode();
    let mut report = ClientReport {
        client: c,
        latencies_ms: Vec::with_capacity(n),
        ..ClientReport::default()
    };
    for i in 0..n {
        let obs = observation(t, c, i);
        let (reply, ms) = client.infer(&obs)?;
        report.replies += 1;
        report.latencies_ms.push(ms);
        match check(t, watch, &mut ep, &obs, &reply, i) {
            Ok((conn, raised)) => {
                report.alarms += raised as usize;
                match (report.connection, conn) {
                    (None, Some(id)) => report.connection = Some(id),
                    (Some(a), Some(b)) if a == b => {}
                    _ => {
                        report.mismatches += 1;
                        report
                            .problems
                            .push(format!("inference {i}: connection id changed"));
                    }
                }
            }
            Err(p) => {
                report.mismatches += 1;
                if report.problems.len() < 5 {
                    report.problems.push(p);
                }
            }
        }
    }
    Ok(report)
}

/// `clients` concurrent clients (threads `bench-client-<c>`), `n` checked inferences each.
pub fn load(
    address: &str,
    cfg: &PolicyConfig,
    watch: &Watch,
    t: &Traffic,
    clients: usize,
    n: usize,
) -> Vec<Result<ClientReport, PolicyError>> {
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..clients)
            .map(|c| {
                std::thread::Builder::new()
                    .name(format!("bench-client-{c}"))
                    .spawn_scoped(s, move || drive(address, cfg, watch, t, c, n))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| match h {
                Ok(h) => h.join().unwrap_or_else(|_| {
                    Err(PolicyError::InProcess {
                        name: "bench client".into(),
                        detail: "the client thread panicked".into(),
                    })
                }),
                Err(e) => Err(PolicyError::InProcess {
                    name: "bench client".into(),
                    detail: format!("cannot start a client thread: {e}"),
                }),
            })
            .collect()
    })
}

/// Paired round trips of the same observations, direct and through the monitor.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Latency {
    /// Round-trip times straight to the upstream, ms.
    pub direct_ms: Vec<f64>,
    /// Round-trip times through the monitor, ms.
    pub monitored_ms: Vec<f64>,
    /// The upstream's own `policy_timing.infer_ms` of the direct requests.
    pub upstream_infer_ms: Vec<f64>,
}

/// `n` inferences alternating between a direct connection and one through the monitor (after
/// `warmup` unmeasured ones), so that both see the same machine load.
pub fn latency(
    direct: &str,
    monitored: &str,
    cfg: &PolicyConfig,
    t: &Traffic,
    n: usize,
    warmup: usize,
) -> Result<Latency, PolicyError> {
    let mut a = RawClient::connect(direct, cfg)?;
    let mut b = RawClient::connect(monitored, cfg)?;
    let mut out = Latency::default();
    for i in 0..warmup + n {
        let obs = observation(t, 0, i);
        let payload = mn::pack(&openpi::obs_to_value(&obs));
        let (reply, direct_ms) = a.infer_bytes(payload.clone())?;
        let (_, monitored_ms) = b.infer_bytes(payload)?;
        if i < warmup {
            continue;
        }
        out.direct_ms.push(direct_ms);
        out.monitored_ms.push(monitored_ms);
        if let Some(ms) = reply
            .as_map()
            .and_then(|m| map_get(m, openpi::KEY_POLICY_TIMING))
            .and_then(Value::as_map)
            .and_then(|m| f64_of(m, "infer_ms"))
        {
            out.upstream_infer_ms.push(ms);
        }
    }
    Ok(out)
}

/// The median (NaN when empty).
pub fn median(v: &[f64]) -> f64 {
    quantile(v, 0.5)
}

/// The q-quantile by linear interpolation (NaN when empty).
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let x = q.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
    s[lo] + (s[hi] - s[lo]) * (x - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_and_distinct_traffic() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&[]).is_nan());
        assert_eq!(quantile(&[0.0, 10.0], 0.9), 9.0);
        let t = Traffic {
            image_px: 4,
            seed: 0,
            hidden_dim: 8,
            horizon: 10,
        };
        assert_ne!(observation(&t, 0, 0), observation(&t, 1, 0));
        assert_ne!(observation(&t, 0, 0), observation(&t, 0, 1));
        assert_eq!(observation(&t, 2, 5), observation(&t, 2, 5));
        assert_eq!(observation(&t, 0, 0).agentview.unwrap().rgb.len(), 48);
    }
}
