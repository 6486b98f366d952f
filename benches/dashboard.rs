//! Dashboard benchmarks on the built-in default scenario.
//!
//! - `render_200x60`: one full frame (both columns, charts with min/max
//!   decimation, spectra, arm drawings) into a 200x60 TestBackend buffer.
//!   Target < 2 ms.
//! - `live_second_both`: one second of simulated time (1000 samples) of
//!   both boundary conditions, with the spectra and derived state the
//!   dashboard updates. Target < 5 ms.
//! - `toggle/payload_200`: the payload switched (on, then off, alternately)
//!   on a dashboard at 200 elements per link, until both rebuilt models
//!   are installed and their derived state refreshed: what a press costs
//!   before the next frame. Target (with the frame) < 100 ms.
//! - bytes per frame: printed once (not timed): the bytes ratatui's
//!   crossterm backend writes per frame for a steady scrolling screen at
//!   200x60, each frame 1/30 s of simulation apart.

use criterion::{criterion_group, criterion_main, Criterion};
use flexarm::tui::app::App;
use flexarm::tui::keys::Action;
use flexarm::tui::params::Source;
use ratatui::backend::{CrosstermBackend, TestBackend};
use ratatui::layout::Rect;
use ratatui::{Terminal, TerminalOptions, Viewport};
use std::hint::black_box;
use std::io::Write;

fn app() -> App {
    let mut a = App::with_defaults(Source::builtin()).unwrap();
    a.step_samples(12_000);
    a
}

/// A writer that counts bytes (shared with the caller).
#[derive(Default, Clone)]
struct Count(std::rc::Rc<std::cell::Cell<usize>>);

impl Write for Count {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.set(self.0.get() + b.len());
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn bytes_per_frame() {
    let mut a = app();
    let area = Rect::new(0, 0, 200, 60);
    let count = Count::default();
    let mut term = Terminal::with_options(
        CrosstermBackend::new(count.clone()),
        TerminalOptions {
            viewport: Viewport::Fixed(area),
        },
    )
    .unwrap();
    term.draw(|f| f.render_widget(&a, f.area())).unwrap();
    let first = count.0.get();
    let frames = 90;
    for _ in 0..frames {
        a.step_samples(33);
        term.draw(|f| f.render_widget(&a, f.area())).unwrap();
    }
    let steady = (count.0.get() - first) / frames;
    println!(
        "bytes per frame: first (full) frame {first} B, steady scrolling frame {steady} B (200x60, 30 fps)"
    );
}

fn benches(c: &mut Criterion) {
    bytes_per_frame();
    let a = app();
    let mut term = Terminal::new(TestBackend::new(200, 60)).unwrap();
    c.bench_function("render_200x60", |b| {
        b.iter(|| {
            term.draw(|f| f.render_widget(&a, f.area())).unwrap();
        });
    });
    let set: Vec<String> = (1..=3).map(|l| format!("link.{l}.elements=200")).collect();
    let mut fine = App::with_defaults(Source::builtin_with(&set)).unwrap();
    fine.settle().unwrap();
    fine.step_samples(2_000);
    let mut g = c.benchmark_group("toggle");
    g.sample_size(20);
    g.bench_function("payload_200", |b| {
        b.iter(|| {
            fine.apply(Action::TogglePayload);
            fine.settle().unwrap();
            black_box(fine.time())
        });
    });
    g.finish();
    let mut live = app();
    c.bench_function("live_second_both", |b| {
        b.iter(|| {
            for _ in 0..30 {
                live.step_samples(1000 / 30);
            }
            live.step_samples(1000 - 30 * (1000 / 30));
            black_box(live.time())
        });
    });
}

criterion_group! {
    name = dashboard;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(4));
    targets = benches
}
criterion_main!(dashboard);
