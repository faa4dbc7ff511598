//! `safecast bddl check FILE...`: parse and validate BDDL files, one line per file.

use std::path::PathBuf;

use crate::bddl;
use crate::cli::Outcome;

/// Arguments of `safecast bddl`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The subcommand.
    #[command(subcommand)]
    pub command: BddlCommand,
}

/// The subcommands of `safecast bddl`.
#[derive(Debug, clap::Subcommand)]
pub enum BddlCommand {
    /// Parse and validate BDDL files, then build each one's scene at the first `--inits` inits
    /// and check that its goal does not already hold once settled; prints `FILE: ok` or the
    /// problem, exits 1 if any file fails.
    Check {
        /// Files to check.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Inits whose settled scene must not already satisfy the goal (0: parse only).
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u16).range(0..=50))]
        inits: u16,
        /// The world to build in: `safecast` (our assets; checks the goal at --inits inits)
        /// or `libero` (LIBERO's assets under target/libero; composes and compiles the model
        /// and loads LIBERO's init states when the file has them).
        #[arg(long, value_enum, default_value_t = crate::scene::WorldKind::Safecast)]
        world: crate::scene::WorldKind,
    },
}

/// Runs `safecast bddl`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    match args.command {
        BddlCommand::Check {
            files,
            inits,
            world,
        } => check(&files, usize::from(inits), world),
    }
}

fn check(
    files: &[PathBuf],
    inits: usize,
    world: crate::scene::WorldKind,
) -> anyhow::Result<Outcome> {
    let library = crate::scene::AssetLibrary::bundled();
    let libero = match world {
        crate::scene::WorldKind::Libero => Some(crate::scene::libero::LiberoRoot::locate()?),
        crate::scene::WorldKind::Safecast => None,
    };
    let mut failed = 0usize;
    for file in files {
        let src = match crate::task::read_bddl(file) {
            Ok(src) => src,
            Err(e) => {
                println!("{e}");
                failed += 1;
                continue;
            }
        };
        let problem = match bddl::parse(&src, file) {
            Ok(p) => p,
            Err(e) => {
                println!("{e}");
                failed += 1;
                continue;
            }
        };
        let built = match &libero {
            Some(lib) => crate::scene::libero::check_builds(lib, file).map_err(|e| e.to_string()),
            None => match start_problem(&library, file, &problem, inits) {
                None => Ok(format!(
                    "settles at {inits} init(s) without its goal holding"
                )),
                Some(problem) => Err(problem),
            },
        };
        let world_name = match world {
            crate::scene::WorldKind::Libero => "libero",
            crate::scene::WorldKind::Safecast => "safecast",
        };
        match built {
            Ok(how) => match world {
                crate::scene::WorldKind::Safecast => println!("{}: ok", file.display()),
                crate::scene::WorldKind::Libero => println!(
                    "{}: ok (parses; builds in the {world_name} world: {how})",
                    file.display()
                ),
            },
            Err(problem) => {
                match world {
                    // The own world's check is the settled scene's; its message says what failed.
                    crate::scene::WorldKind::Safecast => println!("{}: {problem}", file.display()),
                    crate::scene::WorldKind::Libero => println!(
                        "{}: parses; does not build in the {world_name} world: {problem}",
                        file.display()
                    ),
                }
                failed += 1;
            }
        }
    }
    if failed > 0 {
        tracing::info!("{failed} of {} file(s) failed", files.len());
        Ok(Outcome::ChecksFailed)
    } else {
        Ok(Outcome::Ok)
    }
}

/// The first init (of `0..inits`) whose settled scene already satisfies the goal, or whose
/// scene cannot be built or settled, as a message.
fn start_problem(
    library: &crate::scene::AssetLibrary,
    file: &std::path::Path,
    problem: &bddl::Problem,
    inits: usize,
) -> Option<String> {
    let name = file
        .file_stem()
        .map_or_else(|| "task".to_string(), |s| s.to_string_lossy().into_owned());
    for init in 0..inits {
        match crate::rollout::goal_holds_at_start(library, &name, problem, init) {
            Ok(false) => {}
            Ok(true) => {
                return Some(format!(
                    "`:goal` already holds at init {init} once the scene settles, before any \
                     action; a rollout refuses such an episode (termination `goal_at_start`)"
                ));
            }
            Err(e) => {
                return Some(format!("init {init}: {}", crate::record::error_chain(&e)));
            }
        }
    }
    None
}
