//! What the terminal can show, from the environment, and the ASCII pass
//! for the terminals that show no more than ASCII.
//!
//! - `TERM=dumb` (or empty) has no cursor addressing: no dashboard (the
//!   headless commands say what it would).
//! - A terminal of the DEC VT family (`vt52`, `vt100`, `vt102`, `vt220`,
//!   ...) has no colour and no Unicode: monochrome, ASCII.
//! - A locale that is set and not UTF-8 (`LC_ALL=C`, `LANG=POSIX`, ...: the
//!   first of `LC_ALL`, `LC_CTYPE`, `LANG` that is set decides) cannot show
//!   braille or box drawing: ASCII. With none of them set the terminal is
//!   taken as UTF-8 (most containers and SSH sessions are).
//! - `--marker ascii` asks for ASCII anywhere.
//!
//! ASCII is a pass over the finished frame ([`asciify`]): every cell's
//! symbol mapped to ASCII, so every widget (charts, borders, the arm)
//! degrades the same way.

use ratatui::buffer::Buffer;

/// What the dashboard may use.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Capabilities {
    /// Only ASCII symbols.
    pub ascii: bool,
    /// No colours (the monochrome theme).
    pub monochrome: bool,
    /// Why, in words, for the status line (empty: nothing degraded).
    pub reason: String,
}

/// The capabilities of a terminal described by these environment values.
/// `Err`: it cannot run the dashboard at all.
pub fn detect(
    term: Option<&str>,
    lc_all: Option<&str>,
    lc_ctype: Option<&str>,
    lang: Option<&str>,
) -> Result<Capabilities, String> {
    let term = term.unwrap_or("").trim();
    if term.is_empty() || term == "dumb" {
        return Err(format!(
            "the dashboard needs a terminal with cursor addressing (TERM={}); use the headless \
             commands instead (`flexarm modes`, `flexarm run --out DIR`, see `flexarm --help`)",
            if term.is_empty() { "(unset)" } else { term }
        ));
    }
    let mut caps = Capabilities::default();
    let mut reasons = Vec::new();
    if term.starts_with("vt") && term[2..].chars().next().is_some_and(|c| c.is_ascii_digit()) {
        caps.ascii = true;
        caps.monochrome = true;
        reasons.push(format!("TERM={term}: no colour, ASCII"));
    }
    let locale = [lc_all, lc_ctype, lang]
        .into_iter()
        .flatten()
        .map(str::trim)
        .find(|v| !v.is_empty());
    if let Some(l) = locale {
        let lower = l.to_ascii_lowercase();
        let utf8 = lower.contains("utf-8") || lower.contains("utf8");
        if !(utf8 || caps.ascii) {
            caps.ascii = true;
            reasons.push(format!("locale {l} is not UTF-8: ASCII charts"));
        }
    }
    caps.reason = reasons.join("; ");
    Ok(caps)
}

/// The capabilities of this process's terminal.
pub fn from_env() -> Result<Capabilities, String> {
    let var = |k: &str| std::env::var(k).ok();
    detect(
        var("TERM").as_deref(),
        var("LC_ALL").as_deref(),
        var("LC_CTYPE").as_deref(),
        var("LANG").as_deref(),
    )
}

/// The ASCII stand-in of one symbol.
fn ascii_of(symbol: &str) -> &'static str {
    let mut chars = symbol.chars();
    let Some(c) = chars.next() else { return " " };
    match c {
        // Braille: a blank pattern is blank, a sparse one a dot, a dense one a colon.
        '\u{2800}' => " ",
        '\u{2801}'..='\u{28ff}' => {
            if (c as u32 - 0x2800).count_ones() <= 2 {
                "."
            } else {
                ":"
            }
        }
        '─' | '━' | '═' | '╌' | '┄' | '╴' | '╶' => "-",
        '│' | '┃' | '║' | '╎' | '┆' | '╵' | '╷' => "|",
        '┌' | '┐' | '└' | '┘' | '├' | '┤' | '┬' | '┴' | '┼' | '╭' | '╮' | '╯' | '╰' | '╔' | '╗' | '╚'
        | '╝' | '╠' | '╣' | '╦' | '╩' | '╬' => "+",
        '•' | '●' | '○' | '◦' | '∙' => "*",
        '▄' => "_",
        '█' | '▀' | '▌' | '▐' | '▓' | '▒' | '░' | '■' => "#",
        '·' | '…' => ".",
        'ζ' => "z",
        'ω' => "w",
        'θ' => "t",
        '→' => ">",
        '←' => "<",
        '×' => "x",
        _ => "?",
    }
}

/// Replaces every non-ASCII symbol of `buf` by its ASCII stand-in.
pub fn asciify(buf: &mut Buffer) {
    for cell in &mut buf.content {
        if !cell.symbol().is_ascii() {
            let s = ascii_of(cell.symbol());
            cell.set_symbol(s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn terminals_and_locales() {
        assert!(detect(Some("dumb"), None, None, None).is_err());
        assert!(detect(None, None, None, None)
            .unwrap_err()
            .contains("TERM=(unset)"));
        let vt = detect(Some("vt100"), None, None, Some("en_US.UTF-8")).unwrap();
        assert!(vt.ascii && vt.monochrome && vt.reason.contains("vt100"));
        let c = detect(Some("xterm-256color"), Some("C"), None, Some("en_US.UTF-8")).unwrap();
        assert!(c.ascii && !c.monochrome && c.reason.contains("locale C"), "{c:?}");
        let utf = detect(Some("screen"), None, Some("C.UTF-8"), None).unwrap();
        assert_eq!(utf, Capabilities::default());
        // LC_ALL decides over LANG; nothing set is taken as UTF-8.
        assert!(
            !detect(Some("xterm"), Some("de_DE.utf8"), None, Some("C"))
                .unwrap()
                .ascii
        );
        assert_eq!(
            detect(Some("tmux-256color"), None, None, None).unwrap(),
            Capabilities::default()
        );
    }

    #[test]
    fn every_symbol_becomes_ascii() {
        let mut buf = Buffer::with_lines(["┌─ ⣿⠁⠀ •█ ζ0.01 ─┐", "│ plain text │"]);
        asciify(&mut buf);
        let text: String = buf.content.iter().map(ratatui::buffer::Cell::symbol).collect();
        assert!(text.is_ascii(), "{text}");
        assert!(text.starts_with("+- :.  *# z0.01 -+"), "{text}");
    }
}
