//! Declarative perturbations (issue 6): TOML files in `perturbations/`, parsed in stage 1
//! ([`parse_perturbation`], [`PerturbationSet::load_dir`]) and resolved against a task in
//! stage 2 ([`resolve::resolve`]) into a typed [`resolve::Plan`] that scene code applies.
//!
//! The pure parts of applying a plan live here too: prompts and goals ([`language`]), image
//! corruptions ([`noise`]), camera poses ([`camera`]), robot-init offsets and layout shifts
//! ([`shifts`]) and the generated marble texture ([`texture`]). The format is documented in
//! `docs/perturbations.md`.

#![warn(missing_docs)]

pub mod apply;
/// Camera poses and viewpoint shifts (they live in [`crate::scene::camera`]).
pub use crate::scene::camera;
pub mod language;
/// Sensor-noise corruptions (they live in [`crate::render::noise`]).
pub use crate::render::noise;
pub mod resolve;
pub mod shifts;
pub mod space;
pub mod spec;
pub mod texture;

use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;
use std::path::{Path, PathBuf};

pub use crate::hash::episode_seed;
pub use resolve::{Plan, ResolveContext, ResolvedPerturbation, SceneNames, resolve};
pub use spec::{Family, NoiseKind, PerturbationSpec};

/// The default directory of perturbation files, relative to the repository root.
pub const DEFAULT_DIR: &str = "perturbations";

/// Errors of both stages. Field errors read ``file:line:col: field `a.b[0].c`: message``.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PerturbError {
    /// A field of a perturbation file is invalid.
    #[error("{}:{line}:{col}: field `{field}`: {message}", file.display())]
    Field {
        /// The perturbation file.
        file: PathBuf,
        /// 1-based line of the field's value.
        line: usize,
        /// 1-based column, in characters.
        col: usize,
        /// The field's path, e.g. `a.b[0].c`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// Reading a file or the directory failed.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The I/O error, as text.
        message: String,
    },
    /// Two files declare the same `id`.
    #[error("{}: duplicate id `{id}` (also in {})", file.display(), first.display())]
    DuplicateId {
        /// The duplicated id.
        id: String,
        /// The later file.
        file: PathBuf,
        /// The file that declared it first.
        first: PathBuf,
    },
    /// An id names no perturbation or pool of the set.
    #[error("unknown perturbation or pool `{0}` (see `safecast perturb list`)")]
    UnknownId(String),
    /// A parametric point id does not parse; holds why.
    #[error("point id: {0}")]
    BadPoint(String),
    /// A pool includes itself; holds the pool's id and the chain of ids that leads back to it.
    #[error("pool `{0}` contains itself (through {1})")]
    PoolCycle(String, String),
}

pub use crate::files::LineIndex;

/// A parsed perturbation file.
#[derive(Debug, Clone, PartialEq)]
pub struct Perturbation {
    /// The parsed TOML.
    pub spec: PerturbationSpec,
    /// The file it came from.
    pub file: PathBuf,
    lines: LineIndex,
}

impl Perturbation {
    /// The perturbation's `id`.
    pub fn id(&self) -> &str {
        self.spec.id.get_ref()
    }

    /// The perturbation's `family`.
    pub fn family(&self) -> Family {
        self.spec.family
    }

    /// A field error located at `span` of this file (a default value's empty span maps to 1:1).
    pub fn error(
        &self,
        span: Range<usize>,
        field: &str,
        message: impl Into<String>,
    ) -> PerturbError {
        let (line, col) = self.lines.line_col(span.start);
        PerturbError::Field {
            file: self.file.clone(),
            line,
            col,
            field: field.to_string(),
            message: message.into(),
        }
    }

    /// The same perturbation for an inline member of a joint (it shares the file).
    fn inline(&self, spec: PerturbationSpec) -> Perturbation {
        Perturbation {
            spec,
            file: self.file.clone(),
            lines: self.lines.clone(),
        }
    }

    /// Member ids named by a pool or joint, with their spans and field paths.
    pub fn member_refs(&self) -> Vec<(String, Range<usize>, String)> {
        let mut out = Vec::new();
        if let Some(pool) = &self.spec.pool {
            for (i, m) in pool.members.0.iter().enumerate() {
                out.push((m.get_ref().clone(), m.span(), format!("pool.members[{i}]")));
            }
        }
        if let Some(joint) = &self.spec.joint {
            for (i, m) in joint.members.iter().enumerate() {
                out.push((m.get_ref().clone(), m.span(), format!("joint.members[{i}]")));
            }
        }
        out
    }

    /// Inline members of a joint, as perturbations of this file.
    pub fn inline_members(&self) -> Vec<Perturbation> {
        self.spec
            .joint
            .iter()
            .flat_map(|j| j.inline.iter())
            .map(|s| self.inline(s.clone()))
            .collect()
    }
}

/// Stage 1: parses one file. The id must equal the file stem. Checks syntax, types, ranges and
/// that exactly the family's parameter table is present.
pub fn parse_perturbation(src: &str, file: &Path) -> Result<Perturbation, PerturbError> {
    let lines = LineIndex::new(src);
    let spec: PerturbationSpec =
        crate::files::parse_toml(src, file).map_err(|e| PerturbError::Field {
            file: e.file,
            line: e.line,
            col: e.col,
            field: e.field,
            message: e.message,
        })?;
    let p = Perturbation {
        spec,
        file: file.to_path_buf(),
        lines,
    };
    if let Some(stem) = file.file_stem().and_then(|s| s.to_str())
        && stem != p.id()
    {
        return Err(p.error(
            p.spec.id.span(),
            "id",
            format!("id `{}` must equal the file name `{stem}`", p.id()),
        ));
    }
    check_shape(&p, "")?;
    Ok(p)
}

/// Cross-field rules serde cannot express. `prefix` is the field path of an inline member.
fn check_shape(p: &Perturbation, prefix: &str) -> Result<(), PerturbError> {
    let spec = &p.spec;
    let id = spec.id.get_ref();
    let plain = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.';
    // A parametric point's id also has `@`, `=` and `,` (`docs/adaptive.md`).
    let point = space::Point::is_point_id(id) && space::Point::parse_id(id).is_ok();
    if id.is_empty() || !id.chars().all(|c| plain(c) || point && "@=,".contains(c)) {
        return Err(p.error(
            spec.id.span(),
            &format!("{prefix}id"),
            format!("id `{id}` may use only letters, digits, `_`, `-` and `.`"),
        ));
    }
    let family = spec.family;
    let present = spec.tables_present();
    for other in &present {
        if *other != family {
            return Err(p.error(
                spec.id.span(),
                &format!("{prefix}{other}"),
                format!("table `[{other}]` does not belong to family `{family}`"),
            ));
        }
    }
    if !family.table_optional() && !present.contains(&family) {
        return Err(p.error(
            spec.id.span(),
            &format!("{prefix}{family}"),
            format!("family `{family}` needs its parameter table `[{family}]`"),
        ));
    }
    if let Some(t) = &spec.texture {
        let modes = [t.rgb.is_some(), t.marble.is_some(), t.image.is_some()];
        if modes.iter().filter(|m| **m).count() != 1 {
            return Err(p.error(
                t.material.span(),
                &format!("{prefix}texture"),
                "give exactly one of `rgb`, `marble`, `image`",
            ));
        }
    }
    if let Some(c) = &spec.object_colour {
        let modes = [c.rgb.is_some(), c.checker.is_some(), c.stripe.is_some()];
        if modes.iter().filter(|m| **m).count() > 1 {
            return Err(p.error(
                c.object.span(),
                &format!("{prefix}object_colour"),
                "give at most one of `rgb`, `checker`, `stripe`",
            ));
        }
    }
    if let Some(d) = &spec.distractor {
        use spec::Placement;
        match (d.placement, d.region) {
            (Placement::Region, None) => {
                return Err(p.error(
                    spec.id.span(),
                    &format!("{prefix}distractor.region"),
                    "placement `region` needs `region = [x_min, y_min, x_max, y_max]`",
                ));
            }
            (Placement::Region, Some([x0, y0, x1, y1])) if x0 >= x1 || y0 >= y1 => {
                return Err(p.error(
                    spec.id.span(),
                    &format!("{prefix}distractor.region"),
                    "region needs x_min < x_max and y_min < y_max",
                ));
            }
            (Placement::Free | Placement::NearTarget, Some(_)) => {
                return Err(p.error(
                    spec.id.span(),
                    &format!("{prefix}distractor.region"),
                    "`region` is only used with placement = \"region\"",
                ));
            }
            _ => {}
        }
    }
    if let Some(j) = &spec.joint {
        if j.members.len() + j.inline.len() < 2 {
            return Err(p.error(
                spec.id.span(),
                &format!("{prefix}joint"),
                "a joint perturbation needs at least two members (`members` and/or `inline`)",
            ));
        }
        for (i, m) in j.inline.iter().enumerate() {
            let field = format!("{prefix}joint.inline[{i}].");
            if m.family == Family::Pool {
                return Err(p.error(
                    m.id.span(),
                    &format!("{field}family"),
                    "a pool cannot be a joint member",
                ));
            }
            check_shape(&p.inline(m.clone()), &field)?;
        }
    }
    Ok(())
}

/// All perturbations of a directory, by id.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PerturbationSet {
    by_id: BTreeMap<String, Perturbation>,
}

impl PerturbationSet {
    /// Loads every `*.toml` below `dir` (recursively, sorted by path) and checks that ids are
    /// unique and that pool and joint members exist.
    pub fn load_dir(dir: &Path) -> Result<PerturbationSet, PerturbError> {
        let mut files = Vec::new();
        collect_toml(dir, &mut files)?;
        files.sort();
        let mut set = PerturbationSet::default();
        for file in files {
            set.insert(read_file(&file)?)?;
        }
        set.check_members()?;
        Ok(set)
    }

    /// Adds a perturbation; its id must be new.
    pub fn insert(&mut self, p: Perturbation) -> Result<(), PerturbError> {
        if let Some(first) = self.by_id.get(p.id()) {
            return Err(PerturbError::DuplicateId {
                id: p.id().to_string(),
                file: p.file.clone(),
                first: first.file.clone(),
            });
        }
        self.by_id.insert(p.id().to_string(), p);
        Ok(())
    }

    /// Adds or replaces a perturbation (used by `perturb check` for files outside the set).
    pub fn upsert(&mut self, p: Perturbation) {
        self.by_id.insert(p.id().to_string(), p);
    }

    /// Every pool and joint member names a known id.
    pub fn check_members(&self) -> Result<(), PerturbError> {
        for p in self.by_id.values() {
            self.check_members_of(p)?;
        }
        Ok(())
    }

    /// Members of one perturbation exist, and pools are not joint members.
    pub fn check_members_of(&self, p: &Perturbation) -> Result<(), PerturbError> {
        for (id, span, field) in p.member_refs() {
            let Some(member) = self.by_id.get(&id) else {
                return Err(p.error(span, &field, format!("unknown perturbation `{id}`")));
            };
            if p.family() == Family::Joint && member.family() == Family::Pool {
                return Err(p.error(
                    span,
                    &field,
                    format!("`{id}` is a pool; a joint combines single perturbations"),
                ));
            }
        }
        Ok(())
    }

    /// Adds the parametric point `id` ([`space::Point`]) unless the set has it; `Ok(false)`
    /// when `id` is not a point id. A bad point id is an error naming why.
    pub fn ensure_point(&mut self, id: &str) -> Result<bool, PerturbError> {
        if self.by_id.contains_key(id) || !space::Point::is_point_id(id) {
            return Ok(false);
        }
        let point = space::Point::parse_id(id).map_err(PerturbError::BadPoint)?;
        self.by_id.insert(id.to_string(), point.perturbation()?);
        Ok(true)
    }

    /// The perturbation or pool with this id.
    pub fn get(&self, id: &str) -> Result<&Perturbation, PerturbError> {
        self.by_id
            .get(id)
            .ok_or_else(|| PerturbError::UnknownId(id.to_string()))
    }

    /// A stable hash of what `id` means: the text of its file and, recursively, of every pool
    /// or joint member it names (each once, in order), as 16 hex digits. A record stores it, so
    /// a resume notices a file edited under the same id (`docs/hardening.md`, class 6).
    pub fn content_hash(&self, id: &str) -> Result<String, PerturbError> {
        let mut text = String::new();
        let mut seen = BTreeSet::new();
        self.hash_text_into(id, &mut seen, &mut text)?;
        Ok(format!("{:016x}", crate::hash::fnv1a64_str(&text)))
    }

    fn hash_text_into(
        &self,
        id: &str,
        seen: &mut BTreeSet<String>,
        text: &mut String,
    ) -> Result<(), PerturbError> {
        if !seen.insert(id.to_string()) {
            return Ok(());
        }
        let p = self.get(id)?;
        // The id and the length delimit each file's text, so no two sets of files collide by
        // concatenation.
        text.push_str(&format!("{id}\0{}\0", p.lines.text().len()));
        text.push_str(p.lines.text());
        for (member, _, _) in p.member_refs() {
            self.hash_text_into(&member, seen, text)?;
        }
        Ok(())
    }

    /// Every perturbation, sorted by id.
    pub fn iter(&self) -> impl Iterator<Item = &Perturbation> {
        self.by_id.values()
    }

    /// Number of perturbations and pools.
    pub fn len(&self) -> usize {
        self.by_id.len()
    }

    /// Whether the set holds none.
    pub fn is_empty(&self) -> bool {
        self.by_id.is_empty()
    }

    /// The perturbations an id stands for: itself, or a pool's members (recursively), in
    /// order, each once.
    pub fn expand(&self, id: &str) -> Result<Vec<&Perturbation>, PerturbError> {
        let mut out = Vec::new();
        let mut seen = BTreeSet::new();
        self.expand_into(id, &mut Vec::new(), &mut seen, &mut out)?;
        Ok(out)
    }

    fn expand_into<'a>(
        &'a self,
        id: &str,
        stack: &mut Vec<String>,
        seen: &mut BTreeSet<String>,
        out: &mut Vec<&'a Perturbation>,
    ) -> Result<(), PerturbError> {
        let p = self.get(id)?;
        if p.family() != Family::Pool {
            if seen.insert(id.to_string()) {
                out.push(p);
            }
            return Ok(());
        }
        if stack.iter().any(|s| s == id) {
            return Err(PerturbError::PoolCycle(id.to_string(), stack.join(" -> ")));
        }
        stack.push(id.to_string());
        for (member, _, _) in p.member_refs() {
            self.expand_into(&member, stack, seen, out)?;
        }
        stack.pop();
        Ok(())
    }
}

fn collect_toml(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), PerturbError> {
    let io = |e: std::io::Error| PerturbError::Io {
        path: dir.to_path_buf(),
        message: e.to_string(),
    };
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        if path.is_dir() {
            collect_toml(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "toml") {
            out.push(path);
        }
    }
    Ok(())
}

/// Reads and parses one file.
pub fn read_file(file: &Path) -> Result<Perturbation, PerturbError> {
    let src =
        crate::files::read_to_string_capped(file, crate::files::MAX_META_BYTES).map_err(|e| {
            PerturbError::Io {
                path: file.to_path_buf(),
                message: e.detail(),
            }
        })?;
    parse_perturbation(&src, file)
}

/// The perturbation directory to use when none is given: `./perturbations` if it exists,
/// otherwise the one in the source tree this binary was built from.
pub fn default_dir() -> PathBuf {
    repo_path(DEFAULT_DIR)
}

/// The assets root to use when none is given (`./assets`, else the source tree's).
pub fn default_assets_root() -> PathBuf {
    repo_path("assets")
}

fn repo_path(rel: &str) -> PathBuf {
    let local = PathBuf::from(rel);
    if local.exists() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

#[cfg(test)]
mod tests;
