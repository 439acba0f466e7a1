//! `asterism bench …`: measurements that print tables and write JSON (and plots).

pub mod accuracy;
pub mod browser;
pub mod child;
pub mod fanout;
pub mod fleet;
pub mod fleet_load;
mod fleet_target;
mod load;
pub mod metrics;
pub mod page;
pub mod plots;
pub mod readers;
pub mod robot_pose;
pub mod server;
pub mod soak;
pub mod stats;
pub mod survey_solver;
pub mod vision;
pub mod writes;
