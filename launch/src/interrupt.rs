//! Ctrl-C and SIGTERM to the launcher: noted, never acted on in the
//! handler; the supervisor reads the note and stops the stack in order.

use std::sync::atomic::{AtomicBool, Ordering};

/// True once Ctrl-C (or SIGTERM) reached the launcher.
pub fn interrupted() -> bool {
    STOP.load(Ordering::SeqCst)
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Ctrl-C and SIGTERM stop the run in order instead of ending the launcher.
pub fn install() {
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}
