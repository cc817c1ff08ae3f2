//! What a command prints for its user on standard output, which may be a pipe whose reader has
//! gone (`fulcrum report | head -3`). A line that cannot be written is dropped and so is every
//! line after it: the command goes on (a training run still finishes and writes its files) and
//! exits as it would have, instead of panicking as `println!` does on a closed pipe.

use std::io::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};

static CLOSED: AtomicBool = AtomicBool::new(false);

/// Writes one line (see the module's doc); [`say!`](crate::say) is the way to call it.
pub fn line(args: std::fmt::Arguments<'_>) {
    if CLOSED.load(Ordering::Relaxed) {
        return;
    }
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_fmt(args).and_then(|()| out.write_all(b"\n")) {
        CLOSED.store(true, Ordering::Relaxed);
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            tracing::warn!("standard output failed, nothing more is printed there: {e}");
        }
    }
}

/// Writes text that ends its own lines (a table), as [`line`] does.
pub fn text(text: &str) {
    line(format_args!("{}", text.strip_suffix('\n').unwrap_or(text)));
}

/// `println!` for a command's output to its user: a closed standard output drops the line
/// instead of panicking ([`line`]).
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::stdout::line(format_args!($($arg)*))
    };
}
