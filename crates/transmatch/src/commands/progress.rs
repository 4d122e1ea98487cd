//! Progress of a long command: a bar on a terminal; in a log (stderr not a terminal, as in a
//! batch job) one line every few seconds and one at the end, so that the log shows where a run
//! was without a bar's control characters.
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// Seconds between two progress lines in a log.
const LOG_EVERY: Duration = Duration::from_secs(10);

/// Progress over `total` items.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    label: String,
    total: usize,
    done: usize,
    started: Instant,
    last_line: Instant,
}

impl Progress {
    /// A bar on a terminal, log lines otherwise (at `info` level: `-q` hides them), nothing at
    /// all when `quiet`.
    pub fn new(label: &str, total: usize, quiet: bool) -> Progress {
        let bar = (std::io::stderr().is_terminal() && !quiet).then(|| {
            let bar = indicatif::ProgressBar::new(total as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{prefix} {bar:30} {pos}/{len} {msg} eta {eta}").expect("a valid template"),
            );
            bar.set_prefix(label.to_string());
            bar
        });
        let now = Instant::now();
        Progress { bar, label: if quiet { String::new() } else { label.to_string() }, total, done: 0, started: now, last_line: now }
    }

    /// One more item done; `message` is shown beside the count.
    pub fn inc(&mut self, message: &str) {
        self.reach(self.done + 1, message);
    }

    /// `done` items done in all (for work that reports a running count).
    pub fn reach(&mut self, done: usize, message: &str) {
        let before = self.done;
        self.done = done.min(self.total);
        if let Some(bar) = &self.bar {
            bar.set_message(message.to_string());
            bar.inc((self.done - before.min(self.done)) as u64);
        } else if !self.label.is_empty() && (self.last_line.elapsed() >= LOG_EVERY || self.done == self.total) {
            self.last_line = Instant::now();
            let elapsed = self.started.elapsed().as_secs_f64();
            let eta = elapsed / self.done as f64 * (self.total - self.done) as f64;
            tracing::info!("{}: {}/{} {message} ({elapsed:.0} s, eta {eta:.0} s)", self.label, self.done, self.total);
        }
    }

    /// Removes the bar.
    pub fn finish(self) {
        if let Some(bar) = self.bar {
            bar.finish_and_clear();
        }
    }
}
