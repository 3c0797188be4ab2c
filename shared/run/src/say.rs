//! Messages on stderr, and the answer on stdout, written so that output can never end a run:
//!
//! - every line of a message is prefixed with the process's name ([`set_who`]: `fimrh run`,
//!   `world`, `worker-1`, …), and the whole message goes out in one write, so the lines of the
//!   processes of a run, which share one stderr, never interleave mid-line;
//! - a write that fails (stderr closed, a reader that left: EPIPE) is ignored, where `eprintln!`
//!   would panic.

use std::fmt::Display;
use std::io::Write as _;
use std::sync::OnceLock;

static WHO: OnceLock<String> = OnceLock::new();

/// Name this process's messages (once; later calls do nothing).
pub fn set_who(name: &str) {
    let _ = WHO.set(name.to_string());
}

/// The name this process's messages start with (`fimrh` until [`set_who`]).
pub fn who() -> &'static str {
    WHO.get().map_or("fimrh", String::as_str)
}

/// `text` with every line prefixed by `who: ` and ended by a line end.
pub fn prefixed(who: &str, text: &str) -> String {
    let mut out = String::with_capacity(text.len() + who.len() + 3);
    for line in text.trim_end_matches('\n').split('\n') {
        out.push_str(who);
        out.push_str(": ");
        out.push_str(line);
        out.push('\n');
    }
    out
}

/// Write `message` to stderr, each line prefixed with this process's name, in one write; a
/// failure to write is ignored.
pub fn line(message: impl Display) {
    let text = prefixed(who(), &message.to_string());
    let _ = std::io::stderr().lock().write_all(text.as_bytes());
}

/// Write `text` to stdout and flush it. Unlike `print!`, a closed stdout is an error to
/// report, not a panic.
pub fn stdout(text: &str) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()
}

/// A writer for log records (`tracing`): each record, which arrives whole, goes out prefixed and
/// in one write, like [`line`]; failures are ignored.
#[derive(Debug, Clone, Copy, Default)]
pub struct Stderr;

impl std::io::Write for Stderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let text = prefixed(who(), &String::from_utf8_lossy(buf));
        let _ = std::io::stderr().lock().write_all(text.as_bytes());
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// `say!(…)`: [`line`] with `format!` arguments.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::say::line(format_args!($($arg)*))
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_line_is_prefixed_and_ends_once() {
        assert_eq!(prefixed("world", "a"), "world: a\n");
        assert_eq!(prefixed("world", "a\nb\n"), "world: a\nworld: b\n");
    }
}
