//! The command line's output ends where its reader does.
//!
//! Rust ignores SIGPIPE, so `mapwright simulate | head` made `println!`
//! panic with "failed printing to stdout: Broken pipe" once `head` had
//! read its lines. The subcommands that print restore the default
//! disposition and end quietly instead, as Unix tools do. `serve` keeps
//! it ignored: a viewer that goes away must be an error on its socket,
//! not the end of the server.

/// Restores SIGPIPE's default action (terminate) for this process.
#[cfg(unix)]
pub fn end_quietly_on_a_closed_pipe() {
    // SAFETY: setting a signal's disposition to SIG_DFL installs no
    // handler; it is done at the start of main, before any other thread.
    #[allow(unsafe_code)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Elsewhere nothing is needed.
#[cfg(not(unix))]
pub fn end_quietly_on_a_closed_pipe() {}
