//! Parser for LIBERO's BDDL dialect (SPEC §2) into a typed [`Problem`].
//!
//! Pure: [`parse`] takes the source text and the file name (used only in error messages).
//! Parsing has two stages: syntax and shape ([`parse_syntax`]), then a resolved check
//! ([`validate`]) that every name used in `:regions`, `:obj_of_interest`, `:init` and `:goal` is
//! declared. [`Problem::to_bddl`] writes a problem back in the same dialect.

#![warn(missing_docs)]

mod error;
mod region;
mod sexpr;
mod validate;
mod writer;

use std::fmt;
use std::path::Path;

pub use error::{BddlError, ErrorKind, Pos, short_number};
pub use sexpr::MAX_DEPTH;
use sexpr::Sexpr;
pub use validate::validate;

/// Largest BDDL file read (LIBERO's are under 10 kB).
pub const MAX_FILE_BYTES: u64 = 4 << 20;
/// Region coordinates lie within ±this many metres of the target's origin (the table is
/// 1.0 × 1.2 m).
pub const MAX_COORD_M: f64 = 10.0;
/// Yaw bounds lie within ±this many radians.
pub const MAX_YAW_RAD: f64 = 2.0 * std::f64::consts::PI;

/// Section keywords of a problem, in the order the writer emits them.
pub const SECTIONS: [&str; 8] = [
    ":domain",
    ":language",
    ":regions",
    ":fixtures",
    ":objects",
    ":obj_of_interest",
    ":init",
    ":goal",
];

pub(crate) fn is_section_keyword(word: &str) -> bool {
    SECTIONS.iter().any(|s| s.eq_ignore_ascii_case(word))
}

/// A typed declaration `name - type`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Declaration {
    /// The declared name, e.g. `akita_black_bowl_1`.
    pub name: String,
    /// Its type, e.g. `akita_black_bowl`.
    pub type_name: String,
}

/// A region. `name` is the full name `<target>_<region>`, e.g. `main_table_plate_region`.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    /// Full name `<target>_<region>`.
    pub name: String,
    /// The fixture or object the region belongs to, e.g. `main_table`.
    pub target: String,
    /// Boxes `[x_min, y_min, x_max, y_max]` in the target's frame (table frame for the table).
    pub ranges: Vec<[f64; 4]>,
    /// Yaw range `(lo, hi)` in radians for objects spawned here.
    pub yaw_rotation: Option<(f64, f64)>,
    /// Colour `[r, g, b, a]` in 0..1 for drawing the region, if given.
    pub rgba: Option<[f64; 4]>,
}

impl Region {
    /// The region's own name, without the `<target>_` prefix (what the file spells).
    pub fn local_name(&self) -> &str {
        self.name
            .strip_prefix(&self.target)
            .and_then(|rest| rest.strip_prefix('_'))
            .unwrap_or(&self.name)
    }

    /// Centre of the first range, if any.
    pub fn center_xy(&self) -> Option<[f64; 2]> {
        self.ranges
            .first()
            .map(|r| [(r[0] + r[2]) / 2.0, (r[1] + r[3]) / 2.0])
    }
}

/// A predicate of `:init` or `:goal`. Names are matched case-insensitively in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Predicate {
    /// `(On a b)`: `a` rests on `b`.
    On(String, String),
    /// `(In a b)`: `a` is inside region `b` (e.g. a drawer's interior site).
    In(String, String),
    /// `(Open a)`: articulated `a` is open.
    Open(String),
    /// `(Close a)`: articulated `a` is closed.
    Close(String),
    /// `(TurnOn a)`: `a` (e.g. a stove) is switched on.
    TurnOn(String),
    /// `(TurnOff a)`: `a` is switched off.
    TurnOff(String),
    /// `(Up a)`: `a` is lifted off the table.
    Up(String),
    /// Negation.
    Not(Box<Predicate>),
    /// Conjunction of at least one predicate.
    And(Vec<Predicate>),
    /// Disjunction of at least one predicate.
    Or(Vec<Predicate>),
}

impl Predicate {
    /// Every name the predicate refers to, in order.
    pub fn names(&self) -> Vec<&str> {
        let mut out = Vec::new();
        self.collect_names(&mut out);
        out
    }

    fn collect_names<'a>(&'a self, out: &mut Vec<&'a str>) {
        match self {
            Predicate::On(a, b) | Predicate::In(a, b) => {
                out.push(a);
                out.push(b);
            }
            Predicate::Open(a)
            | Predicate::Close(a)
            | Predicate::TurnOn(a)
            | Predicate::TurnOff(a)
            | Predicate::Up(a) => out.push(a),
            Predicate::Not(p) => p.collect_names(out),
            Predicate::And(ps) | Predicate::Or(ps) => {
                for p in ps {
                    p.collect_names(out);
                }
            }
        }
    }
}

impl fmt::Display for Predicate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&writer::predicate(self))
    }
}

/// A parsed BDDL problem.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// The problem name, e.g. `LIBERO_Tabletop_Manipulation`.
    pub name: String,
    /// The domain name, e.g. `robosuite`.
    pub domain: String,
    /// The instruction, whitespace collapsed.
    pub language: String,
    /// The `:regions` section.
    pub regions: Vec<Region>,
    /// The `:fixtures` section: things fixed in the scene (table, cabinet, …).
    pub fixtures: Vec<Declaration>,
    /// The `:objects` section: movable objects.
    pub objects: Vec<Declaration>,
    /// The `:obj_of_interest` section: the names the task is about.
    pub obj_of_interest: Vec<String>,
    /// The `:init` section: facts that hold at reset.
    pub init: Vec<Predicate>,
    /// The `:goal`, a single predicate (an `And` for several).
    pub goal: Predicate,
}

impl Problem {
    /// Writes the problem in the BDDL dialect; [`parse`] reads it back to an equal problem.
    pub fn to_bddl(&self) -> String {
        writer::write(self)
    }

    /// The region with this full name.
    pub fn region(&self, full_name: &str) -> Option<&Region> {
        self.regions.iter().find(|r| r.name == full_name)
    }

    /// The declared type of a fixture or object.
    pub fn type_of(&self, name: &str) -> Option<&str> {
        self.fixtures
            .iter()
            .chain(&self.objects)
            .find(|d| d.name == name)
            .map(|d| d.type_name.as_str())
    }
}

/// A problem together with the source positions the resolved check needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Parsed {
    /// The problem itself.
    pub problem: Problem,
    /// Every name used by reference, with where and in which section.
    pub references: Vec<Reference>,
    /// Every declaration, with its position.
    pub declared_at: Vec<(String, Pos)>,
    /// The position of each region's name, in the order of `problem.regions`.
    pub region_at: Vec<Pos>,
}

/// A use of a name outside the declarations.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// The name used.
    pub name: String,
    /// Where it occurs.
    pub pos: Pos,
    /// In which section.
    pub kind: ReferenceKind,
}

/// Where a [`Reference`] occurs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReferenceKind {
    /// The `:target` of a region.
    RegionTarget,
    /// In `:obj_of_interest`.
    ObjOfInterest,
    /// In `:init`.
    Init,
    /// In `:goal`.
    Goal,
}

/// Parses and validates a problem. `file` is used only in error messages.
pub fn parse(src: &str, file: &Path) -> Result<Problem, BddlError> {
    let parsed = parse_syntax(src, file)?;
    validate(&parsed, file)?;
    Ok(parsed.problem)
}

/// Syntax and shape only: parentheses, sections, ranges, predicates; no name resolution.
pub fn parse_syntax(src: &str, file: &Path) -> Result<Parsed, BddlError> {
    let err = |pos: Pos, kind: ErrorKind| BddlError {
        file: file.to_path_buf(),
        pos,
        kind,
    };
    let forms = sexpr::read_all(src).map_err(|(pos, kind)| err(pos, kind))?;
    let mut forms = forms.into_iter();
    let Some(define) = forms.next() else {
        return Err(err(Pos { line: 1, col: 1 }, ErrorKind::Empty));
    };
    if let Some(extra) = forms.next() {
        return Err(err(extra.pos(), ErrorKind::Trailing));
    }
    let mut builder = Builder::default();
    builder
        .define(&define)
        .map_err(|(pos, kind)| err(pos, kind))?;
    let end = match &define {
        Sexpr::List { close, .. } => *close,
        other => other.pos(),
    };
    builder.finish(end).map_err(|(pos, kind)| err(pos, kind))
}

type Res<T> = Result<T, (Pos, ErrorKind)>;

fn expected(node: &Sexpr, what: &str) -> (Pos, ErrorKind) {
    (
        node.pos(),
        ErrorKind::Expected {
            expected: what.to_string(),
            found: node.describe(),
        },
    )
}

fn expect_atom<'a>(node: &'a Sexpr, what: &str) -> Res<&'a str> {
    node.atom().ok_or_else(|| expected(node, what))
}

fn expect_list<'a>(node: &'a Sexpr, what: &str) -> Res<&'a [Sexpr]> {
    node.list().ok_or_else(|| expected(node, what))
}

fn number(node: &Sexpr) -> Res<f64> {
    let word = expect_atom(node, "a number")?;
    word.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| (node.pos(), ErrorKind::NotANumber(word.to_string())))
}

fn numbers(node: &Sexpr) -> Res<Vec<f64>> {
    expect_list(node, "a list of numbers")?
        .iter()
        .map(number)
        .collect()
}

#[derive(Default)]
struct Builder {
    name: Option<String>,
    domain: Option<String>,
    language: Option<String>,
    regions: Option<Vec<Region>>,
    fixtures: Option<Vec<Declaration>>,
    objects: Option<Vec<Declaration>>,
    obj_of_interest: Option<Vec<String>>,
    init: Option<Vec<Predicate>>,
    goal: Option<Predicate>,
    references: Vec<Reference>,
    declared_at: Vec<(String, Pos)>,
    region_at: Vec<Pos>,
}

impl Builder {
    fn define(&mut self, node: &Sexpr) -> Res<()> {
        let items = expect_list(node, "`(define ...)`")?;
        let head = items
            .first()
            .ok_or_else(|| expected(node, "`(define (problem NAME) ...)`"))?;
        if !head
            .atom()
            .is_some_and(|a| a.eq_ignore_ascii_case("define"))
        {
            return Err(expected(head, "`define`"));
        }
        let problem = items
            .get(1)
            .ok_or_else(|| expected(node, "`(problem NAME)` after `define`"))?;
        match problem.list() {
            Some([kw, name]) if kw.atom().is_some_and(|a| a.eq_ignore_ascii_case("problem")) => {
                self.name = Some(expect_atom(name, "a problem name")?.to_string());
            }
            _ => return Err(expected(problem, "`(problem NAME)`")),
        }
        for section in &items[2..] {
            self.section(section)?;
        }
        Ok(())
    }

    fn section(&mut self, node: &Sexpr) -> Res<()> {
        let items = expect_list(node, "a section such as `(:init ...)`")?;
        let head = items
            .first()
            .ok_or_else(|| expected(node, "a section keyword such as `:init`"))?;
        let kw = expect_atom(head, "a section keyword such as `:init`")?;
        let key = kw.to_ascii_lowercase();
        let body = &items[1..];
        let dup = || (head.pos(), ErrorKind::DuplicateSection(kw.to_string()));
        match key.as_str() {
            ":domain" => {
                let word = match body {
                    [one] => expect_atom(one, "a domain name")?,
                    _ => return Err(expected(node, "`(:domain NAME)`")),
                };
                replace(&mut self.domain, word.to_string()).map_err(|_| dup())
            }
            ":language" => {
                let text = match body {
                    [Sexpr::Text { text, .. }] => text.clone(),
                    [] => String::new(),
                    [other, ..] => return Err(expected(other, "instruction text")),
                };
                replace(&mut self.language, text).map_err(|_| dup())
            }
            ":regions" => {
                let regions = body
                    .iter()
                    .map(|r| self.region(r))
                    .collect::<Res<Vec<_>>>()?;
                replace(&mut self.regions, regions).map_err(|_| dup())
            }
            ":fixtures" => {
                let decls = self.declarations(body, node)?;
                replace(&mut self.fixtures, decls).map_err(|_| dup())
            }
            ":objects" => {
                let decls = self.declarations(body, node)?;
                replace(&mut self.objects, decls).map_err(|_| dup())
            }
            ":obj_of_interest" => {
                let mut names = Vec::new();
                for item in body {
                    let name = expect_atom(item, "an object name")?;
                    self.reference(name, item.pos(), ReferenceKind::ObjOfInterest);
                    names.push(name.to_string());
                }
                replace(&mut self.obj_of_interest, names).map_err(|_| dup())
            }
            ":init" => {
                let preds = body
                    .iter()
                    .map(|p| self.predicate(p, ReferenceKind::Init))
                    .collect::<Res<Vec<_>>>()?;
                replace(&mut self.init, preds).map_err(|_| dup())
            }
            ":goal" => {
                if body.is_empty() {
                    return Err((head.pos(), ErrorKind::EmptyGoal));
                }
                let mut preds = body
                    .iter()
                    .map(|p| self.predicate(p, ReferenceKind::Goal))
                    .collect::<Res<Vec<_>>>()?;
                let goal = if preds.len() == 1 {
                    preds.remove(0)
                } else {
                    Predicate::And(preds)
                };
                replace(&mut self.goal, goal).map_err(|_| dup())
            }
            _ => Err((head.pos(), ErrorKind::UnknownSection(kw.to_string()))),
        }
    }

    fn reference(&mut self, name: &str, pos: Pos, kind: ReferenceKind) {
        self.references.push(Reference {
            name: name.to_string(),
            pos,
            kind,
        });
    }

    fn region(&mut self, node: &Sexpr) -> Res<Region> {
        let items = expect_list(node, "a region `(NAME (:target T) ...)`")?;
        let head = items
            .first()
            .ok_or_else(|| expected(node, "a region name"))?;
        let local = expect_atom(head, "a region name")?;
        let mut target = None;
        let mut ranges = Vec::new();
        let mut yaw_rotation = None;
        let mut rgba = None;
        for prop in &items[1..] {
            let parts = expect_list(prop, "a region property such as `(:target T)`")?;
            let key_node = parts
                .first()
                .ok_or_else(|| expected(prop, "a region property keyword"))?;
            let key = expect_atom(key_node, "a region property keyword")?;
            let rest = &parts[1..];
            match key.to_ascii_lowercase().as_str() {
                ":target" => match rest {
                    [t] => {
                        let t = expect_atom(t, "a target name")?;
                        self.reference(t, rest[0].pos(), ReferenceKind::RegionTarget);
                        target = Some(t.to_string());
                    }
                    _ => return Err(expected(prop, "`(:target NAME)`")),
                },
                ":ranges" => ranges.extend(region::ranges(prop, rest)?),
                ":yaw_rotation" => yaw_rotation = Some(region::yaw_rotation(prop, rest)?),
                ":rgba" => rgba = Some(region::rgba(prop, rest)?),
                _ => {
                    return Err((
                        key_node.pos(),
                        ErrorKind::UnknownRegionProperty(key.to_string()),
                    ));
                }
            }
        }
        let target =
            target.ok_or_else(|| (head.pos(), ErrorKind::RegionWithoutTarget(local.into())))?;
        self.region_at.push(head.pos());
        Ok(Region {
            name: format!("{target}_{local}"),
            target,
            ranges,
            yaw_rotation,
            rgba,
        })
    }

    /// Typed lists: `a b - type c - type2`.
    fn declarations(&mut self, body: &[Sexpr], section: &Sexpr) -> Res<Vec<Declaration>> {
        let mut out = Vec::new();
        let mut pending: Vec<(&str, Pos)> = Vec::new();
        let mut iter = body.iter();
        while let Some(item) = iter.next() {
            let word = expect_atom(item, "a name or `-`")?;
            if word == "-" {
                let ty_node = iter
                    .next()
                    .ok_or_else(|| expected(section, "a type after `-`"))?;
                let ty = expect_atom(ty_node, "a type name")?;
                if pending.is_empty() {
                    return Err(expected(item, "names before `- TYPE`"));
                }
                for (name, pos) in pending.drain(..) {
                    self.declared_at.push((name.to_string(), pos));
                    out.push(Declaration {
                        name: name.to_string(),
                        type_name: ty.to_string(),
                    });
                }
            } else {
                pending.push((word, item.pos()));
            }
        }
        if let Some((name, pos)) = pending.first() {
            return Err((*pos, ErrorKind::UntypedDeclaration(name.to_string())));
        }
        Ok(out)
    }

    fn predicate(&mut self, node: &Sexpr, kind: ReferenceKind) -> Res<Predicate> {
        let items = expect_list(node, "a predicate such as `(On a b)`")?;
        let head = items
            .first()
            .ok_or_else(|| expected(node, "a predicate name"))?;
        let name = expect_atom(head, "a predicate name")?;
        let args = &items[1..];
        let lower = name.to_ascii_lowercase();
        match lower.as_str() {
            "and" | "or" => {
                if args.is_empty() {
                    return Err((head.pos(), ErrorKind::EmptyConnective(name.to_string())));
                }
                let ps = args
                    .iter()
                    .map(|a| self.predicate(a, kind))
                    .collect::<Res<Vec<_>>>()?;
                Ok(if lower == "and" {
                    Predicate::And(ps)
                } else {
                    Predicate::Or(ps)
                })
            }
            "not" => match args {
                [inner] => Ok(Predicate::Not(Box::new(self.predicate(inner, kind)?))),
                _ => Err(arity(head, name, 1, args.len())),
            },
            "on" | "in" => {
                let [a, b] = args else {
                    return Err(arity(head, name, 2, args.len()));
                };
                let a_name = self.name_arg(a, kind)?;
                let b_name = self.name_arg(b, kind)?;
                Ok(if lower == "on" {
                    Predicate::On(a_name, b_name)
                } else {
                    Predicate::In(a_name, b_name)
                })
            }
            "open" | "close" | "turnon" | "turnoff" | "up" => {
                let [a] = args else {
                    return Err(arity(head, name, 1, args.len()));
                };
                let a = self.name_arg(a, kind)?;
                Ok(match lower.as_str() {
                    "open" => Predicate::Open(a),
                    "close" => Predicate::Close(a),
                    "turnon" => Predicate::TurnOn(a),
                    "turnoff" => Predicate::TurnOff(a),
                    _ => Predicate::Up(a),
                })
            }
            _ => Err((head.pos(), ErrorKind::UnknownPredicate(name.to_string()))),
        }
    }

    fn name_arg(&mut self, node: &Sexpr, kind: ReferenceKind) -> Res<String> {
        let name = expect_atom(node, "an object, fixture or region name")?;
        self.reference(name, node.pos(), kind);
        Ok(name.to_string())
    }

    fn finish(self, end: Pos) -> Res<Parsed> {
        let missing = |s: &str| (end, ErrorKind::MissingSection(s.to_string()));
        Ok(Parsed {
            problem: Problem {
                name: self.name.unwrap_or_default(),
                domain: self.domain.ok_or_else(|| missing(":domain"))?,
                language: self.language.ok_or_else(|| missing(":language"))?,
                regions: self.regions.unwrap_or_default(),
                fixtures: self.fixtures.unwrap_or_default(),
                objects: self.objects.unwrap_or_default(),
                obj_of_interest: self.obj_of_interest.unwrap_or_default(),
                init: self.init.ok_or_else(|| missing(":init"))?,
                goal: self.goal.ok_or_else(|| missing(":goal"))?,
            },
            references: self.references,
            declared_at: self.declared_at,
            region_at: self.region_at,
        })
    }
}

/// `v` lies within `[-limit, limit]`.
fn within(pos: Pos, field: &str, v: f64, limit: f64, unit: &'static str) -> Res<()> {
    if (-limit..=limit).contains(&v) {
        return Ok(());
    }
    Err((
        pos,
        ErrorKind::OutOfRange {
            field: field.to_string(),
            value: v,
            lo: -limit,
            hi: limit,
            unit,
        },
    ))
}

/// A `:ranges` box: coordinates within [`MAX_COORD_M`], minimum not above maximum.
fn check_range(pos: Pos, r: &[f64; 4]) -> Res<()> {
    for &v in r {
        within(pos, ":ranges", v, MAX_COORD_M, " m")?;
    }
    for (axis, lo, hi) in [("x", r[0], r[2]), ("y", r[1], r[3])] {
        if lo > hi {
            let (lo_name, hi_name) = if axis == "x" {
                ("x_min", "x_max")
            } else {
                ("y_min", "y_max")
            };
            return Err((
                pos,
                ErrorKind::Inverted {
                    field: ":ranges".into(),
                    lo_name,
                    lo,
                    hi_name,
                    hi,
                },
            ));
        }
    }
    Ok(())
}

fn arity(head: &Sexpr, name: &str, expected: usize, found: usize) -> (Pos, ErrorKind) {
    (
        head.pos(),
        ErrorKind::PredicateArity {
            name: name.to_string(),
            expected,
            found,
        },
    )
}

/// Sets `slot` once; a second set is a duplicate.
fn replace<T>(slot: &mut Option<T>, value: T) -> Result<(), ()> {
    if slot.is_some() {
        return Err(());
    }
    *slot = Some(value);
    Ok(())
}

#[cfg(test)]
mod tests;
