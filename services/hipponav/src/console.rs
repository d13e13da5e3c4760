//! What `hipponav` prints, and how much: `-q` the result only, default a start
//! line, progress, warnings and the result, `-v` everything (child logs too).
//! A closed stdout (`| head -1`) stops the printing, never the program: the run
//! still finishes and writes its files.
use std::io::Write;
use std::sync::atomic::{AtomicBool, AtomicI8, Ordering};

static LEVEL: AtomicI8 = AtomicI8::new(0);
static STDOUT_GONE: AtomicBool = AtomicBool::new(false);
static STDERR_GONE: AtomicBool = AtomicBool::new(false);

/// -1 quiet, 0 default, 1 verbose.
pub fn set_level(quiet: bool, verbose: u8) {
    let l = if quiet { -1 } else { verbose.min(1) as i8 };
    LEVEL.store(l, Ordering::Relaxed);
}

pub fn quiet() -> bool {
    LEVEL.load(Ordering::Relaxed) < 0
}

pub fn verbose() -> bool {
    LEVEL.load(Ordering::Relaxed) > 0
}

fn write(to_stderr: bool, text: &str) {
    let gone = if to_stderr {
        &STDERR_GONE
    } else {
        &STDOUT_GONE
    };
    if gone.load(Ordering::Relaxed) {
        return;
    }
    let r = if to_stderr {
        writeln!(std::io::stderr().lock(), "{text}")
    } else {
        let mut o = std::io::stdout().lock();
        writeln!(o, "{text}").and_then(|_| o.flush())
    };
    if r.is_err() {
        gone.store(true, Ordering::Relaxed);
    }
}

/// A result line: printed even with -q.
pub fn result(text: &str) {
    write(false, text);
}

/// Normal output (start line, progress, map): not with -q.
pub fn info(text: &str) {
    if !quiet() {
        write(false, text);
    }
}

/// Detail: only with -v.
pub fn detail(text: &str) {
    if verbose() {
        write(false, text);
    }
}

/// Warnings and errors on stderr: not with -q.
pub fn warn(text: &str) {
    if !quiet() {
        write(true, text);
    }
}

/// An error on stderr, printed even with -q.
pub fn error(text: &str) {
    write(true, text);
}

/// Child output streamed with -v, on the stream it came from.
pub fn stream(to_stderr: bool, text: &str) {
    write(to_stderr, text);
}

/// `println!` that survives a closed stdout.
#[macro_export]
macro_rules! say {
    ($($t:tt)*) => { $crate::console::info(&format!($($t)*)) };
}
