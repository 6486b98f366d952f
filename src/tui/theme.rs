//! Themes are data: `themes/*.toml`, embedded in the binary, or a user file.
//! Widgets take every colour from a [`Theme`]; none is written in a widget.

use std::str::FromStr;

use ratatui::style::{Color, Modifier, Style};
use serde::Deserialize;

/// The built-in themes, in `t` cycling order.
pub const BUILTIN: [(&str, &str); 4] = [
    ("dark", include_str!("../../themes/dark.toml")),
    ("light", include_str!("../../themes/light.toml")),
    ("high-contrast", include_str!("../../themes/high-contrast.toml")),
    ("mono", include_str!("../../themes/mono.toml")),
];

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTheme {
    name: String,
    background: String,
    text: String,
    dim: String,
    title: String,
    border: String,
    axis: String,
    joints: [String; 3],
    pinned: String,
    clamped: String,
    /// Optional (theme files from before the servo condition): the
    /// highlight colour.
    servo: Option<String>,
    modal: String,
    peak: String,
    warning: String,
    highlight: String,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Theme {
    pub name: String,
    pub background: Color,
    pub text: Color,
    pub dim: Color,
    pub title: Color,
    pub border: Color,
    pub axis: Color,
    pub joints: [Color; 3],
    pub pinned: Color,
    pub clamped: Color,
    pub servo: Color,
    pub modal: Color,
    pub peak: Color,
    pub warning: Color,
    pub highlight: Color,
    /// No colours: distinguish by modifiers instead.
    pub monochrome: bool,
}

/// What colours the terminal can show.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorDepth {
    TrueColor,
    Indexed256,
}

impl ColorDepth {
    /// From `COLORTERM` (`truecolor` or `24bit` means 24-bit colour).
    pub fn detect() -> Self {
        match std::env::var("COLORTERM").as_deref() {
            Ok("truecolor" | "24bit") => ColorDepth::TrueColor,
            _ => ColorDepth::Indexed256,
        }
    }
}

/// Nearest xterm-256 index of an RGB colour (6x6x6 cube or gray ramp).
pub fn nearest_256(r: u8, g: u8, b: u8) -> u8 {
    let level = |v: u8| -> (u8, i32) {
        let steps = [0, 95, 135, 175, 215, 255];
        let (i, s) = steps
            .iter()
            .enumerate()
            .min_by_key(|(_, s)| (**s - v as i32).abs())
            .expect("steps");
        (i as u8, *s)
    };
    let (ri, rv) = level(r);
    let (gi, gv) = level(g);
    let (bi, bv) = level(b);
    let cube = 16 + 36 * ri + 6 * gi + bi;
    let cube_err = (rv - r as i32).pow(2) + (gv - g as i32).pow(2) + (bv - b as i32).pow(2);
    let avg = (r as i32 + g as i32 + b as i32) / 3;
    let gray_i = ((avg - 8).max(0) / 10).min(23);
    let gray_v = 8 + 10 * gray_i;
    let gray_err = 3 * (gray_v - avg).pow(2);
    if gray_err < cube_err {
        232 + gray_i as u8
    } else {
        cube
    }
}

fn parse_color(source: &str, key: &str, value: &str, depth: ColorDepth) -> Result<Color, String> {
    let c = Color::from_str(value).map_err(|_| {
        format!("{source}: {key} = \"{value}\" is not a colour (a name like \"lightblue\", \"#rrggbb\", or an index 0-255)")
    })?;
    Ok(match (c, depth) {
        (Color::Rgb(r, g, b), ColorDepth::Indexed256) => Color::Indexed(nearest_256(r, g, b)),
        (c, _) => c,
    })
}

impl Theme {
    /// Parses a theme file; `source` names it in errors.
    pub fn parse(text: &str, source: &str, depth: ColorDepth) -> Result<Theme, String> {
        let raw: RawTheme = toml::from_str(text).map_err(|e| format!("{source}: {e}"))?;
        let c = |k: &str, v: &str| parse_color(source, k, v, depth);
        Ok(Theme {
            monochrome: raw.name == "mono",
            background: c("background", &raw.background)?,
            text: c("text", &raw.text)?,
            dim: c("dim", &raw.dim)?,
            title: c("title", &raw.title)?,
            border: c("border", &raw.border)?,
            axis: c("axis", &raw.axis)?,
            joints: [
                c("joints[1]", &raw.joints[0])?,
                c("joints[2]", &raw.joints[1])?,
                c("joints[3]", &raw.joints[2])?,
            ],
            pinned: c("pinned", &raw.pinned)?,
            clamped: c("clamped", &raw.clamped)?,
            servo: c("servo", raw.servo.as_deref().unwrap_or(&raw.highlight))?,
            modal: c("modal", &raw.modal)?,
            peak: c("peak", &raw.peak)?,
            warning: c("warning", &raw.warning)?,
            highlight: c("highlight", &raw.highlight)?,
            name: raw.name,
        })
    }

    /// A built-in theme by name.
    pub fn builtin(name: &str, depth: ColorDepth) -> Option<Theme> {
        BUILTIN.iter().find(|(n, _)| *n == name).map(|(n, text)| {
            Theme::parse(text, &format!("built-in theme {n}"), depth).expect("built-in theme")
        })
    }

    /// `NAME` of a built-in theme or a path to a theme file.
    pub fn load(spec: &str, depth: ColorDepth) -> Result<Theme, String> {
        if let Some(t) = Theme::builtin(spec, depth) {
            return Ok(t);
        }
        let names: Vec<&str> = BUILTIN.iter().map(|(n, _)| *n).collect();
        let text = crate::config::read_text(std::path::Path::new(spec)).map_err(|e| {
            format!(
                "theme \"{spec}\": not a built-in theme ({}) and not a readable file: {e}",
                names.join(", ")
            )
        })?;
        Theme::parse(&text, spec, depth)
    }

    pub fn base(&self) -> Style {
        Style::default().fg(self.text).bg(self.background)
    }

    pub fn fg(&self, c: Color) -> Style {
        Style::default().fg(c)
    }

    /// Style of joint `j`'s traces: its colour, or in monochrome a modifier.
    pub fn joint(&self, j: usize) -> Style {
        let s = Style::default().fg(self.joints[j % 3]);
        if self.monochrome {
            match j % 3 {
                0 => s.add_modifier(Modifier::BOLD),
                1 => s,
                _ => s.add_modifier(Modifier::DIM),
            }
        } else {
            s
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_parse_at_both_depths() {
        for (name, _) in BUILTIN {
            for depth in [ColorDepth::TrueColor, ColorDepth::Indexed256] {
                let t = Theme::builtin(name, depth).unwrap();
                assert_eq!(t.name, name);
                if depth == ColorDepth::Indexed256 {
                    for c in [t.text, t.pinned, t.joints[2], t.highlight] {
                        assert!(!matches!(c, Color::Rgb(..)), "{name}: {c:?} not downgraded");
                    }
                }
            }
        }
    }

    #[test]
    fn dark_default_uses_only_the_16_colours() {
        let t = Theme::builtin("dark", ColorDepth::TrueColor).unwrap();
        for c in [
            t.text,
            t.dim,
            t.title,
            t.border,
            t.axis,
            t.pinned,
            t.clamped,
            t.modal,
            t.peak,
            t.warning,
            t.highlight,
        ]
        .iter()
        .chain(t.joints.iter())
        {
            assert!(!matches!(c, Color::Rgb(..) | Color::Indexed(_)), "{c:?}");
        }
    }

    #[test]
    fn nearest_256_of_cube_and_gray() {
        assert_eq!(nearest_256(255, 0, 0), 196);
        assert_eq!(nearest_256(0, 0, 0), 16);
        assert_eq!(nearest_256(128, 128, 128), 244);
    }

    #[test]
    fn bad_colour_names_the_key() {
        let text = BUILTIN[0]
            .1
            .replace("title = \"lightcyan\"", "title = \"sparkly\"");
        let e = Theme::parse(&text, "my.toml", ColorDepth::TrueColor).unwrap_err();
        assert!(
            e.contains("my.toml") && e.contains("title") && e.contains("sparkly"),
            "{e}"
        );
    }
}
