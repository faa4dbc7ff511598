//! Scaffolding shared by the end-to-end tests: the binary, policy servers, the Python venv.
//!
//! (`tests/common/mod.rs` rather than `tests/common.rs`, so that cargo does not build it as a
//! test crate of its own.) Each test crate uses only some of it.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

/// Copies the directory `from` to `to`, sub-directories included.
pub fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), dest).unwrap();
        }
    }
}

/// The `safecast` binary under test.
pub fn safecast() -> Command {
    Command::new(env!("CARGO_BIN_EXE_safecast"))
}

/// Asserts that a command succeeded and returns its stdout (stdout and stderr on failure).
pub fn assert_ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Asserts that a command succeeded and returns its stderr: the log lines (INFO by default),
/// where status lines such as a campaign's "N jobs planned" go.
pub fn assert_ok_log(out: &Output) -> String {
    assert_ok(out);
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Every file below `dir` whose extension is `ext`, sorted.
pub fn files_with_ext(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == ext) {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// A server process that is killed when dropped.
pub struct Server {
    pub child: Child,
    pub url: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `cmd`, which prints `... on ws://HOST:PORT ...` (or `http://…`) on its first stdout line.
pub fn start(mut cmd: Command) -> Server {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn server");
    let stdout = child.stdout.take().unwrap();
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    let url = line
        .split_whitespace()
        .find(|w| {
            ["ws://", "wss://", "http://", "https://"]
                .iter()
                .any(|s| w.starts_with(s))
        })
        .unwrap_or_else(|| panic!("no address in server banner: {line:?}"))
        .to_string();
    Server { child, url }
}

/// `safecast serve --policy scripted-noise` on a free port.
pub fn rust_server(extra: &[&str]) -> Server {
    let mut cmd = safecast();
    cmd.args(["serve", "--policy", "scripted-noise", "--port", "0"])
        .args(extra);
    start(cmd)
}

/// Reports a peer a test needs but cannot find: under `CI=true` (CI provisions every peer
/// with `.ci/setup`) the test fails; locally it prints a clear SKIP line and the caller returns.
pub fn peer_missing(what: &str) {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1");
    assert!(
        !ci,
        "{what} is missing under CI=true; .ci/setup must provide it (a missing peer is a failure in CI)"
    );
    eprintln!(
        "\n\nSKIP: {what} is missing; run .ci/setup to provide it (under CI=true this fails)\n\n"
    );
}

/// The venv `.ci/setup` makes, or `None` after [`peer_missing`] (a failure under `CI=true`).
/// `SAFECAST_TEST_PYENV` overrides the path (the skip test points it at nothing).
pub fn python() -> Option<PathBuf> {
    let p = std::env::var_os("SAFECAST_TEST_PYENV").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/pyenv/bin/python"),
        PathBuf::from,
    );
    if p.exists() {
        Some(p)
    } else {
        peer_missing(&format!("the Python venv {}", p.display()));
        None
    }
}

/// `examples/policy_server.py` on a free port.
pub fn python_server(py: &Path, extra: &[&str]) -> Server {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/policy_server.py");
    let mut cmd = Command::new(py);
    cmd.arg(script).args(["--port", "0"]).args(extra);
    start(cmd)
}

/// The venv's Python when it exists and imports every module of `modules`; otherwise a loud
/// SKIP line and `None`, or a panic under `CI=true` (CI must run the check).
pub fn python_with(modules: &[&str]) -> Option<PathBuf> {
    let missing = |what: String| {
        peer_missing(&what);
        None
    };
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/pyenv/bin/python");
    if !p.exists() {
        return missing(format!("{} is missing", p.display()));
    }
    let import = format!("import {}", modules.join(", "));
    match Command::new(&p).args(["-c", &import]).output() {
        Ok(o) if o.status.success() => Some(p),
        _ => missing(format!("the venv cannot `{import}`")),
    }
}

/// Runs `tests/<script>` with the venv's Python `py` and `args`; its stdout, or a panic with
/// its stderr when it fails.
pub fn run_py_script(py: &Path, script: &str, args: &[&std::ffi::OsStr]) -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join(script);
    let out = Command::new(py).arg(path).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// A private CA (`ca.pem`) and a server certificate it signed for localhost / 127.0.0.1
/// (`cert.pem`, `key.pem`), made with `openssl` (`.ci/setup` installs it when missing).
pub fn private_ca(dir: &Path) -> Option<(PathBuf, PathBuf)> {
    let p = |f: &str| dir.join(f).to_str().unwrap().to_string();
    std::fs::write(
        dir.join("leaf.ext"),
        "basicConstraints=critical,CA:FALSE\nsubjectAltName=DNS:localhost,IP:127.0.0.1\n",
    )
    .unwrap();
    let steps: [Vec<String>; 3] = [
        [
            "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain(["-subj", "/CN=safecast test CA", "-keyout"].map(String::from))
        .chain([p("ca.key"), "-out".into(), p("ca.pem")])
        .collect(),
        [
            "req",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-subj",
            "/CN=localhost",
            "-keyout",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([p("key.pem"), "-out".into(), p("leaf.csr")])
        .collect(),
        ["x509", "-req", "-days", "2", "-in"]
            .iter()
            .map(|s| s.to_string())
            .chain([p("leaf.csr"), "-CA".into(), p("ca.pem"), "-CAkey".into()])
            .chain([p("ca.key"), "-CAcreateserial".into(), "-out".into()])
            .chain([p("cert.pem"), "-extfile".into(), p("leaf.ext")])
            .collect(),
    ];
    for args in &steps {
        match std::process::Command::new("openssl").args(args).output() {
            Ok(o) if o.status.success() => {}
            Ok(o) => panic!("openssl {args:?}: {}", String::from_utf8_lossy(&o.stderr)),
            Err(_) => {
                peer_missing("the openssl CLI");
                return None;
            }
        }
    }
    Some((dir.join("cert.pem"), dir.join("key.pem")))
}
