//! Progress display on stderr: hidden automatically when stderr is not a terminal, so logs
//! and CI output stay clean.

use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

/// A spinner that names the stage being worked on.
pub fn spinner(message: &str) -> ProgressBar {
    let pb = ProgressBar::new_spinner();
    pb.set_style(
        ProgressStyle::with_template("{spinner} {msg} ({elapsed})").expect("valid template"),
    );
    pb.set_message(message.to_string());
    pb.enable_steady_tick(Duration::from_millis(120));
    pb
}

/// A bar over `len` items.
pub fn bar(len: u64, message: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} ({elapsed}, eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    pb.set_message(message.to_string());
    pb
}

/// The library's progress as bars and spinners on stderr: a spinner for a task without a
/// count, a bar for one with.
#[derive(Default)]
pub struct Bars {
    current: Option<ProgressBar>,
}

impl geoid_method::progress::Progress for Bars {
    fn start(&mut self, label: &str, total: Option<usize>) {
        self.finish();
        self.current = Some(match total {
            Some(n) => bar(n as u64, label),
            None => spinner(label),
        });
    }

    fn message(&mut self, text: &str) {
        if let Some(pb) = &self.current {
            pb.set_message(text.to_string());
        }
    }

    fn step(&mut self, text: &str) {
        if let Some(pb) = &self.current {
            pb.set_message(text.to_string());
            pb.inc(1);
        }
    }

    fn finish(&mut self) {
        if let Some(pb) = self.current.take() {
            pb.finish_and_clear();
        }
    }
}
