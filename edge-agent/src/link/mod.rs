//! The edge link: the robot's stream to the server — or to one of several
//! servers that share one database, with failover between them ([`failover`])
//! — with a bounded replay buffer so nothing acknowledged is lost and nothing
//! is applied twice.

mod buffer;
mod client;
pub mod failover;
mod tls;

pub use buffer::{BufferStats, ReplayBuffer};
pub use client::{EdgeLink, LinkConfig, LinkStatus};
pub use tls::LinkTls;
