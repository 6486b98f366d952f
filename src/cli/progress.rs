//! Progress of a command on a terminal: a bar (or a spinner, where the
//! work cannot be counted) on stderr, shown once the command has run for
//! [`SHOW_AFTER`] (a quick command shows nothing), cleared when it ends,
//! and cleared by the signal handler before a Ctrl-C exit
//! ([`clear`], called from `export::clean_up_on`). Nothing is drawn when
//! stderr is not a terminal (scripts, CI, a pipe).

use std::io::IsTerminal;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// How long a command runs before its progress shows.
pub const SHOW_AFTER: Duration = Duration::from_millis(800);

/// The bars alive, by id: shown by their timer, cleared by [`clear`].
static LIVE: Mutex<Vec<(u64, ProgressBar)>> = Mutex::new(Vec::new());
static NEXT: AtomicU64 = AtomicU64::new(0);

fn live() -> std::sync::MutexGuard<'static, Vec<(u64, ProgressBar)>> {
    LIVE.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// One command's progress; cleared when dropped.
pub struct Progress {
    bar: Option<(u64, ProgressBar)>,
}

impl Progress {
    /// A spinner for work that cannot be counted: `what` and the time it
    /// has taken.
    pub fn spinner(what: &str) -> Progress {
        Progress::start(
            ProgressBar::new_spinner(),
            &format!("{what} {{spinner}} {{elapsed}} (Ctrl-C stops)"),
        )
    }

    /// A bar over `total` steps of `unit` (`samples`, `gains`).
    pub fn counted(what: &str, total: u64, unit: &str) -> Progress {
        Progress::start(
            ProgressBar::new(total),
            &format!("{what} {{bar:30}} {{human_pos}}/{{human_len}} {unit}, {{elapsed}}, eta {{eta}} (Ctrl-C stops)"),
        )
    }

    fn start(bar: ProgressBar, template: &str) -> Progress {
        if !std::io::stderr().is_terminal() {
            return Progress { bar: None };
        }
        let Ok(style) = ProgressStyle::with_template(template) else {
            return Progress { bar: None };
        };
        bar.set_style(style);
        bar.set_draw_target(ProgressDrawTarget::hidden());
        let id = NEXT.fetch_add(1, Ordering::Relaxed);
        live().push((id, bar.clone()));
        std::thread::spawn(move || {
            std::thread::sleep(SHOW_AFTER);
            // Shown only while it is alive (under the lock `Drop` and
            // `clear` take).
            let live = live();
            if let Some((_, b)) = live.iter().find(|(i, _)| *i == id) {
                b.set_draw_target(ProgressDrawTarget::stderr());
                b.enable_steady_tick(Duration::from_millis(120));
            }
        });
        Progress { bar: Some((id, bar)) }
    }

    /// `n` more steps done.
    pub fn inc(&self, n: u64) {
        if let Some((_, b)) = &self.bar {
            b.inc(n);
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Some((id, b)) = self.bar.take() {
            let mut live = live();
            live.retain(|(i, _)| *i != id);
            b.finish_and_clear();
        }
    }
}

/// Clears every bar shown (before an exit on a signal).
pub fn clear() {
    for (_, b) in live().drain(..) {
        b.finish_and_clear();
    }
}
