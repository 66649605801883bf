//! The library's notes (`log` records: an ignored schedule cache, what tuning times) for a C host:
//! handed to the callback it installs, never printed.

use std::ffi::{c_char, c_void, CString};
use std::sync::{Once, RwLock};

/// Receives one note: its level (1 error, 2 warning, 3 info, 4 debug, 5 trace), its text (UTF-8,
/// valid during the call only) and the `user` pointer given with the callback. It may be called
/// from any thread that calls into vidm.
pub type VidmLogCallback = Option<unsafe extern "C" fn(level: i32, message: *const c_char, user: *mut c_void)>;

struct Sink {
    callback: VidmLogCallback,
    user: *mut c_void,
    max_level: log::LevelFilter,
}

// The host promises `user` may be used from any thread (the header says so).
unsafe impl Send for Sink {}
unsafe impl Sync for Sink {}

static SINK: RwLock<Sink> = RwLock::new(Sink { callback: None, user: std::ptr::null_mut(), max_level: log::LevelFilter::Off });

struct ToCallback;

impl log::Log for ToCallback {
    fn enabled(&self, metadata: &log::Metadata) -> bool {
        let sink = SINK.read().unwrap_or_else(std::sync::PoisonError::into_inner);
        sink.callback.is_some() && metadata.level() <= sink.max_level
    }

    fn log(&self, record: &log::Record) {
        let sink = SINK.read().unwrap_or_else(std::sync::PoisonError::into_inner);
        let Some(callback) = sink.callback.filter(|_| record.level() <= sink.max_level) else { return };
        // A NUL inside the text would cut it short: replaced.
        let text = CString::new(record.args().to_string().replace('\0', " ")).expect("no NUL left");
        unsafe { callback(record.level() as i32, text.as_ptr(), sink.user) };
    }

    fn flush(&self) {}
}

/// Installs `callback` for the library's notes up to `max_level` (1 errors only .. 5 everything;
/// 0 or a NULL callback: none), replacing any earlier one; `user` is passed back to it. Without a
/// callback the library says nothing. A host that installed its own Rust `log` logger first keeps it.
#[no_mangle]
pub extern "C" fn vidm_set_log_callback(callback: VidmLogCallback, max_level: i32, user: *mut c_void) {
    static INSTALL: Once = Once::new();
    INSTALL.call_once(|| {
        if log::set_logger(&ToCallback).is_ok() {
            log::set_max_level(log::LevelFilter::Trace);
        }
    });
    let max_level = match max_level {
        1 => log::LevelFilter::Error,
        2 => log::LevelFilter::Warn,
        3 => log::LevelFilter::Info,
        4 => log::LevelFilter::Debug,
        l if l >= 5 => log::LevelFilter::Trace,
        _ => log::LevelFilter::Off,
    };
    *SINK.write().unwrap_or_else(std::sync::PoisonError::into_inner) = Sink { callback, user, max_level };
}
