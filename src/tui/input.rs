//! The terminal's input as events: the bytes a terminal sends for keys and
//! the mouse, decoded into crossterm's event types, and the reader thread
//! that waits on the terminal.
//!
//! The dashboard decodes its input itself rather than through crossterm's
//! event reader for two reasons, both seen in tmux:
//!
//! - A key that is the start of an escape sequence (Alt-[ is `ESC [`, Alt-O
//!   is `ESC O`) left crossterm waiting for the rest, which then swallowed
//!   the next key (`ESC [ q` is a sequence, so `q` did not quit). Here a
//!   sequence that is still incomplete [`ESCAPE_WAIT`] after its last byte
//!   is taken as the keys it is made of, as terminals' own line editors do.
//! - Its default event source is edge-triggered: input that arrived
//!   together with a resize stayed unread until the next key. Here one
//!   level-triggered poll(2) waits on the terminal and on the resize signal
//!   at once, and reports the terminal's hang-up too (crossterm 0.29 spins
//!   on a terminal that has gone away, crossterm-rs/crossterm#793).
//!
//! [`Decoder`] is pure (bytes in, events out) and tested on its own.

use std::time::Duration;

use crossterm::event::{Event, KeyCode, KeyEvent, KeyModifiers, MouseButton, MouseEvent, MouseEventKind};

/// How long an incomplete escape sequence waits for its next byte before
/// it is taken as the keys it is made of. Terminals send a sequence in one
/// write (tmux and ssh too, in one packet), so its bytes arrive together;
/// a person's next key comes far later.
pub const ESCAPE_WAIT: Duration = Duration::from_millis(25);

/// Turns the terminal's bytes into key and mouse events.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
}

/// What one attempt to decode the front of the buffer found.
enum Step {
    /// An event, and the bytes it took.
    Event(Event, usize),
    /// Bytes that mean nothing the dashboard takes (a reply, a focus
    /// report, an unknown sequence): dropped, and only them.
    Skip(usize),
    /// The front is the start of a sequence whose end has not arrived.
    Incomplete,
}

impl Decoder {
    /// Adds bytes read from the terminal.
    pub fn feed(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Whether bytes of an incomplete sequence wait for more.
    pub fn pending(&self) -> bool {
        !self.buf.is_empty()
    }

    /// The events of every complete sequence in the buffer, in order; an
    /// incomplete one at its end stays for [`Decoder::feed`] or
    /// [`Decoder::flush`].
    pub fn events(&mut self) -> Vec<Event> {
        let mut out = Vec::new();
        let mut at = 0;
        while at < self.buf.len() {
            match decode(&self.buf[at..]) {
                Step::Event(e, n) => {
                    out.push(e);
                    at += n;
                }
                Step::Skip(n) => at += n,
                Step::Incomplete => break,
            }
        }
        self.buf.drain(..at);
        out
    }

    /// No more bytes came ([`ESCAPE_WAIT`]): what waits is the keys it is
    /// made of. `ESC` alone is Esc, `ESC [` Alt-[, `ESC O` Alt-O; a longer
    /// sequence cut short is dropped.
    pub fn flush(&mut self) -> Vec<Event> {
        let mut out = self.events();
        let rest = std::mem::take(&mut self.buf);
        // A character or a longer sequence cut short gives nothing.
        match rest.as_slice() {
            [0x1b] => out.push(key(KeyCode::Esc, KeyModifiers::NONE)),
            [0x1b, b] if b.is_ascii() => {
                out.push(key(KeyCode::Char(char::from(*b)), KeyModifiers::ALT));
            }
            _ => {}
        }
        out
    }
}

fn key(code: KeyCode, modifiers: KeyModifiers) -> Event {
    Event::Key(KeyEvent::new(code, modifiers))
}

/// A character typed: uppercase letters carry Shift, as crossterm reports them.
fn char_key(c: char, extra: KeyModifiers) -> Event {
    let shift = if c.is_uppercase() {
        KeyModifiers::SHIFT
    } else {
        KeyModifiers::NONE
    };
    key(KeyCode::Char(c), shift | extra)
}

/// The key of one byte below 0x80 outside an escape sequence.
fn control_or_ascii(b: u8, extra: KeyModifiers) -> Event {
    match b {
        b'\r' | b'\n' => key(KeyCode::Enter, extra),
        b'\t' => key(KeyCode::Tab, extra),
        0x7f | 0x08 => key(KeyCode::Backspace, extra),
        0x00 => key(KeyCode::Char(' '), KeyModifiers::CONTROL | extra),
        0x01..=0x1a => key(
            KeyCode::Char(char::from(b - 1 + b'a')),
            KeyModifiers::CONTROL | extra,
        ),
        0x1c..=0x1f => key(
            KeyCode::Char(char::from(b - 0x1c + b'4')),
            KeyModifiers::CONTROL | extra,
        ),
        _ => char_key(char::from(b), extra),
    }
}

/// Decodes the front of `buf` (not empty).
fn decode(buf: &[u8]) -> Step {
    match buf[0] {
        0x1b => decode_escape(buf),
        b if b < 0x80 => Step::Event(control_or_ascii(b, KeyModifiers::NONE), 1),
        _ => match utf8_char(buf) {
            Some(Ok((c, n))) => Step::Event(char_key(c, KeyModifiers::NONE), n),
            Some(Err(n)) => Step::Skip(n),
            None => Step::Incomplete,
        },
    }
}

/// The UTF-8 character at the front: `(char, bytes)`, `Err(bytes)` to skip
/// an invalid one, `None` when it is not all there yet.
fn utf8_char(buf: &[u8]) -> Option<Result<(char, usize), usize>> {
    let len = match buf[0] {
        0xc2..=0xdf => 2,
        0xe0..=0xef => 3,
        0xf0..=0xf4 => 4,
        _ => return Some(Err(1)),
    };
    if buf.len() < len {
        return if buf[1..].iter().all(|b| b & 0xc0 == 0x80) {
            None
        } else {
            Some(Err(1))
        };
    }
    Some(
        std::str::from_utf8(&buf[..len])
            .ok()
            .and_then(|s| s.chars().next())
            .map(|c| (c, len))
            .ok_or(1),
    )
}

fn decode_escape(buf: &[u8]) -> Step {
    let Some(&second) = buf.get(1) else {
        return Step::Incomplete;
    };
    match second {
        b'[' => decode_csi(buf),
        b'O' => match buf.get(2) {
            None => Step::Incomplete,
            Some(&f) => match ss3_key(f) {
                Some(code) => Step::Event(key(code, KeyModifiers::NONE), 3),
                None => Step::Skip(3),
            },
        },
        // Esc, then whatever the second ESC starts.
        0x1b => Step::Event(key(KeyCode::Esc, KeyModifiers::NONE), 1),
        b if b < 0x80 => Step::Event(control_or_ascii(b, KeyModifiers::ALT), 2),
        _ => match utf8_char(&buf[1..]) {
            Some(Ok((c, n))) => Step::Event(char_key(c, KeyModifiers::ALT), 1 + n),
            Some(Err(n)) => Step::Skip(1 + n),
            None => Step::Incomplete,
        },
    }
}

fn ss3_key(f: u8) -> Option<KeyCode> {
    Some(match f {
        b'A' => KeyCode::Up,
        b'B' => KeyCode::Down,
        b'C' => KeyCode::Right,
        b'D' => KeyCode::Left,
        b'H' => KeyCode::Home,
        b'F' => KeyCode::End,
        b'P'..=b'S' => KeyCode::F(f - b'P' + 1),
        _ => return None,
    })
}

/// The modifiers of a sequence's modifier parameter (`1 + bits`: 1 Shift,
/// 2 Alt, 4 Ctrl).
fn modifiers(param: Option<u16>) -> KeyModifiers {
    modifier_bits(param.unwrap_or(1).saturating_sub(1), [1, 2, 4])
}

/// Shift, Alt and Ctrl from the bits of `bits` that `masks` name, in that
/// order (keys and mouse reports put them at different bits).
fn modifier_bits(bits: u16, masks: [u16; 3]) -> KeyModifiers {
    [KeyModifiers::SHIFT, KeyModifiers::ALT, KeyModifiers::CONTROL]
        .into_iter()
        .zip(masks)
        .filter(|(_, mask)| bits & mask != 0)
        .fold(KeyModifiers::NONE, |m, (k, _)| m | k)
}

/// `ESC [` parameters (0x30-0x3f) and intermediates (0x20-0x2f), then one
/// final byte (0x40-0x7e). A byte out of place ends the sequence there:
/// what came before it is dropped, the byte itself is decoded anew.
fn decode_csi(buf: &[u8]) -> Step {
    let mut end = 2;
    loop {
        let Some(&b) = buf.get(end) else {
            return Step::Incomplete;
        };
        match b {
            0x20..=0x3f => end += 1,
            0x40..=0x7e => break,
            _ => return Step::Skip(end),
        }
    }
    let n = end + 1;
    let body = &buf[2..end];
    let last = buf[end];
    // SGR mouse: `ESC [ < b ; x ; y M` (press) or `m` (release).
    if let Some(params) = body.strip_prefix(b"<") {
        return match sgr_mouse(params, last) {
            Some(e) => Step::Event(e, n),
            None => Step::Skip(n),
        };
    }
    // X10 mouse: `ESC [ M` and three bytes (not asked for; skipped whole).
    if body.is_empty() && last == b'M' {
        return if buf.len() < n + 3 {
            Step::Incomplete
        } else {
            Step::Skip(n + 3)
        };
    }
    let params: Vec<Option<u16>> = std::str::from_utf8(body)
        .unwrap_or("")
        .split(';')
        .map(|p| p.parse().ok())
        .collect();
    let first = params.first().copied().flatten();
    let m = modifiers(params.get(1).copied().flatten());
    let code = match last {
        b'A' => KeyCode::Up,
        b'B' => KeyCode::Down,
        b'C' => KeyCode::Right,
        b'D' => KeyCode::Left,
        b'H' => KeyCode::Home,
        b'F' => KeyCode::End,
        b'Z' => return Step::Event(key(KeyCode::BackTab, KeyModifiers::SHIFT), n),
        b'P'..=b'S' => KeyCode::F(last - b'P' + 1),
        b'~' => match first {
            Some(1 | 7) => KeyCode::Home,
            Some(2) => KeyCode::Insert,
            Some(3) => KeyCode::Delete,
            Some(4 | 8) => KeyCode::End,
            Some(5) => KeyCode::PageUp,
            Some(6) => KeyCode::PageDown,
            Some(f @ 11..=15) => KeyCode::F((f - 10) as u8),
            Some(f @ 17..=21) => KeyCode::F((f - 11) as u8),
            Some(f @ 23..=24) => KeyCode::F((f - 12) as u8),
            _ => return Step::Skip(n),
        },
        _ => return Step::Skip(n),
    };
    Step::Event(key(code, m), n)
}

fn sgr_mouse(params: &[u8], last: u8) -> Option<Event> {
    let text = std::str::from_utf8(params).ok()?;
    let mut it = text.split(';').map(|p| p.parse::<u16>().ok());
    let (cb, cx, cy) = (it.next()??, it.next()??, it.next()??);
    let modifiers = modifier_bits(cb, [4, 8, 16]);
    let button = match cb & 3 {
        0 => MouseButton::Left,
        1 => MouseButton::Middle,
        _ => MouseButton::Right,
    };
    let kind = if cb & 64 != 0 {
        match cb & 3 {
            0 => MouseEventKind::ScrollUp,
            1 => MouseEventKind::ScrollDown,
            2 => MouseEventKind::ScrollLeft,
            _ => MouseEventKind::ScrollRight,
        }
    } else if cb & 32 != 0 {
        if cb & 3 == 3 {
            MouseEventKind::Moved
        } else {
            MouseEventKind::Drag(button)
        }
    } else if last == b'm' {
        MouseEventKind::Up(button)
    } else {
        MouseEventKind::Down(button)
    };
    Some(Event::Mouse(MouseEvent {
        kind,
        column: cx.saturating_sub(1),
        row: cy.saturating_sub(1),
        modifiers,
    }))
}

/// What the reader thread reports.
pub enum Input {
    /// A key, a mouse event or a resize.
    Event(Event),
    /// The terminal is gone (hung up, closed, or reading it failed).
    Gone(String),
}

/// Starts the one reader of the terminal (standard input): it waits with
/// poll(2) on the terminal and on SIGWINCH, decodes what it reads and
/// sends each event to `send`, until the terminal is gone or `send`
/// returns false.
pub fn spawn_reader(send: impl Fn(Input) -> bool + Send + 'static) -> std::io::Result<()> {
    use std::io::Read;
    use std::os::fd::AsRawFd;
    let (mut winch, winch_tx) = std::os::unix::net::UnixStream::pair()?;
    winch.set_nonblocking(true)?;
    winch_tx.set_nonblocking(true)?;
    signal_hook::low_level::pipe::register(signal_hook::consts::SIGWINCH, winch_tx)?;
    std::thread::spawn(move || {
        let mut decoder = Decoder::default();
        let mut bytes = [0u8; 1024];
        // When the last byte came: an incomplete sequence waits
        // ESCAPE_WAIT from then, however often a resize wakes the wait.
        let mut last_byte = std::time::Instant::now();
        loop {
            let mut fds = [
                libc::pollfd {
                    fd: libc::STDIN_FILENO,
                    events: libc::POLLIN,
                    revents: 0,
                },
                libc::pollfd {
                    fd: winch.as_raw_fd(),
                    events: libc::POLLIN,
                    revents: 0,
                },
            ];
            let wait = if decoder.pending() {
                // Rounded up: a wake before the deadline only waits again.
                ESCAPE_WAIT
                    .saturating_sub(last_byte.elapsed())
                    .as_micros()
                    .div_ceil(1000) as i32
            } else {
                -1
            };
            // SAFETY: two valid pollfds, for the duration of the call.
            let n = unsafe { libc::poll(fds.as_mut_ptr(), 2, wait) };
            if n < 0 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::Interrupted {
                    continue;
                }
                send(Input::Gone(format!("terminal: {e}")));
                return;
            }
            // The wait is over (a timeout, or bytes that came after it):
            // what waits is the keys it is made of, before anything newer.
            let mut events = Vec::new();
            if decoder.pending() && last_byte.elapsed() >= ESCAPE_WAIT {
                events = decoder.flush();
            }
            if fds[1].revents & libc::POLLIN != 0 {
                while winch.read(&mut bytes).is_ok_and(|k| k > 0) {}
                if let Ok((w, h)) = crossterm::terminal::size() {
                    events.push(Event::Resize(w, h));
                }
            }
            let gone = if fds[0].revents & libc::POLLIN != 0 {
                // SAFETY: reads into a buffer of the length given.
                let k = unsafe { libc::read(libc::STDIN_FILENO, bytes.as_mut_ptr().cast(), bytes.len()) };
                match k {
                    k if k > 0 => {
                        last_byte = std::time::Instant::now();
                        decoder.feed(&bytes[..k as usize]);
                        events.extend(decoder.events());
                        None
                    }
                    0 => Some("the terminal is gone (end of input)".to_string()),
                    _ => {
                        let e = std::io::Error::last_os_error();
                        (e.kind() != std::io::ErrorKind::Interrupted).then(|| format!("terminal: {e}"))
                    }
                }
            } else if fds[0].revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0 {
                Some("the terminal is gone (hung up)".to_string())
            } else {
                None
            };
            for e in events {
                if !send(Input::Event(e)) {
                    return;
                }
            }
            if let Some(why) = gone {
                send(Input::Gone(why));
                return;
            }
        }
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys(bytes: &[u8]) -> Vec<Event> {
        let mut d = Decoder::default();
        d.feed(bytes);
        let mut out = d.events();
        out.extend(d.flush());
        out
    }

    fn k(code: KeyCode, m: KeyModifiers) -> Event {
        key(code, m)
    }

    const NONE: KeyModifiers = KeyModifiers::NONE;

    /// Letters, digits, controls and UTF-8, as crossterm reports them.
    #[test]
    fn plain_keys() {
        assert_eq!(
            keys(b"q2P \r\t\x7f\x03"),
            [
                k(KeyCode::Char('q'), NONE),
                k(KeyCode::Char('2'), NONE),
                k(KeyCode::Char('P'), KeyModifiers::SHIFT),
                k(KeyCode::Char(' '), NONE),
                k(KeyCode::Enter, NONE),
                k(KeyCode::Tab, NONE),
                k(KeyCode::Backspace, NONE),
                k(KeyCode::Char('c'), KeyModifiers::CONTROL),
            ]
        );
        assert_eq!(
            keys("ζµ".as_bytes()),
            [k(KeyCode::Char('ζ'), NONE), k(KeyCode::Char('µ'), NONE)]
        );
    }

    /// Arrows, pages, function keys, with and without modifiers.
    #[test]
    fn sequences() {
        assert_eq!(
            keys(b"\x1b[A\x1b[1;5D\x1bOP\x1b[15~\x1b[5~\x1b[3;2~\x1b[Z\x1b[H"),
            [
                k(KeyCode::Up, NONE),
                k(KeyCode::Left, KeyModifiers::CONTROL),
                k(KeyCode::F(1), NONE),
                k(KeyCode::F(5), NONE),
                k(KeyCode::PageUp, NONE),
                k(KeyCode::Delete, KeyModifiers::SHIFT),
                k(KeyCode::BackTab, KeyModifiers::SHIFT),
                k(KeyCode::Home, NONE),
            ]
        );
    }

    /// Alt-[ and Alt-O are the first bytes of sequences: when nothing
    /// follows, they are those keys, and the next key is itself (it was
    /// swallowed into the sequence).
    #[test]
    fn alt_bracket_and_alt_o_then_a_key() {
        for (bytes, c) in [(&b"\x1b["[..], '['), (&b"\x1bO"[..], 'O')] {
            let mut d = Decoder::default();
            d.feed(bytes);
            assert!(d.events().is_empty(), "waits for a possible sequence");
            assert!(d.pending());
            assert_eq!(d.flush(), [k(KeyCode::Char(c), KeyModifiers::ALT)]);
            d.feed(b"q");
            assert_eq!(d.events(), [k(KeyCode::Char('q'), NONE)]);
        }
        assert_eq!(keys(b"\x1b"), [k(KeyCode::Esc, NONE)]);
        assert_eq!(keys(b"\x1b\x1b"), [k(KeyCode::Esc, NONE), k(KeyCode::Esc, NONE)]);
        assert_eq!(keys(b"\x1bx"), [k(KeyCode::Char('x'), KeyModifiers::ALT)]);
    }

    /// A sequence split over two reads is one key.
    #[test]
    fn a_sequence_split_over_reads() {
        let mut d = Decoder::default();
        d.feed(b"\x1b[1;");
        assert!(d.events().is_empty());
        d.feed(b"5C");
        assert_eq!(d.events(), [k(KeyCode::Right, KeyModifiers::CONTROL)]);
        d.feed(&"é".as_bytes()[..1]);
        assert!(d.events().is_empty());
        d.feed(&"é".as_bytes()[1..]);
        assert_eq!(d.events(), [k(KeyCode::Char('é'), NONE)]);
    }

    /// SGR mouse reports: wheel, press and release, drag, with 1-based
    /// cells made 0-based.
    #[test]
    fn mouse() {
        let ev = |kind, column, row| {
            Event::Mouse(MouseEvent {
                kind,
                column,
                row,
                modifiers: NONE,
            })
        };
        assert_eq!(
            keys(b"\x1b[<64;30;15M\x1b[<65;1;1M\x1b[<0;34;18M\x1b[<0;34;18m\x1b[<32;35;18M"),
            [
                ev(MouseEventKind::ScrollUp, 29, 14),
                ev(MouseEventKind::ScrollDown, 0, 0),
                ev(MouseEventKind::Down(MouseButton::Left), 33, 17),
                ev(MouseEventKind::Up(MouseButton::Left), 33, 17),
                ev(MouseEventKind::Drag(MouseButton::Left), 34, 17),
            ]
        );
    }

    /// Modifiers sit at other bits in mouse reports (4 Shift, 8 Alt, 16 Ctrl)
    /// than in keys (`1 + bits`: 1 Shift, 2 Alt, 4 Ctrl).
    #[test]
    fn modifiers_of_keys_and_mouse() {
        assert_eq!(
            keys(b"\x1b[<20;1;1M\x1b[1;4A"),
            [
                Event::Mouse(MouseEvent {
                    kind: MouseEventKind::Down(MouseButton::Left),
                    column: 0,
                    row: 0,
                    modifiers: KeyModifiers::SHIFT | KeyModifiers::CONTROL,
                }),
                k(KeyCode::Up, KeyModifiers::SHIFT | KeyModifiers::ALT),
            ]
        );
    }

    /// What the dashboard does not take is dropped, and only it: the keys
    /// around an unknown sequence, a focus report or bad bytes survive.
    #[test]
    fn unknown_input_drops_only_itself() {
        assert_eq!(
            keys(b"a\x1b[?1;2cb\x1b[Ic\xffd\x1b[200~e"),
            [
                k(KeyCode::Char('a'), NONE),
                k(KeyCode::Char('b'), NONE),
                k(KeyCode::Char('c'), NONE),
                k(KeyCode::Char('d'), NONE),
                k(KeyCode::Char('e'), NONE),
            ]
        );
        // A control byte inside a sequence ends it; the byte is a key.
        assert_eq!(keys(b"\x1b[1\r"), [k(KeyCode::Enter, NONE)]);
    }
}
