//! Dashboard rendering through ratatui's TestBackend: snapshots at 120x40
//! and 80x24, degenerate areas, and the screen facts users rely on.

use flexarm::tui::app::App;
use flexarm::tui::keys::{default_table, Action};
use flexarm::tui::params::Source;
use flexarm::tui::theme::BUILTIN;
use flexarm::tui::ui::{buffer_text, render_app};
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::Terminal;

fn app() -> App {
    let mut a = App::with_defaults(Source::builtin()).unwrap();
    a.step_samples(1500);
    a
}

fn screen(app: &App, w: u16, h: u16) -> String {
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    t.draw(|f| f.render_widget(app, f.area())).unwrap();
    buffer_text(t.backend().buffer())
}

#[test]
fn snapshot_120x40() {
    insta::assert_snapshot!(screen(&app(), 120, 40));
}

/// The wide layout (200x60): the same columns, more room for every chart.
#[test]
fn snapshot_200x60() {
    insta::assert_snapshot!(screen(&app(), 200, 60));
}

/// The README's dashboard capture is this screen, so it never shows an
/// older dashboard.
#[test]
fn readme_shows_the_current_dashboard() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let shown = screen(&app(), 120, 40);
    let trimmed: Vec<&str> = shown.lines().map(str::trim_end).collect();
    let readme_lines: Vec<&str> = readme.lines().map(str::trim_end).collect();
    assert!(
        readme_lines
            .windows(trimmed.len())
            .any(|w| w == trimmed.as_slice()),
        "README's dashboard capture is stale; it should be:\n{shown}"
    );
}

/// The layout at 160x48 (a common SSH window): every chart label whole.
#[test]
fn snapshot_160x48() {
    insta::assert_snapshot!(screen(&app(), 160, 48));
}

#[test]
fn snapshot_80x24() {
    insta::assert_snapshot!(screen(&app(), 80, 24));
}

#[test]
fn snapshot_help_overlay() {
    let mut a = app();
    a.apply(Action::ToggleHelp);
    insta::assert_snapshot!(screen(&a, 120, 40));
}

/// The servo column with its root locus: pinned-free | servo, the gain
/// raised eight steps from its start, the locus in place of the spectrum.
#[test]
fn snapshot_servo_locus() {
    let mut a = App::with_defaults(Source::builtin()).unwrap();
    a.apply(Action::CycleColumns);
    a.apply(Action::ToggleLocus);
    for _ in 0..8 {
        a.apply(Action::GainUp);
    }
    a.settle().unwrap();
    a.step_samples(1500);
    a.view.status.clear();
    let text = screen(&a, 120, 40);
    assert!(text.contains("servo kp") && text.contains("locus [Hz]"), "{text}");
    insta::assert_snapshot!(text);
}

#[test]
fn snapshot_mode_shapes() {
    let mut a = app();
    a.apply(Action::ToggleModes);
    insta::assert_snapshot!(screen(&a, 120, 40));
}

#[test]
fn both_columns_legend_and_braille() {
    let s = screen(&app(), 120, 40);
    assert!(s.contains("pinned-free") && s.contains("clamped-free"));
    for j in ["│joint 1│", "│joint 2│", "│joint 3│"] {
        assert_eq!(s.matches(j).count(), 2, "{j} in both legends");
    }
    assert!(
        s.chars().any(|c| ('\u{2801}'..='\u{28ff}').contains(&c)),
        "braille"
    );
    assert!(s.contains("[mm]") && s.contains("Hz"), "units");
}

#[test]
fn hiding_a_joint_removes_it_from_the_legend() {
    let mut a = app();
    a.apply(Action::ToggleJoint(1));
    let s = screen(&a, 120, 40);
    assert_eq!(s.matches("joint 2").count(), 0);
    assert_eq!(s.matches("│joint 1│").count(), 2);
}

#[test]
fn header_shows_payload_and_pause_state() {
    let mut a = app();
    assert!(screen(&a, 120, 40).lines().next().unwrap().contains("payload on"));
    a.apply(Action::TogglePayload);
    a.settle().unwrap();
    a.apply(Action::TogglePause);
    let top = screen(&a, 120, 40).lines().next().unwrap().to_string();
    assert!(top.contains("payload off") && top.contains("paused"), "{top}");
}

#[test]
fn footer_and_help_come_from_the_key_table() {
    let mut a = app();
    a.apply(Action::ToggleHelp);
    let s = screen(&a, 120, 40);
    for b in default_table() {
        assert!(s.contains(&b.help), "help lists `{}`", b.help);
    }
    let footer = screen(&app(), 120, 40).lines().last().unwrap().to_string();
    for b in default_table().iter().filter(|b| b.footer.is_some()) {
        let shown = format!("{} {}", b.keys[0].label(), b.footer.unwrap());
        assert!(footer.contains(&shown), "footer shows `{shown}`: {footer}");
    }
    let narrow = screen(&app(), 80, 24).lines().last().unwrap().to_string();
    assert!(narrow.contains("? help") && narrow.contains("q quit"), "{narrow}");
}

#[test]
fn too_small_says_how_large() {
    let s = screen(&app(), 60, 20);
    assert!(s.contains("need at least 80x24, have 60x20"), "{s}");
}

#[test]
fn renders_into_degenerate_areas() {
    let mut a = app();
    for view in [false, true] {
        if view {
            a.apply(Action::ToggleModes);
            a.apply(Action::ToggleHelp);
        }
        for (w, h) in [
            (0, 0),
            (1, 1),
            (0, 10),
            (10, 0),
            (2, 3),
            (80, 1),
            (1, 24),
            (80, 24),
            (81, 25),
        ] {
            let area = Rect::new(0, 0, w, h);
            let mut buf = Buffer::empty(area);
            render_app(&a, area, &mut buf);
        }
    }
}

#[test]
fn every_theme_renders() {
    let mut a = app();
    for _ in 0..BUILTIN.len() {
        a.apply(Action::CycleTheme);
        let s = screen(&a, 100, 30);
        assert!(s.contains("pinned-free"));
    }
}

#[test]
fn non_finite_never_reaches_a_chart() {
    let pts = flexarm::tui::ui::decimate(
        &[0.0, 1.0, 2.0, 3.0],
        &[1.0, f64::NAN, f64::INFINITY, 2.0],
        1.0,
        4,
    );
    assert!(pts.iter().all(|p| p.0.is_finite() && p.1.is_finite()));
    assert_eq!(pts.len(), 2);
}

#[test]
fn decimation_keeps_peaks() {
    let t: Vec<f64> = (0..10_000).map(|i| i as f64).collect();
    let mut x = vec![0.0; 10_000];
    x[1234] = 5.0;
    x[8765] = -7.0;
    let pts = flexarm::tui::ui::decimate(&t, &x, 1.0, 100);
    assert!(pts.len() <= 200);
    assert!(pts.contains(&(1234.0, 5.0)) && pts.contains(&(8765.0, -7.0)));
}

#[test]
fn readme_lists_every_action_of_the_key_table() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    for b in default_table() {
        assert!(readme.contains(&b.help), "README key table lacks `{}`", b.help);
    }
}

/// The nonlinear scenario in the dashboard: both columns draw the arm in
/// the plane at true scale, and after the 2 s commanded move joint 3's tip
/// has left the straight line (the drawing follows the large motion).
#[test]
fn nonlinear_scenario_draws_the_arm_in_the_plane() {
    let s = Source::file(std::path::Path::new("configs/nonlinear-move.toml"), &[]).unwrap();
    let mut a = App::with_defaults(s).unwrap();
    a.step_samples(3000);
    let screen = screen(&a, 120, 40);
    assert_eq!(
        screen.matches("arm in the plane, true scale").count(),
        2,
        "{screen}"
    );
    for p in &a.lab.panels {
        let (x, z) = p.history.tip_position(2).unwrap();
        let (xe, ze) = (*x.last().unwrap(), *z.last().unwrap());
        // Commanded pose: 1, -0.8, 0.6 rad; the tip is far off the x axis.
        assert!(ze > 0.5 && xe < 0.9, "{:?} tip at ({xe}, {ze})", p.bc());
    }
    a.apply(Action::TogglePayload);
    a.settle().unwrap();
    a.step_samples(100);
    assert!(a.lab.panels.iter().all(|p| p.diverged.is_none()));
}

/// At the advertised minimum of 80x24 the header keeps the payload, the
/// damping and the quantity, and the readout cuts no number.
#[test]
fn eighty_by_twenty_four_keeps_what_matters() {
    let s = screen(&app(), 80, 24);
    let lines: Vec<&str> = s.lines().collect();
    let header = lines[0];
    assert!(
        header.contains("pay on 0.050 kg") && header.contains("ζ 0.010"),
        "{header}"
    );
    assert!(header.trim_end().ends_with("│ y"), "the quantity: {header}");
    let readout: Vec<&&str> = lines.iter().filter(|l| l.contains("rigid ")).collect();
    assert_eq!(readout.len(), 1);
    for half in readout[0].split("││") {
        assert!(
            half.trim_end_matches('│').trim_end().ends_with(" J"),
            "energy cut: {half}"
        );
    }
    for l in lines.iter().filter(|l| l.contains("modes ")) {
        for half in l.split("││") {
            let cell = half.trim_matches('│').trim_end();
            assert!(cell.ends_with(|c: char| c.is_ascii_digit()), "a mode cut: {cell}");
        }
    }
}

/// The pinned-free phase portrait and spectrum show the vibration (the
/// elastic `w`), not the rigid drift of the free joints: the tallest peak is
/// a flexible mode, and the titles say `w`.
#[test]
fn pinned_free_vibration_charts_show_the_elastic_part() {
    let a = app();
    let pinned = &a.lab.panels[0];
    let top = pinned.peaks.first().expect("a peak").frequency_hz;
    let first_mode = pinned.modes().iter().find(|m| !m.rigid).unwrap().frequency_hz;
    assert!(
        top > 0.9 * first_mode,
        "tallest peak {top} Hz, first mode {first_mode} Hz"
    );
    let s = screen(&a, 120, 40);
    assert!(
        s.contains("phase j1 w") && s.contains("spectrum j1 w [mm]"),
        "{s}"
    );
}

/// The legend of the scrolling chart sits left, away from the newest data;
/// every peak label is shown whole.
#[test]
fn legend_and_peak_labels_leave_the_data_and_the_border_alone() {
    let a = app();
    let s = screen(&a, 120, 40);
    let mut legends = 0;
    for line in s.lines() {
        for column in line.split("││") {
            if let Some(at) = column.find("joint 1") {
                legends += 1;
                assert!(
                    at < column.len() / 2,
                    "legend at byte {at} of {}: {line}",
                    column.len()
                );
            }
        }
    }
    assert_eq!(legends, 2, "one legend per column");
    for p in a.lab.panels.iter().flat_map(|p| &p.peaks) {
        let label = format!("{:.2}", p.frequency_hz);
        assert!(s.contains(&label), "peak label {label} cut or missing");
    }
}

/// At 80x24 the help overlay shows every key (in two columns).
#[test]
fn help_fits_eighty_by_twenty_four() {
    let mut a = app();
    a.apply(Action::ToggleHelp);
    let s = screen(&a, 80, 24);
    // Long lines wrap in the two columns: every word of every entry shows.
    for b in default_table() {
        for word in b.help.split(' ') {
            assert!(
                s.contains(word),
                "help at 80x24 lacks `{word}` of `{}`:\n{s}",
                b.help
            );
        }
    }
    assert!(
        s.contains("q/Ctrl-c quit") && s.contains("1 show/hide joint 1"),
        "{s}"
    );
    assert!(s.contains("Esc or ? closes this help"), "{s}");
}

/// Hiding every joint leaves a hint, not an empty chart.
#[test]
fn all_joints_hidden_says_how_to_show_one() {
    let mut a = app();
    for j in 0..3 {
        a.apply(Action::ToggleJoint(j));
    }
    let s = screen(&a, 120, 40);
    assert!(s.contains("every joint is hidden: press 1, 2 or 3"), "{s}");
}

/// The y ticks of each column's displacement chart (the label before `│`
/// on the chart's first row).
fn y_ticks(s: &str) -> Vec<String> {
    let lines: Vec<&str> = s.lines().collect();
    let title = lines.iter().position(|l| l.contains("vs t [s]")).unwrap();
    lines[title + 1]
        .split("││")
        .map(|c| {
            c.trim_start_matches('│')
                .split('│')
                .next()
                .unwrap_or("")
                .trim()
                .to_string()
        })
        .collect()
}

/// Side by side, both columns share one y-scale by default (`s` gives
/// each its own): the joint angles, which the clamped-free servos hold
/// near zero, show on the pinned-free scale in both.
#[test]
fn both_columns_share_one_scale_by_default() {
    let mut a = app();
    a.apply(Action::CycleQuantity);
    a.apply(Action::CycleQuantity);
    let shared = y_ticks(&screen(&a, 120, 40));
    assert_eq!(shared[0], shared[1], "{shared:?}");
    a.apply(Action::ToggleSharedScale);
    let own = y_ticks(&screen(&a, 120, 40));
    assert_ne!(own[0], own[1], "{own:?}");
}

/// The paper's tables describe no arm: their note takes two rows, not a
/// fifth of the column.
#[test]
fn the_paper_tables_spend_no_rows_on_an_arm() {
    let s = Source::file(std::path::Path::new("configs/paper-tables.toml"), &[]).unwrap();
    let mut a = App::with_defaults(s).unwrap();
    a.step_samples(100);
    let first = screen(&a, 120, 40);
    let title = first.lines().position(|l| l.contains("vs t [s]")).unwrap();
    assert!(title <= 4, "the chart starts on row {title}:\n{first}");
    // Nothing cut: the note and the model's name are whole at every size.
    for (w, h) in [(80, 24), (120, 40), (160, 48)] {
        let s = screen(&a, w, h);
        let header = s.lines().next().unwrap();
        assert!(
            header.contains("paper's modal model │") || header.contains("paper's modal model (Tables 1-2) │"),
            "{w}x{h}: {header}"
        );
        assert!(
            s.contains("mode i is drawn as joint i)")
                || s.contains("(mode i is joint i)")
                || s.contains("mode i is joint i"),
            "{w}x{h}:\n{s}"
        );
    }
    // `l` and `g` say why they do nothing, and point at no key that is refused.
    a.apply(Action::ToggleLocus);
    assert!(a.view.status.contains("no servo condition"), "{}", a.view.status);
    assert!(!a.view.status.contains("press c"), "{}", a.view.status);
}

/// At 80 columns the footer still shows every footer key (in short words);
/// the spectrum carries its scale (the band's end, and the amplitude of its
/// top where there are rows to spare).
#[test]
fn footer_and_spectrum_scale() {
    let a = app();
    let narrow = screen(&a, 80, 24);
    let footer = narrow.lines().last().unwrap();
    for key in [
        "? help", "q quit", "1-3", "p pay", "d damp", "v qty", "> speed", "e exp", "m modes",
    ] {
        assert!(footer.contains(key), "footer lacks `{key}`: {footer}");
    }
    let wide = screen(&a, 120, 40);
    // The band is in the title only (an end label sat on the data's
    // baseline).
    assert_eq!(
        wide.matches("45 Hz").count(),
        2,
        "the titles of both columns:\n{wide}"
    );
    let spectrum_top = wide.lines().find(|l| l.contains("│mm/s")).unwrap();
    assert_eq!(
        spectrum_top.matches(" mm ").count(),
        2,
        "amplitude labels: {spectrum_top}"
    );
}

/// Every cell of a frame carries the theme's background (a light theme on
/// a dark terminal, high-contrast's black), charts included.
#[test]
fn themes_paint_every_cell() {
    use flexarm::tui::theme::{ColorDepth, Theme};
    for name in ["light", "high-contrast"] {
        let mut a = app();
        let t = Theme::builtin(name, ColorDepth::TrueColor).unwrap();
        let bg = t.background;
        a.view.theme_index = a.settings.themes.iter().position(|x| x.name == name).unwrap();
        let mut term = Terminal::new(TestBackend::new(120, 40)).unwrap();
        term.draw(|f| f.render_widget(&a, f.area())).unwrap();
        let buf = term.backend().buffer();
        let unpainted = buf.content.iter().filter(|c| c.bg != bg).count();
        assert_eq!(
            unpainted, 0,
            "{name}: {unpainted} cells without the theme's background {bg:?}"
        );
    }
}

/// At 80x24 the arm drawing is too short for a row of joint labels: none
/// is printed over the arm (the joints stay marked on it).
#[test]
fn joint_labels_never_overwrite_the_arm() {
    let text = screen(&app(), 80, 24);
    let arm_rows: Vec<&str> = text.lines().skip(2).take(3).collect();
    for row in &arm_rows {
        assert!(!row.contains("J1") && !row.contains("J2"), "{row}");
    }
    // With room (120x40) the labels have their own row.
    let big = screen(&app(), 120, 40);
    assert!(big
        .lines()
        .any(|l| l.contains("J1") && l.contains("J2") && !l.contains('⠶')));
}

/// The spectrum's model-frequency lines are numbered (f1, f2, ... from the
/// first flexible mode) where the chart has the rows for it.
#[test]
fn spectrum_model_lines_are_labelled() {
    let text = screen(&app(), 120, 40);
    let spectrum_rows: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.contains("spectrum j1"))
        .take(4)
        .collect();
    let joined = spectrum_rows.join("\n");
    assert!(joined.contains("f1") && joined.contains("f2"), "{joined}");
}

/// Axis control: `(` halves the time window (its axis starts later), `)`
/// doubles it back, never beyond the history kept nor below 0.5 s; `z`
/// halves the spectrum's band (its title and end label say so), `Z` gives
/// it back; `L` puts the amplitude in dB (title, and the scale's label).
#[test]
fn axis_keys_change_the_window_the_band_and_the_amplitude_scale() {
    let mut a = App::with_defaults(Source::builtin()).unwrap();
    a.step_samples(12_000);
    // The first time label of the displacement chart (the row under its
    // axis line, ending at the current time).
    let start = |s: &str| {
        let lines: Vec<&str> = s.lines().collect();
        let row = (1..lines.len())
            .find(|&i| lines[i - 1].contains("└─") && lines[i].contains("12.0"))
            .map(|i| lines[i])
            .unwrap_or_default();
        row.trim_start_matches('│')
            .split_whitespace()
            .next()
            .unwrap_or("")
            .to_string()
    };
    let s = screen(&a, 120, 40);
    assert_eq!(start(&s), "2.0", "{s}");
    a.apply(Action::WindowShorter);
    let s = screen(&a, 120, 40);
    assert_eq!(start(&s), "7.0", "{s}");
    for _ in 0..10 {
        a.apply(Action::WindowShorter);
    }
    assert_eq!(a.view.window_s, 0.5);
    for _ in 0..10 {
        a.apply(Action::WindowLonger);
    }
    assert_eq!(a.view.window_s, 10.0);
    assert!(
        a.view.status.contains("all the history kept"),
        "{}",
        a.view.status
    );

    assert!(screen(&a, 120, 40).contains("spectrum j1 w [mm] 0-45 Hz"));
    a.apply(Action::SpectrumZoomIn);
    let s = screen(&a, 120, 40);
    assert!(s.contains("spectrum j1 w [mm] 0-22 Hz"), "{s}");
    a.apply(Action::SpectrumZoomOut);
    assert!(screen(&a, 120, 40).contains("0-45 Hz"));
    a.apply(Action::ToggleLogAmplitude);
    let s = screen(&a, 120, 40);
    assert!(
        s.contains("spectrum j1 w [dB] 0-45 Hz") && s.contains("0 dB="),
        "{s}"
    );
}

/// `Y` locks the displacement charts' y-scale: as the response decays the
/// scale stays where it was (its top label unchanged, "y locked" in the
/// title); unlocked, it follows the data down again.
#[test]
fn a_locked_y_scale_stays_as_the_response_decays() {
    let mut a = App::with_defaults(Source::builtin()).unwrap();
    a.step_samples(1500);
    let top = |s: &str| {
        s.lines()
            .find(|l| l.contains("│┌───────┐"))
            .and_then(|l| {
                l.trim_start_matches('│')
                    .split('│')
                    .next()
                    .map(|x| x.trim().to_string())
            })
            .unwrap_or_default()
    };
    let before = screen(&a, 120, 40);
    a.apply(Action::ToggleLockScale);
    a.step_samples(11_000);
    let locked = screen(&a, 120, 40);
    assert_eq!(top(&locked), top(&before), "{locked}");
    assert!(locked.contains("vs t [s] (y locked)"), "{locked}");
    a.apply(Action::ToggleLockScale);
    let free = screen(&a, 120, 40);
    assert_ne!(top(&free), top(&before), "{free}");
    assert!(!free.contains("(y locked)"));
}

/// Types `text` into the parameter panel, then Enter.
fn type_line(a: &mut App, text: &str) {
    use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
    for c in text.chars() {
        a.param_key(&KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE));
    }
    a.param_key(&KeyEvent::new(KeyCode::Enter, KeyModifiers::NONE));
}

/// The parameter panel at 80x24: the scenario's keys with their values, the
/// line, and the outcome. A refused value shows the config's own message
/// and changes nothing; an accepted one is built in the background, then
/// runs from t = 0, and its row shows the new value.
#[test]
fn the_parameter_panel_sets_a_key_with_the_configs_checks() {
    use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
    let mut a = app();
    a.apply(Action::Params);
    let s = screen(&a, 80, 24);
    assert!(
        s.contains("parameters") && s.contains("damping.enabled") && s.contains("= true"),
        "{s}"
    );
    assert!(s.contains("type KEY=VALUE"), "{s}");
    // The footer gives the panel's keys: letters type into its line.
    let footer = s.lines().last().unwrap();
    assert!(
        footer.contains("^C quit") && !footer.contains("q quit"),
        "{footer}"
    );
    assert!(
        s.contains(" of "),
        "a row counter where the list does not fit:\n{s}"
    );
    type_line(&mut a, "link.1.elements=0");
    let s = screen(&a, 80, 24);
    let (error, text) = a.view.params.as_ref().unwrap().message.clone().unwrap();
    assert!(
        error && text.contains("link[1].elements = 0 is not allowed: an integer from 1 to 200"),
        "{text}"
    );
    assert!(
        s.contains("link[1].elements") && s.contains("an integer from 1 to 200"),
        "{s}"
    );
    assert!(!a.lab.building(), "a refused value builds nothing");
    assert_eq!(a.lab.scenario.arm.links()[0].elements, 8);
    type_line(&mut a, "link.1.elements=12");
    assert!(a.lab.building(), "an accepted value is built in the background");
    a.settle().unwrap();
    assert_eq!(a.lab.scenario.arm.links()[0].elements, 12);
    assert_eq!(a.time(), 0.0, "the new scenario runs from t = 0");
    let s = screen(&a, 80, 24);
    assert!(s.contains("set link.1.elements=12: running from t = 0"), "{s}");
    // Row by row: Enter on a row puts it on the line to edit.
    let key = |a: &mut App, code| a.param_key(&KeyEvent::new(code, KeyModifiers::NONE));
    key(&mut a, KeyCode::Home);
    key(&mut a, KeyCode::Enter);
    let line = a.view.params.as_ref().unwrap().input.clone().unwrap();
    assert!(line.starts_with("damping.enabled="), "{line}");
    key(&mut a, KeyCode::Esc);
    key(&mut a, KeyCode::Esc);
    assert!(a.view.params.is_none(), "Esc clears the line, then closes");
}

/// The cell of the first `text` on `screen`: `(column, row)`.
fn find(screen: &str, text: &str) -> (u16, u16) {
    screen
        .lines()
        .enumerate()
        .find_map(|(r, l)| {
            l.find(text)
                .map(|byte| (l[..byte].chars().count() as u16, r as u16))
        })
        .unwrap_or_else(|| panic!("{text} not on screen:\n{screen}"))
}

/// A click on a joint's label, `J2` in an arm drawing or `joint 3` in a
/// legend, selects that joint (found on the columns as drawn); a click
/// elsewhere selects none. Selected, the phase portrait and the spectrum
/// follow it.
#[test]
fn a_click_on_a_joint_label_selects_the_joint() {
    let mut a = app();
    let area = Rect::new(0, 0, 120, 40);
    let s = screen(&a, 120, 40);
    let (x, y) = find(&s, "J2");
    assert_eq!(flexarm::tui::ui::joint_at(&a, area, x, y), Some(1));
    assert_eq!(flexarm::tui::ui::joint_at(&a, area, x + 1, y), Some(1));
    let (x, y) = find(&s, "joint 3");
    assert_eq!(flexarm::tui::ui::joint_at(&a, area, x + 3, y), Some(2));
    assert_eq!(flexarm::tui::ui::joint_at(&a, area, 0, 0), None, "the header");
    let (x, y) = find(&s, "spectrum j1");
    assert_eq!(flexarm::tui::ui::joint_at(&a, area, x, y), None, "a chart title");
    a.select_joint(1);
    let s = screen(&a, 120, 40);
    assert!(s.contains("phase j2") && s.contains("spectrum j2"), "{s}");
}

/// A short window draws the window only, as an envelope: every point is
/// inside the window, every visible sample's extreme is kept, and the
/// y-scale comes from what is visible (one scale in both columns when
/// shared). Before, the whole history was decimated and then clipped: a
/// 0.5 s window showed 3-4 aliased wiggles on a scale from older data.
#[test]
fn a_short_window_is_an_envelope_of_what_is_visible() {
    let mut a = App::with_defaults(Source::builtin()).unwrap();
    // The elastic deflection: it decays, so older data is larger.
    a.apply(Action::CycleQuantity);
    a.step_samples(8000);
    for _ in 0..5 {
        a.apply(Action::WindowShorter);
    }
    assert_eq!(a.view.window_s, 0.5);
    let t1 = a.time();
    for p in &a.lab.panels {
        let h = &p.history;
        let x = h.signal(0, a.view.quantity, flexarm::schema::Derivative::Position);
        let from = h.time.partition_point(|t| *t < t1 - 0.5);
        // The signal's own extremes over the window, in mm.
        let hi = x[from..].iter().copied().fold(f64::NEG_INFINITY, f64::max) * 1e3;
        let lo = x[from..].iter().copied().fold(f64::INFINITY, f64::min) * 1e3;
        let older = x[..from].iter().map(|v| v.abs()).fold(0.0, f64::max) * 1e3;
        let s = flexarm::tui::ui::visible_series(&a, p, 0, 130);
        assert!(
            s.iter().all(|(t, _)| *t >= t1 - 0.5 - 1e-9 && *t <= t1 + 1e-9),
            "{}",
            p.bc()
        );
        let shown_hi = s.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        let shown_lo = s.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        assert_eq!(
            (shown_hi, shown_lo),
            (hi, lo),
            "{}: the envelope keeps the extremes",
            p.bc()
        );
        // 500 samples into 130 buckets: both extremes of every bucket.
        assert!(s.len() > 200, "{}: {} points", p.bc(), s.len());
        assert!(
            older > 1.5 * hi.abs().max(lo.abs()),
            "the test needs older, larger data"
        );
    }
    // The scale: 1.1 x the visible peak (the larger column's, in both).
    let peak = a.window_peak() * 1e3 * 1.1;
    let ticks = y_ticks(&screen(&a, 120, 40));
    assert_eq!(ticks[0], ticks[1], "{ticks:?}");
    let shown: f64 = ticks[0].parse().unwrap();
    assert!(
        (shown - peak).abs() <= 0.051 * peak.max(1.0),
        "tick {shown} for a visible peak x1.1 of {peak}"
    );
}

/// Three columns at 80x24, where every chart is narrow: a label that does
/// not fit is shortened as a number or dropped, never cut. Before, the
/// phase axis read `122` over `-12` (for +-122) and the readout
/// `peak j1 3.013 m` (for mm).
#[test]
fn narrow_columns_cut_no_number() {
    let mut a = App::with_defaults(Source::builtin()).unwrap();
    for _ in 0..3 {
        a.apply(Action::CycleColumns);
    }
    a.settle().unwrap();
    assert_eq!(a.lab.panels.len(), 3);
    a.step_samples(1500);
    for (w, h) in [(80, 24), (100, 30), (120, 40)] {
        let s = screen(&a, w, h);
        let lines: Vec<&str> = s.lines().collect();
        // The phase portrait's y labels: the first and last rows of its plot.
        let title = lines.iter().position(|l| l.contains("phase j1")).unwrap();
        let axis = lines[title..].iter().position(|l| l.contains("└─")).unwrap() + title;
        let label = |row: &str, col: usize| -> String {
            let c: Vec<&str> = row.split("││").collect();
            c[col]
                .trim_start_matches('│')
                .split('│')
                .next()
                .unwrap()
                .trim()
                .to_string()
        };
        for col in 0..3 {
            let top = label(lines[title + 1], col);
            let bottom = label(lines[axis - 1], col);
            let (a_top, a_bottom): (f64, f64) = (
                top.parse().unwrap_or(f64::NAN),
                bottom.parse().unwrap_or(f64::NAN),
            );
            assert!(
                top.is_empty() || bottom.is_empty() || (a_top + a_bottom).abs() <= 1e-9 * a_top.abs(),
                "{w}x{h} column {col}: phase labels {top:?} over {bottom:?}\n{s}"
            );
            assert!(
                !top.is_empty() || !bottom.is_empty(),
                "{w}x{h}: no phase label at all\n{s}"
            );
        }
        // The readout: `peak j1 <number> <unit>` whole, or not there.
        for l in lines.iter().filter(|l| l.contains("peak ")) {
            for cell in l.split("││") {
                if let Some(rest) = cell.split("peak ").nth(1) {
                    let words: Vec<&str> = rest.split_whitespace().collect();
                    let value = words.iter().position(|w| w.parse::<f64>().is_ok());
                    let unit = value
                        .and_then(|i| words.get(i + 1))
                        .map(|u| u.trim_end_matches('│'));
                    assert_eq!(unit, Some("mm"), "{w}x{h}: readout {cell:?}");
                }
            }
        }
    }
}

/// A status message longer than the footer is shown whole, over the rows
/// above it (the export and recording names were cut at 80 and 160
/// columns).
#[test]
fn a_long_status_message_is_readable_whole() {
    let mut a = app();
    let names = [
        "flexarm-20261218-075912-pinned-free.csv",
        "flexarm-20261218-075912-clamped-free.csv",
        "flexarm-20261218-075912-screen.txt",
        "flexarm-20261218-075912-screen.ans",
    ];
    a.view.status = format!("exported {}", names.join(", "));
    for (w, h) in [(80, 24), (160, 48)] {
        let s = screen(&a, w, h);
        for n in names {
            assert!(s.contains(n), "{w}x{h}: {n} missing:\n{s}");
        }
        let last = s.lines().last().unwrap_or("");
        assert!(
            !last.contains("? help"),
            "the message, not the key list, at the bottom"
        );
    }
    let lines = flexarm::tui::ui::wrap_words("a bb ccc\ndddddddddd e", 4);
    assert_eq!(lines, ["a bb", "ccc", "dddd", "dddd", "dd e"]);
}

fn mono_app() -> App {
    let mut a = app();
    while !a.theme().monochrome {
        a.apply(Action::CycleTheme);
    }
    a
}

/// In monochrome the legend is the only way to tell the joints apart: each
/// entry is its name and its own marker, and no chart cell shows through
/// (it read `joint 1▄▄`, joint 3's marker inside joint 1's entry).
#[test]
fn the_monochrome_legend_is_clean() {
    let a = mono_app();
    for (w, h) in [(120, 40), (160, 48)] {
        let s = screen(&a, w, h);
        let entries: Vec<&str> = s
            .lines()
            .flat_map(|l| l.split('│'))
            .filter(|c| c.trim_start().starts_with("joint "))
            .collect();
        assert_eq!(entries.len(), 6, "{w}x{h}: {entries:?}\n{s}");
        for e in entries {
            let e = e.trim_end();
            assert!(
                matches!(e, "joint 1" | "joint 2 █" | "joint 3 ▄"),
                "{w}x{h}: legend entry {e:?}\n{s}"
            );
        }
    }
}

/// The spectrum's labels never write over each other: at every size the
/// scale label reads whole (`2.8 mm`, not `21.86m`), and the title gives
/// the band whole or in a shorter form, never cut.
#[test]
fn spectrum_labels_do_not_collide() {
    let sizes = [(80, 24), (120, 40), (160, 48), (200, 60)];
    let mut a = app();
    for columns in 0..4 {
        a.settle().unwrap();
        a.step_samples(1500);
        for (w, h) in sizes {
            let s = screen(&a, w, h);
            let lines: Vec<&str> = s.lines().collect();
            let Some(title) = lines.iter().position(|l| l.contains("phase j")) else {
                continue;
            };
            for cell in lines[title].split("││") {
                // The band in the title is whole: `0-45 Hz` (or the zoom's).
                assert!(cell.contains(" Hz"), "{w}x{h}, columns {columns}: title {cell:?}");
            }
            for cell in lines[title + 1].split("││") {
                if let Some(i) = cell.find(" mm") {
                    // The scale label: a number right before the unit.
                    let number = cell[..i]
                        .rsplit(|c: char| !(c.is_ascii_digit() || c == '.'))
                        .next()
                        .unwrap();
                    assert!(
                        number.parse::<f64>().is_ok() && cell[..i].ends_with(number),
                        "{w}x{h}, columns {columns}: scale {cell:?}"
                    );
                    let before = cell[..i - number.len()].chars().last();
                    assert!(
                        before.is_none_or(|c| c == ' ' || ('\u{2800}'..='\u{28ff}').contains(&c)),
                        "{w}x{h}: something written against the scale label: {cell:?}"
                    );
                }
            }
        }
        a.apply(Action::CycleColumns);
    }
    // The rule itself: important labels first, a cell between any two.
    let spots =
        flexarm::tui::ui::place_labels(20, 5, &[(0, 0, 6), (3, 0, 4), (3, 0, 4), (3, 0, 4), (18, 2, 4)]);
    assert_eq!(spots, [Some((0, 0)), Some((3, 1)), None, None, Some((16, 2))]);
}

/// With a controller in the loop the readout leads with it: kind,
/// verdict, the selected joint's peak torque and the limit, whole, at
/// 120x40 and (as much as fits) at 80x24.
#[test]
fn the_readout_shows_the_controller() {
    let source = Source::builtin()
        .with_all(&["control.kind=lqr".into(), "control.torque_limit=0.2".into()])
        .unwrap()
        .0;
    let mut a = App::with_defaults(source).unwrap();
    a.step_samples(1500);
    let wide = screen(&a, 120, 40);
    assert!(wide.contains("ctl lqr stable"), "{wide}");
    assert!(wide.contains("limit 0.2 N m"), "{wide}");
    assert!(wide.contains("τ1 peak 0.200 N m"), "{wide}");
    let small = screen(&a, 80, 24);
    assert!(small.contains("ctl lqr stable"), "{small}");
}

/// Issue 30: a measured trace at 120x40, where each column's chart has its
/// legend entry beside the joints', and at 80x24 (the legend gives way to
/// the data there, the joints' as the rig's): the selected joint's readout
/// leads with the residual, whole (the clamped-free model made the data:
/// 0.000 mm).
#[test]
fn a_measured_trace_fits_80x24() {
    let d = tempfile::tempdir().unwrap();
    let s = flexarm::config::load(None, &["simulation.duration=2".into()]).unwrap();
    let bc = flexarm::model::BoundaryCondition::ClampedFree;
    let r = flexarm::engine::build(&s, bc).unwrap().run(s.samples()).unwrap();
    let y3 = r.names.iter().position(|n| n == "y3").unwrap();
    let rows: Vec<String> = r
        .time
        .iter()
        .zip(&r.columns[y3])
        .map(|(t, y)| format!("{t:?},{y:?}"))
        .collect();
    std::fs::write(d.path().join("rig.csv"), format!("t,y3\n{}\n", rows.join("\n"))).unwrap();
    let mut a = App::with_defaults(Source::builtin()).unwrap();
    let (trace, _) = flexarm::tui::measured::Trace::load(&d.path().join("rig.csv"), 3, false).unwrap();
    a.measured = Some(trace);
    a.step_samples(1500);
    a.apply(Action::NextJoint);
    a.apply(Action::NextJoint);
    let wide = screen(&a, 120, 40);
    assert_eq!(wide.matches("│rig 3  │").count(), 2, "{wide}");
    assert_eq!(wide.matches("rig Δy3").count(), 2, "{wide}");
    let shown = screen(&a, 80, 24);
    let readouts: Vec<&str> = shown.lines().filter(|l| l.contains("rig Δy3")).collect();
    assert_eq!(
        readouts.len(),
        1,
        "one line holds both columns' readouts:\n{shown}"
    );
    assert_eq!(readouts[0].matches("rig Δy3").count(), 2, "{shown}");
    assert!(readouts[0].contains("rig Δy3 0.000 mm"), "{shown}");
}
