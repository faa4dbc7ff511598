//! A policy server started by the campaign itself (`--policy-server-cmd 'CMD {port}'`), so that
//! each Slurm array task serves its own VLA on its own node.
//!
//! The command runs under `sh -c` in a process group of its own, with `{port}` replaced by a
//! free TCP port. [`PolicyServerProcess::start`] returns once the policy address answers (a
//! TCP connection to its host and port succeeds), fails early when the command exits first,
//! and gives up after a timeout. The server is stopped (SIGTERM to its group, SIGKILL after a
//! grace period) when the value is dropped, and also when the campaign process receives
//! SIGTERM, SIGINT or SIGHUP (Slurm's preemption and `scancel` send SIGTERM), so no server is
//! left holding a GPU.

use std::net::{TcpListener, TcpStream, ToSocketAddrs};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, ExitStatus};
use std::sync::atomic::{AtomicI32, Ordering};
use std::time::{Duration, Instant};

/// The placeholder replaced by the chosen port, in the command and in the policy address.
pub const PORT_PLACEHOLDER: &str = "{port}";

/// How long a stopped server may take to exit after SIGTERM before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(10);

/// Errors of starting a policy server.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The server command lacks `{port}`; holds the command.
    #[error("--policy-server-cmd `{0}` has no `{{port}}` placeholder")]
    NoPlaceholderInCommand(String),
    /// The policy address lacks `{port}`; holds the address.
    #[error(
        "policy address `{0}` has no `{{port}}` placeholder; with --policy-server-cmd use e.g. \
         `ws://127.0.0.1:{{port}}`"
    )]
    NoPlaceholderInAddress(String),
    /// The policy address (with the port filled in) does not parse.
    #[error("policy address `{address}`: {reason}")]
    Address {
        /// The address.
        address: String,
        /// Why it is rejected.
        reason: String,
    },
    /// No free local port could be found.
    #[error("picking a free port: {0}")]
    Port(std::io::Error),
    /// The server process could not be started.
    #[error("starting the policy server `{command}`: {source}")]
    Spawn {
        /// The command.
        command: String,
        /// The spawn error.
        source: std::io::Error,
    },
    /// The server exited before the address answered.
    #[error("the policy server `{command}` exited ({status}) before {address} answered")]
    Exited {
        /// The command.
        command: String,
        /// Its exit status.
        status: ExitStatus,
        /// The policy address.
        address: String,
    },
    /// The server did not answer in time.
    #[error("the policy server `{command}` did not answer on {address} within {timeout_secs} s")]
    Timeout {
        /// The command.
        command: String,
        /// The policy address.
        address: String,
        /// The timeout, seconds.
        timeout_secs: f64,
    },
}

/// `template` with every `{port}` replaced by `port`.
pub fn substitute_port(template: &str, port: u16) -> String {
    template.replace(PORT_PLACEHOLDER, &port.to_string())
}

/// Host and port a policy address connects to (`ws://`, `wss://`, `http://`, `https://`).
pub fn endpoint(address: &str) -> Result<(String, u16), ServerError> {
    let bad = |reason: &str| ServerError::Address {
        address: address.to_string(),
        reason: reason.to_string(),
    };
    let schemes = [
        ("ws://", 8000),
        ("wss://", 443),
        ("http://", 80),
        ("https://", 443),
    ];
    let (rest, default_port) = schemes
        .iter()
        .find_map(|(s, p)| address.strip_prefix(s).map(|r| (r, *p)))
        .ok_or_else(|| bad("a policy server is reached by ws://, wss://, http:// or https://"))?;
    let authority = rest.split('/').next().unwrap_or_default();
    let (host, port_text) = match authority.strip_prefix('[') {
        // [v6]:port
        Some(v6) => match v6.split_once(']') {
            Some((h, tail)) => (h, tail.strip_prefix(':')),
            None => return Err(bad("unclosed `[` in the host")),
        },
        None => match authority.rsplit_once(':') {
            Some((h, p)) => (h, Some(p)),
            None => (authority, None),
        },
    };
    let port = match port_text {
        Some(p) => p
            .parse::<u16>()
            .map_err(|_| bad("the port is not a number"))?,
        None => default_port,
    };
    if host.is_empty() {
        return Err(bad("no host"));
    }
    Ok((host.to_string(), port))
}

/// A free TCP port on this node (bound once and released, so the server can take it).
pub fn free_port() -> Result<u16, ServerError> {
    let listener = TcpListener::bind("0.0.0.0:0").map_err(ServerError::Port)?;
    Ok(listener.local_addr().map_err(ServerError::Port)?.port())
}

/// Process group of the running server, for the signal handler (0: none).
static SERVER_GROUP: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    let group = SERVER_GROUP.load(Ordering::SeqCst);
    // SAFETY: kill, signal and raise are async-signal-safe; `group` is a process group this
    // process created (or 0, in which case nothing is signalled). Restoring the default action
    // and re-raising ends this process the way the signal would have.
    unsafe {
        if group > 0 {
            libc::kill(-group, libc::SIGTERM);
        }
        libc::signal(sig, libc::SIG_DFL);
        libc::raise(sig);
    }
}

fn install_signal_handlers() {
    for sig in [libc::SIGTERM, libc::SIGINT, libc::SIGHUP] {
        // SAFETY: `on_signal` only calls async-signal-safe functions and reads an atomic.
        unsafe {
            libc::signal(
                sig,
                on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t,
            );
        }
    }
}

/// A running policy server; stopped on drop.
#[derive(Debug)]
pub struct PolicyServerProcess {
    child: Child,
    command: String,
    /// The policy address with the port filled in.
    pub address: String,
    /// The port the server was given.
    pub port: u16,
    /// How long the server took to answer.
    pub startup_secs: f64,
}

impl PolicyServerProcess {
    /// Starts `command_template` on a free port and waits until `address_template` (both with
    /// `{port}`) answers, for at most `timeout`.
    pub fn start(
        command_template: &str,
        address_template: &str,
        timeout: Duration,
    ) -> Result<PolicyServerProcess, ServerError> {
        if !command_template.contains(PORT_PLACEHOLDER) {
            return Err(ServerError::NoPlaceholderInCommand(
                command_template.to_string(),
            ));
        }
        if !address_template.contains(PORT_PLACEHOLDER) {
            return Err(ServerError::NoPlaceholderInAddress(
                address_template.to_string(),
            ));
        }
        let port = free_port()?;
        let command = substitute_port(command_template, port);
        let address = substitute_port(address_template, port);
        let (host, port_to_probe) = endpoint(&address)?;
        install_signal_handlers();
        let child = Command::new("sh")
            .arg("-c")
            .arg(&command)
            .process_group(0)
            .spawn()
            .map_err(|source| ServerError::Spawn {
                command: command.clone(),
                source,
            })?;
        SERVER_GROUP.store(child.id() as i32, Ordering::SeqCst);
        let mut server = PolicyServerProcess {
            child,
            command,
            address,
            port,
            startup_secs: 0.0,
        };
        server.wait_until_answering(&host, port_to_probe, timeout)?;
        Ok(server)
    }

    fn wait_until_answering(
        &mut self,
        host: &str,
        port: u16,
        timeout: Duration,
    ) -> Result<(), ServerError> {
        let t0 = Instant::now();
        loop {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Err(ServerError::Exited {
                    command: self.command.clone(),
                    status,
                    address: self.address.clone(),
                });
            }
            let answered = (host, port).to_socket_addrs().is_ok_and(|mut addrs| {
                addrs.any(|a| TcpStream::connect_timeout(&a, Duration::from_millis(500)).is_ok())
            });
            if answered {
                self.startup_secs = t0.elapsed().as_secs_f64();
                return Ok(());
            }
            if t0.elapsed() >= timeout {
                return Err(ServerError::Timeout {
                    command: self.command.clone(),
                    address: self.address.clone(),
                    timeout_secs: timeout.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// Process id of the shell running the command (also its process group).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Stops the server's whole process group: SIGTERM, then SIGKILL after a grace period.
    fn stop(&mut self) {
        let group = self.child.id() as i32;
        SERVER_GROUP.store(0, Ordering::SeqCst);
        // SAFETY: signalling a process group this process created; a group that is already
        // gone makes kill return ESRCH, which is fine.
        unsafe {
            libc::kill(-group, libc::SIGTERM);
        }
        let t0 = Instant::now();
        while t0.elapsed() < STOP_GRACE {
            if let Ok(Some(_)) = self.child.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        // SAFETY: as above; the whole group goes, including children the shell left behind.
        unsafe {
            libc::kill(-group, libc::SIGKILL);
        }
        let _ = self.child.wait();
    }
}

impl Drop for PolicyServerProcess {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_of_policy_addresses() {
        assert_eq!(
            endpoint("ws://127.0.0.1:8123").unwrap(),
            ("127.0.0.1".to_string(), 8123)
        );
        assert_eq!(
            endpoint("http://node7:9000/act").unwrap(),
            ("node7".to_string(), 9000)
        );
        assert_eq!(
            endpoint("wss://example.org/x").unwrap(),
            ("example.org".to_string(), 443)
        );
        assert_eq!(endpoint("ws://[::1]:81").unwrap(), ("::1".to_string(), 81));
        assert_eq!(endpoint("ws://[::1]/").unwrap(), ("::1".to_string(), 8000));
        assert!(endpoint("reference").is_err());
        assert!(endpoint("ws://host:port").is_err());
    }

    #[test]
    fn placeholders_are_required_and_substituted() {
        assert_eq!(
            substitute_port("serve --port {port} --x {port}", 81),
            "serve --port 81 --x 81"
        );
        let t = Duration::from_secs(1);
        assert!(matches!(
            PolicyServerProcess::start("serve", "ws://127.0.0.1:{port}", t),
            Err(ServerError::NoPlaceholderInCommand(_))
        ));
        assert!(matches!(
            PolicyServerProcess::start("serve {port}", "reference", t),
            Err(ServerError::NoPlaceholderInAddress(_))
        ));
    }

    #[test]
    fn a_server_that_exits_early_is_an_error_naming_its_status() {
        let err = PolicyServerProcess::start(
            "echo no GPU on this node >&2; exit 3 # {port}",
            "ws://127.0.0.1:{port}",
            Duration::from_secs(20),
        )
        .unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, ServerError::Exited { .. }), "{text}");
        assert!(text.contains("exit status: 3"), "{text}");
    }

    #[test]
    fn a_silent_server_times_out_and_its_group_is_stopped() {
        let dir = tempfile::tempdir().unwrap();
        let pidfile = dir.path().join("pid");
        // A child of the shell that never listens; it must die with the group.
        let cmd = format!(
            "sleep 300 & echo $! > {}; wait # {{port}}",
            pidfile.display()
        );
        let t0 = Instant::now();
        let err =
            PolicyServerProcess::start(&cmd, "ws://127.0.0.1:{port}", Duration::from_millis(800))
                .unwrap_err();
        assert!(matches!(err, ServerError::Timeout { .. }), "{err}");
        assert!(t0.elapsed() < Duration::from_secs(8));
        let pid = std::fs::read_to_string(&pidfile).unwrap();
        // Gone, or a zombie nobody has reaped yet (no init reaps in some containers). The
        // kill is asynchronous: on a loaded machine the child may take a moment to die.
        let running = || {
            let stat = std::fs::read_to_string(format!("/proc/{}/stat", pid.trim()));
            stat.is_ok_and(|s| {
                s.rsplit_once(')')
                    .is_some_and(|(_, rest)| !rest.trim_start().starts_with('Z'))
            })
        };
        let deadline = Instant::now() + Duration::from_secs(5);
        while running() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(50));
        }
        let running = running();
        assert!(
            !running,
            "the server's child {pid} outlived the failed start"
        );
    }
}
