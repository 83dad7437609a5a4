//! stdout and stderr that may go away: `eepnet eval ... | head -c 10` closes the pipe, and
//! `eepnet eval > /dev/full` fills a disk. `println!` panics on both; the commands print through
//! [`outln!`](crate::outln) instead.
//!
//! - stdout closed by its reader (`BrokenPipe`): the rest of the output is dropped without a
//!   word and the command goes on, so the files it writes (`--json`, pictures) are still
//!   complete and the exit status still says whether the work succeeded.
//! - any other write error on stdout (a full disk): an error naming stdout, exit status 1.
//! - stderr ([`errln!`](crate::errln)): best effort, errors ignored (there is nowhere left to
//!   report them).

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);
static STDOUT_CLAIMED: AtomicBool = AtomicBool::new(false);

/// An output file is `-` (stdout): from now on the report ([`outln!`](crate::outln)) goes to
/// stderr, so the file's bytes stay alone on stdout.
pub fn claim_stdout() {
    STDOUT_CLAIMED.store(true, Ordering::Relaxed);
}

/// Writes `args` to stdout (see the module doc); `Err` only for a write error other than a closed
/// pipe.
pub fn out_fmt(args: std::fmt::Arguments) -> anyhow::Result<()> {
    if STDOUT_CLOSED.load(Ordering::Relaxed) {
        return Ok(());
    }
    if STDOUT_CLAIMED.load(Ordering::Relaxed) {
        err_fmt(args);
        return Ok(());
    }
    let mut o = std::io::stdout().lock();
    match o.write_fmt(args) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            STDOUT_CLOSED.store(true, Ordering::Relaxed);
            Ok(())
        }
        Err(e) => Err(anyhow::Error::new(e).context("writing to stdout")),
    }
}

/// Whether stdout's reader has gone away.
pub fn stdout_closed() -> bool {
    STDOUT_CLOSED.load(Ordering::Relaxed)
}

/// Writes `args` to stderr; errors are ignored.
pub fn err_fmt(args: std::fmt::Arguments) {
    let _ = std::io::stderr().lock().write_fmt(args);
}

/// `println!` that returns `anyhow::Result<()>` instead of panicking (module doc).
#[macro_export]
macro_rules! outln {
    () => {
        $crate::console::out_fmt(format_args!("\n"))
    };
    ($($t:tt)*) => {
        $crate::console::out_fmt(format_args!("{}\n", format_args!($($t)*)))
    };
}

/// `print!` that returns `anyhow::Result<()>` instead of panicking (module doc).
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => {
        $crate::console::out_fmt(format_args!($($t)*))
    };
}

/// `eprintln!` that never panics (module doc).
#[macro_export]
macro_rules! errln {
    ($($t:tt)*) => {
        $crate::console::err_fmt(format_args!("{}\n", format_args!($($t)*)))
    };
}
