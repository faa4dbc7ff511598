//! BDDL errors: where ([`Pos`]) and what ([`ErrorKind`]), printed as `file:line:col: message`.

use std::fmt;
use std::path::PathBuf;

/// A 1-based line and column in the source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub struct Pos {
    /// Line, from 1.
    pub line: usize,
    /// Column, from 1.
    pub col: usize,
}

impl fmt::Display for Pos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.col)
    }
}

/// A BDDL error: `file:line:col: message` on one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}:{}:{}: {kind}", file.display(), pos.line, pos.col)]
pub struct BddlError {
    /// The file, as given to [`parse`](super::parse).
    pub file: PathBuf,
    /// Where in it.
    pub pos: Pos,
    /// What went wrong.
    pub kind: ErrorKind,
}

/// What went wrong, with the data needed to say so.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ErrorKind {
    /// The file holds no form at all.
    #[error("empty file: expected `(define (problem NAME) ...)`")]
    Empty,
    /// A `(` is never closed.
    #[error("unbalanced parentheses: this '(' is never closed")]
    UnbalancedOpen,
    /// A `)` closes nothing.
    #[error("unbalanced parentheses: ')' without a matching '('")]
    UnbalancedClose,
    /// A section is still open when the next section keyword appears.
    #[error("unbalanced parentheses: this section is not closed before `({section}` at {at}")]
    UnclosedBeforeSection {
        /// The keyword of the section that opened while the earlier one was still open.
        section: String,
        /// Where that section opens.
        at: Pos,
    },
    /// A bare word sits at the top level, outside any list.
    #[error("{0} outside any list")]
    AtomOutsideList(String),
    /// Something follows the one `(define ...)` form.
    #[error("content after the `(define ...)` form")]
    Trailing,
    /// A node has the wrong shape for its place in the grammar.
    #[error("expected {expected}, found {found}")]
    Expected {
        /// What the grammar wanted here.
        expected: String,
        /// What the file has instead (see `Sexpr::describe`).
        found: String,
    },
    /// A section keyword is not one of [`SECTIONS`](super::SECTIONS).
    #[error("unknown section `{0}` (known: {known})", known = super::SECTIONS.join(", "))]
    UnknownSection(String),
    /// A section appears twice.
    #[error("duplicate section `{0}`")]
    DuplicateSection(String),
    /// A required section is absent.
    #[error("missing section `{0}`")]
    MissingSection(String),
    /// A region has a property other than `:target`, `:ranges`, `:yaw_rotation` or `:rgba`.
    #[error("unknown region property `{0}` (known: :target, :ranges, :yaw_rotation, :rgba)")]
    UnknownRegionProperty(String),
    /// A region has no `:target`; holds the region's name.
    #[error("region `{0}` has no `:target`")]
    RegionWithoutTarget(String),
    /// A `:ranges` box does not have exactly 4 numbers; holds the count found.
    #[error("a range has {0} numbers, expected 4 (x_min y_min x_max y_max)")]
    RangeArity(usize),
    /// A fixed-length property (`:yaw_rotation`, `:rgba`) has the wrong number of values.
    #[error("`{field}` has {found} numbers, expected {expected}")]
    Arity {
        /// The property.
        field: String,
        /// How many numbers it takes.
        expected: usize,
        /// How many it has.
        found: usize,
    },
    /// A word where a number is required does not parse as one.
    #[error("`{0}` is not a number")]
    NotANumber(String),
    /// A declared name is not followed by `- TYPE`.
    #[error("declaration without a type: `{0}` must be followed by `- TYPE`")]
    UntypedDeclaration(String),
    /// A predicate name is not one of LIBERO's.
    #[error(
        "unknown predicate `{0}` (known: On, In, Open, Close, TurnOn, TurnOff, Up, Not, And, Or)"
    )]
    UnknownPredicate(String),
    /// A predicate has the wrong number of arguments.
    #[error("predicate `{name}` takes {expected} argument(s), found {found}")]
    PredicateArity {
        /// The predicate, as spelled in the file.
        name: String,
        /// How many arguments it takes.
        expected: usize,
        /// How many it has.
        found: usize,
    },
    /// A name used in `:obj_of_interest`, `:init` or `:goal` is not declared.
    #[error("`{name}` in {context} is not declared (not a fixture, object or region)")]
    Undeclared {
        /// The undeclared name.
        name: String,
        /// The section it is used in.
        context: String,
    },
    /// A region with `:ranges` (or one in use) targets a name that is not declared.
    #[error("region `{region}` targets `{target}`, which is not a declared fixture or object")]
    UndeclaredTarget {
        /// The region's full name.
        region: String,
        /// Its `:target`.
        target: String,
    },
    /// A fixture, object or region name is declared twice.
    #[error("`{0}` is declared twice")]
    DuplicateName(String),
    /// Parentheses nest deeper than [`MAX_DEPTH`](super::MAX_DEPTH).
    #[error("parentheses nest deeper than {limit} levels")]
    TooDeep {
        /// The bound, [`MAX_DEPTH`](super::MAX_DEPTH).
        limit: usize,
    },
    /// A coordinate or yaw lies outside its bound ([`MAX_COORD_M`](super::MAX_COORD_M), [`MAX_YAW_RAD`](super::MAX_YAW_RAD)).
    #[error("`{field}` value {} is outside [{lo}, {hi}]{unit}", short_number(*value))]
    OutOfRange {
        /// The property, e.g. `:ranges`.
        field: String,
        /// The offending value.
        value: f64,
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
        /// Unit suffix for the message, e.g. ` m`.
        unit: &'static str,
    },
    /// A lower bound exceeds its upper bound (a range box, or a yaw range).
    #[error(
        "`{field}` is inverted: {lo_name} {} > {hi_name} {}",
        short_number(*lo),
        short_number(*hi)
    )]
    Inverted {
        /// The property, `:ranges` or `:yaw_rotation`.
        field: String,
        /// Name of the lower bound, e.g. `x_min`.
        lo_name: &'static str,
        /// Its value.
        lo: f64,
        /// Name of the upper bound, e.g. `x_max`.
        hi_name: &'static str,
        /// Its value.
        hi: f64,
    },
    /// `:goal` holds no predicate.
    #[error("`:goal` holds no predicate; an empty goal would be reached at the first step")]
    EmptyGoal,
    /// An `And` or `Or` has no operands; holds the connective as spelled.
    #[error("`({0})` has no operands; give at least one predicate")]
    EmptyConnective(String),
    /// A region on a table fixture has no `:ranges`.
    #[error(
        "region `{region}` is on the table `{target}` but has no `:ranges`; a table region needs at least one (x_min y_min x_max y_max) box"
    )]
    RegionWithoutRanges {
        /// The region's full name.
        region: String,
        /// The table fixture it targets.
        target: String,
    },
    /// The file is not valid UTF-8.
    #[error("not UTF-8 text")]
    NotUtf8,
    /// The file is larger than [`MAX_FILE_BYTES`](super::MAX_FILE_BYTES).
    #[error("file is {bytes} bytes; BDDL files are at most {limit} bytes")]
    TooLarge {
        /// The file's size in bytes.
        bytes: u64,
        /// The bound, [`MAX_FILE_BYTES`](super::MAX_FILE_BYTES).
        limit: u64,
    },
}

/// A number as written by a person: `1e308` rather than its 309 digits.
pub fn short_number(v: f64) -> String {
    if v != 0.0 && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}
