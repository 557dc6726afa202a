//! Progress bars of the long stages, all of one look: elapsed time, a 30-column bar, position / length, the
//! unit, and a message. The one place a bar is set up, so every stage, the demo and the CLI show the same.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `len` items of `unit` (`"frames"`, `"steps"`, …), prefixed by `what` when it is not empty;
/// hidden (draws nothing, costs nothing) when `visible` is false.
///
/// With `rate`, the bar also shows items per second and the remaining time.
pub fn bar(visible: bool, len: u64, what: &str, unit: &str, rate: bool) -> ProgressBar {
    let bar = if visible {
        ProgressBar::new(len)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(style(what, unit, rate));
    bar
}

/// The style of [`bar`], for bars made elsewhere (e.g. added to an `indicatif::MultiProgress`).
pub fn style(what: &str, unit: &str, rate: bool) -> ProgressStyle {
    let prefix = if what.is_empty() {
        String::new()
    } else {
        format!("{what} ")
    };
    let rate = if rate { " {per_sec} eta {eta}" } else { "" };
    ProgressStyle::with_template(&format!(
        "{prefix}{{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {unit}{rate} {{msg}}"
    ))
    .unwrap_or_else(|_| ProgressStyle::default_bar())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hidden_bar_counts_but_draws_nothing() {
        let b = bar(false, 10, "reconstruct 0000", "frames", true);
        b.set_position(4);
        assert_eq!(b.position(), 4);
        assert!(b.is_hidden());
    }
}
