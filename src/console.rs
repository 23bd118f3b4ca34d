//! Lines for the user on stdout and stderr that never panic. `println!` and `eprintln!` panic
//! when the reader has gone away (EPIPE: `rockflow run CASE --quiet 2>&1 | head -1` closes the
//! pipe after one line); a simulation should then go on and write its files, so these drop the
//! line instead. Use [`outln!`](crate::outln) and [`errln!`](crate::errln) everywhere the
//! binary and the library print.

use std::io::Write;

/// Writes one line to stdout; a write error (closed pipe, full disk) drops the line.
pub fn out_line(args: std::fmt::Arguments) {
    let mut out = std::io::stdout().lock();
    let _ = out.write_fmt(args).and_then(|()| out.write_all(b"\n"));
}

/// Writes one line to stderr; a write error drops the line.
pub fn err_line(args: std::fmt::Arguments) {
    let mut err = std::io::stderr().lock();
    let _ = err.write_fmt(args).and_then(|()| err.write_all(b"\n"));
}

/// `println!` that ignores a closed stdout.
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::console::out_line(format_args!($($arg)*))
    };
}

/// `eprintln!` that ignores a closed stderr.
#[macro_export]
macro_rules! errln {
    ($($arg:tt)*) => {
        $crate::console::err_line(format_args!($($arg)*))
    };
}
