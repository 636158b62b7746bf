//! A terminal progress bar for `taskplace solve` and `taskplace experiments`: k values done out of the
//! total, and the best f4 so far.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::domain::solve::{Observer, Progress};

/// Draws on stderr (hidden when stderr is not a terminal, as indicatif does).
pub struct BarObserver {
    bar: ProgressBar,
}

impl BarObserver {
    pub fn new(total: u64, label: &str) -> Self {
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
        let style = ProgressStyle::with_template("{prefix} [{bar:30}] k {pos}/{len}  best f4 {msg}  {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_prefix(label.to_string());
        bar.set_message("–");
        Self { bar }
    }

    pub fn finish(&self) {
        self.bar.finish();
    }
}

impl Observer for BarObserver {
    fn on_progress(&self, event: &Progress) {
        match event {
            Progress::Iteration(e) if e.cycle_end && e.best_f4.is_finite() => {
                self.bar.set_message(format!("{:.4}", e.best_f4))
            }
            Progress::Iteration(_) => {}
            Progress::KDone(_) => self.bar.inc(1),
        }
    }
}
