//! Chunk execution: [`ChunkedPolicy`] turns a policy's action chunks into one action per
//! control step, replanning every k steps, optionally with temporal ensembling.

use super::{
    Hidden, Observation, Policy, PolicyError, Timing, check_action_shape, check_hidden_shape,
};

/// What happened at one control step of a [`ChunkedPolicy`].
#[derive(Debug, Clone, PartialEq)]
pub struct ChunkStep {
    /// The action to apply now.
    pub action: [f32; 7],
    /// Set on steps where a new chunk was requested: the inference's hidden state and timing.
    pub inference: Option<InferenceInfo>,
}

/// Details of one inference made by a [`ChunkedPolicy`].
#[derive(Debug, Clone, PartialEq)]
pub struct InferenceInfo {
    /// 0-based inference count since `reset`.
    pub index: usize,
    /// The inference's hidden state, if any.
    pub hidden: Option<Hidden>,
    /// How long it took.
    pub timing: Timing,
    /// Length H of the chunk returned.
    pub chunk_len: usize,
}

/// Replans every `replan_every` steps: asks for a chunk, plays its first k actions (fewer if the
/// chunk is shorter), then asks again.
///
/// With temporal ensembling ([`ChunkedPolicy::with_ensemble`], ACT's scheme) every chunk is
/// kept for its whole length, and the action at step t is the weighted mean of every kept
/// chunk's prediction for t, weight `exp(-m·i)` with i = 0 for the oldest prediction.
pub struct ChunkedPolicy {
    inner: Box<dyn Policy>,
    replan_every: usize,
    plan: Vec<[f32; 7]>,
    cursor: usize,
    inferences: usize,
    /// Shape of the episode's first hidden state; later ones must match it.
    hidden_shape: Option<Vec<usize>>,
    /// Temporal-ensemble decay m, if ensembling.
    ensemble: Option<f32>,
    /// Ensembling: the chunks still covering the current step, oldest first, with the step
    /// they were inferred at.
    chunks: std::collections::VecDeque<(usize, Vec<[f32; 7]>)>,
    /// Control steps since `reset`.
    step: usize,
}

impl ChunkedPolicy {
    /// Wraps a policy; `replan_every` 0 is taken as 1.
    pub fn new(inner: Box<dyn Policy>, replan_every: usize) -> Self {
        Self {
            inner,
            replan_every: replan_every.max(1),
            plan: Vec::new(),
            cursor: 0,
            inferences: 0,
            hidden_shape: None,
            ensemble: None,
            chunks: std::collections::VecDeque::new(),
            step: 0,
        }
    }

    /// Temporal ensembling with decay `m` (`None`: play chunks as they come).
    pub fn with_ensemble(mut self, m: Option<f32>) -> Self {
        self.ensemble = m.filter(|m| m.is_finite());
        self
    }

    /// The wrapped policy's metadata.
    pub fn metadata(&self) -> serde_json::Value {
        self.inner.metadata()
    }

    /// Starts an episode: drops any pending plan.
    pub fn reset(&mut self, task: &str, prompt: &str) -> Result<(), PolicyError> {
        self.plan.clear();
        self.cursor = 0;
        self.inferences = 0;
        self.hidden_shape = None;
        self.chunks.clear();
        self.step = 0;
        self.inner.reset(task, prompt)
    }

    /// Number of inferences since `reset`.
    pub fn inferences(&self) -> usize {
        self.inferences
    }

    /// Every hidden state of an episode is finite and has the shape of the first one (a
    /// recorded episode whose hidden size changes could never become a dataset row).
    fn check_hidden(&mut self, h: &Hidden) -> Result<(), PolicyError> {
        let bad = |detail: String| PolicyError::BadHidden { detail };
        let n = check_hidden_shape(&h.shape).map_err(bad)?;
        if n != h.data.len() {
            return Err(bad(format!(
                "shape {:?} but {} values",
                h.shape,
                h.data.len()
            )));
        }
        if let Some(i) = h.data.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!(
                "value {i} of the hidden state of inference {} is {} (NaN or infinite)",
                self.inferences, h.data[i]
            )));
        }
        match &self.hidden_shape {
            None => self.hidden_shape = Some(h.shape.clone()),
            Some(first) if *first != h.shape => {
                return Err(bad(format!(
                    "inference {} has a hidden state of shape {:?}, but the episode's first one \
                     had shape {first:?}; the hidden size must not change within an episode",
                    self.inferences, h.shape
                )));
            }
            Some(_) => {}
        }
        Ok(())
    }

    /// The action for this control step, inferring a new chunk when the plan is used up.
    pub fn step(&mut self, obs: &Observation) -> Result<ChunkStep, PolicyError> {
        let mut info = None;
        if self.cursor >= self.plan.len() {
            let inf = self.inner.infer(obs)?;
            let chunk_len = inf.actions.len();
            if chunk_len == 0 {
                return Err(PolicyError::ActionShape { shape: vec![0, 7] });
            }
            check_action_shape(&[chunk_len, 7])?;
            if let Some(h) = &inf.hidden {
                self.check_hidden(h)?;
            }
            if self.ensemble.is_some() {
                self.chunks.push_back((self.step, inf.actions.clone()));
            }
            self.plan = inf.actions;
            self.plan.truncate(self.replan_every);
            self.cursor = 0;
            info = Some(InferenceInfo {
                index: self.inferences,
                hidden: inf.hidden,
                timing: inf.timing,
                chunk_len,
            });
            self.inferences += 1;
        }
        let mut action = self.plan[self.cursor];
        if let Some(m) = self.ensemble {
            action = self.ensembled(m).unwrap_or(action);
        }
        self.cursor += 1;
        self.step += 1;
        Ok(ChunkStep {
            action,
            inference: info,
        })
    }

    /// The weighted mean of every kept chunk's prediction for the current step, dropping
    /// chunks that no longer reach it.
    fn ensembled(&mut self, m: f32) -> Option<[f32; 7]> {
        let t = self.step;
        self.chunks.retain(|(t0, c)| t - t0 < c.len());
        let mut sum = [0f64; 7];
        let mut total = 0f64;
        for (i, (t0, c)) in self.chunks.iter().enumerate() {
            let w = (-(m as f64) * i as f64).exp();
            for (s, a) in sum.iter_mut().zip(c[t - t0]) {
                *s += w * a as f64;
            }
            total += w;
        }
        (total > 0.0 && total.is_finite()).then(|| sum.map(|s| (s / total) as f32))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::Inference;

    struct Counter(usize);
    impl Policy for Counter {
        fn metadata(&self) -> serde_json::Value {
            serde_json::json!({})
        }
        fn reset(&mut self, _: &str, _: &str) -> Result<(), PolicyError> {
            self.0 = 0;
            Ok(())
        }
        fn infer(&mut self, _: &Observation) -> Result<Inference, PolicyError> {
            self.0 += 1;
            let actions = (0..10)
                .map(|h| [self.0 as f32, h as f32, 0., 0., 0., 0., 0.])
                .collect();
            Ok(Inference {
                actions,
                hidden: None,
                timing: Timing::default(),
            })
        }
    }

    #[test]
    fn chunked_replans_every_k() {
        let mut p = ChunkedPolicy::new(Box::new(Counter(0)), 5);
        p.reset("t", "p").unwrap();
        let obs = Observation {
            agentview: None,
            wrist: None,
            state: [0.0; 8],
            prompt: "p".into(),
        };
        let steps: Vec<_> = (0..12).map(|_| p.step(&obs).unwrap()).collect();
        let firsts: Vec<bool> = steps.iter().map(|s| s.inference.is_some()).collect();
        assert_eq!(
            firsts,
            [
                true, false, false, false, false, true, false, false, false, false, true, false
            ]
        );
        assert_eq!(steps[4].action[..2], [1.0, 4.0]);
        assert_eq!(steps[5].action[..2], [2.0, 0.0]);
        assert_eq!(p.inferences(), 3);
    }

    fn obs() -> Observation {
        Observation {
            agentview: None,
            wrist: None,
            state: [0.0; 8],
            prompt: "p".into(),
        }
    }

    #[test]
    fn ensembling_averages_every_chunk_covering_the_step() {
        // Inference n returns [n, h, 0, …] for h in 0..10; replanning every 5 steps, each step
        // from 5 on is covered by two chunks.
        let mut p = ChunkedPolicy::new(Box::new(Counter(0)), 5).with_ensemble(Some(0.0));
        p.reset("t", "p").unwrap();
        let steps: Vec<_> = (0..12).map(|_| p.step(&obs()).unwrap().action).collect();
        assert_eq!(steps[0][..2], [1.0, 0.0]);
        assert_eq!(steps[4][..2], [1.0, 4.0]);
        // Chunk 1 at h = 5 and chunk 2 at h = 0, equal weights.
        assert_eq!(steps[5][..2], [1.5, 2.5]);
        // Chunk 1 has run out; chunks 2 (h = 5) and 3 (h = 0).
        assert_eq!(steps[10][..2], [2.5, 2.5]);
        assert_eq!(p.inferences(), 3);

        // m = ln 2: the older prediction weighs twice the newer.
        let mut p = ChunkedPolicy::new(Box::new(Counter(0)), 5).with_ensemble(Some(2f32.ln()));
        p.reset("t", "p").unwrap();
        let a: Vec<_> = (0..6).map(|_| p.step(&obs()).unwrap().action).collect();
        assert!((a[5][0] - 4.0 / 3.0).abs() < 1e-6, "{:?}", a[5]);
        assert!((a[5][1] - 10.0 / 3.0).abs() < 1e-6, "{:?}", a[5]);

        // A reset drops the old chunks.
        p.reset("t", "p").unwrap();
        assert_eq!(p.step(&obs()).unwrap().action[..2], [1.0, 0.0]);
    }

    #[test]
    fn no_ensemble_plays_chunks_unchanged() {
        let mut plain = ChunkedPolicy::new(Box::new(Counter(0)), 3);
        let mut off = ChunkedPolicy::new(Box::new(Counter(0)), 3).with_ensemble(None);
        plain.reset("t", "p").unwrap();
        off.reset("t", "p").unwrap();
        for _ in 0..10 {
            assert_eq!(plain.step(&obs()).unwrap(), off.step(&obs()).unwrap());
        }
    }
}
