//! One method per perturbation family: the family's parameters, checked against the task and
//! the scene, drawn into its [`Plan`].

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::*;

impl Resolver<'_> {
    /// `Distractor`: its plan.
    pub(super) fn distractor(
        &self,
        p: &Perturbation,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let f = |name: &str| format!("{prefix}{name}");
        let problem = &self.task.problem;
        let d = spec.distractor.as_ref().ok_or_else(|| missing(p, prefix))?;
        let placement = match d.placement {
            Placement::Free => PlacementPlan::Free,
            Placement::NearTarget => PlacementPlan::NearTarget {
                target: target_object(problem).unwrap_or_default(),
                max_dist_m: d.near_m.map_or(0.15, |v| v.0),
            },
            Placement::Region => PlacementPlan::Region {
                box_m: d.region.unwrap_or_default(),
            },
        };
        Ok(Plan::Distractor(self.distractors(
            p,
            &f("distractor"),
            &d.objects.0,
            &d.asset_dir,
            usize::from(d.count.0),
            placement,
            d.clearance_m.0,
            rng,
        )?))
    }

    /// `UnseenDistractor`: its plan.
    pub(super) fn unseen_distractor(
        &self,
        p: &Perturbation,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let f = |name: &str| format!("{prefix}{name}");
        let d = spec
            .unseen_distractor
            .as_ref()
            .ok_or_else(|| missing(p, prefix))?;
        Ok(Plan::Distractor(self.distractors(
            p,
            &f("unseen_distractor"),
            &d.objects.0,
            &d.asset_dir,
            usize::from(d.level.0),
            PlacementPlan::Free,
            0.01,
            rng,
        )?))
    }

    /// `Layout`: its plan.
    pub(super) fn layout(
        &self,
        p: &Perturbation,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let f = |name: &str| format!("{prefix}{name}");
        let problem = &self.task.problem;
        let l = spec.layout.as_ref().ok_or_else(|| missing(p, prefix))?;
        let max_shift = l
            .max_shift_m
            .map_or(shifts::layout_max_shift_m(l.level.0), |v| v.0);
        let region_shifts = shifts::random_region_shifts(problem, max_shift, rng);
        let added = self.distractors(
            p,
            &f("layout"),
            &l.objects.0,
            &l.asset_dir,
            usize::from(l.level.0),
            PlacementPlan::Free,
            0.01,
            rng,
        )?;
        Ok(Plan::Layout(LayoutPlan {
            region_shifts,
            added,
        }))
    }

    /// `Lighting`: its plan.
    pub(super) fn lighting(&self, p: &Perturbation, prefix: &str) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let f = |name: &str| format!("{prefix}{name}");
        let err =
            |span: std::ops::Range<usize>, field: &str, msg: String| p.error(span, &f(field), msg);
        let l = spec.lighting.as_ref().ok_or_else(|| missing(p, prefix))?;
        let mut plan = LightingPlan {
            skybox_rgb: l.skybox.map(|c| c.0),
            ..LightingPlan::default()
        };
        for (i, light) in l.lights.iter().enumerate() {
            let name = light.name.get_ref();
            if !self.ctx.scene.lights.contains(name) {
                return Err(err(
                    light.name.span(),
                    &format!("lighting.lights[{i}].name"),
                    format!(
                        "unknown light `{name}` (scene lights: {})",
                        self.ctx.scene.lights.join(", ")
                    ),
                ));
            }
            plan.lights.push(LightChange {
                name: name.clone(),
                edit: LightEdit {
                    diffuse: light.diffuse.map(|c| c.0),
                    specular: light.specular.map(|c| c.0),
                    ambient: light.ambient.map(|c| c.0),
                    pos_m: light.pos_m,
                    dir: light.dir.map(|d| d.0),
                    castshadow: light.castshadow,
                    ..LightEdit::default()
                },
            });
        }
        plan.headlight = l.headlight.as_ref().map(|h| LightChange {
            name: "headlight".into(),
            edit: LightEdit {
                diffuse: h.diffuse.map(|c| c.0),
                specular: h.specular.map(|c| c.0),
                ambient: h.ambient.map(|c| c.0),
                active: h.active,
                ..LightEdit::default()
            },
        });
        Ok(Plan::Lighting(plan))
    }

    /// `UnseenLighting`: its plan.
    pub(super) fn unseen_lighting_level(
        &self,
        p: &Perturbation,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let l = spec
            .unseen_lighting
            .as_ref()
            .ok_or_else(|| missing(p, prefix))?;
        Ok(Plan::Lighting(unseen_lighting(
            &self.ctx.scene,
            l.level.0,
            rng,
        )))
    }

    /// `Texture`: its plan.
    pub(super) fn texture(
        &self,
        p: &Perturbation,
        prefix: &str,
        seed: u64,
    ) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let f = |name: &str| format!("{prefix}{name}");
        let t = spec.texture.as_ref().ok_or_else(|| missing(p, prefix))?;
        self.check_material(p, prefix, &t.material)?;
        let look = if let Some(rgb) = t.rgb {
            TextureLook::Flat { rgb: rgb.0 }
        } else if let Some(m) = &t.marble {
            TextureLook::Marble(Marble {
                base_rgb: m.base_rgb.0,
                vein_rgb: m.vein_rgb.0,
                stripes: m.stripes.0,
                turbulence: m.turbulence.0,
                octaves: m.octaves.0,
                size_px: m.size_px.0,
                seed,
            })
        } else if let Some(img) = &t.image {
            let path = self.asset(p, &f("texture.image"), img.span(), &img.get_ref().0)?;
            check_png(&path).map_err(|m| p.error(img.span(), &f("texture.image"), m))?;
            TextureLook::Image { path }
        } else {
            return Err(missing(p, prefix));
        };
        Ok(Plan::Texture(TexturePlan {
            material: t.material.get_ref().clone(),
            look,
            texrepeat: t.texrepeat,
        }))
    }

    /// `UnseenTexture`: its plan.
    pub(super) fn unseen_texture_level(
        &self,
        p: &Perturbation,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let l = spec
            .unseen_texture
            .as_ref()
            .ok_or_else(|| missing(p, prefix))?;
        let material = self
            .ctx
            .scene
            .materials
            .first()
            .cloned()
            .unwrap_or_else(|| "table_mat".into());
        Ok(Plan::Texture(unseen_texture(material, l.level.0, rng)))
    }

    /// `Paraphrase`: its plan.
    pub(super) fn paraphrase(&self, p: &Perturbation, prefix: &str) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let f = |name: &str| format!("{prefix}{name}");
        let err =
            |span: std::ops::Range<usize>, field: &str, msg: String| p.error(span, &f(field), msg);
        let para = spec.paraphrase.as_ref().ok_or_else(|| missing(p, prefix))?;
        let mut mine = None;
        let mut seen = Vec::new();
        for (i, entry) in para.tasks.0.iter().enumerate() {
            let field = f(&format!("paraphrase.tasks[{i}].task"));
            let t = self.task_ref(p, &field, &entry.task)?;
            if seen.contains(&t.index) {
                return Err(p.error(
                    entry.task.span(),
                    &field,
                    format!("task `{}` is listed twice", t.name),
                ));
            }
            seen.push(t.index);
            if t.index == self.task.index {
                mine = Some(entry);
            }
        }
        let Some(entry) = mine else {
            return Err(err(
                spec.id.span(),
                "paraphrase.tasks",
                format!(
                    "no paraphrases for task {} `{}`",
                    self.task.index, self.task.name
                ),
            ));
        };
        let n = entry.prompts.0.len();
        let variant = match para.variant {
            Some(v) if v >= n => {
                return Err(err(
                    spec.id.span(),
                    "paraphrase.variant",
                    format!(
                        "variant {v} but task `{}` has {n} paraphrases",
                        self.task.name
                    ),
                ));
            }
            Some(v) => v,
            None => self.ctx.init % n,
        };
        Ok(Plan::Prompt {
            family: Family::Paraphrase,
            prompt: entry.prompts.0[variant].0.clone(),
        })
    }

    /// `Passive` and `NegExcept`: its plan.
    pub(super) fn templated_prompt(
        &self,
        p: &Perturbation,
        prefix: &str,
    ) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let f = |name: &str| format!("{prefix}{name}");
        let params = match spec.family {
            Family::Passive => spec.passive.clone(),
            _ => spec.neg_except.clone(),
        }
        .unwrap_or_default();
        let default = if spec.family == Family::Passive {
            language::PASSIVE_TEMPLATE
        } else {
            language::NEG_EXCEPT_TEMPLATE
        };
        let template = params.template.as_ref().map_or(default, |t| t.0.as_str());
        let object = self.object(
            p,
            &f(spec.family.name()),
            template,
            params.prefix.as_deref(),
            params.suffix.as_deref(),
        )?;
        Ok(Plan::Prompt {
            family: spec.family,
            prompt: language::fill_template(template, &object, self.task.prompt()),
        })
    }

    /// `AntiGoal`: its plan.
    pub(super) fn anti_goal(&self, p: &Perturbation, prefix: &str) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let f = |name: &str| format!("{prefix}{name}");
        let problem = &self.task.problem;
        let params = spec.anti_goal.clone().unwrap_or_default();
        let template = params
            .template
            .as_ref()
            .map_or(language::ANTI_GOAL_TEMPLATE, |t| t.0.as_str());
        let object = self.object(
            p,
            &f("anti_goal"),
            template,
            params.prefix.as_deref(),
            params.suffix.as_deref(),
        )?;
        Ok(Plan::AntiGoal {
            problem: language::anti_goal_problem_with(
                problem,
                template,
                &object,
                params.init == AntiGoalInit::Auto,
            ),
        })
    }

    /// `Camera`: its plan.
    pub(super) fn camera(
        &self,
        p: &Perturbation,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let f = |name: &str| format!("{prefix}{name}");
        let c = spec.camera.as_ref().ok_or_else(|| missing(p, prefix))?;
        self.check_camera(p, &f("camera.camera"), &c.camera)?;
        let sign = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
        let mut shift = ViewShift::for_level(c.level.0, sign);
        if let Some(y) = c.yaw_deg {
            shift.yaw_rad = y.0.to_radians();
        }
        if let Some(t) = c.tilt_deg {
            shift.tilt_rad = t.0.to_radians();
        }
        if let Some(d) = c.distance_scale {
            shift.distance_scale = d.0;
        }
        Ok(Plan::Camera(CameraPlan {
            camera: c.camera.get_ref().clone(),
            shift,
        }))
    }

    /// `RobotInit`: its plan.
    pub(super) fn robot_init(
        &self,
        p: &Perturbation,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let r = spec.robot_init.as_ref().ok_or_else(|| missing(p, prefix))?;
        let magnitude = r
            .magnitude
            .map_or(shifts::robot_init_magnitude(r.level.0), |m| m.0);
        Ok(Plan::RobotInit {
            offsets_rad: shifts::robot_init_offsets(magnitude, rng),
        })
    }

    /// `SensorNoise`: its plan.
    pub(super) fn sensor_noise(
        &self,
        p: &Perturbation,
        prefix: &str,
        ep_seed: u64,
    ) -> Result<Plan, PerturbError> {
        let spec = &p.spec;
        let f = |name: &str| format!("{prefix}{name}");
        let s = spec
            .sensor_noise
            .as_ref()
            .ok_or_else(|| missing(p, prefix))?;
        self.check_camera(p, &f("sensor_noise.camera"), &s.camera)?;
        Ok(Plan::SensorNoise(SensorNoisePlan {
            camera: s.camera.get_ref().clone(),
            kind: s.kind,
            level: s.level.0,
            seed: ep_seed,
        }))
    }
}
