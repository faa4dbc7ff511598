//! Reads a LeRobot v2.1 demonstration dataset (the layout `safecast demos` writes, as openpi's
//! LIBERO conversion does) into [`DemoEpisode`]s at the network's input side.
//!
//! Used columns: `image`, `wrist_image` (PNG bytes in LeRobot's `{bytes, path}` struct),
//! `state` (8), `actions` (7), and the optional privileged `privileged_objects` (6), which is
//! a training target only. The episode's task text (its prompt) comes from `meta/tasks.jsonl`.

use std::path::{Path, PathBuf};

use crate::parquet::read::{Column, File};

use super::LearnedError;
use super::data::{DemoEpisode, DemoFrame};
use super::features::SmallImage;
use super::model::AUX_DIM;
use crate::policy::Image;

/// One line of `meta/episodes.jsonl` (the fields we use).
#[derive(Debug, Clone, serde::Deserialize)]
struct EpisodeLine {
    episode_index: usize,
    tasks: Vec<String>,
    length: usize,
}

/// `meta/info.json` (the fields we use).
#[derive(Debug, Clone, serde::Deserialize)]
struct Info {
    codebase_version: String,
    data_path: String,
    chunks_size: usize,
    features: serde_json::Map<String, serde_json::Value>,
}

fn demos_err(path: &Path, detail: impl Into<String>) -> LearnedError {
    LearnedError::Demos {
        path: path.display().to_string(),
        detail: detail.into(),
    }
}

/// Formats LeRobot's Python-style path template (`{episode_chunk:03d}`, `{episode_index:06d}`);
/// `None` when a field asks for more than [`MAX_TEMPLATE_WIDTH`] digits.
fn format_template(template: &str, chunk: usize, episode: usize) -> Option<String> {
    let mut out = String::new();
    let mut rest = template;
    while let Some(start) = rest.find('{') {
        out.push_str(&rest[..start]);
        let Some(end) = rest[start..].find('}') else {
            out.push_str(&rest[start..]);
            return Some(out);
        };
        let field = &rest[start + 1..start + end];
        let (name, spec) = field.split_once(':').unwrap_or((field, ""));
        let value = match name {
            "episode_chunk" => chunk,
            "episode_index" => episode,
            _ => {
                out.push_str(&rest[start..start + end + 1]);
                rest = &rest[start + end + 1..];
                continue;
            }
        };
        let width: usize = spec
            .trim_start_matches('0')
            .trim_end_matches('d')
            .parse()
            .unwrap_or(0);
        if width > MAX_TEMPLATE_WIDTH {
            return None;
        }
        out.push_str(&format!("{value:0width$}"));
        rest = &rest[start + end + 1..];
    }
    out.push_str(rest);
    Some(out)
}

/// The column of leaf `leaf` (`path` for the error message).
fn read_column(
    f: &File<'_>,
    leaf: Option<usize>,
    name: &str,
    path: &Path,
) -> Result<Column, LearnedError> {
    let i = leaf.ok_or_else(|| demos_err(path, format!("no column `{name}`")))?;
    f.column(i).map_err(|e| demos_err(path, e.to_string()))
}

/// Each row of a list-of-float32 column, checked to have `dim` finite values.
fn float_rows(
    col: &Column,
    rows: usize,
    dim: usize,
    name: &str,
    path: &Path,
) -> Result<Vec<Vec<f32>>, LearnedError> {
    let lists = col
        .float_lists()
        .map_err(|_| demos_err(path, format!("column `{name}` is not a list of float32")))?;
    if lists.len() != rows {
        return Err(demos_err(
            path,
            format!(
                "column `{name}` has {} rows; the file has {rows}",
                lists.len()
            ),
        ));
    }
    lists
        .into_iter()
        .enumerate()
        .map(|(i, v)| {
            if v.len() != dim {
                return Err(demos_err(
                    path,
                    format!(
                        "column `{name}` row {i} has {} values; expected {dim}",
                        v.len()
                    ),
                ));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(demos_err(
                    path,
                    format!("column `{name}` row {i} is not finite"),
                ));
            }
            Ok(v.to_vec())
        })
        .collect()
}

/// Each row's PNG bytes of LeRobot's image struct `name`.
fn png_rows<'c>(
    col: &'c Column,
    rows: usize,
    name: &str,
    path: &Path,
) -> Result<Vec<&'c [u8]>, LearnedError> {
    let bytes = col
        .byte_rows()
        .map_err(|_| demos_err(path, format!("column `{name}` has no binary `bytes` field")))?;
    if bytes.len() != rows {
        return Err(demos_err(
            path,
            format!(
                "column `{name}` has {} rows; the file has {rows}",
                bytes.len()
            ),
        ));
    }
    bytes
        .into_iter()
        .enumerate()
        .map(|(i, b)| {
            b.ok_or_else(|| demos_err(path, format!("column `{name}` row {i} has no image")))
        })
        .collect()
}

fn png(bytes: &[u8], i: usize, name: &str, path: &Path) -> Result<Image, LearnedError> {
    let img = image::load_from_memory(bytes)
        .map_err(|e| demos_err(path, format!("column `{name}` row {i}: {e}")))?
        .to_rgb8();
    Ok(Image {
        width: img.width(),
        height: img.height(),
        rgb: img.into_raw(),
    })
}

/// One episode as `meta/episodes.jsonl` names it.
#[derive(Debug, Clone)]
struct EpisodeRef {
    /// Its parquet file.
    file: PathBuf,
    /// Its task text.
    prompt: String,
    /// The `length` the line claims (frames).
    length: usize,
    /// `meta/episodes.jsonl` and the 1-based line.
    line: (PathBuf, usize),
}

/// Frames reserved before any is read: a claimed length is never trusted for allocation.
const RESERVE_FRAMES: usize = 1024;

/// Largest episode file read.
const MAX_EPISODE_BYTES: u64 = 4 << 30;

fn read_episode(ep: &EpisodeRef, image_px: usize) -> Result<DemoEpisode, LearnedError> {
    let (file, length) = (ep.file.as_path(), ep.length);
    let bytes = crate::files::read_capped(file, MAX_EPISODE_BYTES)
        .map_err(|e| demos_err(file, e.to_string()))?;
    let f = File::parse(&bytes).map_err(|e| demos_err(file, e.to_string()))?;
    let rows = f.num_rows();
    if rows != length as u64 {
        return Err(demos_err(
            &ep.line.0,
            format!(
                "line {}: field `length` = {length}, but {} has {rows} rows",
                ep.line.1,
                file.display()
            ),
        ));
    }
    let col = |leaf: Option<usize>, name: &str| read_column(&f, leaf, name, file);
    let image = col(f.leaf(&["image", "bytes"]), "image")?;
    let wrist = col(f.leaf(&["wrist_image", "bytes"]), "wrist_image")?;
    let image = png_rows(&image, length, "image", file)?;
    let wrist = png_rows(&wrist, length, "wrist_image", file)?;
    let state = float_rows(
        &col(f.single_leaf("state"), "state")?,
        length,
        8,
        "state",
        file,
    )?;
    let actions = float_rows(
        &col(f.single_leaf("actions"), "actions")?,
        length,
        7,
        "actions",
        file,
    )?;
    let aux = match f.single_leaf("privileged_objects") {
        Some(i) => Some(float_rows(
            &col(Some(i), "privileged_objects")?,
            length,
            AUX_DIM,
            "privileged_objects",
            file,
        )?),
        None => None,
    };
    let mut frames = Vec::with_capacity(length.min(RESERVE_FRAMES));
    for i in 0..length {
        let mut frame = DemoFrame {
            agent: SmallImage::from_image(&png(image[i], i, "image", file)?, image_px),
            wrist: SmallImage::from_image(&png(wrist[i], i, "wrist_image", file)?, image_px),
            state: [0.0; 8],
            action: [0.0; 7],
            aux: [0.0; AUX_DIM],
        };
        frame.state.copy_from_slice(&state[i]);
        frame.action.copy_from_slice(&actions[i]);
        if let Some(x) = &aux {
            frame.aux.copy_from_slice(&x[i]);
        }
        frames.push(frame);
    }
    Ok(DemoEpisode {
        prompt: ep.prompt.clone(),
        frames,
    })
}

fn read_meta(path: &Path) -> Result<String, LearnedError> {
    crate::files::read_to_string_capped(path, crate::files::MAX_META_BYTES)
        .map_err(|e| demos_err(path, e.to_string()))
}

/// The widest zero-padded number a path template may ask for.
const MAX_TEMPLATE_WIDTH: usize = 20;

/// The episodes of a dataset, in episode order.
fn episode_files(dir: &Path) -> Result<Vec<EpisodeRef>, LearnedError> {
    let info_text = read_meta(&dir.join("meta/info.json"))?;
    let episodes_text = read_meta(&dir.join("meta/episodes.jsonl"))?;
    parse_meta(dir, &info_text, &episodes_text)
}

/// The episodes `meta/info.json` and `meta/episodes.jsonl` (their texts) name under `dir`.
fn parse_meta(
    dir: &Path,
    text: &str,
    episodes_text: &str,
) -> Result<Vec<EpisodeRef>, LearnedError> {
    let info_path = dir.join("meta/info.json");
    let info: Info =
        serde_json::from_str(text).map_err(|e| demos_err(&info_path, e.to_string()))?;
    if !info.codebase_version.starts_with("v2.") {
        return Err(demos_err(
            &info_path,
            format!("codebase_version {}; expected v2.x", info.codebase_version),
        ));
    }
    for f in ["image", "wrist_image", "state", "actions"] {
        if !info.features.contains_key(f) {
            return Err(demos_err(&info_path, format!("no feature `{f}`")));
        }
    }
    if info.chunks_size == 0 {
        return Err(demos_err(&info_path, "field `chunks_size` is 0"));
    }
    let ep_path = dir.join("meta/episodes.jsonl");
    let text = episodes_text;
    let mut out = Vec::new();
    for (n, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let e: EpisodeLine = serde_json::from_str(line)
            .map_err(|err| demos_err(&ep_path, format!("line {}: {err}", n + 1)))?;
        let prompt = e
            .tasks
            .first()
            .cloned()
            .ok_or_else(|| demos_err(&ep_path, format!("line {}: no task", n + 1)))?;
        let chunk = e.episode_index / info.chunks_size;
        let file = format_template(&info.data_path, chunk, e.episode_index).ok_or_else(|| {
            demos_err(
                &info_path,
                format!("field `data_path`: a number wider than {MAX_TEMPLATE_WIDTH} digits"),
            )
        })?;
        out.push(EpisodeRef {
            file: dir.join(file),
            prompt,
            length: e.length,
            line: (ep_path.clone(), n + 1),
        });
    }
    if out.is_empty() {
        return Err(demos_err(&ep_path, "no episodes"));
    }
    Ok(out)
}

/// Parses the two `meta/` texts of a dataset at `dir` and reads each episode they name
/// (the property tests' entry: no file but the parquet episodes is read).
pub fn load_meta_texts(
    dir: &Path,
    info_text: &str,
    episodes_text: &str,
    image_px: usize,
) -> Result<Vec<DemoEpisode>, LearnedError> {
    parse_meta(dir, info_text, episodes_text)?
        .iter()
        .map(|ep| read_episode(ep, image_px))
        .collect()
}

/// One loader result, filled by its thread.
type Slot = Option<Result<DemoEpisode, LearnedError>>;

/// Loads every episode of the dataset at `dir`, images resized to `image_px`, on `threads`
/// threads; `progress(done, total)` is called as episodes finish.
pub fn load(
    dir: &Path,
    image_px: usize,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<DemoEpisode>, LearnedError> {
    let files = episode_files(dir)?;
    let total = files.len();
    if threads <= 1 {
        // On the calling thread: no loader thread for one.
        return files
            .iter()
            .enumerate()
            .map(|(i, ep)| {
                let e = read_episode(ep, image_px);
                progress(i + 1, total);
                e
            })
            .collect();
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let threads = threads.clamp(1, 16);
    let mut slots: Vec<Slot> = Vec::new();
    slots.resize_with(total, || None);
    let chunks: Vec<(usize, &mut [Slot])> = slots
        .chunks_mut(total.div_ceil(threads))
        .enumerate()
        .collect();
    let per = total.div_ceil(threads);
    std::thread::scope(|s| {
        for (c, slot) in chunks {
            let files = &files;
            let done = &done;
            std::thread::Builder::new()
                .name(format!("demos-load-{c}"))
                .spawn_scoped(s, move || {
                    for (k, out) in slot.iter_mut().enumerate() {
                        *out = Some(read_episode(&files[c * per + k], image_px));
                        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                        progress(d, total);
                    }
                })
                .map(|_| ())
                .unwrap_or_else(|e| {
                    tracing::error!(thread = c, error = %e, "cannot start a loader thread: {e}");
                });
        }
    });
    slots
        .into_iter()
        .enumerate()
        .map(|(i, s)| s.unwrap_or_else(|| Err(demos_err(&files[i].file, "not loaded"))))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lerobot_path_template() {
        assert_eq!(
            format_template(
                "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
                1,
                1234
            )
            .as_deref(),
            Some("data/chunk-001/episode_001234.parquet")
        );
        assert_eq!(
            format_template("a/{other}/{episode_index}", 0, 7).as_deref(),
            Some("a/{other}/7")
        );
        assert_eq!(format_template("{episode_index:0999999999d}", 0, 7), None);
    }
}
