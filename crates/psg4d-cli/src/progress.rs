//! Progress bars, in one place: frames, videos and training steps, and
//! lines printed above a bar.

use indicatif::{ProgressBar, ProgressStyle};
use psg4d_data::Progress;

/// A bar over frames (or other items) with a prefix naming the job.
pub struct Bar(pub ProgressBar);

/// A line above a progress bar, also when the bar is hidden (no terminal,
/// e.g. a log file), where indicatif's own `println` prints nothing.
pub fn say(bar: &ProgressBar, line: String) {
    bar.suspend(|| println!("{line}"));
}

impl Bar {
    pub fn new(total: u64, what: &str) -> Self {
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} frames {msg} ({eta})")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_prefix(what.to_string());
        Bar(bar)
    }
}

impl Progress for Bar {
    fn start_video(&self, id: &str, _frames: u32) {
        self.0.set_message(id.to_string());
    }
    fn frame(&self) {
        self.0.inc(1);
    }
}

/// A bar over videos with a prefix naming the job.
pub fn videos(total: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} videos {msg} ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(what.to_string());
    bar
}

/// A bar over training steps, with the loss as its message (`what`:
/// "train", "train rel").
pub fn steps(what: &str) -> ProgressBar {
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{what} [{{bar:30}}] {{pos}}/{{len}} steps loss {{msg}} ({{eta}})"
        ))
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar
}

/// A bar over videos scored by `psg4d eval`.
pub fn eval(total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("eval [{bar:30}] {pos}/{len} videos ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}
