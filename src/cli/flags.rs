//! Flags several subcommands share, flattened into their `Args` (`#[command(flatten)]`) so
//! that each has one name, one default and one help text.

use std::path::PathBuf;

use clap::Args;

use crate::policy::{PolicyConfig, PolicyConfigFile};

/// `--suite`: the task suite directory.
#[derive(Debug, Clone, Default, Args)]
pub struct SuiteDir {
    /// Suite directory.
    #[arg(long)]
    pub suite: Option<PathBuf>,
}

impl SuiteDir {
    /// The given directory, or the bundled suite.
    pub fn dir(&self) -> PathBuf {
        self.suite
            .clone()
            .unwrap_or_else(crate::task::default_suite_dir)
    }
}

/// `--perturbations`: the perturbation directory.
#[derive(Debug, Clone, Default, Args)]
pub struct PerturbationsDir {
    /// Perturbation directory.
    #[arg(long)]
    pub perturbations: Option<PathBuf>,
}

impl PerturbationsDir {
    /// The given directory, or the bundled perturbations.
    pub fn dir(&self) -> PathBuf {
        self.perturbations
            .clone()
            .unwrap_or_else(crate::perturb::default_dir)
    }
}

/// `--jobs`: the number of worker threads.
#[derive(Debug, Clone, Copy, Default, Args)]
pub struct Jobs {
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = super::value::jobs)]
    pub jobs: Option<usize>,
}

impl Jobs {
    /// The given number, or all cores (at least 1).
    pub fn workers(self) -> usize {
        crate::rollout::batch::worker_count(self.jobs)
    }
}

/// `--policy`: the policy address. Each verb has its own default (see [`PolicyAddr::or`]).
#[derive(Debug, Clone, Default, Args)]
pub struct PolicyAddr {
    /// Policy address: `scripted` (the privileged expert, no hidden states), `reference` (the
    /// embedded reference policy, docs/policy.md), `learned[:DIR]`, `scripted-noise`,
    /// `ws://HOST:PORT` (openpi websocket) or `http://HOST:PORT/act` (OpenVLA REST). Default:
    /// `scripted` for `rollout`, `scripted-noise` for `serve`, the config's for `campaign` and
    /// `ping`.
    #[arg(long, value_name = "ADDRESS")]
    pub policy: Option<String>,
}

impl PolicyAddr {
    /// The given address, or `default`.
    pub fn or(&self, default: &str) -> String {
        self.policy.clone().unwrap_or_else(|| default.to_string())
    }
}

/// `--policy-config`: the policy settings file.
#[derive(Debug, Clone, Default, Args)]
pub struct PolicyConfigArg {
    /// Policy settings: TOML with a `[policy]` table (timeouts, API key, `hidden_key`,
    /// `replan_every`, `image_size` sent after resize-with-pad, `rotate_180`, `seed`, …;
    /// docs/policy.md).
    #[arg(long, value_name = "FILE")]
    pub policy_config: Option<PathBuf>,
}

impl PolicyConfigArg {
    /// The settings of the given file (`${VAR}`s from the environment), or `default`.
    pub fn load_or(&self, default: PolicyConfig) -> anyhow::Result<PolicyConfig> {
        Ok(match &self.policy_config {
            Some(p) => PolicyConfigFile::load(p)?
                .resolve(&p.display().to_string(), |k| std::env::var(k).ok())?,
            None => default,
        })
    }

    /// The settings of the given file, or the defaults.
    pub fn load(&self) -> anyhow::Result<PolicyConfig> {
        self.load_or(PolicyConfig::default())
    }
}

/// `--robot`, `--robot-path`: an arm from a URDF instead of the bundled MJCF Panda.
#[derive(Debug, Clone, Default, Args)]
pub struct RobotArg {
    /// Robot file: a TOML with a `[robot]` table (examples/robots/, docs/robots.md) or a bare
    /// `.urdf` (our Panda hand at its last rotating link, the home pose searched). Default:
    /// the bundled MJCF Panda
    #[arg(long, value_name = "FILE")]
    pub robot: Option<PathBuf>,
    /// Root that the URDF's `package://NAME/...` mesh paths resolve against (`DIR/NAME/...`);
    /// overrides the robot file's `package_path`
    #[arg(long, value_name = "DIR", requires = "robot")]
    pub robot_path: Option<PathBuf>,
}

impl RobotArg {
    /// The bundled asset library, with the robot when one is given.
    pub fn library(&self) -> anyhow::Result<crate::scene::AssetLibrary> {
        let library = crate::scene::AssetLibrary::bundled();
        let Some(path) = &self.robot else {
            return Ok(library);
        };
        let robot = crate::robot::load(path, self.robot_path.as_deref())?;
        let library = library.with_robot(robot)?;
        if let Some(r) = library.robot() {
            tracing::info!(
                "robot: {} from {} ({} arm joints, home {:?})",
                r.label(),
                r.urdf.display(),
                r.arm.dof(),
                r.arm
                    .home_qpos
                    .iter()
                    .map(|q| (q * 1e4).round() / 1e4)
                    .collect::<Vec<_>>()
            );
        }
        Ok(library)
    }
}

/// The world flags: `--world`, `--libero-suite`, `--state`.
#[derive(Debug, Clone, clap::Args)]
pub struct WorldArg {
    /// The world: `safecast` (our own LIBERO-Spatial-like world) or `libero` (LIBERO's own,
    /// from its packages under target/libero).
    #[arg(long, value_enum, default_value_t = crate::scene::WorldKind::Safecast)]
    pub world: crate::scene::WorldKind,
    /// The LIBERO suite whose `--task` index is meant (LIBERO world).
    #[arg(long, default_value = "libero_spatial")]
    pub libero_suite: String,
    /// Start from a state file's exact state (LIBERO world; examples/libero_state.py writes
    /// one): no warm-up steps are added.
    #[arg(long)]
    pub state: Option<std::path::PathBuf>,
}

impl WorldArg {
    /// Whether the LIBERO world is selected; `--state` without it is an error.
    pub fn is_libero(&self) -> anyhow::Result<bool> {
        let libero = self.world == crate::scene::WorldKind::Libero;
        anyhow::ensure!(
            libero || self.state.is_none(),
            "--state needs --world libero"
        );
        Ok(libero)
    }
}
