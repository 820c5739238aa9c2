//! Progress of long jobs when nobody is watching a terminal. indicatif's bars draw nothing when
//! stderr is not a terminal (CI, logs, jobs run side by side), so a job there prints a line a
//! minute instead, with the time it has left: a log then shows that a 7-minute scoring run is
//! alive and when it will end.

use std::sync::Mutex;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

/// Whether a progress line is due: one a minute.
#[derive(Debug)]
pub struct MinuteLines {
    last: Instant,
}

impl MinuteLines {
    /// The first line is due a minute from now.
    pub fn start() -> Self {
        Self { last: Instant::now() }
    }

    /// Whether a minute has passed since the last line (and, if so, the clock restarts).
    pub fn due(&mut self) -> bool {
        let due = self.last.elapsed().as_secs() >= 60;
        if due {
            self.last = Instant::now();
        }
        due
    }
}

/// `45 s`, `12 min`, `2 h 05 min`.
pub fn duration_words(seconds: f64) -> String {
    let s = seconds.round() as u64;
    match s {
        0..90 => format!("{s} s"),
        90..5400 => format!("{} min", (s + 30) / 60),
        _ => {
            let m = (s + 30) / 60;
            format!("{} h {:02} min", m / 60, m % 60)
        }
    }
}

/// Seconds left with `done` of `total` items finished in `elapsed_s`, at that pace; `None`
/// before the first item or when nothing is left.
pub fn items_left_s(elapsed_s: f64, done: u64, total: u64) -> Option<f64> {
    (done > 0 && done < total).then(|| elapsed_s / done as f64 * (total - done) as f64)
}

/// A bar over a job's items (the tracks a predictor scores): drawn on a terminal, otherwise a
/// line a minute (`cv: 40/99 tracks, about 3 min left`). Safe to advance from parallel threads.
pub struct ItemProgress {
    bar: ProgressBar,
    label: String,
    unit: &'static str,
    started: Instant,
    lines: Mutex<Lines>,
}

/// When the next line is due, and the count and time of the latest item before this one.
struct Lines {
    minute: MinuteLines,
    previous: (u64, f64),
}

impl ItemProgress {
    /// `total` items of `unit` (plural, e.g. `tracks`), labelled `label`.
    pub fn new(total: usize, label: &str, unit: &'static str) -> Self {
        let bar = ProgressBar::new(total as u64).with_message(label.to_string());
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "{{msg:>8}} [{{bar:40}}] {{pos}}/{{len}} {unit} {{per_sec}} eta {{eta}}"
            ))
            .expect("valid template")
            .progress_chars("=> "),
        );
        let lines = Mutex::new(Lines { minute: MinuteLines::start(), previous: (0, 0.0) });
        Self { bar, label: label.to_string(), unit, started: Instant::now(), lines }
    }

    /// One more item done.
    ///
    /// A due line reports the count before this item: a batching predictor finishes its items
    /// in bursts (16 tracks at once, a minute apart), and the first item of a burst, counted
    /// against the time the whole burst took, would put the end an hour away.
    pub fn inc(&self) {
        self.bar.inc(1);
        if !self.bar.is_hidden() {
            return;
        }
        // A poisoned lock only means another thread panicked mid-line: no more lines.
        let Ok(mut lines) = self.lines.lock() else { return };
        if lines.minute.due() {
            let (done, at) = lines.previous;
            eprintln!("{}", self.line(done, at));
        }
        lines.previous = (self.bar.position(), self.started.elapsed().as_secs_f64());
    }

    /// The line printed without a terminal, for `done` items finished after `elapsed_s`.
    fn line(&self, done: u64, elapsed_s: f64) -> String {
        let total = self.bar.length().unwrap_or(0);
        let left = items_left_s(elapsed_s, done, total)
            .map_or(String::new(), |s| format!(", about {} left", duration_words(s)));
        format!("{}: {done}/{total} {}{left}", self.label, self.unit)
    }

    /// Removes the bar (nothing to remove without a terminal).
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_as_words_and_the_time_left_follows_the_pace() {
        assert_eq!(
            [45.0, 280.0, 5399.0, 7530.0].map(duration_words),
            ["45 s", "5 min", "90 min", "2 h 06 min"].map(String::from)
        );
        assert_eq!(items_left_s(30.0, 10, 40), Some(90.0));
        assert_eq!(items_left_s(30.0, 0, 40), None, "no pace before the first item");
        assert_eq!(items_left_s(30.0, 40, 40), None, "nothing left");
    }

    #[test]
    fn the_line_without_a_terminal_names_the_job_its_count_and_the_time_left() {
        let p = ItemProgress::new(4, "cv", "tracks");
        assert_eq!(p.line(0, 5.0), "cv: 0/4 tracks");
        assert_eq!(p.line(1, 60.0), "cv: 1/4 tracks, about 3 min left");
        assert_eq!(p.line(4, 240.0), "cv: 4/4 tracks");
        // As without a terminal, wherever the test runs.
        p.bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        p.inc();
        assert_eq!(p.lines.lock().unwrap().previous.0, 1, "the count a later line reports");
    }
}
