//! The page's gallery: per evaluation family, a few failures the detector caught, a few it
//! missed and a few false alarms, each as a clip of the cameras with the detector's score
//! strip under it ([`crate::report::video`]).
//!
//! Scores, band and alarm come from the saved detector ([`Detector::scores`],
//! [`Detector::alarm`], [`Detector::threshold_at`]), as `safecast detector score` computes
//! them. Frames come from the record when it has them (`--record-images`), else from an
//! in-process replay ([`super::replay`]), which is checked against the record.

#![warn(missing_docs)]

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use super::replay::{ReplayCheck, decode_frame};
use crate::dataset::Split;
use crate::dataset::from_record::{Conversion, convert};
use crate::detector::Detector;
use crate::record::{Label, RolloutRecord};
use crate::report::video::{Layout, Moment, ScoreTrack, compose, encode_apng};

/// Which camera(s) a clip shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum CameraChoice {
    /// The scene camera.
    Agentview,
    /// The wrist camera.
    #[value(name = "eye_in_hand")]
    EyeInHand,
    /// Both, side by side.
    #[default]
    Both,
}

impl CameraChoice {
    /// The camera names, left to right.
    pub fn names(self) -> &'static [&'static str] {
        match self {
            CameraChoice::Agentview => &["agentview"],
            CameraChoice::EyeInHand => &["eye_in_hand"],
            CameraChoice::Both => &["agentview", "eye_in_hand"],
        }
    }
}

/// What the detector made of an evaluation episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Kind {
    /// A failure the detector alarmed on.
    Caught,
    /// A failure without an alarm.
    Missed,
    /// A success with an alarm.
    FalseAlarm,
}

impl Kind {
    /// Every kind, in page order.
    pub const ALL: [Kind; 3] = [Kind::Caught, Kind::Missed, Kind::FalseAlarm];

    /// The kind of an episode with this label and alarm; `None` for a success without one.
    pub fn of(failure: bool, alarm: bool) -> Option<Kind> {
        match (failure, alarm) {
            (true, true) => Some(Kind::Caught),
            (true, false) => Some(Kind::Missed),
            (false, true) => Some(Kind::FalseAlarm),
            (false, false) => None,
        }
    }

    /// Machine name (CSS class).
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Caught => "caught",
            Kind::Missed => "missed",
            Kind::FalseAlarm => "false_alarm",
        }
    }

    /// Heading.
    pub fn title(self) -> &'static str {
        match self {
            Kind::Caught => "failures caught",
            Kind::Missed => "failures missed",
            Kind::FalseAlarm => "false alarms",
        }
    }
}

/// The family a condition counts under (`camera/camera_l3` → `camera`), as in
/// `detector_eval.md`.
pub fn family(condition: &str) -> String {
    condition.split('/').next().unwrap_or("source").to_string()
}

/// The detector's score track of a record; `None` when the record has no labelled row
/// (aborted, stopped, no hidden states). The alarm is the library's
/// ([`Detector::alarm_within_horizon`]: the first alarm within the detector's horizon for the
/// task, as `detector_eval.md` counts it); the whole curve is kept for the strip.
pub fn track(det: &Detector, rec: &RolloutRecord) -> Result<Option<ScoreTrack>, String> {
    let row = match convert(rec, Some(Split::Eval), None).map_err(|e| e.to_string())? {
        Conversion::Row(row) => row,
        _ => return Ok(None),
    };
    let scores = det.scores(&row).map_err(|e| e.to_string())?;
    let (alarm, scored) = det
        .alarm_within_horizon(&row.task, &scores)
        .map_err(|e| e.to_string())?;
    let band = (0..scores.len()).map(|t| det.threshold_at(t)).collect();
    Ok(Some(ScoreTrack {
        horizon: (scored < scores.len()).then_some(scored),
        scores,
        band,
        alarm,
    }))
}

/// An evaluation episode picked for the gallery.
#[derive(Debug, Clone)]
pub struct Pick {
    /// The record's stem.
    pub stem: String,
    /// Its family.
    pub family: String,
    /// Its condition.
    pub condition: String,
    /// Caught, missed or false alarm.
    pub kind: Kind,
    /// The detector's account.
    pub track: ScoreTrack,
    /// Control step of the alarm's inference.
    pub alarm_step: Option<u32>,
    /// Control step of every inference, in order.
    pub inference_steps: Vec<u32>,
    /// The record (hidden states dropped).
    pub record: RolloutRecord,
}

/// How many episodes of each kind a family had, and which were picked.
#[derive(Debug, Clone, Default)]
pub struct Picks {
    /// The picked episodes, by family then kind.
    pub picks: Vec<Pick>,
    /// Episodes per (family, kind) before picking.
    pub available: BTreeMap<(String, Kind), usize>,
}

/// `k` of `n` indices spread evenly (all when `n ≤ k`).
fn spread(n: usize, k: usize) -> Vec<usize> {
    if n <= k {
        return (0..n).collect();
    }
    (0..k).map(|i| (2 * i + 1) * n / (2 * k)).collect()
}

/// Scores every record with the detector and keeps up to `per_kind` of each kind per family,
/// spread over the records' (stem) order, and at most `max_clips` in all (0: no limit): the
/// first of every (family, kind) before any second one ([`round_robin`]). Records that cannot
/// be scored are skipped, each with a line in the returned notes.
pub fn pick(
    det: &Detector,
    records: impl IntoIterator<Item = RolloutRecord>,
    per_kind: usize,
    max_clips: usize,
) -> (Picks, Vec<String>) {
    let mut notes = Vec::new();
    let mut by: BTreeMap<(String, Kind), Vec<Pick>> = BTreeMap::new();
    for mut rec in records {
        if !matches!(rec.meta.label, Label::Success | Label::Failure) {
            continue;
        }
        let track = match track(det, &rec) {
            Ok(Some(t)) => t,
            Ok(None) => continue,
            Err(e) => {
                notes.push(format!("{}: not scored: {e}", rec.meta.id));
                continue;
            }
        };
        let failure = rec.meta.label == Label::Failure;
        let Some(kind) = Kind::of(failure, track.alarm.is_some()) else {
            continue;
        };
        let alarm_step = track.alarm.and_then(|a| rec.hidden.get(a)).map(|h| h.step);
        let inference_steps = rec.hidden.iter().map(|h| h.step).collect();
        rec.hidden = Vec::new();
        let condition = if rec.meta.condition.is_empty() {
            "source".to_string()
        } else {
            rec.meta.condition.clone()
        };
        by.entry((family(&condition), kind))
            .or_default()
            .push(Pick {
                stem: rec.meta.id.clone(),
                family: family(&condition),
                condition,
                kind,
                track,
                alarm_step,
                inference_steps,
                record: rec,
            });
    }
    let mut out = Picks::default();
    let mut groups = Vec::new();
    for (key, mut v) in by {
        v.sort_by(|a, b| a.stem.cmp(&b.stem));
        out.available.insert(key, v.len());
        let keep = spread(v.len(), per_kind);
        groups.push(
            v.into_iter()
                .enumerate()
                .filter(|(i, _)| keep.contains(i))
                .map(|(_, p)| p)
                .collect::<Vec<_>>(),
        );
    }
    let sizes: Vec<usize> = groups.iter().map(Vec::len).collect();
    let take = round_robin(&sizes, max_clips);
    for (group, n) in groups.into_iter().zip(take) {
        out.picks.extend(group.into_iter().take(n));
    }
    (out, notes)
}

/// How many of each group to keep so that at most `budget` are kept in all (0: all of them):
/// one of every group in turn, then a second of every group that has one, and so on.
pub fn round_robin(sizes: &[usize], budget: usize) -> Vec<usize> {
    let total: usize = sizes.iter().sum();
    if budget == 0 || total <= budget {
        return sizes.to_vec();
    }
    let mut take = vec![0; sizes.len()];
    let mut left = budget;
    while left > 0 {
        for (t, &n) in take.iter_mut().zip(sizes) {
            if left > 0 && *t < n {
                *t += 1;
                left -= 1;
            }
        }
    }
    take
}

/// The moments of a record with frames: the chosen cameras at every frame step, each with its
/// inference index (the position of its step in `inference_steps`, else the frame steps'
/// order).
pub fn moments(
    rec: &RolloutRecord,
    cameras: CameraChoice,
    inference_steps: &[u32],
) -> Result<Vec<Moment>, String> {
    let inference_of: HashMap<u32, usize> = inference_steps
        .iter()
        .enumerate()
        .map(|(k, &s)| (s, k))
        .collect();
    let mut by_step: BTreeMap<u32, Vec<Option<crate::types::Image>>> = BTreeMap::new();
    let names = cameras.names();
    for f in &rec.frames {
        let Some(slot) = names.iter().position(|n| *n == f.camera) else {
            continue;
        };
        let img = decode_frame(f)?;
        by_step
            .entry(f.step)
            .or_insert_with(|| vec![None; names.len()])[slot] = Some(img);
    }
    if by_step.is_empty() {
        return Err(format!(
            "the record has no frames of camera {}",
            names.join(" or ")
        ));
    }
    Ok(by_step
        .into_iter()
        .enumerate()
        .map(|(k, (step, cams))| {
            let side = cams.iter().flatten().map(|i| i.width).next().unwrap_or(1);
            Moment {
                inference: inference_of.get(&step).copied().unwrap_or(k),
                cameras: cams
                    .into_iter()
                    .map(|c| c.unwrap_or_else(|| crate::types::Image::black(side, side)))
                    .collect(),
            }
        })
        .collect())
}

/// Writes the clip of `moments` (with `track`'s strip) as an APNG at `path`; returns its size
/// in bytes.
pub fn write_clip(
    path: &Path,
    moments: &[Moment],
    track: Option<&ScoreTrack>,
    layout: &Layout,
) -> Result<u64, String> {
    let frames = compose(moments, track, layout);
    let bytes = encode_apng(&frames, layout.frame_ms).map_err(|e| e.to_string())?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(path, &bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(bytes.len() as u64)
}

/// A picked episode as shown: its clip (or why there is none) and its replay check.
#[derive(Debug, Clone)]
pub struct Shown {
    /// The pick.
    pub pick: Pick,
    /// File name of its clip in the gallery directory.
    pub clip: Option<String>,
    /// Why there is no clip (frames missing, replay failed).
    pub missing: Option<String>,
    /// The replay's comparison with the record, when it was replayed.
    pub check: Option<ReplayCheck>,
    /// The clip's size, bytes.
    pub bytes: u64,
}

/// What `safecast video` is asked for.
#[derive(Debug, Clone)]
pub struct VideoRequest<'a> {
    /// The rollout.
    pub rollout: &'a Path,
    /// The APNG to write (`.png` or `.apng`).
    pub out: &'a Path,
    /// Which cameras.
    pub cameras: CameraChoice,
    /// A saved detector whose score strip goes under the frames.
    pub detector: Option<&'a Path>,
    /// The clip's layout.
    pub layout: Layout,
    /// The scene assets (for a replay).
    pub library: &'a crate::scene::AssetLibrary,
    /// The suite a campaign's config is resolved against.
    pub suite_dir: std::path::PathBuf,
    /// The perturbations it is resolved against.
    pub perturbations_dir: std::path::PathBuf,
    /// The policy settings a replay runs with.
    pub policy_cfg: crate::policy::PolicyConfig,
}

/// What `safecast video` wrote.
#[derive(Debug, Clone)]
pub struct VideoReport {
    /// Frames in the clip.
    pub frames: usize,
    /// Its size, bytes.
    pub bytes: u64,
    /// `recorded frames` or `replay`.
    pub source: &'static str,
    /// The replay's comparison with the record, when replayed.
    pub check: Option<ReplayCheck>,
    /// The detector's alarm (inference, control step), when scored.
    pub alarm: Option<(usize, Option<u32>)>,
}

fn video_err(path: &Path, detail: impl std::fmt::Display) -> super::page::PageError {
    super::page::PageError::Video {
        path: path.to_path_buf(),
        detail: detail.to_string(),
    }
}

/// Writes one episode as a clip: from its recorded frames, or replayed when it is a record of
/// a campaign with an in-process policy (`DIR/rollouts/<stem>.mcap` beside `DIR/campaign.toml`).
pub fn episode_video(req: &VideoRequest<'_>) -> Result<VideoReport, super::page::PageError> {
    let ext = req.out.extension().and_then(|e| e.to_str()).unwrap_or("");
    if !matches!(ext, "png" | "apng") {
        return Err(video_err(
            req.out,
            "only animated PNG is written: name the output .png or .apng (docs/report.md says why)",
        ));
    }
    let rec = crate::record::read_rollout(req.rollout).map_err(|e| video_err(req.rollout, e))?;
    let track = match req.detector {
        Some(d) => {
            let det = Detector::load(d).map_err(|e| video_err(d, e))?;
            let t = track(&det, &rec).map_err(|e| video_err(req.rollout, e))?;
            Some(t.ok_or_else(|| {
                video_err(
                    req.rollout,
                    format!(
                        "a {} rollout without a labelled row cannot be scored",
                        rec.meta.label.as_str()
                    ),
                )
            })?)
        }
        None => None,
    };
    let steps: Vec<u32> = rec.hidden.iter().map(|h| h.step).collect();
    let alarm = track
        .as_ref()
        .and_then(|t| t.alarm)
        .map(|a| (a, steps.get(a).copied()));
    let (moments, source, check) = if !rec.frames.is_empty() {
        let m = moments(&rec, req.cameras, &steps).map_err(|e| video_err(req.rollout, e))?;
        (m, "recorded frames", None)
    } else {
        let r = replay_record(req, &rec)?;
        let m = moments(&r.record, req.cameras, &steps).map_err(|e| video_err(req.rollout, e))?;
        (m, "replay", Some(r.check))
    };
    let frames = crate::report::video::thin(moments.len(), req.layout.max_frames).len();
    let bytes = write_clip(req.out, &moments, track.as_ref(), &req.layout)
        .map_err(|e| video_err(req.out, e))?;
    Ok(VideoReport {
        frames,
        bytes,
        source,
        check,
        alarm,
    })
}

/// Replays a campaign record without frames.
fn replay_record(
    req: &VideoRequest<'_>,
    rec: &RolloutRecord,
) -> Result<super::replay::Replayed, super::page::PageError> {
    let missing = |why: String| {
        video_err(
            req.rollout,
            format!("no camera frames in the record (`--record-images` stores them), and {why}"),
        )
    };
    let dir = req
        .rollout
        .parent()
        .filter(|p| p.file_name().is_some_and(|n| n == "rollouts"))
        .and_then(Path::parent)
        .filter(|d| d.join("campaign.toml").is_file())
        .ok_or_else(|| {
            missing(
                "it is not in a campaign's rollouts/ directory, so it cannot be replayed".into(),
            )
        })?;
    let cfg_path = dir.join("campaign.toml");
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| video_err(&cfg_path, e))?;
    let cfg: super::CampaignConfig = toml::from_str(&text).map_err(|e| video_err(&cfg_path, e))?;
    if let Some(why) = super::replay::not_replayable(&cfg.policy) {
        return Err(missing(why));
    }
    let campaign = super::Resolved::new(cfg, req.suite_dir.clone(), req.perturbations_dir.clone())
        .map_err(|e| video_err(&cfg_path, e))?;
    let stem = req
        .rollout
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let job = campaign
        .jobs
        .iter()
        .find(|j| j.stem() == stem)
        .ok_or_else(|| missing(format!("`{stem}` is not a job of {}", cfg_path.display())))?;
    let scratch = std::env::temp_dir().join(format!("safecast-replay-{}", std::process::id()));
    let out = super::replay::replay(
        &campaign,
        &req.policy_cfg,
        req.library,
        &[(job, rec)],
        &scratch,
        1,
    );
    let _ = std::fs::remove_dir_all(&scratch);
    out.into_iter()
        .next()
        .ok_or_else(|| video_err(req.rollout, "the replay returned nothing"))?
        .map_err(|e| video_err(req.rollout, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clip_budget_takes_one_of_every_group_first() {
        assert_eq!(round_robin(&[2, 2, 1], 0), vec![2, 2, 1]);
        assert_eq!(round_robin(&[2, 2, 1], 9), vec![2, 2, 1]);
        assert_eq!(round_robin(&[2, 2, 1], 3), vec![1, 1, 1]);
        assert_eq!(round_robin(&[2, 2, 1], 4), vec![2, 1, 1]);
        assert_eq!(round_robin(&[2, 0, 2], 3), vec![2, 0, 1]);
        assert_eq!(round_robin(&[3, 3], 5).iter().sum::<usize>(), 5);
    }

    #[test]
    fn kinds_and_families() {
        assert_eq!(Kind::of(true, true), Some(Kind::Caught));
        assert_eq!(Kind::of(true, false), Some(Kind::Missed));
        assert_eq!(Kind::of(false, true), Some(Kind::FalseAlarm));
        assert_eq!(Kind::of(false, false), None);
        assert_eq!(family("camera/camera_l3"), "camera");
        assert_eq!(family("lighting/warm_dim+language/passive"), "lighting");
        assert_eq!(family("source"), "source");
    }

    #[test]
    fn spread_picks_evenly() {
        assert_eq!(spread(2, 3), vec![0, 1]);
        assert_eq!(spread(10, 2), vec![2, 7]);
        assert_eq!(spread(9, 3), vec![1, 4, 7]);
    }
}
