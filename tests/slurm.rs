//! End-to-end: campaigns on a real one-node Slurm (Debian's slurmctld, slurmd, slurm-client and
//! munge, installed by `.ci/setup`), started here without systemd and stopped by PID.
//!
//! One test function, one cluster: (1) a campaign through `--slurm --shards 3` gives the same
//! `rollouts/` files, `rejection.jsonl`, `dataset/` files and `report/metrics.csv` as the
//! same campaign run locally; (2) a campaign whose per-shard policy server fails to start on one
//! array task: finalize does not run, `campaign status` names the missing jobs, and resubmitting
//! only that shard completes the campaign, with every policy server stopped.

use std::collections::BTreeSet;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::assert_ok;

/// The reference campaign (18 jobs): as in `tests/campaign.rs`.
const CONFIG: &str = r#"
policy = "reference"
tasks = "0"
seeds = 1
image_size = 128

[source]
train_inits = "0..3"
cal_inits = "4..5"

[contrast]
perturbations = ["combined_lighting", "passive"]
inits = "6..7"
budget_success = 2
budget_failure = 2
tau = 0.02
radius = 1
cal_every = 2

[eval]
perturbations = ["source", "camera_l2"]
inits = "40..41"
"#;

/// A campaign against a policy server started per shard (6 jobs; shard 1 of 3 owns 2).
const SERVED: &str = r#"
policy = "ws://127.0.0.1:{port}"
tasks = "0"
seeds = 1
image_size = 32

[source]
train_inits = "0..1"
cal_inits = "2..3"

[contrast]
perturbations = ["passive"]
inits = "4"
budget_success = 1
budget_failure = 1
tau = 0.02
radius = 1
cal_every = 2

[eval]
perturbations = ["source"]
inits = "40"
"#;

const JOB_TIMEOUT: Duration = Duration::from_secs(600);

/// Prints a SKIP line, or fails under `CI=true`.
fn missing(what: &str) {
    let msg = format!("{what}; run .ci/setup (CI does)");
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("CI=true and {msg}");
    }
    eprintln!("\n\n!!!!! SKIPPED: {msg} !!!!!\n\n");
}

fn which(prog: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(["/usr/sbin".into(), "/sbin".into()])
        .map(|d| d.join(prog))
        .find(|p| p.is_file())
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `uid:gid` of a system user, from /etc/passwd.
fn user_ids(name: &str) -> Option<(u32, u32)> {
    let passwd = std::fs::read_to_string("/etc/passwd").ok()?;
    passwd.lines().find_map(|l| {
        let f: Vec<&str> = l.split(':').collect();
        (f.len() > 3 && f[0] == name).then(|| Some((f[2].parse().ok()?, f[3].parse().ok()?)))?
    })
}

fn chmod(p: &Path, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
}

fn chown(p: &Path, uid: u32, gid: u32) {
    std::os::unix::fs::chown(p, Some(uid), Some(gid)).unwrap();
}

/// munged, slurmctld and slurmd, started in the foreground as children of this test.
struct Cluster {
    dir: tempfile::TempDir,
    conf: PathBuf,
    daemons: Vec<(&'static str, Child)>,
}

impl Cluster {
    fn start() -> Option<Cluster> {
        let progs: Vec<Option<PathBuf>> = ["munged", "slurmctld", "slurmd", "sbatch", "squeue"]
            .iter()
            .map(|p| which(p))
            .collect();
        if progs.iter().any(Option::is_none) {
            missing("Slurm (slurmctld, slurmd, slurm-client) or munge is not installed");
            return None;
        }
        let Some((munge_uid, munge_gid)) = user_ids("munge") else {
            missing("there is no `munge` user");
            return None;
        };
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            missing("slurmd must run as root and this test is not root");
            return None;
        }
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        chmod(&root, 0o755);
        let (key_dir, run_dir, state, spool, log) = (
            root.join("munge"),
            root.join("run"),
            root.join("state"),
            root.join("spool"),
            root.join("log"),
        );
        for d in [&key_dir, &run_dir, &state, &spool, &log] {
            std::fs::create_dir_all(d).unwrap();
        }
        // The munge key (random, owned by munge, private) and munged as the munge user.
        let mut key = vec![0u8; 1024];
        {
            use std::io::Read;
            std::fs::File::open("/dev/urandom")
                .unwrap()
                .read_exact(&mut key)
                .unwrap();
        }
        let key_file = key_dir.join("munge.key");
        std::fs::write(&key_file, &key).unwrap();
        for (p, mode) in [(&key_dir, 0o700), (&key_file, 0o400), (&run_dir, 0o755)] {
            chown(p, munge_uid, munge_gid);
            chmod(p, mode);
        }
        let socket = run_dir.join("munge.socket");
        let mut daemons = Vec::new();
        let log_file = |name: &str| std::fs::File::create(log.join(name)).unwrap();
        let munged = Command::new("munged")
            .arg("--foreground")
            .arg(format!("--key-file={}", key_file.display()))
            .arg(format!("--socket={}", socket.display()))
            .arg(format!(
                "--pid-file={}",
                run_dir.join("munged.pid").display()
            ))
            .arg(format!(
                "--log-file={}",
                key_dir.join("munged.log").display()
            ))
            .arg(format!(
                "--seed-file={}",
                key_dir.join("munged.seed").display()
            ))
            .uid(munge_uid)
            .gid(munge_gid)
            .stdout(log_file("munged.out"))
            .stderr(log_file("munged.err"))
            .spawn()
            .unwrap();
        daemons.push(("munged", munged));

        let host = String::from_utf8(Command::new("hostname").arg("-s").output().unwrap().stdout)
            .unwrap()
            .trim()
            .to_string();
        let conf = root.join("slurm.conf");
        std::fs::write(
            &conf,
            format!(
                "ClusterName=safecast\n\
                 SlurmctldHost={host}(127.0.0.1)\n\
                 SlurmUser=root\nSlurmdUser=root\n\
                 AuthType=auth/munge\nCredType=cred/munge\n\
                 AuthInfo=socket={socket}\n\
                 SlurmctldPort={ctld_port}\nSlurmdPort={d_port}\n\
                 StateSaveLocation={state}\nSlurmdSpoolDir={spool}\n\
                 SlurmctldPidFile={run}/slurmctld.pid\nSlurmdPidFile={run}/slurmd.pid\n\
                 SlurmctldLogFile={log}/slurmctld.log\nSlurmdLogFile={log}/slurmd.log\n\
                 ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n\
                 SelectType=select/cons_tres\nSelectTypeParameters=CR_CPU\n\
                 SchedulerType=sched/builtin\n\
                 JobCompType=jobcomp/none\nJobAcctGatherType=jobacct_gather/none\n\
                 AccountingStorageType=accounting_storage/none\n\
                 MpiDefault=none\nMailProg=/bin/true\nReturnToService=2\n\
                 SlurmdParameters=config_overrides\nMinJobAge=3600\n\
                 NodeName={host} NodeAddr=127.0.0.1 CPUs=2 State=UNKNOWN\n\
                 PartitionName=debug Nodes={host} Default=YES MaxTime=INFINITE State=UP\n",
                socket = socket.display(),
                ctld_port = free_port(),
                d_port = free_port(),
                state = state.display(),
                spool = spool.display(),
                run = run_dir.display(),
                log = log.display(),
            ),
        )
        .unwrap();
        let mut cluster = Cluster { dir, conf, daemons };
        cluster.wait_for("munge socket", || socket.exists());
        for daemon in ["slurmctld", "slurmd"] {
            let child = Command::new(daemon)
                .arg("-D")
                .arg("-f")
                .arg(&cluster.conf)
                .env("SLURM_CONF", &cluster.conf)
                .stdout(log_file(&format!("{daemon}.out")))
                .stderr(log_file(&format!("{daemon}.err")))
                .spawn()
                .unwrap();
            cluster.daemons.push((daemon, child));
        }
        let conf = cluster.conf.clone();
        cluster.wait_for("an idle node", || {
            let out = Command::new("sinfo")
                .env("SLURM_CONF", &conf)
                .args(["-h", "-o", "%T"])
                .output();
            out.is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "idle")
        });
        Some(cluster)
    }

    /// Waits up to 30 s for `ready`, else fails with the daemons' logs.
    fn wait_for(&mut self, what: &str, mut ready: impl FnMut() -> bool) {
        let t0 = Instant::now();
        while !ready() {
            let exited = self
                .daemons
                .iter_mut()
                .find_map(|(name, child)| Some((*name, child.try_wait().ok()??)));
            if let Some((name, status)) = exited {
                panic!("{name} exited ({status})\n{}", self.logs());
            }
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "no {what} after 30 s\n{}",
                self.logs()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    fn logs(&self) -> String {
        let mut s = String::new();
        for p in common::files_with_ext(&self.dir.path().join("log"), "log")
            .into_iter()
            .chain(common::files_with_ext(&self.dir.path().join("log"), "err"))
            .chain(common::files_with_ext(
                &self.dir.path().join("munge"),
                "log",
            ))
        {
            let text = std::fs::read_to_string(&p).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(30).collect();
            s.push_str(&format!("--- {} ---\n", p.display()));
            for l in tail.into_iter().rev() {
                s.push_str(l);
                s.push('\n');
            }
        }
        s
    }

    /// A Slurm client command pointed at this cluster.
    fn client(&self, prog: &str) -> Command {
        let mut c = Command::new(prog);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    /// `safecast …` pointed at this cluster.
    fn safecast(&self) -> Command {
        let mut c = common::safecast();
        c.env("SLURM_CONF", &self.conf);
        c
    }

    /// `id -> STATE` of jobs `ids` (array tasks as `A_i`).
    fn states(&self, ids: &[&str]) -> Vec<(String, String)> {
        let out = self
            .client("squeue")
            .args(["--states=all", "-h", "-o", "%i|%T", "-j", &ids.join(",")])
            .output()
            .unwrap();
        let mut v: Vec<(String, String)> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| l.split_once('|'))
            .map(|(a, b)| (a.trim().to_string(), b.trim().to_string()))
            .collect();
        v.sort();
        v
    }

    /// Waits until none of `ids` is pending or running; returns their final states.
    fn wait_jobs(&self, ids: &[&str], campaign: &Path) -> Vec<(String, String)> {
        let t0 = Instant::now();
        loop {
            let states = self.states(ids);
            let busy = states.is_empty()
                || states.iter().any(|(_, s)| {
                    ["PENDING", "RUNNING", "CONFIGURING", "COMPLETING"].contains(&s.as_str())
                });
            if !busy {
                return states;
            }
            assert!(
                t0.elapsed() < JOB_TIMEOUT,
                "jobs {ids:?} still busy: {states:?}\n{}\n{}",
                job_logs(campaign),
                self.logs()
            );
            std::thread::sleep(Duration::from_millis(500));
        }
    }
}

impl Drop for Cluster {
    /// Cancels whatever still runs on the cluster (after a failed assertion), then stops the
    /// daemons this test started, by PID: SIGTERM, then SIGKILL after 10 s.
    fn drop(&mut self) {
        let queued = self
            .client("squeue")
            .args([
                "-h",
                "-o",
                "%A",
                "--states=PENDING,RUNNING,CONFIGURING,COMPLETING",
            ])
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
            .unwrap_or_default();
        let ids: Vec<&str> = queued.split_whitespace().collect();
        if !ids.is_empty() {
            let _ = self.client("scancel").args(&ids).status();
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(15) {
                let left = self
                    .client("squeue")
                    .args(["-h", "-o", "%A", "--states=RUNNING,COMPLETING"])
                    .output()
                    .map(|o| !o.stdout.is_empty())
                    .unwrap_or(false);
                if !left {
                    break;
                }
                std::thread::sleep(Duration::from_millis(200));
            }
        }
        for (_, child) in self.daemons.iter_mut().rev() {
            // SAFETY: signalling a child process of this test by its PID.
            unsafe {
                libc::kill(child.id() as i32, libc::SIGTERM);
            }
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(10) {
                if let Ok(Some(_)) = child.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Every job log of a campaign (`DIR/slurm/logs`).
fn job_logs(campaign: &Path) -> String {
    let mut s = String::new();
    for p in common::files_with_ext(&campaign.join("slurm/logs"), "out") {
        s.push_str(&format!(
            "--- {} ---\n{}\n",
            p.display(),
            std::fs::read_to_string(&p).unwrap_or_default()
        ));
    }
    s
}

/// The job id after `prefix` in a submission's output.
fn job_id(text: &str, prefix: &str) -> String {
    text.lines()
        .find_map(|l| l.strip_prefix(prefix))
        .and_then(|rest| rest.split_whitespace().next())
        .unwrap_or_else(|| panic!("no `{prefix}` in {text}"))
        .to_string()
}

fn file_names(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

fn status_json(cluster: &Cluster, dir: &Path) -> serde_json::Value {
    let out = cluster
        .safecast()
        .args(["campaign", "status", "--json"])
        .arg(dir)
        .output()
        .unwrap();
    serde_json::from_str(assert_ok(&out).trim()).unwrap()
}

fn run(cmd: &mut Command) -> Output {
    cmd.stdin(Stdio::null()).output().unwrap()
}

#[test]
fn slurm_campaigns_match_local_runs_and_recover_a_failed_shard() {
    let t0 = Instant::now();
    let phase = |what: &str| {
        eprintln!(
            "slurm test: {what} after {:.1} s",
            t0.elapsed().as_secs_f64()
        )
    };
    let Some(cluster) = Cluster::start() else {
        return;
    };
    phase("cluster up");
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("c.toml");
    std::fs::write(&cfg, CONFIG).unwrap();

    // (1) The same campaign locally and through a 3-task job array.
    let local = tmp.path().join("local");
    assert_ok(&run(cluster
        .safecast()
        .arg("campaign")
        .arg(&cfg)
        .arg("--out")
        .arg(&local)
        .args(["--quiet", "--jobs", "2"])));
    phase("local campaign");
    let viaslurm = tmp.path().join("slurm");
    let submitted = assert_ok(&run(cluster
        .safecast()
        .arg("campaign")
        .arg(&cfg)
        .arg("--out")
        .arg(&viaslurm)
        .args(["--slurm", "--shards", "3"])));
    let array = job_id(&submitted, "submitted array job ");
    let finalize = job_id(&submitted, "submitted finalize job ");
    let states = cluster.wait_jobs(&[&array, &finalize], &viaslurm);
    phase("Slurm campaign");
    let expected: Vec<(String, String)> = [
        (finalize.clone(), "COMPLETED"),
        (format!("{array}_0"), "COMPLETED"),
        (format!("{array}_1"), "COMPLETED"),
        (format!("{array}_2"), "COMPLETED"),
    ]
    .into_iter()
    .map(|(a, b)| (a, b.to_string()))
    .collect();
    let mut sorted_expected = expected.clone();
    sorted_expected.sort();
    assert_eq!(states, sorted_expected, "{}", job_logs(&viaslurm));
    let logs = job_logs(&viaslurm);
    for shard in ["0/3", "1/3", "2/3"] {
        assert!(logs.contains(&format!("shard {shard} done")), "{logs}");
    }
    assert!(logs.contains("campaign done"), "{logs}");
    assert_eq!(
        file_names(&viaslurm.join("rollouts")),
        file_names(&local.join("rollouts"))
    );
    assert_eq!(file_names(&local.join("rollouts")).len(), 18);
    // The dataset is compared file by file (`manifest.json` is its index, plus the arrays).
    let dataset = file_names(&local.join("dataset"));
    assert!(dataset.contains("manifest.json"), "{dataset:?}");
    assert_eq!(file_names(&viaslurm.join("dataset")), dataset);
    let dataset = dataset.iter().map(|f| format!("dataset/{f}"));
    for f in [
        "rejection.jsonl".to_string(),
        "report/metrics.csv".to_string(),
    ]
    .into_iter()
    .chain(dataset)
    {
        assert_eq!(
            std::fs::read(viaslurm.join(&f)).unwrap(),
            std::fs::read(local.join(&f)).unwrap(),
            "{f} differs between the Slurm and the local run"
        );
    }
    let status = status_json(&cluster, &viaslurm);
    assert_eq!(status["status"]["total"]["done"], 18, "{status}");
    assert_eq!(status["finalized"], true);

    // (2) Per-shard policy servers; shard 1's fails to start the first time.
    let served = tmp.path().join("served.toml");
    std::fs::write(&served, SERVED).unwrap();
    let failing = tmp.path().join("failing");
    let marker = tmp.path().join("shard1-failed-once");
    let server_cmd = format!(
        "if [ \"$SLURM_ARRAY_TASK_ID\" = 1 ] && mkdir {} 2>/dev/null; then \
         echo 'no GPU on this node' >&2; exit 3; fi; \
         exec {} serve --policy scripted-noise --port {{port}}",
        marker.display(),
        env!("CARGO_BIN_EXE_safecast")
    );
    let submit = |extra: &[&str]| {
        let mut c = cluster.safecast();
        c.arg("campaign")
            .arg(&served)
            .arg("--out")
            .arg(&failing)
            .args(["--slurm", "--shards", "3", "--no-experiment"])
            .args(["--policy-server-cmd", &server_cmd])
            .args(["--policy-server-timeout", "60"])
            .args(extra);
        assert_ok(&run(&mut c))
    };
    let submitted = submit(&[]);
    let array = job_id(&submitted, "submitted array job ");
    let finalize = job_id(&submitted, "submitted finalize job ");
    let states = cluster.wait_jobs(&[&array, &finalize], &failing);
    phase("failing campaign");
    let state_of = |states: &[(String, String)], id: &str| {
        states
            .iter()
            .find(|(i, _)| i == id)
            .map(|(_, s)| s.clone())
            .unwrap_or_default()
    };
    let logs = job_logs(&failing);
    assert_eq!(state_of(&states, &format!("{array}_1")), "FAILED", "{logs}");
    assert_eq!(
        state_of(&states, &format!("{array}_0")),
        "COMPLETED",
        "{logs}"
    );
    assert_eq!(
        state_of(&states, &format!("{array}_2")),
        "COMPLETED",
        "{logs}"
    );
    assert_eq!(state_of(&states, &finalize), "CANCELLED", "{logs}");
    assert!(
        logs.contains("no GPU on this node") && logs.contains("exited"),
        "{logs}"
    );
    assert!(!failing.join("summary.json").exists() && !failing.join("dataset").exists());

    // Status names shard 1's jobs (plan positions 1 and 4 of 6) and the Slurm states.
    let status = status_json(&cluster, &failing);
    assert_eq!(status["status"]["total"]["done"], 4, "{status}");
    assert_eq!(status["status"]["total"]["missing"], 2, "{status}");
    assert_eq!(status["shards_to_run"], serde_json::json!([1]), "{status}");
    let pending: Vec<&serde_json::Value> = status["status"]["pending"]
        .as_array()
        .unwrap()
        .iter()
        .collect();
    assert!(pending.iter().all(|p| p["shard"] == 1), "{status}");
    assert_eq!(status["finalized"], false);
    let text = assert_ok(&run(cluster
        .safecast()
        .args(["campaign", "status"])
        .arg(&failing)));
    eprintln!("campaign status after the failed shard:\n{text}");
    assert!(text.contains("FAILED (NonZeroExitCode)"), "{text}");
    assert!(
        text.contains("CANCELLED DependencyNeverSatisfied"),
        "{text}"
    );
    for p in &pending {
        assert!(text.contains(p["stem"].as_str().unwrap()), "{text}");
    }
    assert!(text.contains("--array=1 "), "{text}");

    // Resubmitting only shard 1, then finalize, completes the campaign.
    let resubmitted = submit(&["--only-missing"]);
    assert!(resubmitted.contains("(shards 1 of 3)"), "{resubmitted}");
    let array = job_id(&resubmitted, "submitted array job ");
    let finalize = job_id(&resubmitted, "submitted finalize job ");
    let states = cluster.wait_jobs(&[&array, &finalize], &failing);
    phase("resubmitted shard and finalize");
    let logs = job_logs(&failing);
    assert_eq!(
        state_of(&states, &format!("{array}_1")),
        "COMPLETED",
        "{logs}"
    );
    assert_eq!(state_of(&states, &finalize), "COMPLETED", "{logs}");
    assert!(failing.join("summary.json").exists(), "{logs}");
    assert_eq!(file_names(&failing.join("rollouts")).len(), 6);
    let status = status_json(&cluster, &failing);
    assert_eq!(status["status"]["total"]["done"], 6, "{status}");

    // Every policy server the shards started is gone (finalize had nothing to run).
    let pids: Vec<&str> = logs
        .lines()
        .filter_map(|l| l.split_once("policy server: pid ").map(|(_, rest)| rest))
        .filter_map(|r| r.split_whitespace().next())
        .collect();
    assert_eq!(pids.len(), 3, "shards 0 and 2, then 1 again: {logs}");
    for pid in pids {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        let running = stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| !rest.trim_start().starts_with('Z'));
        assert!(!running, "policy server {pid} is still running");
    }
}

#[test]
fn dry_runs_write_the_scripts_and_bad_server_options_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("c.toml");
    std::fs::write(&cfg, SERVED).unwrap();
    let dir = tmp.path().join("run");
    let server = "safecast serve --policy scripted-noise --port {port}";
    let text = assert_ok(
        &common::safecast()
            .arg("campaign")
            .arg(&cfg)
            .arg("--out")
            .arg(&dir)
            .args(["--slurm", "--shards", "4", "--dry-run", "--no-experiment"])
            .args([
                "--sbatch-arg=--gres=gpu:1",
                "--sbatch-arg",
                "--time=01:00:00",
            ])
            .args(["--policy-server-cmd", server])
            .output()
            .unwrap(),
    );
    let array = std::fs::read_to_string(dir.join("slurm/array.sbatch")).unwrap();
    let finalize = std::fs::read_to_string(dir.join("slurm/finalize.sbatch")).unwrap();
    assert!(text.contains(&array) && text.contains(&finalize), "{text}");
    assert!(text.contains("would submit"), "{text}");
    assert!(array.contains("#SBATCH --array=0-3\n"), "{array}");
    assert!(
        array.contains("#SBATCH --gres=gpu:1\n#SBATCH --time=01:00:00\n"),
        "{array}"
    );
    assert!(
        array.contains(&format!("--policy-server-cmd '{server}'")),
        "{array}"
    );
    assert!(finalize.contains("--no-experiment") && !finalize.contains("--shard"));
    assert!(
        !dir.join("slurm/submissions.jsonl").exists(),
        "a dry run submits nothing"
    );
    for script in ["array.sbatch", "finalize.sbatch"] {
        let out = Command::new("bash")
            .arg("-n")
            .arg(dir.join("slurm").join(script))
            .output()
            .unwrap();
        assert_ok(&out);
    }

    // A placeholder on one side only is refused before anything runs.
    let refused = |extra: &[&str], config: &str| {
        let cfg = tmp.path().join("bad.toml");
        std::fs::write(&cfg, config).unwrap();
        let out = common::safecast()
            .arg("campaign")
            .arg(&cfg)
            .arg("--out")
            .arg(tmp.path().join("bad"))
            .args(extra)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2));
        std::fs::remove_dir_all(tmp.path().join("bad")).ok();
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = refused(&[], SERVED);
    assert!(
        err.contains("{port}") && err.contains("--policy-server-cmd"),
        "{err}"
    );
    let err = refused(&["--policy-server-cmd", "serve --port 8000"], SERVED);
    assert!(
        err.contains("serve --port 8000") && err.contains("{port}"),
        "{err}"
    );
    let err = refused(&["--policy-server-cmd", server], CONFIG);
    assert!(err.contains("`reference`"), "{err}");
    let err = refused(&["--slurm", "--shards", "0", "--dry-run"], CONFIG);
    assert!(err.contains("--shards"), "{err}");
}
