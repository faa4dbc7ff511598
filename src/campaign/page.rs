//! A campaign's web page, `DIR/report/index.html` (`safecast report DIR`, and the end of every
//! campaign): the run, success by stage, family and level, contrast-set acceptance, the
//! experiment's tables and plots, the per-shift alarm table and a gallery of episodes
//! ([`show`]). It reads only the directory; whatever is missing is listed at the top of the
//! page and in [`PageReport::missing`], never a broken page.
//!
//! Tables (`report/*.md`, `detector_eval.md`) and plots (every `report/*.png`) are shown as
//! the experiment wrote them, so new rows, tables and plots appear without changes here.

#![warn(missing_docs)]

pub mod show;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::{CampaignConfig, Resolved, RunContext, RunPlan, Stage};
use crate::policy::PolicyConfig;
use crate::record::{Label, RolloutMeta};
use crate::report::html::{self, RateCell, Section, escape};
use crate::scene::AssetLibrary;

pub use show::{DEFAULT_MAX_CLIPS, PageOptions};

/// Page errors: the page could not be written at all.
#[derive(Debug, thiserror::Error)]
pub enum PageError {
    /// The directory does not exist or is not a directory.
    #[error("{path}: not a directory")]
    NotADirectory {
        /// The path given.
        path: PathBuf,
    },
    /// `index.html` exists and another program wrote it.
    #[error("{path} exists and was not written by `safecast report`; move it away first")]
    NotOurs {
        /// The file.
        path: PathBuf,
    },
    /// Reading or writing a file failed.
    #[error("{what} {path}: {source}")]
    Io {
        /// `writing`, `creating`, …
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A video could not be made.
    #[error("{path}: {detail}")]
    Video {
        /// The rollout or output file.
        path: PathBuf,
        /// What went wrong.
        detail: String,
    },
}

fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> PageError {
    let path = path.to_path_buf();
    move |source| PageError::Io { what, path, source }
}

/// What the page is made from.
#[derive(Debug, Clone)]
pub struct PageInputs<'a> {
    /// The campaign directory.
    pub dir: &'a Path,
    /// The scene assets (for replays).
    pub library: &'a AssetLibrary,
    /// The suite `campaign.toml` is resolved against.
    pub suite_dir: PathBuf,
    /// The perturbations it is resolved against.
    pub perturbations_dir: PathBuf,
    /// The policy settings replays run with (the campaign's `--policy-config`).
    pub policy_cfg: PolicyConfig,
    /// The campaign, when the caller has it resolved already.
    pub campaign: Option<Resolved>,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct PageReport {
    /// `DIR/report/index.html`.
    pub index: PathBuf,
    /// What the page says is missing (empty: nothing).
    pub missing: Vec<String>,
    /// Clips in the gallery.
    pub clips: usize,
    /// Every replay's comparison with its record.
    pub checks: Vec<super::replay::ReplayCheck>,
    /// The page and everything it shows, bytes.
    pub bytes: u64,
    /// Wall time, seconds.
    pub secs: f64,
}

/// One record's stem, stage and metadata.
#[derive(Debug, Clone)]
pub struct Entry {
    /// File stem.
    pub stem: String,
    /// Stage, from the stem's prefix.
    pub stage: Option<Stage>,
    /// The metadata.
    pub meta: RolloutMeta,
}

impl Entry {
    /// The condition (`source` when the record predates conditions and has no perturbation).
    pub fn condition(&self) -> String {
        if !self.meta.condition.is_empty() {
            return self.meta.condition.clone();
        }
        if self.meta.perturbation_ids.is_empty() {
            "source".to_string()
        } else {
            self.meta.perturbation_ids.join("+")
        }
    }
}

const STAGES: [Stage; 4] = [Stage::SrcTrain, Stage::SrcCal, Stage::Contrast, Stage::Eval];

fn stage_of(stem: &str) -> Option<Stage> {
    let prefix = stem.split("__").next()?;
    STAGES.into_iter().find(|s| s.as_str() == prefix)
}

/// Family and level of a condition: `camera/camera_l3` → (`camera`, 3),
/// `lighting/warm_dim+language/passive` → (`lighting+language`, none), `source` → (`source`, none).
pub fn family_level(condition: &str) -> (String, Option<u32>) {
    let level_of = |id: &str| {
        id.rsplit_once("_l")
            .and_then(|(_, n)| n.parse::<u32>().ok())
    };
    if condition != "source" && !condition.contains('/') {
        // A bare perturbation id: a record aborted before its perturbation was applied.
        return match (condition.rsplit_once("_l"), level_of(condition)) {
            (Some((family, _)), Some(l)) => (family.to_string(), Some(l)),
            _ => (condition.to_string(), None),
        };
    }
    let parts: Vec<&str> = condition.split('+').collect();
    let family = parts
        .iter()
        .map(|p| p.split('/').next().unwrap_or(p))
        .collect::<Vec<_>>()
        .join("+");
    let level = match parts.as_slice() {
        [one] => one.rsplit('/').next().and_then(level_of),
        _ => None,
    };
    (family, level)
}

/// Reads every finished record's metadata in `rollouts/`, sorted by stem.
fn read_entries(dir: &Path, notes: &mut Vec<String>) -> Vec<Entry> {
    let rollouts = super::run::rollouts_dir(dir);
    let files = match crate::record::list_rollouts(&rollouts) {
        Ok(f) => f,
        Err(e) => {
            notes.push(format!("no records: {e}"));
            return Vec::new();
        }
    };
    let mut out = Vec::new();
    for path in files {
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        match crate::record::meta::read_meta(&path) {
            Ok(meta) => out.push(Entry {
                stage: stage_of(&stem),
                stem,
                meta,
            }),
            Err(e) => notes.push(format!("unreadable record: {e}")),
        }
    }
    out
}

/// The campaign of the directory: the one given, else `campaign.toml` resolved.
fn load_campaign(inputs: &PageInputs<'_>, notes: &mut Vec<String>) -> Option<Resolved> {
    if let Some(c) = &inputs.campaign {
        return Some(c.clone());
    }
    let path = inputs.dir.join("campaign.toml");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(_) => {
            notes.push(format!(
                "not a campaign directory: {} is missing (`safecast campaign --out DIR` writes it)",
                path.display()
            ));
            return None;
        }
    };
    let cfg: CampaignConfig = match toml::from_str(&text) {
        Ok(c) => c,
        Err(e) => {
            notes.push(format!("{}: {e}", path.display()));
            return None;
        }
    };
    match Resolved::new(
        cfg,
        inputs.suite_dir.clone(),
        inputs.perturbations_dir.clone(),
    ) {
        Ok(r) => Some(r),
        Err(e) => {
            notes.push(format!("{}: cannot be planned: {e}", path.display()));
            None
        }
    }
}

/// Writes `DIR/report/index.html` and its clips (`DIR/report/gallery/`).
pub fn write_page(inputs: &PageInputs<'_>, opts: &PageOptions) -> Result<PageReport, PageError> {
    let started = Instant::now();
    let dir = inputs.dir;
    if !dir.is_dir() {
        return Err(PageError::NotADirectory {
            path: dir.to_path_buf(),
        });
    }
    let report_dir = dir.join("report");
    let index = report_dir.join("index.html");
    if let Ok(old) = std::fs::read_to_string(&index)
        && !old.contains(html::GENERATOR)
    {
        return Err(PageError::NotOurs { path: index });
    }
    std::fs::create_dir_all(&report_dir).map_err(io("creating", &report_dir))?;
    let mut notes = Vec::new();
    let campaign = load_campaign(inputs, &mut notes);
    let entries = read_entries(dir, &mut notes);
    if let Some(c) = &campaign {
        missing_records(c, &entries, &mut notes);
    }
    let summary: Option<serde_json::Value> = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    if campaign.is_some() && summary.is_none() {
        notes.push(format!(
            "{}: missing; the campaign has not finished (run `safecast campaign` on it again)",
            dir.join("summary.json").display()
        ));
    }
    let gallery = show::gallery(inputs, campaign.as_ref(), &entries, opts, &mut notes)?;
    let secs_so_far = started.elapsed().as_secs_f64();
    let sections = vec![
        run_section(
            dir,
            campaign.as_ref(),
            &entries,
            summary.as_ref(),
            secs_so_far,
        ),
        success_section(&entries),
        contrast_section(dir, &entries, &mut notes),
        experiment_section(&report_dir, &mut notes),
        alarms_section(dir, &mut notes),
        gallery.section,
    ];
    let subtitle = campaign.as_ref().map_or_else(
        || dir.display().to_string(),
        |c| format!("{} · policy {}", dir.display(), c.cfg.policy),
    );
    let text = html::page("safecast campaign report", &subtitle, &notes, &sections);
    let tmp = report_dir.join(".index.html.tmp");
    std::fs::write(&tmp, &text).map_err(io("writing", &tmp))?;
    std::fs::rename(&tmp, &index).map_err(io("writing", &index))?;
    let bytes = text.len() as u64 + gallery.bytes + png_bytes(&report_dir);
    Ok(PageReport {
        index,
        missing: notes,
        clips: gallery.clips,
        checks: gallery.checks,
        bytes,
        secs: started.elapsed().as_secs_f64(),
    })
}

/// Notes on planned records that are not in `rollouts/`, per stage.
fn missing_records(c: &Resolved, entries: &[Entry], notes: &mut Vec<String>) {
    let have: std::collections::BTreeSet<&str> = entries.iter().map(|e| e.stem.as_str()).collect();
    for stage in STAGES {
        let planned: Vec<&super::Job> = c.jobs.iter().filter(|j| j.stage == stage).collect();
        let absent = planned
            .iter()
            .filter(|j| !have.contains(j.stem().as_str()))
            .count();
        if stage == Stage::Eval && absent == planned.len() {
            notes.push(format!(
                "no evaluation stage: none of the {} planned evaluation records is in rollouts/",
                planned.len()
            ));
        } else if absent > 0 {
            notes.push(format!(
                "{absent} of {} planned {} records are not in rollouts/ yet",
                planned.len(),
                stage.as_str()
            ));
        }
    }
}

fn png_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

fn pre(text: &str) -> String {
    format!("<pre>{}</pre>", escape(text))
}

fn json_pre(v: &serde_json::Value) -> String {
    pre(&serde_json::to_string_pretty(v).unwrap_or_default())
}

/// The run: where, what, which policy (and its card), seeds, counts and wall times.
fn run_section(
    dir: &Path,
    campaign: Option<&Resolved>,
    entries: &[Entry],
    summary: Option<&serde_json::Value>,
    page_secs: f64,
) -> Section {
    let mut facts: Vec<(&str, String)> = vec![("directory", escape(&dir.display().to_string()))];
    if let Some(c) = campaign {
        let cfg = &c.cfg;
        facts.push(("policy", format!("<code>{}</code>", escape(&cfg.policy))));
        facts.push(("tasks", escape(&cfg.tasks)));
        facts.push(("experiment seeds", cfg.seeds.to_string()));
        facts.push(("image size", format!("{} px", cfg.image_size)));
        facts.push(("planned rollouts", c.jobs.len().to_string()));
    }
    facts.push(("records", entries.len().to_string()));
    let mut times: Vec<(&str, String)> = Vec::new();
    let secs = summary.and_then(|s| s.get("stage_secs"));
    for stage in ["rollouts", "records", "rejection", "dataset", "experiment"] {
        if let Some(v) = secs.and_then(|s| s.get(stage)).and_then(|v| v.as_f64()) {
            times.push((stage, format!("{v:.1} s")));
        }
    }
    if let Some(train) = summary
        .and_then(|s| s.get("train_secs"))
        .and_then(|v| v.as_f64())
    {
        times.push(("probe training (experiment)", format!("{train:.1} s")));
    }
    for stage in STAGES {
        let of: Vec<&Entry> = entries.iter().filter(|e| e.stage == Some(stage)).collect();
        if of.is_empty() {
            continue;
        }
        let wall: f64 = of.iter().map(|e| e.meta.timings.wall_secs).sum();
        let inferences: u64 = of.iter().map(|e| e.meta.timings.inferences as u64).sum();
        times.push((
            stage.as_str(),
            format!(
                "{wall:.1} s summed over {} episodes ({inferences} inferences)",
                of.len()
            ),
        ));
    }
    times.push(("this page", format!("{page_secs:.1} s before writing it")));
    let mut b = format!(
        "<div class=\"cols\"><div><h3>Campaign</h3>{}</div><div><h3>Wall times</h3>{}</div></div>",
        html::kv_table(&facts),
        html::kv_table(&times)
    );
    if let Some(first) = entries.first() {
        let m = &first.meta.policy_metadata;
        let _ = write!(
            b,
            "<h3>Policy</h3><p>Address <code>{}</code>.</p>{}<details><summary>policy metadata (first record)</summary>{}</details>",
            escape(&first.meta.policy_address),
            card_html(m),
            json_pre(m)
        );
    }
    if let Some(c) = campaign {
        let toml = toml::to_string(&c.cfg).unwrap_or_default();
        let _ = write!(
            b,
            "<details><summary>campaign.toml</summary>{}</details>",
            pre(&toml)
        );
    }
    if let Some(s) = summary {
        let _ = write!(
            b,
            "<details><summary>summary.json</summary>{}</details>",
            json_pre(s)
        );
    }
    Section {
        id: "run",
        title: "The run".into(),
        body: b,
    }
}

/// The learned policy's card, from the weights directory its metadata names.
fn card_html(meta: &serde_json::Value) -> String {
    let Some(weights) = meta.get("weights").and_then(|w| w.as_str()) else {
        return "<p>No card: only the learned policy's weights carry one.</p>".into();
    };
    // The shipped weights are named relative to the repository: read them from there when
    // this directory is elsewhere.
    let named = Path::new(weights).join(crate::policy::learned::CARD_FILE);
    let mut path = named.clone();
    if !path.is_file() && weights.starts_with("models/") {
        path = crate::policy::learned::shipped(weights).join(crate::policy::learned::CARD_FILE);
    }
    let card: Option<serde_json::Value> = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let Some(card) = card else {
        return format!(
            "<p class=\"bad\">The policy's card {} is not readable here.</p>",
            escape(&path.display().to_string())
        );
    };
    let keys = [
        "format",
        "parameters",
        "hidden_layer",
        "train_samples",
        "val_samples",
        "final_train_loss",
        "final_val_loss",
        "wall_secs",
        "evaluation",
    ];
    let rows: Vec<(&str, String)> = keys
        .iter()
        .filter_map(|k| card.get(*k).map(|v| (*k, v)))
        .map(|(k, v)| {
            let v = match v {
                serde_json::Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            (k, escape(&v))
        })
        .collect();
    format!(
        "<p>Card <code>{}</code>:</p>{}<details><summary>the whole card</summary>{}</details>",
        escape(&named.display().to_string()),
        html::kv_table(&rows),
        json_pre(&card)
    )
}

/// Success rate per stage as heat maps: family × level.
fn success_section(entries: &[Entry]) -> Section {
    let mut b = String::from(
        "<p>Success rate of the labelled episodes (success over success and failure; aborted and \
         stopped ones are in no rate), per stage, by perturbation family and level.</p>",
    );
    if entries.is_empty() {
        b.push_str("<p class=\"bad\">No records.</p>");
    }
    b.push_str("<div class=\"cols\">");
    for stage in STAGES {
        let mut cells: BTreeMap<(String, Option<u32>), RateCell> = BTreeMap::new();
        for e in entries.iter().filter(|e| e.stage == Some(stage)) {
            let c = cells.entry(family_level(&e.condition())).or_default();
            match e.meta.label {
                Label::Success => c.success += 1,
                Label::Failure => c.failure += 1,
                Label::Aborted | Label::Stopped => c.other += 1,
            }
        }
        if cells.is_empty() {
            continue;
        }
        let mut families: Vec<String> = cells.keys().map(|(f, _)| f.clone()).collect();
        families.dedup();
        let mut levels: Vec<Option<u32>> = cells.keys().map(|(_, l)| *l).collect();
        levels.sort();
        levels.dedup();
        let cols: Vec<String> = levels
            .iter()
            .map(|l| l.map_or("no level".to_string(), |l| format!("level {l}")))
            .collect();
        let all = cells.values().fold(RateCell::default(), |mut a, c| {
            a.success += c.success;
            a.failure += c.failure;
            a.other += c.other;
            a
        });
        let _ = write!(
            b,
            "<div><h3>{}: {} episodes, success rate {}</h3>",
            stage.as_str(),
            all.success + all.failure + all.other,
            crate::report::pct(all.rate())
        );
        b.push_str(&html::heatmap("family", &families, &cols, &|r, c| {
            cells.get(&(families[r].clone(), levels[c])).copied()
        }));
        b.push_str("</div>");
    }
    b.push_str("</div>");
    Section {
        id: "success",
        title: "Success by stage, family and level".into(),
        body: b,
    }
}

/// Contrast candidates per family: offered, too close, over budget, accepted.
fn contrast_section(dir: &Path, entries: &[Entry], notes: &mut Vec<String>) -> Section {
    let path = dir.join("rejection.jsonl");
    let mut b = String::from(
        "<p>Active rejection of the contrast candidates (<code>rejection.jsonl</code>): a \
         candidate is accepted while its pool is below budget and it is at least τ from every \
         accepted path. Aborted and stopped candidates are never offered.</p>",
    );
    let condition: BTreeMap<&str, String> = entries
        .iter()
        .map(|e| (e.stem.as_str(), e.condition()))
        .collect();
    #[derive(Default)]
    struct Row {
        candidates: usize,
        too_close: usize,
        pool_full: usize,
        cs_train: usize,
        cs_cal: usize,
        not_offered: usize,
    }
    let mut by: BTreeMap<String, Row> = BTreeMap::new();
    for e in entries.iter().filter(|e| e.stage == Some(Stage::Contrast)) {
        if !matches!(e.meta.label, Label::Success | Label::Failure) {
            by.entry(family_level(&e.condition()).0)
                .or_default()
                .not_offered += 1;
        }
    }
    match std::fs::read_to_string(&path) {
        Err(_) => {
            notes.push(format!(
                "{}: missing; contrast acceptance is not shown (rejection runs once every rollout is in)",
                path.display()
            ));
        }
        Ok(text) => {
            for (k, line) in text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
            {
                let v: serde_json::Value = match serde_json::from_str(line) {
                    Ok(v) => v,
                    Err(e) => {
                        notes.push(format!("{}:{}: {e}", path.display(), k + 1));
                        continue;
                    }
                };
                let s = |key: &str| v.get(key).and_then(|x| x.as_str()).unwrap_or("");
                let fam = condition
                    .get(s("stem"))
                    .map(|c| family_level(c).0)
                    .unwrap_or_else(|| s("perturbation").to_string());
                let row = by.entry(fam).or_default();
                row.candidates += 1;
                match (s("decision"), s("split")) {
                    ("too_close", _) => row.too_close += 1,
                    ("pool_full", _) => row.pool_full += 1,
                    ("accepted", "cs_cal") => row.cs_cal += 1,
                    ("accepted", _) => row.cs_train += 1,
                    _ => {}
                }
            }
        }
    }
    let rows: Vec<Vec<String>> = by
        .iter()
        .map(|(f, r)| {
            vec![
                escape(f),
                r.candidates.to_string(),
                r.too_close.to_string(),
                r.pool_full.to_string(),
                format!(
                    "{} ({} cs_train, {} cs_cal)",
                    r.cs_train + r.cs_cal,
                    r.cs_train,
                    r.cs_cal
                ),
                r.not_offered.to_string(),
            ]
        })
        .collect();
    if rows.is_empty() {
        b.push_str("<p class=\"bad\">No contrast candidates.</p>");
    } else {
        b.push_str(&html::table(
            &[
                "family",
                "candidates",
                "too close",
                "over budget",
                "accepted",
                "not offered (aborted, stopped)",
            ],
            &rows,
        ));
    }
    Section {
        id: "contrast",
        title: "Contrast-set acceptance".into(),
        body: b,
    }
}

/// `report/summary.md` (Table 1), every `report/*.png`, and the other tables folded.
fn experiment_section(report_dir: &Path, notes: &mut Vec<String>) -> Section {
    let mut b = String::new();
    match std::fs::read_to_string(report_dir.join("summary.md")) {
        Ok(md) => {
            b.push_str("<h3>Table 1</h3>");
            b.push_str(&html::markdown(&md));
        }
        Err(_) => notes.push(format!(
            "{}: missing; the experiment has not run (`--no-experiment`, or the campaign has not finished)",
            report_dir.join("summary.md").display()
        )),
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(report_dir)
        .map(|rd| rd.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    files.sort();
    let pngs: Vec<&PathBuf> = files
        .iter()
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    if !pngs.is_empty() {
        b.push_str("<h3>Plots</h3><div class=\"figs\">");
        for p in pngs {
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let stem = name.trim_end_matches(".png");
            let mut links = String::new();
            for ext in ["csv", "svg"] {
                if p.with_extension(ext).exists() {
                    let _ = write!(
                        links,
                        " · <a href=\"{0}.{ext}\">{0}.{ext}</a>",
                        escape(stem)
                    );
                }
            }
            let _ = write!(
                b,
                "<figure><img src=\"{0}\" alt=\"{1}\"><figcaption>{1}{links}</figcaption></figure>",
                escape(&name),
                escape(stem)
            );
        }
        b.push_str("</div>");
    }
    for p in files
        .iter()
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
    {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if name == "summary.md" {
            continue;
        }
        if let Ok(md) = std::fs::read_to_string(p) {
            let _ = write!(
                b,
                "<details><summary>{}</summary>{}</details>",
                escape(&name),
                html::markdown(&md)
            );
        }
    }
    if b.is_empty() {
        b.push_str("<p class=\"bad\">No experiment results in report/.</p>");
    }
    Section {
        id: "experiment",
        title: "Detectors: Table 1 and plots".into(),
        body: b,
    }
}

/// `detector_eval.md`: alarms per evaluation shift.
fn alarms_section(dir: &Path, notes: &mut Vec<String>) -> Section {
    let path = dir.join("detector_eval.md");
    let body = match std::fs::read_to_string(&path) {
        Ok(md) => html::markdown(&md),
        Err(_) => {
            notes.push(format!(
                "{}: missing; the saved detector was not evaluated (no experiment)",
                path.display()
            ));
            "<p class=\"bad\">No per-shift alarm table.</p>".into()
        }
    };
    Section {
        id: "alarms",
        title: "Alarms per shift".into(),
        body,
    }
}

/// Writes the page at the end of a campaign run when `plan.page` says so; a failure is a
/// status line, not an error (the campaign's results are all written by then).
pub fn after_campaign(plan: &RunPlan, ctx: &RunContext<'_>, reporter: &mut dyn super::Reporter) {
    if !plan.page {
        return;
    }
    let inputs = PageInputs {
        dir: ctx.out,
        library: ctx.library,
        suite_dir: plan.campaign.suite_dir.clone(),
        perturbations_dir: plan.campaign.perturbations_dir.clone(),
        policy_cfg: plan.policy_cfg.clone(),
        campaign: Some(plan.campaign.clone()),
    };
    let opts = PageOptions {
        workers: plan.workers,
        ..PageOptions::default()
    };
    match write_page(&inputs, &opts) {
        Ok(r) => reporter.message(&r.text()),
        Err(e) => reporter.message(&format!("report page: not written: {e}")),
    }
}

impl PageReport {
    /// Status lines: where the page is, its size, the replays and what is missing.
    pub fn text(&self) -> String {
        let matched = self.checks.iter().filter(|c| c.matches()).count();
        let mut s = format!(
            "report page: {} ({} clips, {:.1} MB with its assets, {:.1} s)",
            self.index.display(),
            self.clips,
            self.bytes as f64 / 1e6,
            self.secs
        );
        if !self.checks.is_empty() {
            let _ = write!(
                s,
                "\nreplays: {matched} of {} match their records (label, steps, end-effector path bit for bit)",
                self.checks.len()
            );
            for c in self.checks.iter().filter(|c| !c.matches()) {
                let _ = write!(s, "\n  {}", c.text());
            }
        }
        for m in &self.missing {
            let _ = write!(s, "\nmissing: {m}");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn family_and_level_of_conditions() {
        assert_eq!(family_level("camera/camera_l3"), ("camera".into(), Some(3)));
        assert_eq!(
            family_level("sensor_noise/sensor_noise_fog_l5"),
            ("sensor_noise".into(), Some(5))
        );
        assert_eq!(family_level("lighting/warm_dim"), ("lighting".into(), None));
        assert_eq!(
            family_level("lighting/warm_dim+language/passive"),
            ("lighting+language".into(), None)
        );
        assert_eq!(family_level("source"), ("source".into(), None));
        assert_eq!(family_level("layout_l4"), ("layout".into(), Some(4)));
        assert_eq!(family_level("warm_dim"), ("warm_dim".into(), None));
        assert_eq!(stage_of("eval__t00__i40__source"), Some(Stage::Eval));
        assert_eq!(stage_of("src_cal__t01__i10__source"), Some(Stage::SrcCal));
        assert_eq!(stage_of("t0_01_abc"), None);
    }
}
