//! Success tables: episode results counted by task and by perturbation, as Markdown.
//! Aborted and stopped episodes are counted apart and never enter a success rate.

use std::collections::BTreeMap;

use super::Label;
use super::batch::EpisodeResult;

/// Counts of one row.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Episodes labelled `success`.
    pub success: usize,
    /// Episodes labelled `failure`.
    pub failure: usize,
    /// Episodes labelled `aborted`.
    pub aborted: usize,
    /// Ended by a monitor's alarm: neither success nor failure.
    pub stopped: usize,
}

impl Counts {
    fn add(&mut self, label: Label) {
        match label {
            Label::Success => self.success += 1,
            Label::Failure => self.failure += 1,
            Label::Aborted => self.aborted += 1,
            Label::Stopped => self.stopped += 1,
        }
    }

    /// Success rate over labelled (non-aborted) episodes; `None` when there are none.
    pub fn rate(&self) -> Option<f64> {
        let n = self.success + self.failure;
        (n > 0).then(|| self.success as f64 / n as f64)
    }
}

/// Results counted per perturbation (`source` when none) and per task index.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tally {
    /// Per perturbation id (`source` for none).
    pub by_perturbation: BTreeMap<String, Counts>,
    /// Per task index.
    pub by_task: BTreeMap<usize, Counts>,
    /// Over every episode.
    pub all: Counts,
}

impl Tally {
    /// Counts `results`.
    pub fn of(results: &[EpisodeResult]) -> Self {
        let mut t = Tally::default();
        for r in results {
            let key = r.perturbation.clone().unwrap_or_else(|| "source".into());
            t.by_perturbation.entry(key).or_default().add(r.label);
            t.by_task.entry(r.task_index).or_default().add(r.label);
            t.all.add(r.label);
        }
        t
    }

    /// Two Markdown tables: by perturbation, then by task.
    pub fn markdown(&self) -> String {
        let row = |name: &str, c: &Counts| {
            let rate = c
                .rate()
                .map_or("–".into(), |r| format!("{:.1}%", 100.0 * r));
            format!(
                "| {name} | {} | {} | {} | {} | {rate} |\n",
                c.success, c.failure, c.aborted, c.stopped
            )
        };
        let head = |k: &str| {
            format!(
                "| {k} | success | failure | aborted | stopped | success rate |\n\
                 |---|---|---|---|---|---|\n"
            )
        };
        let mut s = head("perturbation");
        for (k, c) in &self.by_perturbation {
            s.push_str(&row(k, c));
        }
        s.push_str(&row("**all**", &self.all));
        s.push('\n');
        s.push_str(&head("task"));
        for (k, c) in &self.by_task {
            s.push_str(&row(&k.to_string(), c));
        }
        s.push_str(&row("**all**", &self.all));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(task: usize, p: Option<&str>, label: Label) -> EpisodeResult {
        EpisodeResult {
            perturbation: p.map(str::to_string),
            task_index: task,
            task: format!("t{task}"),
            init: 0,
            seed: 0,
            label,
            steps: 1,
            reason: String::new(),
            wall_secs: 0.0,
            inferences: 0,
            perception: serde_json::Value::Null,
            file: None,
            write_error: None,
            monitor: None,
        }
    }

    #[test]
    fn aborted_episodes_are_counted_apart() {
        let rs = [
            result(0, None, Label::Success),
            result(0, None, Label::Aborted),
            result(1, Some("red"), Label::Failure),
            result(1, Some("red"), Label::Success),
        ];
        let t = Tally::of(&rs);
        assert_eq!(t.by_perturbation["source"].rate(), Some(1.0));
        assert_eq!(t.by_perturbation["red"].rate(), Some(0.5));
        assert_eq!(t.by_task[&0].aborted, 1);
        assert_eq!(t.all.rate(), Some(2.0 / 3.0));
        let md = t.markdown();
        assert!(md.contains("| red | 1 | 1 | 0 | 0 | 50.0% |"), "{md}");
        assert_eq!(Counts::default().rate(), None);
    }
}
