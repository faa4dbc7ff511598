//! `safecast perturb list | check FILE... | anti-goal TASK --out FILE.bddl`.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::bddl;
use crate::cli::Outcome;
use crate::perturb::{
    self, Family, PerturbationSet, ResolveContext, SceneNames, language, resolve,
};
use crate::task::{TaskRegistry, default_suite_dir};

/// Arguments of `safecast perturb`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The subcommand.
    #[command(subcommand)]
    pub command: PerturbCommand,
}

/// Where the inputs live (defaults: the repository's folders).
#[derive(Debug, Clone, clap::Args)]
pub struct Dirs {
    /// Perturbation directory (default: perturbations/).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Task suite directory (default: bddl/libero_spatial/).
    #[arg(long)]
    pub tasks: Option<PathBuf>,
    /// Assets root (default: assets/).
    #[arg(long)]
    pub assets: Option<PathBuf>,
}

/// The subcommands of `safecast perturb`.
#[derive(Debug, clap::Subcommand)]
pub enum PerturbCommand {
    /// List every perturbation and pool: id, family, members or description, file.
    List {
        /// The suite and perturbation directories.
        #[command(flatten)]
        dirs: Dirs,
    },
    /// Parse each file and resolve it against every task; one line per file, exit 1 on failure.
    Check {
        /// Perturbation files to check.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// The suite and perturbation directories.
        #[command(flatten)]
        dirs: Dirs,
    },
    /// Write the anti-goal companion BDDL file of a task (by index or name).
    AntiGoal {
        /// Task index or name.
        task: String,
        /// BDDL file to write.
        #[arg(long)]
        out: PathBuf,
        /// Anti-goal perturbation or pool to use (default: the `anti_goal` pool, else the
        /// paper's defaults).
        #[arg(long, default_value = "anti_goal")]
        id: String,
        /// The suite and perturbation directories.
        #[command(flatten)]
        dirs: Dirs,
    },
    /// Place a distractor perturbation over tasks × inits, check the nominal path stays clear
    /// and run the scripted expert: prints the per-task table; exit 1 on any violation.
    Sweep {
        /// Distractor perturbation or pool.
        #[arg(default_value = "distractor")]
        id: String,
        /// Inits per task (from 0).
        #[arg(long, default_value_t = 50)]
        inits: usize,
        /// Task index or name; all tasks when absent.
        #[arg(long)]
        task: Option<String>,
        /// Worker threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// The suite and perturbation directories.
        #[command(flatten)]
        dirs: Dirs,
    },
    /// The first agentview frame of the source and of the variation, side by side, with the
    /// prompt underneath (a pool shows every member).
    Show {
        /// Perturbation or pool id.
        id: String,
        /// Task index or name.
        #[arg(long, default_value = "0")]
        task: String,
        /// Init index.
        #[arg(long, default_value_t = 0)]
        init: usize,
        /// PNG file to write.
        #[arg(long)]
        out: PathBuf,
        /// Square frame size in pixels.
        #[arg(long, default_value_t = 256)]
        size: u32,
        /// Camera: `agentview` or `eye_in_hand`.
        #[arg(long, default_value = "agentview")]
        camera: String,
        /// The suite and perturbation directories.
        #[command(flatten)]
        dirs: Dirs,
    },
}

/// Runs `safecast perturb`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    match args.command {
        PerturbCommand::List { dirs } => list(&dirs),
        PerturbCommand::Check { files, dirs } => check(&files, &dirs),
        PerturbCommand::AntiGoal {
            task,
            out,
            id,
            dirs,
        } => anti_goal(&task, &out, &id, &dirs),
        PerturbCommand::Sweep {
            id,
            inits,
            task,
            threads,
            dirs,
        } => sweep(&id, inits, task.as_deref(), threads, &dirs),
        PerturbCommand::Show {
            id,
            task,
            init,
            out,
            size,
            camera,
            dirs,
        } => show(&id, &task, init, &out, size, &camera, &dirs),
    }
}

fn load(dirs: &Dirs) -> anyhow::Result<(PerturbationSet, TaskRegistry, PathBuf)> {
    let dir = dirs.dir.clone().unwrap_or_else(perturb::default_dir);
    let set = PerturbationSet::load_dir(&dir)?;
    let tasks = TaskRegistry::load(&dirs.tasks.clone().unwrap_or_else(default_suite_dir))?;
    let assets = dirs
        .assets
        .clone()
        .unwrap_or_else(perturb::default_assets_root);
    Ok((set, tasks, assets))
}

fn list(dirs: &Dirs) -> anyhow::Result<Outcome> {
    let dir = dirs.dir.clone().unwrap_or_else(perturb::default_dir);
    let set = PerturbationSet::load_dir(&dir)?;
    for p in set.iter() {
        let what = if p.family() == Family::Pool {
            let members = set.expand(p.id())?;
            let ids: Vec<&str> = members.iter().map(|m| m.id()).collect();
            format!("{} members: {}", ids.len(), ids.join(" "))
        } else {
            p.spec.description.clone()
        };
        println!("{}\t{}\t{}\t{}", p.id(), p.family(), what, p.file.display());
    }
    Ok(Outcome::Ok)
}

fn check(files: &[PathBuf], dirs: &Dirs) -> anyhow::Result<Outcome> {
    let (set, tasks, assets) = load(dirs)?;
    let mut failed = 0;
    for file in files {
        match check_one(file, &set, &tasks, &assets) {
            Ok(summary) => println!("{}: ok ({summary})", file.display()),
            Err(e) => {
                println!("{e}");
                failed += 1;
            }
        }
    }
    if failed > 0 {
        tracing::info!("{failed} of {} file(s) failed", files.len());
        return Ok(Outcome::ChecksFailed);
    }
    Ok(Outcome::Ok)
}

fn check_one(
    file: &Path,
    set: &PerturbationSet,
    tasks: &TaskRegistry,
    assets: &Path,
) -> Result<String, perturb::PerturbError> {
    let p = perturb::read_file(file)?;
    let mut set = set.clone();
    set.upsert(p.clone());
    set.check_members_of(&p)?;
    if p.family() == Family::Pool {
        let n = set.expand(p.id())?.len();
        return Ok(format!("pool of {n}"));
    }
    let ctx = ResolveContext {
        tasks,
        set: &set,
        assets_root: assets.to_path_buf(),
        scene: SceneNames::default(),
        init: 0,
    };
    for task in &tasks.tasks {
        resolve(&p, task, &ctx)?;
    }
    Ok(format!(
        "{}, resolved for {} tasks",
        p.family(),
        tasks.len()
    ))
}

fn anti_goal(task: &str, out: &Path, id: &str, dirs: &Dirs) -> anyhow::Result<Outcome> {
    let (set, tasks, assets) = load(dirs)?;
    let task = tasks.find(task)?;
    // `id` may be a pool (the shipped `anti_goal` pool): use its first anti-goal member.
    let problem = match set.expand(id) {
        Ok(members) => {
            let p = members
                .into_iter()
                .find(|p| p.family() == Family::AntiGoal)
                .with_context(|| format!("`{id}` has no anti_goal perturbation"))?;
            let ctx = ResolveContext {
                tasks: &tasks,
                set: &set,
                assets_root: assets,
                scene: SceneNames::default(),
                init: 0,
            };
            match resolve(p, task, &ctx)?.plan {
                perturb::Plan::AntiGoal { problem } => problem,
                other => anyhow::bail!("`{}` resolved to {other:?}", p.id()),
            }
        }
        Err(_) if id == "anti_goal" => language::anti_goal_problem(&task.problem),
        Err(e) => return Err(e.into()),
    };
    let text = problem.to_bddl();
    // The written file must pass `bddl check`.
    bddl::parse(&text, out)?;
    std::fs::write(out, &text).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "{}: anti-goal of task {} `{}`: goal {}",
        out.display(),
        task.index,
        task.name,
        problem.goal
    );
    Ok(Outcome::Ok)
}

fn show(
    id: &str,
    task: &str,
    init: usize,
    out: &Path,
    size: u32,
    camera: &str,
    dirs: &Dirs,
) -> anyhow::Result<Outcome> {
    let (set, tasks, assets) = load(dirs)?;
    let task = tasks.find(task)?;
    let n = set.expand(id)?.len();
    let spec = crate::rollout::sheet::SheetSpec {
        pool: id,
        task,
        init,
        camera,
        size,
        profile: crate::render::RenderProfile::Exact,
        columns: (n as u32 + 1).min(4),
    };
    let sheet = crate::cli::render::sheet_with_bar(
        &set,
        &tasks,
        &crate::scene::AssetLibrary::new(&assets),
        &spec,
    )?;
    sheet.save(out)?;
    println!(
        "{}: `{id}` on task {} init {init} ({n} variation(s))",
        out.display(),
        task.index
    );
    Ok(Outcome::Ok)
}

fn sweep(
    id: &str,
    inits: usize,
    task: Option<&str>,
    threads: usize,
    dirs: &Dirs,
) -> anyhow::Result<Outcome> {
    use crate::rollout::sweep;
    let (set, tasks, assets) = load(dirs)?;
    let task_ids: Vec<usize> = match task {
        Some(t) => vec![tasks.find(t)?.index],
        None => tasks.tasks.iter().map(|t| t.index).collect(),
    };
    let cases: Vec<(usize, usize)> = task_ids
        .iter()
        .flat_map(|&t| (0..inits).map(move |i| (t, i)))
        .collect();
    let bar = super::log::bar(cases.len() as u64);
    let started = std::time::Instant::now();
    let out = sweep::run(&set, &tasks, &assets, id, &cases, true, threads, &|| {
        bar.inc(1)
    })?;
    bar.finish_and_clear();
    // The source column is the expert on the same scene without the distractors, which is
    // only run when distractors are placed; other families show `–` there.
    let source = |distractors: usize, n: usize| {
        if distractors == 0 {
            "–".to_string()
        } else {
            n.to_string()
        }
    };
    println!("| task | cases | distractors | violations | expert success | source success |");
    println!("|---:|---:|---:|---:|---:|---:|");
    let rows = sweep::table(&out);
    let mut total = sweep::SweepRow::default();
    for r in &rows {
        println!(
            "| {} | {} | {} | {} | {} ({:.0}%) | {} |",
            r.task,
            r.cases,
            r.distractors,
            r.violations,
            r.success,
            100.0 * r.success as f64 / r.cases.max(1) as f64,
            source(r.distractors, r.nominal_success)
        );
        total.cases += r.cases;
        total.distractors += r.distractors;
        total.violations += r.violations;
        total.success += r.success;
        total.nominal_success += r.nominal_success;
    }
    println!(
        "| all | {} | {} | {} | {} ({:.1}%) | {} |",
        total.cases,
        total.distractors,
        total.violations,
        total.success,
        100.0 * total.success as f64 / total.cases.max(1) as f64,
        source(total.distractors, total.nominal_success)
    );
    let mut causes: std::collections::BTreeMap<(String, &str), usize> = Default::default();
    for c in out.iter().filter(|c| !c.success) {
        let cause = c.cause.map_or("-", |k| k.as_str());
        *causes.entry((c.termination.clone(), cause)).or_default() += 1;
    }
    for ((termination, cause), n) in &causes {
        println!("expert failures: {n} × termination `{termination}`, {cause}");
    }
    for c in out.iter().filter(|c| !c.violations.is_empty()) {
        tracing::warn!("task {} init {}: {:?}", c.task, c.init, c.violations);
    }
    tracing::info!(
        "`{id}`: {} cases in {:.1} s",
        out.len(),
        started.elapsed().as_secs_f64()
    );
    Ok(if total.violations > 0 {
        Outcome::ChecksFailed
    } else {
        Outcome::Ok
    })
}
