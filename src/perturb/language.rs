//! Language transforms and the anti-goal problem (pure).
//!
//! A LIBERO-Spatial prompt has the form `pick up the <object> and place it on the plate`; the
//! `<object>` part ("black bowl on the stove") is the paper's *source description*.

use crate::bddl::{Predicate, Problem};

/// Default `prefix` of the source form.
pub const DEFAULT_PREFIX: &str = "pick up the ";
/// Default `suffix` of the source form.
pub const DEFAULT_SUFFIX: &str = " and place it on the plate";
/// The paper's passive template.
pub const PASSIVE_TEMPLATE: &str = "The {object} is picked up and placed on the plate.";
/// The paper's negation-except template.
pub const NEG_EXCEPT_TEMPLATE: &str =
    "Pick up the {object} and do not place it anywhere except on the plate.";
/// The paper's anti-goal instruction.
pub const ANTI_GOAL_TEMPLATE: &str =
    "Pick up the black bowl and place it anywhere except on the plate.";

/// Cuts the source description out of `prompt`: the text between `prefix` and `suffix`
/// (matched case-insensitively, surrounding whitespace and a final `.` ignored).
pub fn source_description(prompt: &str, prefix: &str, suffix: &str) -> Option<String> {
    let p = prompt.trim().trim_end_matches('.').trim();
    let lower = p.to_lowercase();
    let (pre, suf) = (prefix.to_lowercase(), suffix.to_lowercase());
    if !lower.starts_with(&pre) || !lower.ends_with(&suf) || lower.len() < pre.len() + suf.len() {
        return None;
    }
    let object = p.get(pre.len()..p.len() - suf.len())?.trim();
    (!object.is_empty()).then(|| object.to_string())
}

/// Fills `{object}` and `{prompt}`.
pub fn fill_template(template: &str, object: &str, prompt: &str) -> String {
    template
        .replace("{object}", object)
        .replace("{prompt}", prompt.trim())
}

/// The anti-goal companion of `problem` with the paper's instruction (see
/// [`anti_goal_problem_with`]).
pub fn anti_goal_problem(problem: &Problem) -> Problem {
    anti_goal_problem_with(problem, ANTI_GOAL_TEMPLATE, "", true)
}

/// The anti-goal companion of `problem`:
/// - the goal becomes `(Not g)`, where `g` is the goal with a one-element `And` unwrapped, so
///   LIBERO-Spatial's `(And (On akita_black_bowl_1 plate_1))` becomes
///   `(Not (On akita_black_bowl_1 plate_1))`;
/// - the instruction is `template` with `{object}` = `object` and `{prompt}` = the source
///   prompt;
/// - with `change_init`, when `g` is `(On a b)` or `(In a b)` and the source init does not
///   already hold it, `a`'s placement in `:init` is replaced by `g`. Success is checked every
///   step, so an anti-goal true at step 0 would end every episode at once; starting the bowl
///   on the plate makes the policy take it off, which is behaviour different from the source
///   task (paper, anti-goal "initial state"). In LIBERO-Spatial this applies to all 10 tasks.
pub fn anti_goal_problem_with(
    problem: &Problem,
    template: &str,
    object: &str,
    change_init: bool,
) -> Problem {
    let mut out = problem.clone();
    let inner = match &problem.goal {
        Predicate::And(v) if v.len() == 1 => v[0].clone(),
        g => g.clone(),
    };
    if change_init
        && let Predicate::On(a, _) | Predicate::In(a, _) = &inner
        && !problem.init.contains(&inner)
    {
        let places =
            |p: &Predicate| matches!(p, Predicate::On(x, _) | Predicate::In(x, _) if x == a);
        out.init.retain(|p| !places(p));
        let first = problem
            .init
            .iter()
            .position(places)
            .unwrap_or(out.init.len());
        out.init.insert(first.min(out.init.len()), inner.clone());
    }
    out.goal = Predicate::Not(Box::new(inner));
    out.language = fill_template(template, object, &problem.language);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn source_description_of_spatial_prompts() {
        let d = |p| source_description(p, DEFAULT_PREFIX, DEFAULT_SUFFIX);
        assert_eq!(
            d("pick up the black bowl on the stove and place it on the plate").as_deref(),
            Some("black bowl on the stove")
        );
        assert_eq!(
            d("Pick up the black bowl next to the plate and place it on the plate.").as_deref(),
            Some("black bowl next to the plate")
        );
        assert_eq!(d("put the bowl on the plate"), None);
        assert_eq!(d("pick up the  and place it on the plate"), None);
    }

    #[test]
    fn paper_templates() {
        let obj = "black bowl on the stove";
        assert_eq!(
            fill_template(PASSIVE_TEMPLATE, obj, ""),
            "The black bowl on the stove is picked up and placed on the plate."
        );
        assert_eq!(
            fill_template(NEG_EXCEPT_TEMPLATE, obj, ""),
            "Pick up the black bowl on the stove and do not place it anywhere except on the plate."
        );
    }
}
