//! The gallery section: picks the episodes ([`crate::campaign::gallery::pick`]), gets their
//! frames (recorded, or replayed and checked), writes one clip per episode into
//! `report/gallery/` on `workers` threads, and lays out the cards.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use super::{Entry, PageError, PageInputs};
use crate::campaign::gallery::{CameraChoice, Kind, Pick, Shown, moments, pick, write_clip};
use crate::campaign::replay::{ReplayCheck, not_replayable, replay_each, scratch_dir};
use crate::campaign::{Job, Resolved, Stage};
use crate::detector::Detector;
use crate::record::RolloutRecord;
use crate::report::html::{Section, escape};
use crate::report::video::{Layout, encode_png, score_strip};

/// The gallery's default clip budget: about 50 s of replays on 2 cores (`docs/report.md`).
pub const DEFAULT_MAX_CLIPS: usize = 48;

/// How the gallery is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PageOptions {
    /// Episodes of each kind (caught, missed, false alarm) per family.
    pub per_kind: usize,
    /// Most clips in the gallery (0: no limit); one of every family and kind comes first.
    pub max_clips: usize,
    /// The clips' layout.
    pub layout: Layout,
    /// Which cameras the clips show.
    pub cameras: CameraChoice,
    /// Threads for replays and encoding.
    pub workers: usize,
}

impl Default for PageOptions {
    fn default() -> Self {
        Self {
            per_kind: 2,
            max_clips: DEFAULT_MAX_CLIPS,
            layout: Layout::default(),
            cameras: CameraChoice::Both,
            workers: crate::rollout::batch::worker_count(None),
        }
    }
}

/// The gallery section and what went into it.
#[derive(Debug, Clone)]
pub struct Gallery {
    /// The section.
    pub section: Section,
    /// Clips written.
    pub clips: usize,
    /// Bytes of the clips and strips.
    pub bytes: u64,
    /// Every replay's comparison with its record.
    pub checks: Vec<ReplayCheck>,
}

const LEGEND: &str = "<p class=\"legend\">Each clip shows the episode's cameras at every policy \
    inference (agentview left, wrist right) and, under them, the saved detector's score \
    <span style=\"background:#1f5ab4\"></span>score (faint: still to come) \
    <span style=\"background:#eb7814\"></span>band δ<sub>t</sub> \
    <span style=\"background:#d21e1e\"></span>first alarm within the detector's horizon (shaded \
    after; grey past the horizon, which the detector does not read) and a dotted cursor at the \
    frame's inference. Frames are re-simulated in-process from the record's task, init, \
    perturbation and policy, and the replay is checked against the record.</p>";

fn empty(body: String) -> Gallery {
    Gallery {
        section: Section {
            id: "gallery",
            title: "Gallery".into(),
            body,
        },
        clips: 0,
        bytes: 0,
        checks: Vec::new(),
    }
}

/// Builds the gallery of the campaign in `inputs.dir`.
pub fn gallery(
    inputs: &PageInputs<'_>,
    campaign: Option<&Resolved>,
    entries: &[Entry],
    opts: &PageOptions,
    notes: &mut Vec<String>,
) -> Result<Gallery, PageError> {
    let dir = inputs.dir;
    let evals: Vec<&Entry> = entries
        .iter()
        .filter(|e| e.stage == Some(Stage::Eval))
        .collect();
    if evals.is_empty() {
        return Ok(empty(
            "<p class=\"bad\">No evaluation rollouts, so no gallery.</p>".into(),
        ));
    }
    let det_dir = dir.join("detector");
    let det = match Detector::load(&det_dir) {
        Ok(d) => d,
        Err(e) => {
            notes.push(format!(
                "no gallery: the campaign's saved detector does not load ({e}); the experiment writes it"
            ));
            return Ok(empty(format!(
                "<p class=\"bad\">No detector in {}, so no gallery.</p>",
                escape(&det_dir.display().to_string())
            )));
        }
    };
    let rollouts = crate::campaign::run::rollouts_dir(dir);
    let records = evals.iter().filter_map(|e| {
        let path = rollouts.join(format!("{}.mcap", e.stem));
        crate::record::read_rollout(&path)
            .map_err(|err| tracing::warn!("{err}"))
            .ok()
    });
    let (picks, pick_notes) = pick(&det, records, opts.per_kind, opts.max_clips);
    notes.extend(pick_notes);
    let gallery_dir = dir.join("report").join("gallery");
    clear_clips(&gallery_dir)?;
    let why_no_replay = match campaign {
        None => Some("not a campaign directory, so nothing can be replayed".to_string()),
        Some(c) => not_replayable(&c.cfg.policy),
    };
    let shown = show_all(
        inputs,
        campaign,
        &picks.picks,
        &gallery_dir,
        opts,
        why_no_replay.as_deref(),
    );
    let missing_frames = shown.iter().filter(|s| s.clip.is_none()).count();
    if missing_frames > 0 {
        let why = shown
            .iter()
            .find_map(|s| s.missing.clone())
            .unwrap_or_default();
        notes.push(format!(
            "frames of {missing_frames} of {} gallery episodes are missing ({why}); their cards show the score strip only",
            shown.len()
        ));
    }
    let differ = shown
        .iter()
        .filter(|s| s.check.as_ref().is_some_and(|c| !c.matches()))
        .count();
    if differ > 0 {
        notes.push(format!(
            "{differ} replayed episodes differ from their records (see their cards)"
        ));
    }
    let body = cards(dir, &shown, &picks.available);
    Ok(Gallery {
        section: Section {
            id: "gallery",
            title: "Gallery".into(),
            body,
        },
        clips: shown.iter().filter(|s| s.clip.is_some()).count(),
        bytes: shown.iter().map(|s| s.bytes).sum(),
        checks: shown.iter().filter_map(|s| s.check.clone()).collect(),
    })
}

/// Removes the clips of an earlier page (the directory holds nothing else).
fn clear_clips(gallery_dir: &Path) -> Result<(), PageError> {
    let Ok(rd) = std::fs::read_dir(gallery_dir) else {
        return Ok(());
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "png") {
            std::fs::remove_file(&p).map_err(super::io("removing", &p))?;
        }
    }
    Ok(())
}

/// Frames, replay check and clip of every pick: recorded frames first, then the replays on
/// `opts.workers` threads, each clip encoded as soon as its replay is in.
fn show_all(
    inputs: &PageInputs<'_>,
    campaign: Option<&Resolved>,
    picks: &[Pick],
    gallery_dir: &Path,
    opts: &PageOptions,
    why_no_replay: Option<&str>,
) -> Vec<Shown> {
    let mut shown: Vec<Shown> = picks
        .iter()
        .map(|p| Shown {
            pick: p.clone(),
            clip: None,
            missing: None,
            check: None,
            bytes: 0,
        })
        .collect();
    let mut to_replay: Vec<(usize, &Job)> = Vec::new();
    for (i, p) in picks.iter().enumerate() {
        let job = campaign.and_then(|c| c.jobs.iter().find(|j| j.stem() == p.stem));
        let frames = if !p.record.frames.is_empty() {
            moments(&p.record, opts.cameras, &p.inference_steps)
        } else if let Some(why) = why_no_replay {
            Err(format!("no recorded frames, and {why}"))
        } else if let Some(job) = job {
            to_replay.push((i, job));
            continue;
        } else {
            Err(format!("{} is not a job of campaign.toml's plan", p.stem))
        };
        finish(&mut shown[i], frames, gallery_dir, opts);
    }
    let Some(c) = campaign.filter(|_| !to_replay.is_empty()) else {
        return shown;
    };
    let jobs: Vec<(&Job, &RolloutRecord)> = to_replay
        .iter()
        .map(|&(i, job)| (job, &picks[i].record))
        .collect();
    let scratch = scratch_dir(&inputs.dir.join("report"));
    let started = Instant::now();
    replay_each(
        c,
        &inputs.policy_cfg,
        inputs.library,
        &jobs,
        &scratch,
        opts.workers,
        |k, r| {
            let i = to_replay[k].0;
            let replayed_at = started.elapsed().as_secs_f64();
            let frames = r.and_then(|rep| {
                shown[i].check = Some(rep.check.clone());
                moments(&rep.record, opts.cameras, &picks[i].inference_steps)
            });
            finish(&mut shown[i], frames, gallery_dir, opts);
            tracing::debug!(
                stem = %picks[i].stem,
                replayed_at,
                clip_secs = started.elapsed().as_secs_f64() - replayed_at,
                "gallery clip"
            );
        },
    );
    let _ = std::fs::remove_dir_all(&scratch);
    shown
}

/// Writes the clip of `frames`, or, without frames, the score strip alone and why.
fn finish(
    shown: &mut Shown,
    frames: Result<Vec<crate::report::video::Moment>, String>,
    gallery_dir: &Path,
    opts: &PageOptions,
) {
    let p = &shown.pick;
    let clip = frames.and_then(|m| {
        let name = format!("{}.png", p.stem);
        write_clip(&gallery_dir.join(&name), &m, Some(&p.track), &opts.layout).map(|b| (name, b))
    });
    match clip {
        Ok((name, bytes)) => {
            shown.clip = Some(name);
            shown.bytes = bytes;
        }
        Err(e) => {
            let width = opts.layout.tile_px * opts.cameras.names().len() as u32;
            let strip = score_strip(&p.track, width, opts.layout.strip_px.max(24), None);
            let path = gallery_dir.join(format!("{}.strip.png", p.stem));
            let written = encode_png(&strip).map_err(|e| e.to_string()).and_then(|b| {
                std::fs::create_dir_all(gallery_dir)
                    .and_then(|()| std::fs::write(&path, &b))
                    .map(|()| b.len() as u64)
                    .map_err(|e| e.to_string())
            });
            shown.bytes = written.unwrap_or(0);
            shown.missing = Some(e);
        }
    }
}

/// The cards, by family and kind.
fn cards(
    dir: &Path,
    shown: &[Shown],
    available: &std::collections::BTreeMap<(String, Kind), usize>,
) -> String {
    let mut b = String::from(LEGEND);
    let mut families: Vec<&String> = available.keys().map(|(f, _)| f).collect();
    families.dedup();
    if families.is_empty() {
        b.push_str(
            "<p>The detector caught, missed or falsely alarmed on no evaluation episode.</p>",
        );
    }
    for fam in families {
        let n = |kind| available.get(&(fam.clone(), kind)).copied().unwrap_or(0);
        let _ = write!(
            b,
            "<h3>{}: {} failures caught, {} missed; {} false alarms</h3><div class=\"kinds\">",
            escape(fam),
            n(Kind::Caught),
            n(Kind::Missed),
            n(Kind::FalseAlarm)
        );
        for kind in Kind::ALL {
            let of: Vec<&Shown> = shown
                .iter()
                .filter(|s| &s.pick.family == fam && s.pick.kind == kind)
                .collect();
            let _ = write!(
                b,
                "<div><h4>{} ({} of {} shown)</h4>",
                kind.title(),
                of.len(),
                n(kind)
            );
            if of.is_empty() {
                b.push_str("<p class=\"meta\">none</p>");
            }
            for s in of {
                b.push_str(&card(dir, s));
            }
            b.push_str("</div>");
        }
        b.push_str("</div>");
    }
    b
}

fn card(dir: &Path, s: &Shown) -> String {
    let p = &s.pick;
    let m = &p.record.meta;
    let img = match (&s.clip, &s.missing) {
        (Some(clip), _) => format!(
            "<img src=\"gallery/{}\" alt=\"{}\">",
            escape(clip),
            escape(&p.stem)
        ),
        (None, why) => format!(
            "<img src=\"gallery/{}.strip.png\" alt=\"score of {}\"><p class=\"bad\">frames missing: {}</p>",
            escape(&p.stem),
            escape(&p.stem),
            escape(why.as_deref().unwrap_or("unknown"))
        ),
    };
    let alarm = match (p.track.alarm, p.alarm_step) {
        (Some(i), step) => {
            let at = step.map_or(String::new(), |s| format!(", control step {s}"));
            let s = p.track.scores.get(i).copied().unwrap_or(f32::NAN);
            let d = p.track.band.get(i).copied().unwrap_or(f64::NAN);
            format!("alarm at inference {i}{at} (score {s:.3} ≥ band {d:.3})")
        }
        (None, _) => {
            let read = p.track.horizon.unwrap_or(p.track.scores.len());
            let max = p.track.scores[..read.min(p.track.scores.len())]
                .iter()
                .copied()
                .fold(f32::NEG_INFINITY, f32::max);
            format!("no alarm (max score {max:.3} within the horizon)")
        }
    };
    let alarm = match p.track.horizon {
        Some(h) => format!(
            "{alarm}; the detector reads {h} of {} inferences",
            p.track.scores.len()
        ),
        None => alarm,
    };
    let check = match &s.check {
        Some(c) if c.matches() => format!(
            "<span class=\"ok\">replay matches the record: label, {} steps, end-effector path bit for bit</span>",
            c.steps.0
        ),
        Some(c) => format!("<span class=\"bad\">{}</span>", escape(&c.text())),
        None if s.clip.is_some() => "frames recorded in the record".to_string(),
        None => String::new(),
    };
    let mcap = dir.join("rollouts").join(format!("{}.mcap", p.stem));
    let command = format!(
        "safecast video {} --out {}.png --camera both --score {}",
        mcap.display(),
        p.stem,
        dir.join("detector").display()
    );
    format!(
        "<figure class=\"card\">{img}<figcaption><span class=\"tag {}\">{}</span> <strong>{}</strong> · {} init {} · {} after {} steps · {alarm}\
         <div class=\"meta\">{check}</div>\
         <div class=\"cmd\"><a href=\"../rollouts/{}.mcap\">{}.mcap</a><details><summary>the command that makes this clip</summary><code>{}</code></details></div></figcaption></figure>",
        p.kind.as_str(),
        p.kind.title(),
        escape(&p.condition),
        escape(&m.task),
        m.init,
        m.label.as_str(),
        m.steps,
        escape(&p.stem),
        escape(&p.stem),
        escape(&command)
    )
}
