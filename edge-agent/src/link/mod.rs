//! The edge link: the robot's stream to the server, with a bounded replay
//! buffer so nothing acknowledged is lost and nothing is applied twice.

mod buffer;
mod client;
mod tls;

pub use buffer::{BufferStats, ReplayBuffer};
pub use client::{EdgeLink, LinkConfig, LinkStatus};
pub use tls::LinkTls;
