//! Structured logs through `tracing`.

use tracing_subscriber::EnvFilter;

/// `RUST_LOG` when set and valid, else `filter`, else `info`.
fn env_filter(filter: &str) -> EnvFilter {
    EnvFilter::try_from_default_env()
        .or_else(|_| EnvFilter::try_new(filter))
        .unwrap_or_else(|_| EnvFilter::new("info"))
}

/// Installs the global subscriber writing plain text (no colours) to `file`, appending: for a
/// program whose terminal shows something else (the demo's live table). `RUST_LOG` wins over
/// `filter` when set; does nothing if a subscriber is already installed.
pub fn init_to_file(filter: &str, file: std::fs::File) {
    let filter = env_filter(filter);
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(false)
        .with_writer(std::sync::Mutex::new(file))
        .try_init();
}

/// Installs the global subscriber: `filter` in `RUST_LOG` syntax (the
/// `RUST_LOG` variable wins when set), `json` for one JSON object per line.
pub fn init(filter: &str, json: bool) {
    let filter = env_filter(filter);
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let _ = if json {
        builder.json().try_init()
    } else {
        builder.try_init()
    };
}
