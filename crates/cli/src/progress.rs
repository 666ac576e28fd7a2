//! Progress bars and the batch helper shared by the subcommands.

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar over `len` items (hidden when stderr is not a terminal).
pub(crate) fn bar(len: usize, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len}, {per_sec}, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

/// Maps `f` over `items` on all cores, keeping the order.
pub(crate) fn parallel_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    itertag_pipeline::parallel::map(items, 0, f)
}
