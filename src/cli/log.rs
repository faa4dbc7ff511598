//! Levelled logs and progress bars: `-v`/`-q` on every verb, `RUST_LOG`, and one
//! [`MultiProgress`] that every bar is drawn through, so log lines and bars never garble each
//! other.
//!
//! Logs go to stderr; stdout carries only results (tables, JSON). Bars go to stderr too, and
//! only when it is a terminal: they never reach stdout, so `--json` output stays parseable
//! (verbs with `--json` also hide their bars, [`hide_progress`]).

use std::io::{self, IsTerminal, Write};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget};
use tracing::level_filters::LevelFilter;
use tracing_subscriber::EnvFilter;

/// `-v`/`--verbose` and `-q`/`--quiet`, flattened into the top-level command and accepted
/// before or after any verb.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::Args)]
pub struct Verbosity {
    /// More log lines on stderr: `-v` debug, `-vv` trace. `RUST_LOG` (e.g.
    /// `RUST_LOG=safecast=debug`) overrides both flags' level.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Fewer: `-q` warnings and errors only, and no progress bars; `-qq` errors only.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub quiet: u8,
}

impl Verbosity {
    /// The level the flags ask for: INFO by default, each `-v` one finer, each `-q` one
    /// coarser (ERROR at the coarsest, TRACE at the finest).
    pub fn level(self) -> LevelFilter {
        match i16::from(self.verbose) - i16::from(self.quiet) {
            i16::MIN..=-2 => LevelFilter::ERROR,
            -1 => LevelFilter::WARN,
            0 => LevelFilter::INFO,
            1 => LevelFilter::DEBUG,
            _ => LevelFilter::TRACE,
        }
    }

    /// Whether progress bars are hidden (any `-q`).
    pub fn hides_progress(self) -> bool {
        self.quiet > 0
    }

    /// The filter: `RUST_LOG` when it is set and not empty, else [`Verbosity::level`].
    fn filter(self, rust_log: Option<&str>) -> EnvFilter {
        let default = EnvFilter::default().add_directive(self.level().into());
        match rust_log.map(str::trim).filter(|s| !s.is_empty()) {
            Some(spec) => EnvFilter::builder()
                .with_default_directive(self.level().into())
                .parse(spec)
                .unwrap_or_else(|e| {
                    eprintln!("warning: ignoring RUST_LOG={spec:?}: {e}");
                    default
                }),
            None => default,
        }
    }
}

static PROGRESS_HIDDEN: AtomicBool = AtomicBool::new(false);

/// The one set of bars, drawn on stderr (nothing is drawn when stderr is not a terminal).
fn multi() -> &'static MultiProgress {
    static MULTI: OnceLock<MultiProgress> = OnceLock::new();
    MULTI.get_or_init(|| MultiProgress::with_draw_target(ProgressDrawTarget::stderr()))
}

/// Whether progress bars are hidden (`-q`, or a verb's `--json`).
pub fn progress_hidden() -> bool {
    PROGRESS_HIDDEN.load(Ordering::Relaxed)
}

/// Hides every bar created from now on (a verb's `--json`).
pub fn hide_progress() {
    PROGRESS_HIDDEN.store(true, Ordering::Relaxed);
}

/// A progress bar of `len` units on stderr, drawn with the others; hidden under `-q`.
pub fn bar(len: u64) -> ProgressBar {
    if progress_hidden() {
        ProgressBar::hidden()
    } else {
        multi().add(ProgressBar::new(len))
    }
}

/// Runs `f` with the bars cleared (to print a line on stdout between two redraws). `f` must
/// not log: a log line inside would wait for the bars forever.
pub fn suspend<R>(f: impl FnOnce() -> R) -> R {
    multi().suspend(f)
}

/// Writes log lines to stderr with the bars cleared.
struct BarsAside;

impl Write for BarsAside {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        multi().suspend(|| io::stderr().lock().write(buf))
    }

    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        multi().suspend(|| io::stderr().lock().write_all(buf))
    }

    fn flush(&mut self) -> io::Result<()> {
        io::stderr().flush()
    }
}

/// Installs the stderr log subscriber (once; later calls do nothing) and the progress
/// setting. `RUST_LOG`, when set, overrides the flags' level.
pub fn init(v: Verbosity) {
    if v.hides_progress() {
        hide_progress();
    }
    let rust_log = std::env::var("RUST_LOG").ok();
    let detailed = v.verbose > 0 || rust_log.as_deref().is_some_and(|s| !s.trim().is_empty());
    let builder = tracing_subscriber::fmt()
        .with_env_filter(v.filter(rust_log.as_deref()))
        .with_writer(|| BarsAside)
        .with_ansi(io::stderr().is_terminal())
        .with_target(detailed);
    // A second subscriber (tests that run the CLI twice in one process) is refused: fine.
    let _ = if detailed {
        builder
            .with_timer(tracing_subscriber::fmt::time::uptime())
            .try_init()
    } else {
        builder.without_time().try_init()
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(verbose: u8, quiet: u8) -> Verbosity {
        Verbosity { verbose, quiet }
    }

    #[test]
    fn flags_map_to_levels() {
        assert_eq!(v(0, 0).level(), LevelFilter::INFO);
        assert_eq!(v(1, 0).level(), LevelFilter::DEBUG);
        assert_eq!(v(2, 0).level(), LevelFilter::TRACE);
        assert_eq!(v(9, 0).level(), LevelFilter::TRACE);
        assert_eq!(v(0, 1).level(), LevelFilter::WARN);
        assert_eq!(v(0, 2).level(), LevelFilter::ERROR);
        assert_eq!(v(0, 200).level(), LevelFilter::ERROR);
        assert_eq!(v(1, 1).level(), LevelFilter::INFO);
    }

    #[test]
    fn only_quiet_hides_progress() {
        assert!(!v(0, 0).hides_progress());
        assert!(!v(2, 0).hides_progress());
        assert!(v(0, 1).hides_progress());
        assert!(v(0, 2).hides_progress());
    }

    #[test]
    fn rust_log_overrides_the_flags() {
        assert_eq!(
            v(0, 0).filter(None).max_level_hint(),
            Some(LevelFilter::INFO)
        );
        assert_eq!(
            v(0, 1).filter(Some("")).max_level_hint(),
            Some(LevelFilter::WARN)
        );
        assert_eq!(
            v(0, 1).filter(Some("debug")).max_level_hint(),
            Some(LevelFilter::DEBUG)
        );
        assert_eq!(
            v(2, 0).filter(Some("safecast=warn")).max_level_hint(),
            Some(LevelFilter::WARN)
        );
        // A spec that does not parse falls back to the flags.
        assert_eq!(
            v(1, 0).filter(Some("safecast=loud")).max_level_hint(),
            Some(LevelFilter::DEBUG)
        );
    }

    #[test]
    fn flags_parse_before_and_after_the_verb() {
        use clap::Parser;
        let before = crate::cli::Cli::try_parse_from(["safecast", "-v", "tasks", "list"]);
        let after = crate::cli::Cli::try_parse_from(["safecast", "tasks", "list", "-qq"]);
        assert_eq!(before.map(|c| c.verbosity).ok(), Some(v(1, 0)));
        assert_eq!(after.map(|c| c.verbosity).ok(), Some(v(0, 2)));
        let long = crate::cli::Cli::try_parse_from(["safecast", "rollout", "--quiet"]);
        assert_eq!(long.map(|c| c.verbosity).ok(), Some(v(0, 1)));
    }
}
