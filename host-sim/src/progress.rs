//! The one progress-bar style of every long job (suite, calibration, recording, dataset,
//! training), on stderr: `what [=====>    ] 12/32 unit  elapsed, eta  message`.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps counted in `unit` (episodes, frames, samples, steps) labelled `what`;
/// hidden when `show` is false (tests, `--quiet`, piped runs keep their output clean).
pub fn bar(len: u64, what: &str, unit: &str, show: bool) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let template = format!(
        "{{prefix:>10}} [{{bar:32}}] {{pos}}/{{len}} {unit}  {{elapsed}}, eta {{eta}}  {{msg}}"
    );
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    b.set_prefix(what.to_owned());
    b
}

/// A spinner for work of unknown length, labelled `what`, ticking on its own.
pub fn spinner(what: &str, show: bool) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new_spinner();
    b.set_style(
        ProgressStyle::with_template("{prefix:>10} {spinner} {elapsed}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    b.set_prefix(what.to_owned());
    b.enable_steady_tick(std::time::Duration::from_millis(120));
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hidden_bars_count_but_draw_nothing() {
        let b = bar(5, "test", "steps", false);
        b.inc(3);
        assert!(b.is_hidden());
        assert_eq!(b.position(), 3);
        assert!(spinner("test", false).is_hidden());
        let shown = bar(5, "test", "steps", true);
        assert_eq!(shown.length(), Some(5));
    }
}
