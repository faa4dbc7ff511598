//! The task registry: the BDDL files of a suite, in index order, named by index or by name.
//!
//! A suite directory holds `*.bddl` files and `order.txt`, which lists the file names one per
//! line (`#` comments allowed); line k is task k (SPEC §2 table order). Every `.bddl` file of
//! the directory must be listed exactly once.

#![warn(missing_docs)]

use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};

use crate::bddl::{self, BddlError, Problem};

/// The default suite, relative to the repository root.
pub const DEFAULT_SUITE_DIR: &str = "bddl/libero_spatial";

/// Errors while loading a suite or resolving a task reference.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// Reading `path` failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A BDDL file does not parse or validate.
    #[error(transparent)]
    Bddl(#[from] BddlError),
    /// `order.txt` lists a file that does not exist.
    #[error("{}:{line}: `{name}` is listed but there is no such file", order.display())]
    MissingFile {
        /// The `order.txt` file.
        order: PathBuf,
        /// Its 1-based line.
        line: usize,
        /// The listed file name.
        name: String,
    },
    /// `order.txt` lists a file twice.
    #[error("{}:{line}: `{name}` is listed twice", order.display())]
    Duplicate {
        /// The `order.txt` file.
        order: PathBuf,
        /// The 1-based line of the second listing.
        line: usize,
        /// The listed file name.
        name: String,
    },
    /// A `.bddl` file of the directory is not listed in `order.txt`.
    #[error("{}: `{}` is not listed in {}", dir.display(), file.display(), order.display())]
    Unlisted {
        /// The suite directory.
        dir: PathBuf,
        /// The unlisted file.
        file: PathBuf,
        /// The `order.txt` file.
        order: PathBuf,
    },
    /// The index is not below the suite's task count.
    #[error("task index {index} is out of range (the suite has {count} tasks)")]
    IndexOutOfRange {
        /// The index asked for.
        index: usize,
        /// The number of tasks in the suite.
        count: usize,
    },
    /// No task has this file stem, file name or prompt.
    #[error("unknown task `{0}` (use an index or a name from `safecast tasks list`)")]
    UnknownName(String),
}

/// How a task is named on the command line: by index or by name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TaskRef {
    /// The task's index in `order.txt`, from 0.
    Index(usize),
    /// A file stem, file name or prompt.
    Name(String),
}

impl TaskRef {
    /// `"3"` is an index; anything else is a name (file stem, file name or prompt).
    pub fn parse(s: &str) -> TaskRef {
        match s.trim().parse::<usize>() {
            Ok(i) => TaskRef::Index(i),
            Err(_) => TaskRef::Name(s.trim().to_string()),
        }
    }
}

impl std::str::FromStr for TaskRef {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(TaskRef::parse(s))
    }
}

impl fmt::Display for TaskRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TaskRef::Index(i) => write!(f, "{i}"),
            TaskRef::Name(n) => f.write_str(n),
        }
    }
}

/// One task of a suite.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// Position in `order.txt`, from 0.
    pub index: usize,
    /// The file stem, e.g. `pick_up_the_black_bowl_on_the_stove_and_place_it_on_the_plate`.
    pub name: String,
    /// The `.bddl` file.
    pub path: PathBuf,
    /// The parsed problem.
    pub problem: Problem,
}

impl Task {
    /// The instruction the policy receives: the problem's `:language`.
    pub fn prompt(&self) -> &str {
        &self.problem.language
    }
}

/// The tasks of a suite in index order.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskRegistry {
    /// The suite directory.
    pub dir: PathBuf,
    /// The tasks, `tasks[k].index == k`.
    pub tasks: Vec<Task>,
}

/// The suite directory to use when none is given: `./bddl/libero_spatial` if it exists,
/// otherwise the one in the source tree this binary was built from.
pub fn default_suite_dir() -> PathBuf {
    let local = PathBuf::from(DEFAULT_SUITE_DIR);
    if local.is_dir() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_SUITE_DIR)
}

/// Parses `order.txt`: file names with their 1-based line numbers.
pub fn parse_order(text: &str) -> Vec<(usize, String)> {
    text.lines()
        .enumerate()
        .filter_map(|(i, l)| {
            let l = l.split('#').next().unwrap_or("").trim();
            (!l.is_empty()).then(|| (i + 1, l.to_string()))
        })
        .collect()
}

impl TaskRegistry {
    /// Loads and validates every task of `dir`.
    pub fn load(dir: &Path) -> Result<TaskRegistry, TaskError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| TaskError::Io { path, source }
        };
        let order_path = dir.join("order.txt");
        let order_text = std::fs::read_to_string(&order_path).map_err(io(&order_path))?;
        let mut on_disk = BTreeSet::new();
        for entry in std::fs::read_dir(dir).map_err(io(dir))? {
            let path = entry.map_err(io(dir))?.path();
            if path.extension().is_some_and(|e| e == "bddl") {
                on_disk.insert(path);
            }
        }
        let mut tasks = Vec::new();
        let mut seen = BTreeSet::new();
        for (line, file_name) in parse_order(&order_text) {
            let path = dir.join(&file_name);
            if !seen.insert(path.clone()) {
                return Err(TaskError::Duplicate {
                    order: order_path,
                    line,
                    name: file_name,
                });
            }
            if !on_disk.contains(&path) {
                return Err(TaskError::MissingFile {
                    order: order_path,
                    line,
                    name: file_name,
                });
            }
            let src = read_bddl(&path)?;
            let problem = bddl::parse(&src, &path)?;
            let name = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            tasks.push(Task {
                index: tasks.len(),
                name,
                path,
                problem,
            });
        }
        if let Some(file) = on_disk.difference(&seen).next() {
            return Err(TaskError::Unlisted {
                dir: dir.to_path_buf(),
                file: file.clone(),
                order: order_path,
            });
        }
        tracing::debug!(dir = %dir.display(), tasks = tasks.len(), "task suite loaded");
        Ok(TaskRegistry {
            dir: dir.to_path_buf(),
            tasks,
        })
    }

    /// Loads [`default_suite_dir`].
    pub fn load_default() -> Result<TaskRegistry, TaskError> {
        Self::load(&default_suite_dir())
    }

    /// The task named by `r`: an index, a file stem, a file name, or the prompt itself.
    pub fn get(&self, r: &TaskRef) -> Result<&Task, TaskError> {
        match r {
            TaskRef::Index(i) => self.tasks.get(*i).ok_or(TaskError::IndexOutOfRange {
                index: *i,
                count: self.tasks.len(),
            }),
            TaskRef::Name(n) => {
                let stem = n.strip_suffix(".bddl").unwrap_or(n);
                let as_name = stem.replace(' ', "_");
                self.tasks
                    .iter()
                    .find(|t| t.name == stem || t.name == as_name || t.prompt() == n)
                    .ok_or_else(|| TaskError::UnknownName(n.clone()))
            }
        }
    }

    /// Shorthand for `get(&TaskRef::parse(s))`.
    pub fn find(&self, s: &str) -> Result<&Task, TaskError> {
        self.get(&TaskRef::parse(s))
    }

    /// Number of tasks.
    pub fn len(&self) -> usize {
        self.tasks.len()
    }

    /// Whether the suite has no task.
    pub fn is_empty(&self) -> bool {
        self.tasks.is_empty()
    }
}

/// Reads a BDDL file as UTF-8, refusing one larger than [`bddl::MAX_FILE_BYTES`] before
/// reading it whole; a FIFO, device or directory is refused ([`crate::files::open_regular`]).
pub fn read_bddl(path: &Path) -> Result<String, TaskError> {
    use std::io::Read as _;
    let io = |source| TaskError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = crate::files::open_regular(path).map_err(|e| match e {
        crate::files::FileError::Io { source, .. } => io(source),
        other => io(std::io::Error::other(other.detail())),
    })?;
    let mut bytes = Vec::new();
    file.take(bddl::MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    let at_start = |kind| {
        TaskError::Bddl(BddlError {
            file: path.to_path_buf(),
            pos: bddl::Pos { line: 1, col: 1 },
            kind,
        })
    };
    if bytes.len() as u64 > bddl::MAX_FILE_BYTES {
        return Err(at_start(bddl::ErrorKind::TooLarge {
            bytes: std::fs::metadata(path).map_or(bytes.len() as u64, |m| m.len()),
            limit: bddl::MAX_FILE_BYTES,
        }));
    }
    String::from_utf8(bytes).map_err(|e| {
        let before = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
        let col = before.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
        TaskError::Bddl(BddlError {
            file: path.to_path_buf(),
            pos: bddl::Pos { line, col },
            kind: bddl::ErrorKind::NotUtf8,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bddl::Predicate;

    fn registry() -> TaskRegistry {
        TaskRegistry::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_SUITE_DIR)).unwrap()
    }

    #[test]
    fn ten_tasks_in_spec_order() {
        let reg = registry();
        assert_eq!(reg.len(), 10);
        let wheres = [
            "between the plate and the ramekin",
            "next to the ramekin",
            "from table center",
            "on the cookie box",
            "in the top drawer of the wooden cabinet",
            "on the ramekin",
            "next to the cookie box",
            "on the stove",
            "next to the plate",
            "on the wooden cabinet",
        ];
        for (i, w) in wheres.iter().enumerate() {
            let t = &reg.tasks[i];
            assert_eq!(t.index, i);
            assert_eq!(
                t.prompt(),
                format!("pick up the black bowl {w} and place it on the plate")
            );
            assert_eq!(t.name, t.prompt().replace(' ', "_"));
        }
    }

    #[test]
    fn all_tasks_share_regions_objects_and_goal() {
        let reg = registry();
        let first = &reg.tasks[0].problem;
        let goal = Predicate::And(vec![Predicate::On(
            "akita_black_bowl_1".into(),
            "plate_1".into(),
        )]);
        for t in &reg.tasks {
            assert_eq!(t.problem.regions, first.regions);
            assert_eq!(t.problem.objects, first.objects);
            assert_eq!(t.problem.fixtures, first.fixtures);
            assert_eq!(t.problem.goal, goal);
        }
        // Only task 4 starts with the drawer open.
        for t in &reg.tasks {
            let open = t
                .problem
                .init
                .iter()
                .any(|p| matches!(p, Predicate::Open(_)));
            assert_eq!(open, t.index == 4, "task {}", t.index);
        }
    }

    #[test]
    fn lookup_by_index_name_and_prompt() {
        let reg = registry();
        let stove = "pick_up_the_black_bowl_on_the_stove_and_place_it_on_the_plate";
        assert_eq!(reg.find("7").unwrap().name, stove);
        assert_eq!(reg.find(stove).unwrap().index, 7);
        assert_eq!(reg.find(&format!("{stove}.bddl")).unwrap().index, 7);
        assert_eq!(reg.find(&stove.replace('_', " ")).unwrap().index, 7);
        assert!(matches!(
            reg.find("10"),
            Err(TaskError::IndexOutOfRange {
                index: 10,
                count: 10
            })
        ));
        assert!(matches!(reg.find("nope"), Err(TaskError::UnknownName(_))));
    }

    #[test]
    fn task_ref_parse() {
        assert_eq!(TaskRef::parse("3"), TaskRef::Index(3));
        assert_eq!(TaskRef::parse(" 3 "), TaskRef::Index(3));
        assert_eq!(TaskRef::parse("abc"), TaskRef::Name("abc".into()));
    }

    #[test]
    fn order_file_comments_and_blank_lines() {
        let o = parse_order("# c\n\na.bddl # x\n b.bddl\n");
        assert_eq!(o, vec![(3, "a.bddl".into()), (4, "b.bddl".into())]);
    }
}
