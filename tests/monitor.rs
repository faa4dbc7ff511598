//! `safecast monitor` end to end: the real binary between real clients (openpi-client in the
//! venv, safecast's Rust client) and real upstream policy servers (`safecast serve`, the Python
//! example server, an in-test `PolicyServer`).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

use safecast::dataset::{Dataset, Hidden, Label, RolloutData, Split};
use safecast::eval::experiment::ExperimentConfig;
use safecast::monitor::Watch;
use safecast::monitor::bench::{Traffic, load};
use safecast::policy::scripted::ScriptedNoise;
use safecast::policy::server::{PolicyFactory, PolicyServer, ServerConfig};
use safecast::policy::websocket::WebSocketPolicy;
use safecast::policy::{Image, Inference, Observation, Policy, PolicyConfig, PolicyError};

mod common;

use common::{Server, assert_ok, python, python_server, rust_server, safecast, start};

const DIM: usize = 32;

fn gray() -> Image {
    Image {
        width: 16,
        height: 16,
        rgb: vec![128; 16 * 16 * 3],
    }
}

fn toy_obs(state: [f32; 8]) -> Observation {
    Observation {
        agentview: Some(gray()),
        wrist: Some(gray()),
        state,
        prompt: "pick up the black bowl".into(),
    }
}

/// A detector for `scripted-noise` with D = 32: toy episodes of 12 inferences from start x in
/// [-0.35, -0.05], labelled failure when x > -0.2 (the policy's hidden state sees the state).
fn toy_detector(dir: &Path) -> PathBuf {
    let policy = ScriptedNoise::new(0, DIM, 10);
    let mut ds = Dataset::new();
    for k in 0..48 {
        let x0 = -0.35 + 0.30 * k as f32 / 47.0;
        let mut state = [x0, 0.05, 1.15, 3.1, 0.0, 0.0, 0.04, -0.04];
        let mut data = Vec::new();
        for _ in 0..12 {
            let obs = toy_obs(state);
            data.extend(policy.hidden(&obs).data);
            let a = policy.actions(&obs)[0];
            for j in 0..3 {
                state[j] += 0.05 * a[j];
            }
        }
        let failure = x0 > -0.2;
        ds.push(RolloutData {
            id: format!("toy{k}"),
            task: "toy".into(),
            label: if failure {
                Label::Failure
            } else {
                Label::Success
            },
            split: if k % 3 == 0 {
                Split::SrcCal
            } else {
                Split::SrcTrain
            },
            condition: "source".into(),
            hidden: Hidden::Steps {
                steps: 12,
                dim: DIM,
                data,
            },
            ee_pos_m: None,
            actions: None,
        })
        .unwrap();
    }
    let mut cfg = ExperimentConfig {
        seeds: 1,
        ..ExperimentConfig::default()
    };
    cfg.probe.hidden_units = 16;
    let plan = cfg.plan(None).unwrap();
    let det = safecast::detector::fit(&ds, &plan, "C1", 0, 0.2, |_| {}).unwrap();
    let out = dir.join("detector");
    det.save(&out).unwrap();
    out
}

/// `[policy] hidden_dim = 32` for `safecast serve`.
fn policy_config(dir: &Path) -> PathBuf {
    let p = dir.join("p32.toml");
    std::fs::write(&p, format!("[policy]\nhidden_dim = {DIM}\n")).unwrap();
    p
}

fn upstream(dir: &Path, port: u16) -> Server {
    let cfg = policy_config(dir);
    let mut cmd = safecast();
    cmd.args(["serve", "--policy", "scripted-noise", "--port"])
        .arg(port.to_string())
        .arg("--config")
        .arg(cfg);
    start(cmd)
}

fn monitor(detector: &Path, upstream: &str, extra: &[&str]) -> Server {
    let mut cmd = safecast();
    cmd.args(["monitor", "--port", "0", "--detector"])
        .arg(detector)
        .args(["--upstream", upstream])
        .args(extra);
    start(cmd)
}

fn healthz(url: &str) -> String {
    let mut s = TcpStream::connect(url.trim_start_matches("ws://")).unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    out
}

/// The monitor process is alive and answers its health check.
fn assert_up(m: &mut Server) {
    assert!(m.child.try_wait().unwrap().is_none(), "the monitor exited");
    assert!(healthz(&m.url).starts_with("HTTP/1.1 200"));
}

fn client_cfg(read_timeout_secs: f64) -> PolicyConfig {
    PolicyConfig {
        connect_attempts: 20,
        retry_backoff_secs: 0.05,
        read_timeout_secs,
        hidden_dim: DIM,
        ..PolicyConfig::default()
    }
}

fn f64s(v: &serde_json::Value) -> Vec<f64> {
    v["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// openpi-client drives the same episodes directly and through the monitor: identical actions,
/// the monitor's keys on every reply, episodes split by connection and by `reset()`; the alarm
/// steps equal `safecast detector score` on records of those episodes, and the alarm log
/// has exactly those alarms.
#[test]
fn openpi_client_through_the_monitor() {
    let Some(py) = python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let det = toy_detector(tmp.path());
    let up = upstream(tmp.path(), 0);
    let log = tmp.path().join("alarms.jsonl");
    let mon = monitor(&det, &up.url, &["--log", log.to_str().unwrap()]);
    let strip = monitor(&det, &up.url, &["--strip-hidden"]);
    let x0 = [-0.33, -0.1, -0.3, -0.08, -0.28, -0.12];
    let spec = serde_json::json!({"x0": x0, "steps": 12, "same_connection": 3});
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/openpi_monitor_check.py");
    let out = Command::new(&py)
        .arg(script)
        .args([&up.url, &mon.url, &strip.url, &spec.to_string()])
        .output()
        .unwrap();
    let j: serde_json::Value = serde_json::from_str(&assert_ok(&out)).unwrap();

    let m = &j["metadata"];
    assert_eq!(
        m["policy"], "scripted-noise",
        "upstream metadata passes through"
    );
    assert_eq!(m["safecast/monitor"]["config"], "C1");
    assert_eq!(m["safecast/monitor"]["alpha"], 0.2);
    assert_eq!(m["safecast/monitor"]["detector"], det.to_str().unwrap());

    let records = tmp.path().join("records");
    std::fs::create_dir_all(&records).unwrap();
    let mut first_alarms = Vec::new();
    let mut connections = Vec::new();
    for (e, ep) in j["episodes"].as_array().unwrap().iter().enumerate() {
        let path = records.join(format!("ep{e}.mcap"));
        let mut w = safecast::record::RolloutWriter::create(&path, Default::default()).unwrap();
        let replies = ep["replies"].as_array().unwrap();
        for (i, r) in replies.iter().enumerate() {
            assert_eq!(
                f64s(&r["direct_actions"]),
                f64s(&r["monitor_actions"]),
                "episode {e} inference {i}: the monitor changed the actions"
            );
            let s = &r["safecast"];
            for k in [
                "score",
                "threshold",
                "alarm",
                "first_alarm_step",
                "step",
                "episode",
            ] {
                assert!(s.get(format!("safecast/{k}")).is_some(), "no safecast/{k}");
            }
            // Beyond its own keys the monitor adds nothing and removes nothing.
            let extra: Vec<&serde_json::Value> = r["keys"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|k| !k.as_str().unwrap().starts_with("safecast/"))
                .collect();
            assert_eq!(
                extra,
                r["direct_keys"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .collect::<Vec<_>>()
            );
            assert_eq!(s["safecast/step"], i);
            let want_episode = if e < 3 { e } else { 0 };
            assert_eq!(s["safecast/episode"], want_episode, "episode {e}");
            let hidden: Vec<f32> = f64s(&r["hidden"]).iter().map(|&v| v as f32).collect();
            let state: Vec<f32> = r["state"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap() as f32)
                .collect();
            w.write_hidden(
                i as u32,
                i as u32,
                &safecast::policy::Hidden {
                    shape: vec![DIM],
                    data: hidden,
                },
            )
            .unwrap();
            w.write_step(&safecast::record::StepRecord {
                step: i as u32,
                ee_pos_m: [0.0; 3],
                proprio: state.try_into().unwrap(),
                action: [0.0; 7],
            })
            .unwrap();
        }
        let last = &replies.last().unwrap()["safecast"];
        first_alarms.push(last["safecast/first_alarm_step"].as_u64());
        connections.push(last["safecast/connection"].as_u64().unwrap());
        let label = if x0[e] > -0.2 {
            safecast::record::Label::Failure
        } else {
            safecast::record::Label::Success
        };
        w.finish(&safecast::record::RolloutMeta {
            id: format!("ep{e}"),
            task: "toy".into(),
            init: e as u32,
            seed: 0,
            prompt: "pick up the black bowl".into(),
            perturbation_ids: vec![],
            perturbation_hash: None,
            robot: None,
            condition: "source".into(),
            split: "eval".into(),
            policy_address: mon.url.clone(),
            policy_metadata: serde_json::Value::Null,
            label,
            termination: "step_limit".into(),
            steps: replies.len() as u32,
            timings: Default::default(),
            monitor: None,
        })
        .unwrap();
    }
    // One connection for the first three episodes (reset() between them), then one each.
    assert!(connections[..3].iter().all(|&c| c == connections[0]));
    let mut rest = connections[2..].to_vec();
    rest.dedup();
    assert_eq!(rest.len(), 4, "{connections:?}");
    assert!(first_alarms.iter().any(Option::is_some), "{first_alarms:?}");
    assert!(first_alarms.iter().any(Option::is_none), "{first_alarms:?}");

    let out = safecast()
        .args(["detector", "score", "--json", "--detector"])
        .arg(&det)
        .arg(&records)
        .output()
        .unwrap();
    let text = assert_ok(&out);
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let Some(id) = v["id"].as_str() else { continue };
        let e: usize = id.trim_start_matches("ep").parse().unwrap();
        assert_eq!(v["alarm_step"].as_u64(), first_alarms[e], "episode {e}");
    }

    // The alarm log: one line per alarmed episode, with its connection, episode and step.
    let want: Vec<(u64, u64, u64)> = (0..x0.len())
        .filter_map(|e| {
            first_alarms[e].map(|s| (connections[e], if e < 3 { e as u64 } else { 0 }, s))
        })
        .collect();
    let mut got = Vec::new();
    for _ in 0..100 {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        got = text
            .lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).unwrap();
                assert!(v["time_unix_secs"].as_f64().unwrap() > 1.6e9);
                assert!(v["score"].as_f64().unwrap() >= v["threshold"].as_f64().unwrap());
                (
                    v["connection"].as_u64().unwrap(),
                    v["episode"].as_u64().unwrap(),
                    v["step"].as_u64().unwrap(),
                )
            })
            .collect();
        if got.len() >= want.len() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    got.sort();
    let mut want = want;
    want.sort();
    assert_eq!(got, want);

    let keys: Vec<&str> = j["stripped_keys"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k.as_str().unwrap())
        .collect();
    assert!(keys.contains(&"actions") && keys.contains(&"safecast/score"));
    assert!(!keys.contains(&"hidden_state"), "--strip-hidden: {keys:?}");
    assert_eq!(
        j["stripped_metadata"]["safecast/monitor"]["strip_hidden"],
        true
    );
}

/// 8 concurrent clients × 1,000 inferences: every reply carries its own connection's actions
/// and scores (checked against a local detector on that client's observations).
#[test]
fn eight_clients_each_get_their_own_scores() {
    let tmp = tempfile::tempdir().unwrap();
    let det = toy_detector(tmp.path());
    let up = upstream(tmp.path(), 0);
    let mon = monitor(&det, &up.url, &[]);
    let watch = Watch::load(&det).unwrap();
    let traffic = Traffic {
        image_px: 8,
        seed: 0,
        hidden_dim: DIM,
        horizon: 10,
    };
    let reports = load(&mon.url, &client_cfg(30.0), &watch, &traffic, 8, 1000);
    let mut ids = Vec::new();
    for r in reports {
        let r = r.unwrap();
        assert_eq!(r.replies, 1000, "client {}", r.client);
        assert_eq!(r.mismatches, 0, "client {}: {:?}", r.client, r.problems);
        ids.push(r.connection.unwrap());
    }
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 8, "one connection per client");
    // The check can tell clients apart: their episodes score differently.
    let mut finals: Vec<u32> = (0..8)
        .map(|c| {
            let mut ep = watch.episode();
            let p = traffic.policy();
            let mut s = 0.0;
            for i in 0..20 {
                let o = safecast::monitor::bench::observation(&traffic, c, i);
                s = ep.observe(&watch, &p.hidden(&o)).unwrap().score;
            }
            s.to_bits()
        })
        .collect();
    finals.sort();
    finals.dedup();
    assert_eq!(finals.len(), 8);
}

fn obs(prompt: &str) -> Observation {
    Observation {
        prompt: prompt.into(),
        ..toy_obs([-0.3, 0.05, 1.15, 3.1, 0.0, 0.0, 0.04, -0.04])
    }
}

/// The error contract: a text frame (its message returned), then close 1011.
fn expect_contract(r: Result<Inference, PolicyError>) -> String {
    match r {
        Err(PolicyError::ServerError {
            message,
            close_code,
            ..
        }) => {
            assert_eq!(close_code, Some(1011), "{message}");
            message
        }
        other => panic!("expected a text frame and close 1011, got {other:?}"),
    }
}

#[test]
fn killed_upstream_gives_the_error_contract_and_the_monitor_stays_up() {
    let tmp = tempfile::tempdir().unwrap();
    let det = toy_detector(tmp.path());
    let mut up = upstream(tmp.path(), 0);
    let port: u16 = up.url.rsplit(':').next().unwrap().parse().unwrap();
    let mut mon = monitor(&det, &up.url, &["--timeout-secs", "5"]);
    let mut p = WebSocketPolicy::connect(&mon.url, &client_cfg(30.0)).unwrap();
    p.infer(&obs("a")).unwrap();
    p.infer(&obs("a")).unwrap();
    up.child.kill().unwrap();
    up.child.wait().unwrap();
    let t0 = Instant::now();
    let msg = expect_contract(p.infer(&obs("a")));
    assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
    assert!(
        msg.contains("safecast monitor") && msg.contains(&up.url),
        "{msg}"
    );
    assert_up(&mut mon);
    // A new upstream on the same port: new connections are served again.
    let _up2 = upstream(tmp.path(), port);
    let mut q = WebSocketPolicy::connect(&mon.url, &client_cfg(30.0)).unwrap();
    assert_eq!(q.infer(&obs("a")).unwrap().actions.len(), 10);
    assert_up(&mut mon);
}

/// `scripted-noise`, except that the prompt `hang` makes it sleep for 10 s.
struct HangOnPrompt(ScriptedNoise);

impl Policy for HangOnPrompt {
    fn metadata(&self) -> serde_json::Value {
        self.0.metadata()
    }
    fn reset(&mut self, _: &str, _: &str) -> Result<(), PolicyError> {
        Ok(())
    }
    fn infer(&mut self, obs: &Observation) -> Result<Inference, PolicyError> {
        if obs.prompt == "hang" {
            std::thread::sleep(Duration::from_secs(10));
        }
        self.0.infer(obs)
    }
}

/// A hung upstream answers nothing: the client gets the error contract after the monitor's
/// timeout, while another client on the same monitor is served all along.
#[test]
fn hung_upstream_times_out_and_other_connections_are_served() {
    let tmp = tempfile::tempdir().unwrap();
    let det = toy_detector(tmp.path());
    let factory: PolicyFactory =
        Arc::new(|| Ok(Box::new(HangOnPrompt(ScriptedNoise::new(0, DIM, 10))) as Box<dyn Policy>));
    let server = PolicyServer::bind("127.0.0.1:0", factory, ServerConfig::default())
        .unwrap()
        .spawn()
        .unwrap();
    let mut mon = monitor(&det, &server.url(), &["--timeout-secs", "1.5"]);
    let url = mon.url.clone();
    let other = std::thread::spawn(move || {
        let mut p = WebSocketPolicy::connect(&url, &client_cfg(30.0)).unwrap();
        let t0 = Instant::now();
        let mut n = 0;
        while t0.elapsed() < Duration::from_secs(3) {
            p.infer(&obs("fine")).unwrap();
            n += 1;
        }
        n
    });
    let mut p = WebSocketPolicy::connect(&mon.url, &client_cfg(30.0)).unwrap();
    p.infer(&obs("fine")).unwrap();
    let t0 = Instant::now();
    let msg = expect_contract(p.infer(&obs("hang")));
    let waited = t0.elapsed();
    assert!(
        waited >= Duration::from_millis(1400) && waited < Duration::from_secs(5),
        "{waited:?}"
    );
    assert!(msg.contains("did not answer within 1.5 s"), "{msg}");
    let served = other.join().unwrap();
    assert!(served > 10, "the other connection got {served} replies");
    assert_up(&mut mon);
}

/// Garbage from the upstream, and the upstream's own traceback, both reach the client as the
/// error contract (the traceback verbatim).
#[test]
fn garbage_and_tracebacks_from_the_upstream() {
    let Some(py) = python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let det = toy_detector(tmp.path());
    for (fault, want) in [
        ("garbage", "not msgpack"),
        ("traceback", "injected fault: the policy crashed"),
    ] {
        let up = python_server(
            &py,
            &["--fault", fault, "--after", "2", "--hidden-dim", "32"],
        );
        let mut mon = monitor(&det, &up.url, &["--timeout-secs", "5"]);
        let mut p = WebSocketPolicy::connect(&mon.url, &client_cfg(30.0)).unwrap();
        p.infer(&obs("a")).unwrap();
        p.infer(&obs("a")).unwrap();
        let t0 = Instant::now();
        let msg = expect_contract(p.infer(&obs("a")));
        assert!(t0.elapsed() < Duration::from_secs(5));
        assert!(msg.contains(want), "{fault}: {msg}");
        if fault == "traceback" {
            assert!(msg.contains("Traceback"), "{msg}");
        }
        assert_up(&mut mon);
    }
}

/// A `wss://` upstream with a private CA: trusted through `tls_ca_file` in `--policy-config`,
/// replies come through; untrusted, the client gets the error contract naming the certificate.
#[test]
fn wss_upstream_with_a_private_ca() {
    let Some(py) = python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let Some((cert, key)) = common::private_ca(tmp.path()) else {
        return;
    };
    let det = toy_detector(tmp.path());
    let cfg = tmp.path().join("tls.toml");
    std::fs::write(&cfg, "[policy]\ntls_ca_file = \"ca.pem\"\n").unwrap();
    let (cert, key) = (cert.to_str().unwrap(), key.to_str().unwrap());
    let up = python_server(
        &py,
        &["--tls-cert", cert, "--tls-key", key, "--hidden-dim", "32"],
    );
    assert!(up.url.starts_with("wss://"), "{}", up.url);
    let mon = monitor(&det, &up.url, &["--policy-config", cfg.to_str().unwrap()]);
    let mut p = WebSocketPolicy::connect(&mon.url, &client_cfg(30.0)).unwrap();
    assert_eq!(p.infer(&obs("a")).unwrap().actions.len(), 10);
    assert_eq!(
        p.metadata()["safecast/monitor"]["upstream"],
        up.url.as_str()
    );
    let untrusted = monitor(&det, &up.url, &[]);
    match WebSocketPolicy::connect(&untrusted.url, &client_cfg(30.0)) {
        Err(PolicyError::ServerError { message, .. }) => {
            let m = message.to_lowercase();
            assert!(
                m.contains("certificate") || m.contains("issuer"),
                "{message}"
            );
        }
        Err(e) => panic!("expected the error contract, got {e}"),
        Ok(_) => panic!("an untrusted certificate was accepted"),
    }
}

/// Replies without the hidden state, a detector of another width, and bad arguments.
#[test]
fn wrong_setups_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let det = toy_detector(tmp.path());
    let up = upstream(tmp.path(), 0);
    let mut mon = monitor(&det, &up.url, &["--hidden-key", "features"]);
    let mut p = WebSocketPolicy::connect(&mon.url, &client_cfg(30.0)).unwrap();
    let msg = expect_contract(p.infer(&obs("a")));
    assert!(msg.contains("no `features` in the reply"), "{msg}");
    assert_up(&mut mon);
    // The default upstream sends 64-d states; this detector takes 32.
    let up64 = rust_server(&[]);
    let mon64 = monitor(&det, &up64.url, &[]);
    let mut p = WebSocketPolicy::connect(&mon64.url, &client_cfg(30.0)).unwrap();
    let msg = expect_contract(p.infer(&obs("a")));
    assert!(msg.contains("[64]") && msg.contains("[32]"), "{msg}");
    // No upstream at all: the client learns it on connecting.
    let gone = monitor(&det, "ws://127.0.0.1:9", &[]);
    match WebSocketPolicy::connect(&gone.url, &client_cfg(30.0)) {
        Err(PolicyError::ServerError { message, .. }) => {
            assert!(message.contains("cannot reach the upstream"), "{message}")
        }
        Err(e) => panic!("expected the error contract, got {e}"),
        Ok(_) => panic!("expected an error"),
    }
    for (args, want) in [
        (vec!["--upstream", "http://x:1/act"], "ws:// or wss://"),
        (
            vec!["--upstream", &up.url, "--timeout-secs", "0"],
            "--timeout-secs",
        ),
    ] {
        let out = safecast()
            .args(["monitor", "--detector"])
            .arg(&det)
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{err}");
    }
    let out = safecast()
        .args(["monitor", "--detector"])
        .arg(tmp.path().join("nothing"))
        .args(["--upstream", &up.url])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("detector.json"));
}
