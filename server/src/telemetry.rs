//! Structured logs through `tracing`.

use tracing_subscriber::EnvFilter;

/// Installs the global subscriber: `filter` in `RUST_LOG` syntax (the
/// `RUST_LOG` variable wins when set), `json` for one JSON object per line.
pub fn init(filter: &str, json: bool) {
    let filter = EnvFilter::try_from_default_env()
        .or_else(|_| EnvFilter::try_new(filter))
        .unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let _ = if json {
        builder.json().try_init()
    } else {
        builder.try_init()
    };
}
