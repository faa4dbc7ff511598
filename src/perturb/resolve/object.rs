//! The object families (issue 25): names resolved against the task's objects, level
//! parameters filled in, replacement assets checked.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::perturb::spec::{ObjectLookDefault, PatternParams, TABLE};
use crate::perturb::texture::{Pattern, PatternKind};

/// A new look for one object: every geom of its body tree gets a material of its own.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectLookPlan {
    /// The object's instance name.
    pub object: String,
    /// Its new look.
    pub look: ObjectLook,
}

/// How an object looks.
#[derive(Debug, Clone, PartialEq)]
pub enum ObjectLook {
    /// A flat colour, RGB 0..1.
    Flat {
        /// The colour.
        rgb: [f64; 3],
    },
    /// A generated pattern, mapped uniformly at `repeat_per_m` repeats per metre.
    Pattern {
        /// The pattern.
        pattern: Pattern,
        /// Repeats per metre.
        repeat_per_m: f64,
    },
}

/// Mass and friction factors for one object (or `table`).
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectPhysicsPlan {
    /// The object's instance name, or `table`.
    pub object: String,
    /// Factor on the mass and inertia of every body of the object.
    pub mass_scale: Option<f64>,
    /// Factor on the friction of every geom of the object.
    pub friction_scale: Option<f64>,
}

/// Side of generated object textures, pixels.
pub const OBJECT_TEXTURE_PX: u32 = 128;

/// Which names an object field accepts besides movable objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Accept {
    fixtures: bool,
    table: bool,
}

impl Resolver<'_> {
    /// An object field: `target`, `plate`, `table` (when accepted) or an instance name.
    fn object_name(
        &self,
        p: &Perturbation,
        field: &str,
        name: &Spanned<String>,
        accept: Accept,
    ) -> Result<String, PerturbError> {
        let problem = &self.task.problem;
        let goal = problem.goal.names();
        let n = name.get_ref().as_str();
        let by_role = match n {
            spec::TARGET => goal.first().map(|s| s.to_string()),
            spec::PLATE => goal.get(1).map(|s| s.to_string()),
            _ => None,
        };
        if matches!(n, spec::TARGET | spec::PLATE) {
            let found = by_role.filter(|o| problem.objects.iter().any(|d| &d.name == o));
            return found.ok_or_else(|| {
                p.error(
                    name.span(),
                    field,
                    format!(
                        "task {} `{}` has no `{n}` object (goal {})",
                        self.task.index, self.task.name, problem.goal
                    ),
                )
            });
        }
        if n == TABLE && accept.table {
            return Ok(TABLE.to_string());
        }
        let objects = problem.objects.iter();
        let fixtures = problem
            .fixtures
            .iter()
            .filter(|d| accept.fixtures && d.type_name != "table");
        let known: Vec<&str> = objects.chain(fixtures).map(|d| d.name.as_str()).collect();
        if known.contains(&n) {
            return Ok(n.to_string());
        }
        let mut roles = vec![spec::TARGET, spec::PLATE];
        if accept.table {
            roles.push(TABLE);
        }
        Err(p.error(
            name.span(),
            field,
            format!(
                "unknown object `{n}` for task {} `{}` (use {} or one of: {})",
                self.task.index,
                self.task.name,
                roles.join(", "),
                known.join(", ")
            ),
        ))
    }

    /// `ObjectColour`: its plan.
    pub(super) fn object_colour(
        &self,
        p: &Perturbation,
        prefix: &str,
    ) -> Result<Plan, PerturbError> {
        let c = p
            .spec
            .object_colour
            .as_ref()
            .ok_or_else(|| missing(p, prefix))?;
        let accept = Accept {
            fixtures: true,
            table: false,
        };
        let object = self.object_name(
            p,
            &format!("{prefix}object_colour.object"),
            &c.object,
            accept,
        )?;
        let pattern = |kind, pp: &PatternParams| ObjectLook::Pattern {
            pattern: Pattern {
                kind,
                rgb_a: pp.rgb_a.0,
                rgb_b: pp.rgb_b.0,
                cells: pp.cells.0,
                size_px: OBJECT_TEXTURE_PX,
            },
            repeat_per_m: pp.repeat_per_m.0,
        };
        let look = if let Some(rgb) = c.rgb {
            ObjectLook::Flat { rgb: rgb.0 }
        } else if let Some(pp) = &c.checker {
            pattern(PatternKind::Checker, pp)
        } else if let Some(pp) = &c.stripe {
            pattern(PatternKind::Stripe, pp)
        } else {
            level_look(spec::colour_level(c.level.0))
        };
        Ok(Plan::ObjectLook(ObjectLookPlan { object, look }))
    }

    /// `ObjectSize`: its plan.
    pub(super) fn object_size(
        &self,
        p: &Perturbation,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Plan, PerturbError> {
        let s = p
            .spec
            .object_size
            .as_ref()
            .ok_or_else(|| missing(p, prefix))?;
        let accept = Accept {
            fixtures: false,
            table: false,
        };
        let object =
            self.object_name(p, &format!("{prefix}object_size.object"), &s.object, accept)?;
        // Drawn always, so an override does not change later draws.
        let grow = rng.gen_bool(0.5);
        let scale = s
            .scale
            .map_or_else(|| spec::size_scale(s.level.0, grow), |v| v.0);
        Ok(Plan::ObjectScale { object, scale })
    }

    /// `ObjectSwap`: its plan.
    pub(super) fn object_swap(&self, p: &Perturbation, prefix: &str) -> Result<Plan, PerturbError> {
        let s = p
            .spec
            .object_swap
            .as_ref()
            .ok_or_else(|| missing(p, prefix))?;
        let field = format!("{prefix}object_swap");
        let accept = Accept {
            fixtures: false,
            table: false,
        };
        let object = self.object_name(p, &format!("{field}.object"), &s.object, accept)?;
        let own_type = self.task.problem.type_of(&object).unwrap_or_default();
        let kinds: Vec<(String, std::ops::Range<usize>, String)> = match &s.with {
            Some(list) => list
                .0
                .iter()
                .enumerate()
                .map(|(i, k)| (k.get_ref().clone(), k.span(), format!("{field}.with[{i}]")))
                .collect(),
            None => spec::swap_kinds(s.level.0)
                .iter()
                .map(|k| (k.to_string(), s.object.span(), format!("{field}.level")))
                .collect(),
        };
        let mut chosen = None;
        let mut excluded = Vec::new();
        for (kind, span, kfield) in &kinds {
            if kind.is_empty() || !kind.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(p.error(
                    span.clone(),
                    kfield,
                    format!("object kind `{kind}` may use only letters, digits and `_`"),
                ));
            }
            let rel = format!(
                "{}/{kind}.xml",
                s.asset_dir.get_ref().0.trim_end_matches('/')
            );
            let asset = self.asset(p, kfield, span.clone(), &rel)?;
            let reason = if kind == own_type {
                Some("it is the object's own kind".to_string())
            } else {
                kind_excluded(kind, self.task)
            };
            match reason {
                Some(r) => excluded.push(format!("`{kind}` ({r})")),
                None if chosen.is_none() => chosen = Some((kind.clone(), asset)),
                None => {}
            }
        }
        let Some((kind, asset)) = chosen else {
            return Err(p.error(
                kinds.first().map_or(0..0, |k| k.1.clone()),
                &format!("{field}.with"),
                format!(
                    "no replacement kind may be used for task {} `{}`: {}",
                    self.task.index,
                    self.task.name,
                    excluded.join(", ")
                ),
            ));
        };
        Ok(Plan::ObjectSwap {
            object,
            kind,
            asset,
        })
    }

    /// `ObjectMass` and `ObjectFriction`: their plan.
    pub(super) fn object_physics(
        &self,
        p: &Perturbation,
        prefix: &str,
    ) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let (name, field, plan) = if let Some(m) = &spec.object_mass {
            let field = format!("{prefix}object_mass.object");
            let scale = m.scale.map_or_else(|| spec::mass_scale(m.level.0), |v| v.0);
            (&m.object, field, (Some(scale), None))
        } else if let Some(f) = &spec.object_friction {
            let field = format!("{prefix}object_friction.object");
            let scale = f
                .scale
                .map_or_else(|| spec::friction_scale(f.level.0), |v| v.0);
            (&f.object, field, (None, Some(scale)))
        } else {
            return Err(missing(p, prefix));
        };
        let accept = Accept {
            fixtures: false,
            table: plan.1.is_some(),
        };
        if plan.0.is_some() && name.get_ref() == TABLE {
            return Err(p.error(
                name.span(),
                &field,
                "the table is fixed to the world and has no mass to scale (use `target`, \
                 `plate` or a movable object)",
            ));
        }
        let object = self.object_name(p, &field, name, accept)?;
        Ok(Plan::ObjectPhysics(ObjectPhysicsPlan {
            object,
            mass_scale: plan.0,
            friction_scale: plan.1,
        }))
    }
}

fn level_look(d: ObjectLookDefault) -> ObjectLook {
    let pattern = |kind, a, b, cells| ObjectLook::Pattern {
        pattern: Pattern {
            kind,
            rgb_a: a,
            rgb_b: b,
            cells,
            size_px: OBJECT_TEXTURE_PX,
        },
        repeat_per_m: 10.0,
    };
    match d {
        ObjectLookDefault::Rgb(rgb) => ObjectLook::Flat { rgb },
        ObjectLookDefault::Checker(a, b, c) => pattern(PatternKind::Checker, a, b, c),
        ObjectLookDefault::Stripe(a, b, c) => pattern(PatternKind::Stripe, a, b, c),
    }
}
