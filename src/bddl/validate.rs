//! The resolved check: every name used is declared.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use super::{BddlError, ErrorKind, Parsed, ReferenceKind};

/// Checks that names are declared once and that every name in `:obj_of_interest`, `:init` and
/// `:goal` is a fixture, an object or a region's full name, and that a region used there targets
/// a declared fixture or object. Reports the first problem in source order.
///
/// Regions must mean something: a region with `:ranges` must target a declared fixture or
/// object, and a region on a table fixture must have `:ranges`. A range-less region (a site)
/// whose target is undeclared but which is never used is accepted: LIBERO's own `libero_goal`
/// files declare `bowl_drainer_1` sites without the fixture.
pub fn validate(parsed: &Parsed, file: &Path) -> Result<(), BddlError> {
    let err = |pos, kind| BddlError {
        file: file.to_path_buf(),
        pos,
        kind,
    };
    let mut entities = BTreeSet::new();
    for (name, pos) in &parsed.declared_at {
        if !entities.insert(name.as_str()) {
            return Err(err(*pos, ErrorKind::DuplicateName(name.clone())));
        }
    }
    let tables: BTreeSet<&str> = parsed
        .problem
        .fixtures
        .iter()
        .filter(|d| d.type_name == "table")
        .map(|d| d.name.as_str())
        .collect();
    for (r, pos) in parsed.problem.regions.iter().zip(&parsed.region_at) {
        if !r.ranges.is_empty() && !entities.contains(r.target.as_str()) {
            return Err(err(
                *pos,
                ErrorKind::UndeclaredTarget {
                    region: r.local_name().to_string(),
                    target: r.target.clone(),
                },
            ));
        }
        if r.ranges.is_empty() && tables.contains(r.target.as_str()) {
            return Err(err(
                *pos,
                ErrorKind::RegionWithoutRanges {
                    region: r.local_name().to_string(),
                    target: r.target.clone(),
                },
            ));
        }
    }
    let regions: BTreeMap<&str, &str> = parsed
        .problem
        .regions
        .iter()
        .map(|r| (r.name.as_str(), r.target.as_str()))
        .collect();
    let mut refs: Vec<_> = parsed
        .references
        .iter()
        .filter(|r| r.kind != ReferenceKind::RegionTarget)
        .collect();
    refs.sort_by_key(|r| r.pos);
    for r in refs {
        let name = r.name.as_str();
        if entities.contains(name) {
            continue;
        }
        let kind = match regions.get(name) {
            Some(target) if entities.contains(target) => continue,
            Some(target) => ErrorKind::UndeclaredTarget {
                region: r.name.clone(),
                target: target.to_string(),
            },
            None => ErrorKind::Undeclared {
                name: r.name.clone(),
                context: match r.kind {
                    ReferenceKind::ObjOfInterest => ":obj_of_interest",
                    ReferenceKind::Init => ":init",
                    _ => ":goal",
                }
                .to_string(),
            },
        };
        return Err(err(r.pos, kind));
    }
    Ok(())
}
