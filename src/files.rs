//! The shared guards of every file a user hands safecast (issue 28):
//!
//! - [`open_regular`] opens a file only if it is a regular file: a FIFO would hang the
//!   reader, a device could be endless, a directory is not data. Every reader of a user file
//!   goes through it (or [`read_capped`], [`read_to_string_capped`]).
//! - [`claimed_bytes`] multiplies the sizes a file claims (steps × tokens × dims × bytes)
//!   with checked arithmetic, so a product that wraps around u64 is an error, not a small
//!   number; callers compare the result with the bytes actually present before allocating.
//! - [`refuse_existing`] is the one check before an output is written: an output that is
//!   already there is named and refused unless `--force` is given.
//!
//! A leaf: it uses no other module of the crate.

#![warn(missing_docs)]

use std::fs::File;
use std::io::Read;
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

/// Errors of the shared file guards.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// Opening, inspecting or reading the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The path is a FIFO, socket, device or directory.
    #[error("{path}: is {kind}, not a regular file")]
    NotRegular {
        /// The path.
        path: PathBuf,
        /// What it is (`a FIFO`, `a directory`, …).
        kind: &'static str,
    },
    /// The file is larger than its reader accepts.
    #[error("{path}: is {size} bytes, larger than the {limit} bytes accepted")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size (at least; a growing file may be larger).
        size: u64,
        /// The reader's limit.
        limit: u64,
    },
    /// An output is already there and `--force` was not given.
    #[error(
        "{path}: already holds {what}; refusing to replace it (pass --force to replace it, or choose another --out)"
    )]
    Exists {
        /// The output path.
        path: PathBuf,
        /// What is there (`a detector (detector.json, probe.safetensors)`, …).
        what: String,
    },
}

impl FileError {
    /// The message without the path (for errors that name the path themselves).
    pub fn detail(&self) -> String {
        match self {
            FileError::Io { source, .. } => source.to_string(),
            FileError::NotRegular { kind, .. } => format!("is {kind}, not a regular file"),
            FileError::TooLarge { size, limit, .. } => {
                format!("is {size} bytes, larger than the {limit} bytes accepted")
            }
            FileError::Exists { what, .. } => format!(
                "already holds {what}; refusing to replace it (pass --force to replace it, or choose another --out)"
            ),
        }
    }

    /// An I/O error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        FileError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

fn kind_name(t: std::fs::FileType) -> &'static str {
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_char_device() {
        "a character device"
    } else {
        "not a regular file"
    }
}

/// Opens `path` for reading if it is a regular file (symbolic links are followed). The open
/// does not block on a FIFO (`O_NONBLOCK`), and the type is checked on the opened descriptor,
/// so a file swapped in between cannot slip through.
pub fn open_regular(path: &Path) -> Result<File, FileError> {
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| FileError::io(path, e))?;
    let meta = file.metadata().map_err(|e| FileError::io(path, e))?;
    if !meta.file_type().is_file() {
        return Err(FileError::NotRegular {
            path: path.to_path_buf(),
            kind: kind_name(meta.file_type()),
        });
    }
    Ok(file)
}

/// Checks that `path`, if it exists, is a regular file (for readers that take a path).
pub fn check_regular(path: &Path) -> Result<(), FileError> {
    let meta = std::fs::metadata(path).map_err(|e| FileError::io(path, e))?;
    if meta.file_type().is_file() {
        Ok(())
    } else {
        Err(FileError::NotRegular {
            path: path.to_path_buf(),
            kind: kind_name(meta.file_type()),
        })
    }
}

/// The size of an opened file in bytes.
pub fn len_of(file: &File, path: &Path) -> Result<u64, FileError> {
    Ok(file.metadata().map_err(|e| FileError::io(path, e))?.len())
}

/// Reads a regular file of at most `limit` bytes whole.
pub fn read_capped(path: &Path, limit: u64) -> Result<Vec<u8>, FileError> {
    let file = open_regular(path)?;
    let size = len_of(&file, path)?;
    if size > limit {
        return Err(FileError::TooLarge {
            path: path.to_path_buf(),
            size,
            limit,
        });
    }
    let mut out = Vec::with_capacity(size as usize);
    file.take(limit + 1)
        .read_to_end(&mut out)
        .map_err(|e| FileError::io(path, e))?;
    if out.len() as u64 > limit {
        return Err(FileError::TooLarge {
            path: path.to_path_buf(),
            size: out.len() as u64,
            limit,
        });
    }
    Ok(out)
}

/// Reads a regular UTF-8 text file of at most `limit` bytes whole.
pub fn read_to_string_capped(path: &Path, limit: u64) -> Result<String, FileError> {
    let bytes = read_capped(path, limit)?;
    String::from_utf8(bytes).map_err(|e| {
        FileError::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
            ),
        )
    })
}

/// The limit of a JSON or JSONL metadata file (a manifest, `detector.json`, LeRobot's `meta/`).
pub const MAX_META_BYTES: u64 = 64 << 20;

/// The product of the sizes a file claims, each named (`("steps", 10), ("hidden_dim", 64)`),
/// times `elem_bytes`, or `None` when it overflows u64 (or usize).
pub fn claimed_bytes(factors: &[(&str, u64)], elem_bytes: u64) -> Option<u64> {
    let p = factors
        .iter()
        .try_fold(elem_bytes, |acc, (_, v)| acc.checked_mul(*v))?;
    usize::try_from(p).ok().map(|_| p)
}

/// `steps 3 × hidden_dim 64 × 4 bytes`: the claimed factors, for messages.
pub fn describe_claim(factors: &[(&str, u64)], elem_bytes: u64) -> String {
    let mut s: Vec<String> = factors.iter().map(|(n, v)| format!("{n} {v}")).collect();
    s.push(format!("{elem_bytes} bytes"));
    s.join(" × ")
}

/// Refuses to replace `path` when it already holds an output (`what` names it) unless
/// `force`. `what` is `None` when nothing of the kind is there (an empty or absent
/// directory), which is never refused.
pub fn refuse_existing(path: &Path, what: Option<String>, force: bool) -> Result<(), FileError> {
    match what {
        Some(what) if !force => Err(FileError::Exists {
            path: path.to_path_buf(),
            what,
        }),
        _ => Ok(()),
    }
}

/// The names of the entries of `dir` among `names` that exist, joined by `, `; `None` when
/// none does (or `dir` is absent).
pub fn present(dir: &Path, names: &[&str]) -> Option<String> {
    let found: Vec<&str> = names
        .iter()
        .copied()
        .filter(|n| std::fs::symlink_metadata(dir.join(n)).is_ok())
        .collect();
    (!found.is_empty()).then(|| found.join(", "))
}

/// Byte offsets of line starts, to turn spans into 1-based line:col.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LineIndex {
    starts: Vec<usize>,
    src: String,
}

impl LineIndex {
    /// Indexes `src`.
    pub fn new(src: &str) -> LineIndex {
        let mut starts = vec![0];
        starts.extend(src.match_indices('\n').map(|(i, _)| i + 1));
        LineIndex {
            starts,
            src: src.to_string(),
        }
    }

    /// The indexed text.
    pub fn text(&self) -> &str {
        &self.src
    }

    /// 1-based line and column (in characters) of a byte offset.
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        let line = self.starts.partition_point(|&s| s <= offset).max(1);
        let start = self.starts[line - 1];
        let end = offset.min(self.src.len()).max(start);
        let col = self
            .src
            .get(start..end)
            .map_or(end - start, |s| s.chars().count())
            + 1;
        (line, col)
    }
}

/// A TOML file that does not parse into its config type, located at the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}:{line}:{col}: field `{field}`: {message}", file.display())]
pub struct TomlFieldError {
    /// The file.
    pub file: std::path::PathBuf,
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub col: usize,
    /// The field's path (`contrast.rounds`; `(file)` for the whole file).
    pub field: String,
    /// What is wrong.
    pub message: String,
}

/// Parses `text` (the contents of `file`) as `T`, an error naming the file, line, column and
/// field.
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &Path,
) -> Result<T, TomlFieldError> {
    let de = toml::Deserializer::new(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let field = e
            .path()
            .to_string()
            .split('.')
            .filter(|seg| !seg.starts_with("$__serde_spanned"))
            .collect::<Vec<_>>()
            .join(".");
        let inner = e.into_inner();
        let (line, col) = LineIndex::new(text).line_col(inner.span().map_or(0, |s| s.start));
        TomlFieldError {
            file: file.to_path_buf(),
            line,
            col,
            field: if field == "." || field.is_empty() {
                "(file)".into()
            } else {
                field
            },
            message: inner.message().trim().to_string(),
        }
    })
}

/// Writes `rgb` (`width` × `height`, 8-bit RGB rows) to `path` as PNG: the plots draw into a
/// buffer with plotters and are encoded here, with the PNG encoder the rest of the crate uses.
pub fn write_rgb_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), String> {
    if rgb.len() as u64 != u64::from(width) * u64::from(height) * 3 {
        return Err(format!(
            "{} bytes for a {width}x{height} RGB image",
            rgb.len()
        ));
    }
    image::save_buffer_with_format(
        path,
        rgb,
        width,
        height,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    )
    .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fifo_is_refused_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("index.jsonl");
        let c = std::ffi::CString::new(fifo.as_os_str().as_encoded_bytes()).unwrap();
        // SAFETY: `c` is a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = open_regular(&fifo).unwrap_err().to_string();
        assert!(e.contains("index.jsonl") && e.contains("a FIFO"), "{e}");
        let e = read_capped(dir.path(), 10).unwrap_err().to_string();
        assert!(e.contains("a directory"), "{e}");
    }

    #[test]
    fn reads_are_capped_and_claims_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        std::fs::write(&p, b"0123456789").unwrap();
        assert_eq!(read_capped(&p, 10).unwrap().len(), 10);
        let e = read_capped(&p, 9).unwrap_err().to_string();
        assert!(e.contains("a.json") && e.contains("10 bytes"), "{e}");
        assert_eq!(claimed_bytes(&[("steps", 3), ("d", 5)], 4), Some(60));
        assert_eq!(claimed_bytes(&[("steps", u64::MAX / 2), ("d", 3)], 4), None);
        assert_eq!(
            describe_claim(&[("steps", 3), ("d", 5)], 4),
            "steps 3 × d 5 × 4 bytes"
        );
    }

    #[test]
    fn an_existing_output_is_refused_unless_forced() {
        let dir = tempfile::tempdir().unwrap();
        assert!(present(dir.path(), &["x"]).is_none());
        std::fs::write(dir.path().join("x"), b"1").unwrap();
        let what = present(dir.path(), &["x", "y"]);
        assert_eq!(what.as_deref(), Some("x"));
        let e = refuse_existing(dir.path(), what.clone(), false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--force") && e.contains('x'), "{e}");
        refuse_existing(dir.path(), what, true).unwrap();
    }
}
