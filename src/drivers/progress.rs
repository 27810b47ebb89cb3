//! Progress on a terminal (indicatif, on stderr): simulated time against the end
//! time, steps, ETA, the current Δt and the stage backpressure (the share of wall time
//! the simulation spent waiting on its stages). Drawn only when stderr is a terminal
//! and `--quiet` is not given; otherwise every call is a no-op, so JSON on stdout and
//! logs redirected to files stay clean.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;

/// Resolution of the bar: simulated time in thousandths of the end time.
const TICKS: u64 = 1000;

pub struct Progress {
    bar: Option<ProgressBar>,
    t_end: f64,
    /// The scene's step limit, when it ends the run before t_end.
    max_steps: Option<u64>,
    quiet: bool,
}

impl Progress {
    /// A bar when `enabled` and stderr is a terminal; otherwise a silent one. The
    /// run's progress is the larger of t/t_end and step/max_steps.
    pub fn new(enabled: bool, t_end: f64, t_now: f64, max_steps: Option<u64>) -> Progress {
        let bar = (enabled && std::io::stderr().is_terminal() && t_end > 0.0).then(|| {
            let b = ProgressBar::with_draw_target(Some(TICKS), ProgressDrawTarget::stderr());
            b.set_style(
                ProgressStyle::with_template(
                    "{prefix}{spinner} [{elapsed_precise}] {bar:30} {percent:>3}% ETA {eta_precise} {msg}",
                )
                .expect("progress template parses"),
            );
            b.set_position(((t_now / t_end) * TICKS as f64) as u64);
            b.reset_eta();
            b
        });
        Progress {
            bar,
            t_end,
            max_steps,
            quiet: !enabled,
        }
    }

    /// A progress that draws and prints nothing (a library call's default).
    pub fn silent() -> Progress {
        Progress::new(false, 0.0, 0.0, None)
    }

    /// The bar with `label` in front (what it counts, when it is not the run itself).
    pub fn labelled(self, label: &str) -> Progress {
        if let Some(b) = &self.bar {
            b.set_prefix(format!("{label} "));
        }
        self
    }

    /// Updates the bar after a step.
    pub fn update(&self, step: u64, t: f64, dt: f64, wait_fraction: Option<f64>) {
        if let Some(b) = &self.bar {
            let by_steps = self.max_steps.map_or(0.0, |m| step as f64 / m as f64);
            let frac = (t / self.t_end).max(by_steps).min(1.0);
            b.set_position((frac * TICKS as f64) as u64);
            let wait = wait_fraction
                .map(|w| format!("  stages waited {:.0}%", 100.0 * w))
                .unwrap_or_default();
            b.set_message(format!(
                "t = {t:.4}/{:.4}  step {step}  Δt = {dt:.2e}{wait}",
                self.t_end
            ));
        }
    }

    /// Prints a line above the bar (or on stderr when there is no bar; nothing
    /// with `--quiet`).
    pub fn println(&self, line: &str) {
        match &self.bar {
            Some(b) => b.println(line),
            None if !self.quiet => eprintln!("{line}"),
            None => {}
        }
    }

    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
