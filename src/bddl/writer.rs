//! Writes a [`Problem`] back in the BDDL dialect.

use std::fmt::Write;

use super::{Declaration, Predicate, Problem};

/// The text of `problem`, laid out like LIBERO's files.
pub fn write(problem: &Problem) -> String {
    let mut out = String::new();
    // Writing to a String cannot fail; the results are ignored on purpose.
    let _ = write_into(problem, &mut out);
    out
}

fn write_into(p: &Problem, out: &mut String) -> std::fmt::Result {
    writeln!(out, "(define (problem {})", p.name)?;
    writeln!(out, "  (:domain {})", p.domain)?;
    writeln!(out, "  (:language {})", p.language)?;
    writeln!(out, "  (:regions")?;
    for r in &p.regions {
        writeln!(out, "    ({}", r.local_name())?;
        writeln!(out, "      (:target {})", r.target)?;
        if !r.ranges.is_empty() {
            writeln!(out, "      (:ranges (")?;
            for [a, b, c, d] in &r.ranges {
                writeln!(out, "          ({a} {b} {c} {d})")?;
            }
            writeln!(out, "        )")?;
            writeln!(out, "      )")?;
        }
        if let Some((lo, hi)) = r.yaw_rotation {
            writeln!(out, "      (:yaw_rotation (")?;
            writeln!(out, "          ({lo} {hi})")?;
            writeln!(out, "        )")?;
            writeln!(out, "      )")?;
        }
        if let Some([a, b, c, d]) = r.rgba {
            writeln!(out, "      (:rgba ({a} {b} {c} {d}))")?;
        }
        writeln!(out, "    )")?;
    }
    writeln!(out, "  )")?;
    writeln!(out)?;
    write_decls(out, ":fixtures", &p.fixtures)?;
    write_decls(out, ":objects", &p.objects)?;
    writeln!(out, "  (:obj_of_interest")?;
    for name in &p.obj_of_interest {
        writeln!(out, "    {name}")?;
    }
    writeln!(out, "  )")?;
    writeln!(out)?;
    writeln!(out, "  (:init")?;
    for pred in &p.init {
        writeln!(out, "    {}", predicate(pred))?;
    }
    writeln!(out, "  )")?;
    writeln!(out)?;
    writeln!(out, "  (:goal")?;
    writeln!(out, "    {}", predicate(&p.goal))?;
    writeln!(out, "  )")?;
    writeln!(out, ")")
}

/// Groups consecutive declarations of one type on a line: `a b - type`.
fn write_decls(out: &mut String, section: &str, decls: &[Declaration]) -> std::fmt::Result {
    writeln!(out, "  ({section}")?;
    let mut i = 0;
    while i < decls.len() {
        let ty = &decls[i].type_name;
        let mut j = i;
        let mut names = Vec::new();
        while j < decls.len() && decls[j].type_name == *ty {
            names.push(decls[j].name.as_str());
            j += 1;
        }
        writeln!(out, "    {} - {ty}", names.join(" "))?;
        i = j;
    }
    writeln!(out, "  )")?;
    writeln!(out)
}

/// One predicate as an s-expression, with LIBERO's spelling of the names.
pub fn predicate(p: &Predicate) -> String {
    match p {
        Predicate::On(a, b) => format!("(On {a} {b})"),
        Predicate::In(a, b) => format!("(In {a} {b})"),
        Predicate::Open(a) => format!("(Open {a})"),
        Predicate::Close(a) => format!("(Close {a})"),
        Predicate::TurnOn(a) => format!("(Turnon {a})"),
        Predicate::TurnOff(a) => format!("(Turnoff {a})"),
        Predicate::Up(a) => format!("(Up {a})"),
        Predicate::Not(inner) => format!("(Not {})", predicate(inner)),
        Predicate::And(ps) | Predicate::Or(ps) => {
            let head = if matches!(p, Predicate::And(_)) {
                "And"
            } else {
                "Or"
            };
            let mut s = format!("({head}");
            for q in ps {
                s.push(' ');
                s.push_str(&predicate(q));
            }
            s.push(')');
            s
        }
    }
}
